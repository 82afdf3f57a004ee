"""The compiled planner (issue 21): eq. stackelberg2's search written once as a numba
function of one arrival (:func:`cone_env.theory.stackelberg.plan_row`), run over rows by
:func:`~cone_env.theory.stackelberg_simplified` and directly by the analytic defender.

* The search equals, field by field and to the bit, an independent vectorised numpy
  coding of eq. stackelberg2 (the (B, 2, n) broadcasting the package used before), over
  random arrivals in the paper's cone, non-convex ones, a narrow one and geometries where
  the escape bound fails (the exact escape test per candidate), for every option.
* The numpy wrapper's rows are :func:`plan_row`'s, and the defender's plans are the
  wrapper's.
* The compiled scalars of eq. escape_condition / guard_condition equal the numpy
  predicates of :mod:`cone_env.theory.conditions`.
* ``NUMBA_DISABLE_JIT=1`` runs the planner as Python and gives the same plans.
"""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
from cone_env.agents import AnalyticDefender

from cone_env.params import GameParams
from cone_env.theory import (
    capture_point,
    capture_table,
    capture_table_point,
    distance_to_target,
    escape_margin_exact,
    max_radius_in_sector,
    stackelberg_simplified,
)
from cone_env.theory._util import length_tol, sector_max_radius, target_distance
from cone_env.theory.stackelberg import TIE_TOL, _candidates, plan_inputs, plan_row

GEOMETRIES = {
    "paper": GameParams(),
    "nonconvex-120": GameParams(phi=math.radians(120)),
    "nonconvex-170": GameParams(phi=math.radians(170)),
    "narrow-2deg": GameParams(phi=math.radians(2)),
    "no-escape-bound": GameParams(rho_t=6.0),  # rho_t < 2 gamma rho_a: escape_ok False
    "no-escape-bound-slow": GameParams(nu=0.7, rho_t=2.7),
}

OPTIONS = [
    {"refine": False},
    {"refine": False, "nonconvex": "cap", "force": True},
    {"refine": False, "nonconvex": "geodesic", "n_candidates": 64, "unsensed": True},
    {"refine": False, "lemma3": "paper", "engagement": "full", "n_candidates": 40},
    {"tau_step": 0.05, "refine": False, "unsensed": True, "force": True},
    # the analytic defender's plan
    {"tau_step": 0.05, "refine": False, "capture_points": False, "unsensed": True,
     "via_centre_slack": 0.05, "sense_margin": 4e-3, "nonconvex": "geodesic"},
]


def _arrivals(p: GameParams, seed: int, n: int = 120) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    r, th = rng.uniform(0.0, p.r_out, n), rng.uniform(-p.phi, p.phi, n)
    xd = np.stack([r * np.cos(th), r * np.sin(th)], axis=1)
    ta = rng.uniform(-p.phi, p.phi, n)
    xd[:4] = 0.0  # the target centre, the attacker on the axis, on the walls
    ta[2:6] = (0.0, 0.0, p.phi, -p.phi)
    xd[6:9, 1] = 0.0
    return xd, ta


def _reference(p: GameParams, xd0: np.ndarray, ta0: np.ndarray, **kw) -> dict[str, np.ndarray]:
    """eq. stackelberg2 over the tangent candidates, vectorised in numpy over (B, 2, n):
    the oracle for the compiled search (table capture points, no refinement)."""
    nonconvex = kw.get("nonconvex", "paper")
    cand = _candidates(p, kw.get("n_candidates", 256), kw.get("tau_step"))
    table = capture_table(p, kw.get("engagement", "tangent"), kw.get("lemma3", "exact"),
                          nonconvex)
    tol, B = length_tol(p), len(ta0)
    flip = (ta0 < 0.0) | ((ta0 == 0.0) & (xd0[:, 1] < 0.0))
    xd = np.where(flip[:, None], xd0 * [1.0, -1.0], xd0)
    ta = np.where(flip, -ta0, ta0)
    xr = (np.cos(ta) * xd[:, 0] + np.sin(ta) * xd[:, 1])[:, None, None]
    yr = (np.cos(ta) * xd[:, 1] - np.sin(ta) * xd[:, 0])[:, None, None]
    th_d = np.arctan2(xd[:, 1], xd[:, 0])
    side = np.where(th_d - ta >= 0.0, 1.0, -1.0)
    sg = side[:, None, None] * np.array([[1.0], [-1.0]])
    ta3 = ta[:, None, None]
    ddx, ddy = cand.ex - xr, sg * cand.ey - yr
    deficit = np.sqrt(ddx * ddx + ddy * ddy) - cand.tau
    if p.phi > math.pi / 2:
        via = cand.r_eng + np.hypot(xr, yr) + kw.get("via_centre_slack", 0.0) - cand.tau
        if nonconvex == "geodesic":
            far = np.abs(th_d[:, None, None] - (ta3 + sg * cand.phi_eng)) > math.pi
            deficit = np.where(far, via, deficit)
        else:
            far = (np.abs(th_d - ta) > math.pi)[:, None, None]
            deficit = np.where(far, np.inf if nonconvex == "cap" else via, deficit)
    abs_psi = np.abs(np.pi - np.mod(np.pi - (ta3 + sg * cand.psi_rel), 2.0 * np.pi))
    # the table read on its uniform grid (np.interp rounds differently)
    u = np.minimum(abs_psi / (table.psi[1] - table.psi[0]), table.psi.size - 1.0)
    j = np.minimum(u.astype(np.intp), table.psi.size - 2)
    value = table.value[j] + (u - j) * (table.value[j + 1] - table.value[j])
    ok = (np.abs(ta3 + sg * cand.phi_eng) <= p.phi + 1e-12) & (abs_psi <= table.psi_max)
    if not cand.escape_ok:
        a = p.r_out - p.nu * cand.tau
        th = ta3 + sg * cand.theta
        xc = np.stack([a * np.cos(ta3) - p.beta * p.rho_a * np.cos(th),
                       a * np.sin(ta3) - p.beta * p.rho_a * np.sin(th)], axis=-1)
        ok &= escape_margin_exact(p, xc, p.ac_radius) >= -tol
    if kw.get("unsensed"):
        t = np.maximum(cand.tau, 1e-12)
        rate = cand.dx * (ddx / t + p.nu) + sg * cand.dy * (ddy / t)
        start_ok = np.hypot(xr - p.r_out, yr) >= p.rho_a - tol
        ok &= (rate <= tol - kw.get("sense_margin", 0.0)) & start_ok
    feasible = ok & (deficit <= tol)
    if cand.front:
        feasible[:, :, -1] &= ~feasible[:, :, :-1].reshape(B, -1).any(axis=1)[:, None]
    capturable = feasible.reshape(B, -1).any(axis=1)
    v = np.where(feasible, value, -np.inf)
    forced = np.zeros(B, dtype=bool)
    if kw.get("force"):
        forced = ~capturable & ok.reshape(B, -1).any(axis=1)
        d = np.where(ok, deficit, np.inf)
        dmin = d.reshape(B, -1).min(axis=1)[:, None, None]
        v = np.where(forced[:, None, None], np.where(d <= dmin + tol, value, -np.inf), v)
    near = v >= v.reshape(B, -1).max(axis=1)[:, None, None] - TIE_TOL
    k = np.argmax(near[:, 0] | near[:, 1], axis=1)
    rows = np.arange(B)
    s_idx = np.where(near[rows, 0, k], 0, 1)
    chosen = capturable | forced
    sgn = np.where(s_idx == 0, side, -side)
    th = np.where(chosen, sgn * cand.theta[k], 0.0)
    tau = np.where(chosen, cand.tau[k], 0.0)
    a = p.r_out - p.nu * tau
    e = np.stack([np.cos(ta + th), np.sin(ta + th)], axis=1)
    xa = a[:, None] * np.stack([np.cos(ta), np.sin(ta)], axis=1)
    psi = np.pi - np.mod(np.pi - (ta + sgn * cand.psi_rel[k]), 2.0 * np.pi)
    cp = capture_table_point(table, psi, p.phi)
    m = np.array([1.0, -1.0])
    out = {
        "capturable": capturable,
        "forced": forced,
        "tau": tau,
        "theta": np.where(flip, -th, th),
        "x_eng": np.where(chosen[:, None], xa + p.rho_a * e, xd),
        "ac_centre": np.where(chosen[:, None], xa - p.beta * p.rho_a * e, xd),
        "value": np.where(chosen, value[rows, s_idx, k], 0.0),
        "capture_point": np.where(chosen[:, None], cp, 0.0),
    }
    for f in ("x_eng", "ac_centre", "capture_point"):
        out[f] = np.where(flip[:, None], out[f] * m, out[f])
    return out


@pytest.mark.parametrize("name", list(GEOMETRIES))
def test_compiled_search_equals_a_numpy_coding_of_eq_stackelberg2(name: str) -> None:
    p = GEOMETRIES[name]
    xd, ta = _arrivals(p, seed=len(name))
    kinds = set()
    for kw in OPTIONS:
        res = stackelberg_simplified(p, xd, ta, **kw)
        ref = _reference(p, xd, ta, **kw)
        for f, want in ref.items():
            got = getattr(res, f)
            if got is None:
                continue
            np.testing.assert_array_equal(got, want, err_msg=f"{kw} {f}")  # to the bit
        kinds.add((bool(res.capturable.any()), bool((~res.capturable).any()),
                   bool(res.forced.any())))
    assert any(k[0] for k in kinds) and any(k[1] for k in kinds)  # both kinds of rows


@pytest.mark.parametrize("name", list(GEOMETRIES))
def test_wrapper_rows_are_the_compiled_rows(name: str) -> None:
    """The numpy wrapper over a batch and :func:`plan_row` called one arrival at a time."""
    p = GEOMETRIES[name]
    xd, ta = _arrivals(p, seed=3 + len(name), n=40)
    for kw in OPTIONS:
        res = stackelberg_simplified(p, xd, ta, **kw)
        inp = plan_inputs(
            p, **{k: v for k, v in kw.items() if k not in ("refine", "capture_points")},
            table_points=kw.get("capture_points", True),
        )
        n = inp.cand.shape[1]
        fbuf, bbuf = np.empty((2, 2, n)), np.empty((2, 2, n), dtype=bool)
        for i in range(len(ta)):
            row = plan_row(float(xd[i, 0]), float(xd[i, 1]), float(ta[i]), *inp, fbuf, bbuf)
            assert (row[0], row[1]) == (res.capturable[i], res.forced[i])
            got = np.array(row[2:9])
            want = np.array([res.tau[i], res.theta[i], *res.x_eng[i], *res.ac_centre[i],
                             res.value[i]])
            np.testing.assert_array_equal(got, want)
            if res.capture_point is not None:
                np.testing.assert_array_equal(row[9:], res.capture_point[i])


def test_refined_capture_points_are_the_exact_routine_on_the_chosen_circles() -> None:
    p = GEOMETRIES["nonconvex-120"]
    xd, ta = _arrivals(p, seed=8, n=30)
    res = stackelberg_simplified(p, xd, ta, force=True)
    table = stackelberg_simplified(p, xd, ta, force=True, refine=False)
    for f in ("capturable", "tau", "theta", "x_eng", "ac_centre", "forced"):
        np.testing.assert_array_equal(getattr(res, f), getattr(table, f))
    c = res.capturable | res.forced
    cp, val = capture_point(p, res.ac_centre[c], p.ac_radius)
    np.testing.assert_allclose(res.capture_point[c], cp, atol=1e-12)
    np.testing.assert_array_equal(res.value[c], np.where(np.isfinite(val), val, table.value[c]))
    assert not res.capture_point[~c].any() and not res.value[~c].any()


@pytest.mark.parametrize("name", ["paper", "nonconvex-120", "no-escape-bound"])
def test_the_defender_plans_what_the_wrapper_finds(name: str) -> None:
    """AnalyticDefender._plan (the compiled planner on its rows) against
    stackelberg_simplified with the defender's options."""
    from cone_env.agents.defender import _plan_keywords

    p = GEOMETRIES[name].replace(num_attackers=3)
    xd, ta = _arrivals(p, seed=11, n=50)
    xa = (p.r_out * np.stack([np.cos(ta), np.sin(ta)], axis=1)).astype(np.float32)
    xa = xa.astype(np.float64)
    ta0 = np.clip(np.arctan2(xa[:, 1], xa[:, 0]), -p.phi, p.phi)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        d = AnalyticDefender(p)
    d.reset(len(ta))
    rows = np.arange(len(ta))[::2]  # some rows only
    eng = np.full(len(ta), 1, dtype=np.int64)
    d._plan(rows, np.concatenate([xd, xa], axis=1), eng)
    res = stackelberg_simplified(p, xd[rows], ta0[rows], refine=False, tau_step=p.dt,
                                 capture_points=False, **_plan_keywords(p))
    np.testing.assert_array_equal(d.log_capturable[rows, 1], res.capturable)
    np.testing.assert_array_equal(d.theta_rel[rows], res.theta)
    np.testing.assert_array_equal(d.theta_a0[rows], ta0[rows])
    k = np.maximum(np.rint(res.tau / p.dt).astype(np.int64), 1)
    np.testing.assert_array_equal(d.k_eng[rows], k)
    np.testing.assert_array_equal(d.log_value[rows, 1], np.where(res.capturable, res.value,
                                                                 np.nan))
    np.testing.assert_array_equal(d.phase[rows], np.where(res.capturable, 1, 3))
    assert not d.phase[1::2].any() and not d.log_capturable[:, [0, 2]].any()
    assert (np.linalg.norm(d.vel[rows], axis=1) <= 1.0 + 1e-12).all()
    assert d.plans == len(rows) and d.planning_ms_per_arrival() > 0.0


@pytest.mark.parametrize("phi", [math.radians(60), math.radians(120), 0.05])
def test_the_numpy_predicates_are_the_compiled_scalars_over_arrays(phi: float) -> None:
    """``max_radius_in_sector`` and ``distance_to_target`` run the planner's scalars (one
    copy of eq. escape_condition and eq. guard_condition), with numpy's shapes: a scalar
    radius and leading axes broadcast."""
    rng = np.random.default_rng(5)
    n = 2000
    c = rng.uniform(-15.0, 15.0, (n, 2))
    c[:20] = 0.0
    rho = rng.uniform(0.0, 6.0, n)
    ang = np.abs(np.arctan2(c[:, 1], c[:, 0]))
    far = [sector_max_radius(c[i, 0], c[i, 1], ang[i], rho[i], phi) for i in range(n)]
    np.testing.assert_array_equal(far, max_radius_in_sector(c, rho, phi))
    p = GameParams(phi=phi)
    dist = [target_distance(c[i, 0], c[i, 1], ang[i], p.r0, phi) for i in range(n)]
    np.testing.assert_array_equal(dist, distance_to_target(p, c))
    grid = c.reshape(40, 50, 2)
    np.testing.assert_array_equal(distance_to_target(p, grid), np.reshape(dist, (40, 50)))
    one = [sector_max_radius(c[i, 0], c[i, 1], ang[i], 2.5, phi) for i in range(n)]
    np.testing.assert_array_equal(max_radius_in_sector(grid, 2.5, phi), np.reshape(one, (40, 50)))
    assert max_radius_in_sector(c[7], rho[7], phi).shape == ()


_PLAN_SCRIPT = """
import hashlib, math, warnings
import numpy as np
from cone_env.params import GameParams
from cone_env.theory import stackelberg_simplified
from cone_env.agents import AnalyticDefender
warnings.simplefilter("ignore")
h = hashlib.sha256()
for p in (GameParams(phi=math.radians(120), num_attackers=2), GameParams(rho_t=6.0)):
    rng = np.random.default_rng(1)
    r, th = rng.uniform(0, p.r_out, 12), rng.uniform(-p.phi, p.phi, 12)
    xd = np.stack([r * np.cos(th), r * np.sin(th)], 1)
    ta = rng.uniform(-p.phi, p.phi, 12)
    for kw in ({"refine": False, "force": True},
               {"refine": False, "tau_step": p.dt, "unsensed": True, "nonconvex": "geodesic"}):
        res = stackelberg_simplified(p, xd, ta, n_candidates=32, **kw)
        for f in ("capturable", "tau", "theta", "x_eng", "value", "capture_point"):
            h.update(np.ascontiguousarray(getattr(res, f)).tobytes())
    d = AnalyticDefender(p)
    d.reset(12)
    x = np.concatenate([xd, p.r_out * np.stack([np.cos(ta), np.sin(ta)], 1)], 1)
    d._plan(np.arange(12), x, np.zeros(12, dtype=np.int64))
    for a in (d.theta_rel, d.k_eng, d.vel, d.via_centre, d.log_value):
        h.update(np.ascontiguousarray(a).tobytes())
print(h.hexdigest())
"""


def test_the_planner_runs_as_python_under_numba_disable_jit() -> None:
    """``NUMBA_DISABLE_JIT=1``: the search, its wrapper and the defender's compiled
    bookkeeping run as their Python source and give the same plans, to the bit."""
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run([sys.executable, "-c", _PLAN_SCRIPT], env=env, capture_output=True,
                         text=True, timeout=600, check=False)
    assert out.returncode == 0, out.stderr
    here = subprocess.run([sys.executable, "-c", _PLAN_SCRIPT], capture_output=True,
                          text=True, timeout=600, check=False)
    assert here.returncode == 0, here.stderr
    assert out.stdout.strip() == here.stdout.strip()
    assert len(hashlib.sha256().hexdigest()) == len(out.stdout.strip())
