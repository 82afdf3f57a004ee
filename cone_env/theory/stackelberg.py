"""The defender's Stackelberg choice of the engagement (eq. stackelberg2 over the simplified
capturable set, eq. stackelberg over the full one)."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from cone_env.geometry import unit
from cone_env.params import GameParams
from cone_env.theory._util import (
    GeometryKey,
    as_array,
    as_points,
    check_choice,
    geometry_key,
    hypot2,
    length_tol,
    params_from_key,
    rot,
    uniform_interp,
    wrap,
)
from cone_env.theory.capture import capture_point, capture_table, capture_table_point
from cone_env.theory.conditions import escape_margin_exact, guard_margin_exact, tangent_theta
from cone_env.theory.reach import ENGAGEMENTS, _tangent_param

__all__ = [
    "MAX_CANDIDATES",
    "TIE_TOL",
    "StackelbergResult",
    "stackelberg_full",
    "stackelberg_simplified",
]

TIE_TOL = 1e-9
"""Values within this of the best are ties (broken toward the earliest tau); it absorbs the
table's interpolation error on the plateau where min P over the AC is exactly constant."""


_SIGNS = np.array([[1.0], [-1.0]])  # (2, 1): the sign axis of the (B, 2, n) arrays
_SIGNS.flags.writeable = False


@dataclass(frozen=True)
class StackelbergResult:
    """The chosen engagement per arrival. Where ``capturable`` is False the engagement fields
    are 0 (``x_eng = ac_centre = x_d0``) and ``capture_point`` is the origin (the defender
    returns to the centre)."""

    capturable: np.ndarray
    """(B,) bool: some candidate is in S_engage and reachable."""
    tau: np.ndarray
    """(B,) engagement time."""
    theta: np.ndarray
    """(B,) relative engagement angle (theta_eng - theta_a0)."""
    x_eng: np.ndarray
    """(B, 2) defender's engagement point."""
    ac_centre: np.ndarray
    """(B, 2) AC centre at the engagement (radius gamma rho_a)."""
    value: np.ndarray
    """(B,) min P over the AC ∩ R_E (the max-min value)."""
    capture_point: np.ndarray | None
    """(B, 2) the attacker's best response (eq. capture_point); None when not asked for."""
    forced: np.ndarray
    """(B,) bool: no candidate was reachable, the least-infeasible one was taken (``force``)."""


@dataclass(frozen=True)
class _TangentCandidates:
    tau: np.ndarray  # (n,)
    theta: np.ndarray  # (n,) >= 0
    r_eng: np.ndarray  # (n,)
    phi_eng: np.ndarray  # (n,) >= 0 (angle of the engagement point for +theta)
    psi_rel: np.ndarray  # (n,) angle of x_C for +theta (<= 0)
    escape_ok: bool  # the escape condition holds on the whole tangent set
    ex: np.ndarray  # (n,) engagement point for +theta, attacker's entry direction along +x
    ey: np.ndarray  # (n,)
    dx: np.ndarray  # (n,) rho_a u(theta): from the attacker to the engagement point
    dy: np.ndarray  # (n,)
    front: bool = False  # the last candidate is the step grid's stand-in for (tau2*, pi)


@functools.lru_cache(maxsize=64)
def _tangent_candidates(key: GeometryKey, n: int, tau_step: float = 0.0) -> _TangentCandidates:
    """``n`` tangent engagements spread over theta, or with ``tau_step > 0`` every
    tangent engagement at a multiple of ``tau_step`` (a simulation's step grid)."""
    params = params_from_key(key)
    front = False
    if tau_step > 0.0:
        k = np.arange(
            max(math.ceil(params.tau1 / tau_step - 1e-9), 1),  # not tau = 0
            math.floor(params.tau2 / tau_step + 1e-9) + 1,
        )
        tau = k * tau_step
        theta, valid = tangent_theta(params, tau)
        tau, theta = tau[valid], theta[valid]
        tau_last = k[-1] * tau_step if k.size else 0.0
        tau, theta, front = _with_front_candidate(params, tau, theta, tau_last)
    else:
        tau, theta = _tangent_param(params, np.linspace(0.0, 1.0, n))
    a = params.r_out - params.nu * tau
    br = params.beta * params.rho_a
    x = a + params.rho_a * np.cos(theta)
    y = params.rho_a * np.sin(theta)
    psi_rel = np.arctan2(-br * np.sin(theta), a - br * np.cos(theta))
    # tangent AC: max |x| over AC <= |x_C| + r_C = r0 + 2 gamma rho_a (Remark capturecone)
    escape_ok = params.capture_cone_radius <= params.r_out + length_tol(params)
    return _TangentCandidates(
        tau,
        theta,
        np.hypot(x, y),
        np.arctan2(y, x),
        psi_rel,
        escape_ok,
        x,
        y,
        params.rho_a * np.cos(theta),
        y,
        front,
    )


def _with_front_candidate(
    params: GameParams, tau: np.ndarray, theta: np.ndarray, tau_last: float
) -> tuple[np.ndarray, np.ndarray, bool]:
    """The step grid's tangent candidates ``(tau, theta)`` plus the engagement straight
    ahead of the attacker (theta = pi) at ``tau_last``, the last grid time <= tau2*, and
    whether it was added.

    The tangent set ends at (tau2*, theta = pi), which a step grid only hits by chance,
    and near it theta_tan(tau) ~ pi - c sqrt(tau2* - tau) moves fast: the grid's last
    tangent angles are ~ sqrt(dt) short of pi (pi - 0.14 at the paper's dt). Their
    engagement points are then ~ 0.14 rho_a off the attacker's radial line, outside a
    cone narrower than about 1 degree, so in such a cone the grid had no candidate in
    the cone at all and the defender gave up on every arrival. The theta = pi
    engagement at ``tau_last`` is the grid's stand-in for that end point: its AC is the
    tangent one moved out by nu (tau2* - tau_last), so it guards the target with that
    margin (it is in S_engage if the escape condition holds, which the caller tests
    exactly where the tangent bound does not cover it). It is not itself tangent, so
    :func:`stackelberg_simplified` takes it only for an arrival for which no tangent
    candidate is feasible: wherever the grid holds one, the choice is eq.
    stackelberg2's over the tangent candidates alone, as before.
    """
    if tau_last <= 0.0 or (tau.size and tau[-1] == tau_last and theta[-1] >= math.pi - 1e-12):
        return tau, theta, False
    # max |x| over its AC is |x_C| + r_C = a + (beta + gamma) rho_a: keep it only where
    # the escape bound holds or the candidates get the exact escape test anyway
    a = params.r_out - params.nu * tau_last
    r_max = params.r_out + length_tol(params)
    bound_ok = a + (params.beta + params.gamma) * params.rho_a <= r_max
    if not bound_ok and params.capture_cone_radius <= r_max:
        return tau, theta, False
    return np.append(tau, tau_last), np.append(theta, math.pi), True


MAX_CANDIDATES = 10**6
"""Most tangent candidates per arrival (``n_candidates``, or the ``tau_step`` grid over
[tau1*, tau2*]): checked before they are built, since a fine grid (``dt = 1e-9``: 6e9 of
them) asks for tens of GiB. The search itself is cut into batches of
:data:`_MAX_BATCH_ELEMENTS` elements whatever the number of arrivals."""

_MAX_BATCH_ELEMENTS = 2**22
"""Most elements of one (B, 2, n) array of :func:`stackelberg_simplified` (32 MiB): larger
batches of arrivals are searched in parts, with the same result."""


def _candidates(params: GameParams, n: int, tau_step: float | None) -> _TangentCandidates:
    if tau_step is not None and not (math.isfinite(tau_step) and tau_step > 0.0):
        raise ValueError(f"tau_step must be None or a finite number > 0, got {tau_step!r}")
    if tau_step is None:
        what, count = f"n_candidates={n!r}", float(n)
    else:
        span = params.tau2 - max(params.tau1, 0.0)
        what = f"tau_step={tau_step!r} over tau1*..tau2* (a span of {span:.3g})"
        count = span / tau_step
    if count > MAX_CANDIDATES:
        raise ValueError(
            f"{what}: {count:.3g} tangent candidates, more than {MAX_CANDIDATES:.0e} (each "
            f"array of the search would take {count * 16 / 2**30:.3g} GiB per arrival); use a "
            "larger step (dt)"
        )
    return _tangent_candidates(geometry_key(params), int(n), float(tau_step or 0.0))


def _concat(parts: list[StackelbergResult]) -> StackelbergResult:
    """The results of consecutive batches of arrivals as one."""
    from dataclasses import fields

    return StackelbergResult(
        **{
            f.name: None
            if getattr(parts[0], f.name) is None
            else np.concatenate([getattr(q, f.name) for q in parts])
            for f in fields(StackelbergResult)
        }
    )


def _canonical(xd0: np.ndarray, theta_a0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mirror so that theta_a0 >= 0 (and x_d0 upper when theta_a0 == 0): exact mirror symmetry."""
    flip = (theta_a0 < 0.0) | ((theta_a0 == 0.0) & (xd0[:, 1] < 0.0))
    if not np.count_nonzero(flip):  # (the planner's hot path: skip the no-op copies)
        return xd0, theta_a0, flip
    xd = np.where(flip[:, None], xd0 * np.array([1.0, -1.0]), xd0)
    return xd, np.where(flip, -theta_a0, theta_a0), flip


def _check_inputs(params: GameParams, xd0: np.ndarray, theta_a0: np.ndarray):
    xd0 = as_points("xd0", xd0)
    theta_a0 = as_array("theta_a0", theta_a0)
    if xd0.ndim != 2 or theta_a0.ndim != 1 or xd0.shape[0] != theta_a0.shape[0]:
        raise ValueError(f"xd0 must be (B, 2) and theta_a0 (B,), got {xd0.shape}, {theta_a0.shape}")
    if np.count_nonzero(np.abs(theta_a0) > params.phi + 1e-9):
        raise ValueError("theta_a0 must lie in [-phi, phi]")
    return xd0, theta_a0


def _reach_deficit(
    params: GameParams,
    r: np.ndarray,
    th_d: np.ndarray,
    theta_a0: np.ndarray,
    r_eng: np.ndarray,
    ang_eng: np.ndarray,
    tau: np.ndarray,
    nonconvex: str,
    via_centre_slack: float = 0.0,
) -> np.ndarray:
    """Path length from x_d0 to the engagement point minus tau (<= 0: reachable); a path
    through the centre must leave ``via_centre_slack`` more."""
    d_line = np.sqrt(
        np.maximum(r * r + r_eng * r_eng - 2.0 * r * r_eng * np.cos(th_d - ang_eng), 0.0)
    )
    if params.phi <= math.pi / 2:
        return d_line - tau
    d_centre = r + r_eng + via_centre_slack
    if nonconvex == "geodesic":
        far = np.abs(th_d - ang_eng) > math.pi
    else:
        far = np.abs(th_d - theta_a0) > math.pi
    if nonconvex == "cap":
        return np.where(far, np.inf, d_line - tau)
    return np.where(far, d_centre, d_line) - tau


def stackelberg_simplified(
    params: GameParams,
    xd0: np.ndarray,
    theta_a0: np.ndarray,
    *,
    engagement: str = "tangent",
    lemma3: str = "exact",
    nonconvex: str = "paper",
    n_candidates: int = 256,
    refine: bool = True,
    force: bool = False,
    unsensed: bool = False,
    tau_step: float | None = None,
    capture_points: bool = True,
    via_centre_slack: float = 0.0,
    sense_margin: float = 0.0,
) -> StackelbergResult:
    """Defender's max-min engagement over the simplified capturable set (eq. stackelberg2).

    Candidates: ``n_candidates`` tangent angles ``theta`` in [theta_lo, pi] (a grid of tau
    over [max(tau1*, 0), tau2*], denser where theta_tan changes fast) times the two signs;
    kept when in S_engage, with the engagement point in the cone and reachable
    (straight line; through the centre per ``nonconvex``). Value = min P over the AC (from
    the tangent-AC table); max value wins, ties (:data:`TIE_TOL`) to the earliest tau, then to the
    defender's side. ``refine`` recomputes the chosen capture point exactly instead of
    rotating the table's nearest entry. ``engagement``/``lemma3``/``nonconvex`` choose P.
    ``unsensed`` also requires the straight constant-speed approach to stay outside the
    attacker's sensing disc until tau (see :func:`approach_unsensed`; Lemma 2 assumes it,
    but it fails for engagement points behind the attacker). ``tau_step``: take instead
    every tangent engagement at a multiple of it (a simulation's ``dt``), so that the
    chosen circle is exactly tangent at a time the simulation visits; for an arrival with
    none of them feasible, also the grid's stand-in for the set's end point (tau2*,
    theta = pi), the engagement straight ahead at the last grid time before tau2* (see
    :func:`_with_front_candidate`: without it a cone narrower than about 1 degree had
    no capturable arrival).
    ``capture_points=False`` skips the attacker's best responses (``capture_point`` is
    then None), for a defender that only needs its own plan. For a defender moving in
    discrete steps: ``via_centre_slack`` is extra path length a path through the centre
    must leave (stopping on the centre costs up to a step), ``sense_margin`` how fast
    (``d . d'``, lengths^2/time) the approach must still close on the sensing circle at
    the engagement, so that an aim a hair inside it is not sensed a step early.
    """
    check_choice("engagement", engagement, ENGAGEMENTS)
    xd0, theta_a0 = _check_inputs(params, xd0, theta_a0)
    B = xd0.shape[0]
    xd, ta, flip = _canonical(xd0, theta_a0)
    cand = _candidates(params, n_candidates, tau_step)
    if B > 1 and 2 * B * cand.tau.size > _MAX_BATCH_ELEMENTS:
        # many arrivals on a fine grid: search them in batches (rows are independent)
        rows = max(1, _MAX_BATCH_ELEMENTS // (2 * cand.tau.size))
        kw = {
            "engagement": engagement,
            "lemma3": lemma3,
            "nonconvex": nonconvex,
            "n_candidates": n_candidates,
            "refine": refine,
            "force": force,
            "unsensed": unsensed,
            "tau_step": tau_step,
            "capture_points": capture_points,
            "via_centre_slack": via_centre_slack,
            "sense_margin": sense_margin,
        }
        return _concat(
            [
                stackelberg_simplified(params, xd0[i : i + rows], theta_a0[i : i + rows], **kw)
                for i in range(0, B, rows)
            ]
        )
    if cand.tau.size == 0:  # a step grid that holds no tangent engagement at all
        z, zb, pts = np.zeros(B), np.zeros(B, dtype=bool), np.zeros((B, 2))
        return StackelbergResult(
            zb, z, z, xd0.copy(), xd0.copy(), z, pts if capture_points else None, zb
        )
    table = capture_table(params, engagement, lemma3, nonconvex)
    tol = length_tol(params)
    # Work in the attacker's frame (entry direction along +x), where the candidates are
    # fixed points; arrays are (B, 2, n): the sign of theta, then the candidate.
    cos_a, sin_a = np.cos(ta), np.sin(ta)
    xr = (cos_a * xd[:, 0] + sin_a * xd[:, 1])[:, None]
    yr = (cos_a * xd[:, 1] - sin_a * xd[:, 0])[:, None]
    th_d = np.arctan2(xd[:, 1], xd[:, 0])
    side = np.where(th_d - ta >= 0.0, 1.0, -1.0)  # sign index 0: the defender's side
    start_ok = np.hypot(xr[:, 0] - params.r_out, yr[:, 0]) >= params.rho_a - tol
    step = table.psi[1] - table.psi[0]
    # (B, 2, n) arrays (sign index 0: the defender's side); values that do not depend
    # on the sign stay (B, 1, n) and broadcast. The candidates run along the last axis:
    # numpy's broadcasting is slow along a short trailing one.
    sg = side[:, None, None] * _SIGNS  # [side, -side] (np.stack is slow on tiny arrays)
    ta3 = ta[:, None, None]
    xr3, yr3 = xr[:, :, None], yr[:, :, None]
    tau, phi_eng = cand.tau, cand.phi_eng
    ddx = cand.ex - xr3
    ddy = sg * cand.ey - yr3
    deficit = np.sqrt(ddx * ddx + ddy * ddy) - tau
    if params.phi > math.pi / 2:
        via = cand.r_eng + np.hypot(xr3, yr3) + via_centre_slack - tau
        if nonconvex == "geodesic":
            far_c = np.abs(th_d[:, None, None] - (ta3 + sg * phi_eng)) > math.pi
            deficit = np.where(far_c, via, deficit)
        else:  # the rule on the entry angle
            far = (np.abs(th_d - ta) > math.pi)[:, None, None]
            deficit = np.where(far, np.inf if nonconvex == "cap" else via, deficit)
    abs_psi = np.abs(wrap(ta3 + sg * cand.psi_rel))  # wide cones: |psi| may pass pi
    value = uniform_interp(abs_psi, 0.0, step, table.value)
    ok = (np.abs(ta3 + sg * phi_eng) <= params.phi + 1e-12) & (abs_psi <= table.psi_max)
    if not cand.escape_ok:
        ok &= np.stack(
            [_tangent_escape_exact(params, cand, ta, sgn[:, None]) for sgn in (side, -side)],
            axis=1,
        )
    if unsensed:
        # Lemma 2's premise, checked directly: |d(t)|^2 (d = x_D - x_A) is convex in
        # t with |d(tau)| = rho_a, so the approach stays unsensed iff it starts
        # outside the disc and d(tau) . d'(tau) <= 0 (d' = approach velocity + nu)
        t = np.maximum(tau, 1e-12)  # tau = 0 (tau1* < 0) is reachable only in place
        rate = cand.dx * (ddx / t + params.nu) + sg * cand.dy * (ddy / t)
        ok &= (rate <= tol - sense_margin) & start_ok[:, None, None]
    feasible = ok & (deficit <= tol)
    if cand.front:
        # the grid's stand-in for (tau2*, pi) only where no tangent candidate is
        # feasible (see _with_front_candidate)
        feasible[:, :, -1] &= ~feasible[:, :, :-1].reshape(B, -1).any(axis=1)[:, None]
    capturable = feasible.reshape(B, -1).any(axis=1)
    v = np.where(feasible, value, -np.inf).reshape(B, -1)
    forced = np.zeros(B, dtype=bool)
    if force:
        need = ~capturable & ok.reshape(B, -1).any(axis=1)
        if need.any():
            d = np.where(ok, deficit, np.inf).reshape(B, -1)[need]
            dmin = d.min(axis=1, keepdims=True)
            vn = np.where(d <= dmin + tol, value.reshape(B, -1)[need], -np.inf)
            v[need] = vn
            forced = need
    best = v.max(axis=1, keepdims=True)
    # the earliest candidate within TIE_TOL of the best, then the defender's side
    near = (v >= best - TIE_TOL).reshape(B, 2, -1)
    k = np.argmax(near[:, 0] | near[:, 1], axis=1)
    rows = np.arange(B)
    s_idx = np.where(near[rows, 0, k], 0, 1)
    chosen = capturable | forced
    sg = np.where(s_idx == 0, side, -side)
    th = sg * cand.theta[k]
    tau_c = cand.tau[k]
    a = params.r_out - params.nu * tau_c
    xa = a[:, None] * unit(ta)
    e = unit(ta + th)
    x_eng = xa + params.rho_a * e
    xc = xa - params.beta * params.rho_a * e
    val = value[rows, s_idx, k]
    cp = None
    if capture_points:
        if refine:
            cp, val_exact = capture_point(
                params,
                xc,
                params.ac_radius,
                engagement=engagement,
                lemma3=lemma3,
                nonconvex=nonconvex,
            )
            val = np.where(np.isfinite(val_exact), val_exact, val)
        else:
            cp = capture_table_point(table, wrap(ta + sg * cand.psi_rel[k]), params.phi)
    # (the two fix-ups below are skipped when they change nothing: the planner's hot path)
    if np.count_nonzero(chosen) < B:
        th = np.where(chosen, th, 0.0)
        tau_c = np.where(chosen, tau_c, 0.0)
        x_eng = np.where(chosen[:, None], x_eng, xd)
        xc = np.where(chosen[:, None], xc, xd)
        val = np.where(chosen, val, 0.0)
        if cp is not None:
            cp = np.where(chosen[:, None], cp, 0.0)
    if np.count_nonzero(flip):
        mirror = np.array([1.0, -1.0])
        fl = flip[:, None]
        th = np.where(flip, -th, th)
        x_eng = np.where(fl, x_eng * mirror, x_eng)
        xc = np.where(fl, xc * mirror, xc)
        if cp is not None:
            cp = np.where(fl, cp * mirror, cp)
    return StackelbergResult(
        capturable=capturable,
        tau=tau_c,
        theta=th,
        x_eng=x_eng,
        ac_centre=xc,
        value=val,
        capture_point=cp,
        forced=forced,
    )


def _tangent_escape_exact(
    params: GameParams, cand: _TangentCandidates, ta: np.ndarray, sg: np.ndarray
) -> np.ndarray:
    """Exact escape test of every tangent candidate (B, n) for one sign (only needed when
    rho_t < 2 gamma rho_a)."""
    a = params.r_out - params.nu * cand.tau
    th = ta[:, None] + sg * cand.theta
    xa = a[..., None] * unit(ta)[:, None, :]
    xc = xa - params.beta * params.rho_a * unit(th)
    return escape_margin_exact(params, xc, params.ac_radius) >= -length_tol(params)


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
