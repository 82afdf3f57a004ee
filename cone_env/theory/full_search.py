"""The defender's max-min engagement over the full capturable set (eq. stackelberg): the
tangent search of :mod:`cone_env.theory.stackelberg` as its floor, plus a (tau, theta)
grid kept by the exact predicates and the same reachability rule
(:func:`~cone_env.theory.stackelberg.reach_deficit`, here over the grid). Slow by design."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cone_env.params import GameParams
from cone_env.theory._util import check_choice, hypot2, length_tol, rot
from cone_env.theory.capture import NONCONVEX, capture_point
from cone_env.theory.conditions import escape_margin_exact, guard_margin_exact
from cone_env.theory.reach import ENGAGEMENTS
from cone_env.theory.stackelberg import (
    TIE_TOL,
    StackelbergResult,
    _canonical,
    _check_inputs,
    reach_deficit,
    stackelberg_simplified,
)

__all__ = ["stackelberg_full"]


@njit(cache=True)
def _reach_rows(line: np.ndarray, r_eng: np.ndarray, r_d: float, tau: np.ndarray, wide: bool,
                nonconvex: int, far_bearing: np.ndarray, far_entry: bool, slack: float,
                out: np.ndarray) -> None:
    for i in range(line.shape[0]):
        out[i] = reach_deficit(line[i], r_eng[i], r_d, tau[i], wide, nonconvex, far_bearing[i],
                               far_entry, slack)


def _reach_deficit(
    params: GameParams,
    r: float,
    th_d: float,
    theta_a0: float,
    r_eng: np.ndarray,
    ang_eng: np.ndarray,
    tau: np.ndarray,
    nonconvex: str,
    via_centre_slack: float = 0.0,
) -> np.ndarray:
    """:func:`reach_deficit` from the defender at polar ``(r, th_d)`` to each engagement
    point ``(r_eng, ang_eng)`` at ``tau`` (the entry angle ``theta_a0``)."""
    line = np.sqrt(np.maximum(r * r + r_eng * r_eng - 2.0 * r * r_eng * np.cos(th_d - ang_eng),
                              0.0))
    out = np.empty(line.shape)
    _reach_rows(line, np.ascontiguousarray(r_eng, dtype=np.float64), float(r),
                np.ascontiguousarray(tau, dtype=np.float64), params.phi > math.pi / 2,
                NONCONVEX.index(nonconvex), np.abs(th_d - ang_eng) > math.pi,
                bool(abs(th_d - theta_a0) > math.pi), float(via_centre_slack), out)
    return out



def stackelberg_full(
    params: GameParams,
    xd0: np.ndarray,
    theta_a0: np.ndarray,
    *,
    engagement: str = "tangent",
    lemma3: str = "exact",
    nonconvex: str = "paper",
    n_tau: int = 48,
    n_theta: int = 48,
    n_boundary: int = 64,
    n_tangent: int = 256,
    n_finalists: int = 4,
    tau_step: float | None = None,
    unsensed: bool = False,
    via_centre_slack: float = 0.0,
    sense_margin: float = 0.0,
) -> StackelbergResult:
    """Defender's max-min engagement over the full capturable set (eq. stackelberg).

    The tangent candidates of eq. stackelberg2 are :func:`stackelberg_simplified` itself,
    called with the same readings, premise and slack (``n_tangent`` candidates or the
    ``tau_step`` grid; its value exact by the capture-point routine): its choice is the
    floor, so the full search is never worse on the same inputs (the value is ``>=`` that
    call's, the choice identical unless beaten). On top, a (tau, theta) grid over
    (0, rho_t / nu) x (-pi, pi] (tau on multiples of ``tau_step`` if given), kept where
    in S_engage (exact predicates), the engagement point is in the cone and reachable
    (``via_centre_slack`` on paths through the centre) and, with ``unsensed``, where the
    approach stays outside the attacker's sensing disc until tau, closing on it at the
    end at least at ``sense_margin`` (the same test as :func:`stackelberg_simplified`;
    on a path through the centre, of its last leg). Each grid candidate's value is min P
    over its AC by the batched capture-point routine (``n_boundary`` samples), the best
    ``n_finalists`` are re-valued at the simplified table's precision, and the best of
    them replaces the tangent choice only if it beats it by more than :data:`TIE_TOL`.
    Slow by design (the paper calls it intractable in real time)."""
    check_choice("engagement", engagement, ENGAGEMENTS)
    xd0, theta_a0 = _check_inputs(params, xd0, theta_a0)
    B = xd0.shape[0]
    if int(n_finalists) < 1:
        raise ValueError(f"n_finalists must be >= 1, got {n_finalists!r}")
    readings = {"engagement": engagement, "lemma3": lemma3, "nonconvex": nonconvex}
    # the simplified (tangent) set, under the same premise: the floor of the max-min
    base = stackelberg_simplified(
        params,
        xd0,
        theta_a0,
        n_candidates=n_tangent,
        tau_step=tau_step,
        unsensed=unsensed,
        via_centre_slack=via_centre_slack,
        sense_margin=sense_margin,
        **readings,
    )
    xd, ta, flip = _canonical(xd0, theta_a0)
    tol = length_tol(params)
    t_hi = params.rho_t / params.nu
    tau_g = (np.arange(n_tau) + 0.5) * t_hi / n_tau
    if tau_step:
        tau_g = np.unique(np.maximum(np.rint(tau_g / tau_step), 1.0)) * tau_step
    th_g = (np.arange(n_theta) + 0.5) * 2.0 * np.pi / n_theta - np.pi
    TAU, TH = (g.ravel() for g in np.meshgrid(tau_g, th_g, indexing="ij"))  # tau-major
    a = params.r_out - params.nu * TAU
    rel_e = np.stack((np.cos(TH), np.sin(TH)), axis=-1)
    rel_xa = np.stack((a, np.zeros_like(a)), axis=-1)
    x_eng_rel = rel_xa + params.rho_a * rel_e
    xc_rel = rel_xa - params.beta * params.rho_a * rel_e
    r_eng = hypot2(x_eng_rel)
    ang_rel = np.arctan2(x_eng_rel[:, 1], x_eng_rel[:, 0])
    rad = params.ac_radius
    # the grid's own choice per arrival (canonical frame); NaN tau: none
    g_tau = np.full(B, np.nan)
    g_th, g_val = np.zeros(B), np.full(B, -np.inf)
    g_xe, g_xc, g_cp = np.zeros((B, 2)), np.zeros((B, 2)), np.zeros((B, 2))
    for b in range(B):
        xc = rot(xc_rel, ta[b])
        x_eng = rot(x_eng_rel, ta[b])
        ok = (guard_margin_exact(params, xc, rad) >= -tol) & (
            escape_margin_exact(params, xc, rad) >= -tol
        )
        ok &= np.abs(ang_rel + ta[b]) <= params.phi + 1e-12
        rb = float(hypot2(xd[b]))
        thd = float(np.arctan2(xd[b, 1], xd[b, 0]))
        deficit = _reach_deficit(
            params,
            np.float64(rb),
            np.float64(thd),
            np.float64(ta[b]),
            r_eng,
            ang_rel + ta[b],
            TAU,
            nonconvex,
            via_centre_slack,
        )
        ok &= deficit <= tol
        if unsensed:
            rate = _grid_unsensed(
                params, xd[b], ta[b], rb, thd, TAU, TH, x_eng, ang_rel + ta[b], nonconvex
            )
            ok &= rate <= tol - sense_margin
        idx = np.flatnonzero(ok)
        if idx.size == 0:
            continue
        _, val = capture_point(
            params, xc[idx], rad, n_boundary=n_boundary, n_rings=2, refine=3, **readings
        )
        # re-value the best few at the precision of the tangent table (capture_point's
        # defaults), so that the comparison with the tangent choice is like for like
        m = min(int(n_finalists), idx.size)
        fin = np.sort(np.argpartition(-val, m - 1)[:m])  # sorted: still tau-major
        cp, val = capture_point(params, xc[idx[fin]], rad, **readings)
        j = int(np.argmax(val >= np.max(val) - TIE_TOL))  # earliest tau wins ties
        i = idx[fin[j]]
        g_tau[b], g_th[b], g_val[b] = TAU[i], TH[i], val[j]
        g_xe[b], g_xc[b], g_cp[b] = x_eng[i], xc[i], cp[j]
    mirror = np.array([1.0, -1.0])
    fl = flip[:, None]
    g_th = np.where(flip, -g_th, g_th)
    g_xe, g_xc, g_cp = (np.where(fl, v * mirror, v) for v in (g_xe, g_xc, g_cp))
    grid = np.isfinite(g_tau) & np.isfinite(g_val)
    grid &= ~base.capturable | (g_val > base.value + TIE_TOL)
    assert base.capture_point is not None  # (capture_points=True)
    g2 = grid[:, None]
    return StackelbergResult(
        capturable=base.capturable | grid,
        tau=np.where(grid, g_tau, base.tau),
        theta=np.where(grid, g_th, base.theta),
        x_eng=np.where(g2, g_xe, base.x_eng),
        ac_centre=np.where(g2, g_xc, base.ac_centre),
        value=np.where(grid, g_val, base.value),
        capture_point=np.where(g2, g_cp, base.capture_point),
        forced=np.zeros(B, dtype=bool),
    )


def _grid_unsensed(
    params: GameParams,
    xd: np.ndarray,
    ta: float,
    rb: float,
    thd: float,
    tau: np.ndarray,
    th: np.ndarray,
    x_eng: np.ndarray,
    ang_eng: np.ndarray,
    nonconvex: str,
) -> np.ndarray:
    """``d(tau) . d'(tau)`` of the approach to each grid candidate (d = x_D - x_A): the
    approach stays unsensed until tau iff this is <= 0 (|d|^2 is convex along a straight
    constant-speed leg, |d(tau)| = rho_a) and the leg starts outside the sensing disc;
    ``+inf`` where it starts inside. A path through the centre (the geodesic rule) is
    judged on its last leg, from the centre at time |x_d0| (the first leg runs away from
    an attacker more than pi away in bearing)."""
    t = np.maximum(tau, 1e-12)
    u_a = np.array([math.cos(ta), math.sin(ta)])
    start = xd
    t_leg = t
    a0 = np.full_like(tau, params.r_out)  # attacker's distance at the leg's start
    if params.phi > math.pi / 2 and nonconvex == "geodesic":
        via = np.abs(thd - ang_eng) > math.pi
        t_leg = np.where(via, np.maximum(t - rb, 1e-12), t)
        a0 = np.where(via, params.r_out - params.nu * np.minimum(rb, t), a0)
        start = np.where(via[:, None], 0.0, xd)
    vel = (x_eng - start) / t_leg[:, None]
    d_end = params.rho_a * np.stack((np.cos(ta + th), np.sin(ta + th)), axis=-1)
    rate = d_end @ u_a * params.nu + np.sum(d_end * vel, axis=-1)
    d0 = start - a0[:, None] * u_a
    return np.where(hypot2(d0) >= params.rho_a - length_tol(params), rate, np.inf)
