"""The defender's Stackelberg choice of the engagement over the simplified capturable set
(eq. stackelberg2; the full set, eq. stackelberg, is :mod:`cone_env.theory.full_search`).

eq. stackelberg2 is written once, as a compiled function of one arrival
(:func:`plan_row`): :func:`stackelberg_simplified` runs it over its rows and the analytic
defender calls it directly for each new arrival. Its inputs (the tangent candidates and
the tangent-AC table) are numpy arrays computed once per geometry (:func:`plan_inputs`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from cone_env.params import GameParams
from cone_env.theory._util import (
    GeometryKey,
    as_array,
    as_points,
    check_choice,
    geometry_key,
    interp_step,
    length_tol,
    params_from_key,
    sector_max_radius,
    wrap_angle,
)
from cone_env.theory.capture import NONCONVEX, capture_point, capture_table, table_point
from cone_env.theory.conditions import tangent_theta
from cone_env.theory.reach import ENGAGEMENTS, _tangent_param

__all__ = [
    "MAX_CANDIDATES",
    "TIE_TOL",
    "PlanInputs",
    "StackelbergResult",
    "plan_inputs",
    "plan_row",
    "stackelberg_simplified",
]

TIE_TOL = 1e-9
"""Values within this of the best are ties (broken toward the earliest tau); it absorbs the
table's interpolation error on the plateau where min P over the AC is exactly constant."""

# rows of _TangentCandidates.packed (the compiled search reads the candidates from it)
_TAU, _THETA, _R_ENG, _PHI_ENG, _PSI_REL, _EX, _EY, _DX, _DY = range(9)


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

    @functools.cached_property
    def packed(self) -> np.ndarray:
        """(9, n): the per-candidate arrays as rows (``_TAU`` ... ``_DY``), for the
        compiled search."""
        out = np.stack([self.tau, self.theta, self.r_eng, self.phi_eng, self.psi_rel,
                        self.ex, self.ey, self.dx, self.dy]).astype(np.float64)
        out.setflags(write=False)
        return out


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
them) asks for tens of GiB. Many arrivals are searched in batches of
:data:`_MAX_BATCH_ELEMENTS` candidate evaluations whatever their number."""

_MAX_BATCH_ELEMENTS = 2**22
"""Most candidate evaluations (B x 2 x n) of one batch of :func:`stackelberg_simplified`:
larger batches of arrivals are searched in parts, with the same result (which bounds the
arrays of the capture-point refinement and of the results)."""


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
    flip = (theta_a0 < 0.0) | ((theta_a0 == 0.0) & (xd0[:, 1] < 0.0))  # (as plan_row's)
    if not np.count_nonzero(flip):  # (skip the no-op copies)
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


class PlanInputs(NamedTuple):
    """What the compiled search (:func:`plan_row`) reads, built by :func:`plan_inputs`."""

    cand: np.ndarray
    """(9, n) the tangent candidates (``_TangentCandidates.packed``)."""
    table: np.ndarray
    """(4, m) the tangent-AC table (``CaptureTable.packed``)."""
    const: tuple[float, float, float, float, float, float, float, float, float]
    """``r_out, rho_a, nu, beta, phi, tol, via_centre_slack, sense_margin, ac_radius``."""
    flags: tuple[int, bool, bool, bool, bool, bool]
    """``nonconvex`` (index into NONCONVEX), ``unsensed``, ``force``, ``escape_ok`` (the
    bound covers the whole tangent set), ``front`` (see :func:`_with_front_candidate`),
    ``table_points`` (read the capture point from the table)."""


def plan_inputs(
    params: GameParams,
    *,
    engagement: str = "tangent",
    lemma3: str = "exact",
    nonconvex: str = "paper",
    n_candidates: int = 256,
    force: bool = False,
    unsensed: bool = False,
    tau_step: float | None = None,
    table_points: bool = False,
    via_centre_slack: float = 0.0,
    sense_margin: float = 0.0,
) -> PlanInputs:
    """The candidates, table and constants of eq. stackelberg2's search for these
    options (those of :func:`stackelberg_simplified`; ``table_points``: also the
    attacker's best response from the table), for :func:`plan_row`."""
    check_choice("engagement", engagement, ENGAGEMENTS)
    cand = _candidates(params, n_candidates, tau_step)
    table = capture_table(params, engagement, lemma3, nonconvex)
    const = (
        params.r_out, params.rho_a, params.nu, params.beta, params.phi, length_tol(params),
        float(via_centre_slack), float(sense_margin), params.ac_radius,
    )
    flags = (
        NONCONVEX.index(nonconvex), bool(unsensed), bool(force), bool(cand.escape_ok),
        bool(cand.front), bool(table_points),
    )
    return PlanInputs(cand.packed, table.packed, const, flags)


_PAPER, _CAP, _GEODESIC = (NONCONVEX.index(n) for n in ("paper", "cap", "geodesic"))


@njit(cache=True)
def reach_deficit(
    line: float,
    r_eng: float,
    r_d: float,
    tau: float,
    wide: bool,
    nonconvex: int,
    far_bearing: bool,
    far_entry: bool,
    slack: float,
) -> float:
    """The defender's path length to the engagement point minus ``tau`` (<= 0:
    reachable in time): the straight ``line``; in a cone wider than a half-plane
    (``wide``), the path through the centre, ``r_d + r_eng`` and ``slack``, where the
    ``nonconvex`` reading (index into NONCONVEX) says the straight one leaves the cone:
    ``geodesic`` when the engagement point is more than pi from the defender in bearing
    (``far_bearing``), ``paper`` when the entry angle is (``far_entry``); ``cap`` calls
    that case unreachable."""
    d = line - tau
    if wide:
        via = r_eng + r_d + slack - tau
        if nonconvex == _GEODESIC:
            if far_bearing:
                d = via
        elif far_entry:
            d = math.inf if nonconvex == _CAP else via
    return d


@njit(cache=True)
def plan_row(
    xdx: float,
    xdy: float,
    ta: float,
    cand: np.ndarray,
    table: np.ndarray,
    const: tuple[float, float, float, float, float, float, float, float, float],
    flags: tuple[int, bool, bool, bool, bool, bool],
    fbuf: np.ndarray,
    bbuf: np.ndarray,
) -> tuple[bool, bool, float, float, float, float, float, float, float, float, float]:
    """The defender's max-min engagement (eq. stackelberg2) for one arrival: defender at
    ``(xdx, xdy)``, attacker entering at angle ``ta``, over the tangent candidates
    ``cand`` valued from ``table`` (:class:`PlanInputs`; ``fbuf``/``bbuf``: (2, 2, n)
    float/bool scratch). Returns ``capturable, forced, tau, theta, x_eng, ac_centre,
    value, capture point`` (points as x, y; see :class:`StackelbergResult`; the capture
    point is (0, 0) unless ``table_points``)."""
    r_out, rho_a, nu, beta, phi, tol, slack, sense_margin, ac_radius = const
    nonconvex, unsensed, force, escape_ok, front, table_points = flags
    n = cand.shape[1]
    # mirror so that ta >= 0 (and x_d0 upper when ta == 0): exact mirror symmetry
    flip = ta < 0.0 or (ta == 0.0 and xdy < 0.0)
    if flip:
        xdy, ta = -xdy, -ta
    # the attacker's frame (entry direction along +x), where the candidates are fixed
    cos_a, sin_a = math.cos(ta), math.sin(ta)
    xr = cos_a * xdx + sin_a * xdy
    yr = cos_a * xdy - sin_a * xdx
    th_d = math.atan2(xdy, xdx)
    side = 1.0 if th_d - ta >= 0.0 else -1.0  # sign index 0: the defender's side
    start_ok = math.hypot(xr - r_out, yr) >= rho_a - tol
    wide = phi > math.pi / 2
    via_r = math.hypot(xr, yr) if wide else 0.0
    far_entry = abs(th_d - ta) > math.pi
    step = table[0, 1] - table[0, 0]
    psi_max = table[0, table.shape[1] - 1]
    br = beta * rho_a
    # (2, n) per sign and candidate: |psi| (then the value), the reach deficit, in
    # S_engage and unsensed (ok), and also reachable (feasible)
    value, deficit = fbuf[0], fbuf[1]
    ok, feasible = bbuf[0], bbuf[1]
    capturable = any_ok = False
    # (an approach that starts inside the sensing disc has no unsensed candidate)
    n_try = 0 if unsensed and not start_ok else n
    for s in range(2):
        sg = side if s == 0 else -side
        for j in range(n_try):
            tau = cand[_TAU, j]
            ddx = cand[_EX, j] - xr
            ddy = sg * cand[_EY, j] - yr
            d = reach_deficit(math.sqrt(ddx * ddx + ddy * ddy), cand[_R_ENG, j], via_r, tau,
                              wide, nonconvex,
                              abs(th_d - (ta + sg * cand[_PHI_ENG, j])) > math.pi, far_entry,
                              slack)
            abs_psi = abs(wrap_angle(ta + sg * cand[_PSI_REL, j]))  # wide cones: may pass pi
            good = abs(ta + sg * cand[_PHI_ENG, j]) <= phi + 1e-12 and abs_psi <= psi_max
            if good and not escape_ok:
                # the exact escape test (eq. escape_condition) of the candidate's AC
                a = r_out - nu * tau
                th = ta + sg * cand[_THETA, j]
                cx = a * cos_a - br * math.cos(th)
                cy = a * sin_a - br * math.sin(th)
                far = sector_max_radius(cx, cy, abs(math.atan2(cy, cx)), ac_radius, phi)
                good = r_out - far >= -tol
            if good and unsensed:
                # Lemma 2's premise, checked directly: |d(t)|^2 (d = x_D - x_A) is convex
                # in t with |d(tau)| = rho_a, so the approach stays unsensed iff it starts
                # outside the disc and d(tau) . d'(tau) <= 0 (d' = approach velocity + nu)
                t = max(tau, 1e-12)  # tau = 0 (tau1* < 0) is reachable only in place
                rate = cand[_DX, j] * (ddx / t + nu) + sg * cand[_DY, j] * (ddy / t)
                good = rate <= tol - sense_margin
            value[s, j] = abs_psi  # (valued below where it counts)
            ok[s, j] = good
            deficit[s, j] = d
            feasible[s, j] = good and d <= tol
            any_ok = any_ok or good
            capturable = capturable or feasible[s, j]
    if front and capturable:
        # the grid's stand-in for (tau2*, pi) only where no tangent candidate is
        # feasible (see _with_front_candidate)
        rest = False
        for s in range(2):
            for j in range(n - 1):
                rest = rest or feasible[s, j]
        if rest:
            feasible[0, n - 1] = feasible[1, n - 1] = False
    # value = min P over the AC, from the table; -inf where not a choice
    forced = False
    if capturable:
        for s in range(2):
            for j in range(n):
                value[s, j] = (interp_step(value[s, j], 0.0, step, table[1])
                               if feasible[s, j] else -math.inf)
    elif force and any_ok:  # the least-infeasible candidates
        forced = True
        dmin = math.inf
        for s in range(2):
            for j in range(n):
                if ok[s, j]:
                    dmin = min(dmin, deficit[s, j])
        for s in range(2):
            for j in range(n):
                near = (deficit[s, j] if ok[s, j] else math.inf) <= dmin + tol
                value[s, j] = (interp_step(value[s, j], 0.0, step, table[1])
                               if near else -math.inf)
    th = tau_c = val = cpx = cpy = 0.0
    xex, xey = xcx, xcy = xdx, xdy
    if capturable or forced:
        best = -math.inf
        for s in range(2):
            for j in range(n):
                best = max(best, value[s, j])
        # the earliest candidate within TIE_TOL of the best, then the defender's side
        k, s_k = 0, 0
        for j in range(n):
            if value[0, j] >= best - TIE_TOL or value[1, j] >= best - TIE_TOL:
                k, s_k = j, 0 if value[0, j] >= best - TIE_TOL else 1
                break
        sg = side if s_k == 0 else -side
        th = sg * cand[_THETA, k]
        tau_c = cand[_TAU, k]
        a = r_out - nu * tau_c
        xax, xay = a * cos_a, a * sin_a
        ex, ey = math.cos(ta + th), math.sin(ta + th)
        xex, xey = xax + rho_a * ex, xay + rho_a * ey
        xcx, xcy = xax - br * ex, xay - br * ey
        val = value[s_k, k]
        if table_points:
            cpx, cpy = table_point(wrap_angle(ta + sg * cand[_PSI_REL, k]), table, phi)
    if flip:
        th, xey, xcy, cpy = -th, -xey, -xcy, -cpy
    return capturable, forced, tau_c, th, xex, xey, xcx, xcy, val, cpx, cpy


@njit(cache=True)
def _search_rows(
    xd: np.ndarray,
    ta: np.ndarray,
    cand: np.ndarray,
    table: np.ndarray,
    const: tuple[float, float, float, float, float, float, float, float, float],
    flags: tuple[int, bool, bool, bool, bool, bool],
    flag_out: np.ndarray,
    num_out: np.ndarray,
) -> None:
    """eq. stackelberg2 (:func:`plan_row`) over rows: ``flag_out`` (B, 2) capturable,
    forced; ``num_out`` (B, 9) tau, theta, x_eng, ac_centre, value, capture point."""
    n = cand.shape[1]
    fbuf, bbuf = np.empty((2, 2, n)), np.empty((2, 2, n), dtype=np.bool_)
    for i in range(xd.shape[0]):
        res = plan_row(xd[i, 0], xd[i, 1], ta[i], cand, table, const, flags, fbuf, bbuf)
        flag_out[i, 0], flag_out[i, 1] = res[0], res[1]
        o = num_out[i]
        o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7], o[8] = res[2:]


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
    inp = plan_inputs(
        params, engagement=engagement, lemma3=lemma3, nonconvex=nonconvex,
        n_candidates=n_candidates, force=force, unsensed=unsensed, tau_step=tau_step,
        table_points=capture_points and not refine, via_centre_slack=via_centre_slack,
        sense_margin=sense_margin,
    )
    flags, num = np.empty((B, 2), dtype=bool), np.empty((B, 9))
    _search_rows(np.ascontiguousarray(xd0), np.ascontiguousarray(theta_a0), *inp, flags, num)
    capturable, forced = flags[:, 0].copy(), flags[:, 1].copy()
    x_eng, xc, val = num[:, 2:4].copy(), num[:, 4:6].copy(), num[:, 6].copy()
    cp = num[:, 7:9].copy() if capture_points and not refine else None
    if capture_points and refine:
        # the chosen ACs' capture points solved exactly, in the mirrored frame of the
        # search (the mirror is exact), instead of rotating the table's nearest entry
        chosen = capturable | forced
        flip = _canonical(xd0, theta_a0)[2]
        mirror = np.array([1.0, -1.0])
        cp = np.zeros((B, 2))
        if chosen.any():
            xc_c = np.where(flip[:, None], xc * mirror, xc)[chosen]
            cp_c, val_exact = capture_point(
                params, xc_c, params.ac_radius, engagement=engagement, lemma3=lemma3,
                nonconvex=nonconvex,
            )
            cp[chosen] = cp_c
            val[chosen] = np.where(np.isfinite(val_exact), val_exact, val[chosen])
        cp = np.where(flip[:, None], cp * mirror, cp)
    return StackelbergResult(
        capturable=capturable,
        tau=num[:, 0].copy(),
        theta=num[:, 1].copy(),
        x_eng=x_eng,
        ac_centre=xc,
        value=val,
        capture_point=cp,
        forced=forced,
    )
