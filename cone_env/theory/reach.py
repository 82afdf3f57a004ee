"""Reachability of engagement points: eq. Maxanglesep, Lemma 2 (lemma:sufficiency) and
the tabulated ``theta_max(r)`` of Lemma 3 (label capture_prob)."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from cone_env.params import GameParams
from cone_env.theory._util import (
    GeometryKey,
    as_array,
    check_choice,
    geometry_key,
    length_tol,
    params_from_key,
    uniform_interp,
)

__all__ = [
    "ENGAGEMENTS",
    "ThetaMaxTable",
    "engagement_radius",
    "lemma2_holds",
    "theta_max",
    "theta_max_r",
    "theta_max_table",
]

ENGAGEMENTS = ("tangent", "full")
"""Readings of the engagement set maximised over in Lemma 3: ``tangent`` (the simplified
set, |x_C| = r0 + gamma rho_a, which the analytic defender plays) and ``full`` (S_engage
with the inside-angle forms eq. critical_theta and eq. critical_theta_guard, the lemma's text)."""


def engagement_radius(
    params: GameParams, tau: np.ndarray | float, theta: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """``(r_eng, phi_eng)``: polar radius and angle (relative to theta_a0) of the defender's
    engagement point (eq. Maxanglesep b, c; ``phi_eng`` via atan2, equal to the printed
    arcsin whenever ``a >= rho_a``)."""
    tau = as_array("tau", tau)
    theta = as_array("theta", theta)
    a = params.r_out - params.nu * tau
    x = a + params.rho_a * np.cos(theta)
    y = params.rho_a * np.sin(theta)
    return np.hypot(x, y), np.arctan2(y, x)


def _theta_max_core(
    r_eng: np.ndarray, phi_eng: np.ndarray, tau: np.ndarray, r: np.ndarray, tol: float
) -> np.ndarray:
    # reachable iff |r_eng - r| <= tau (the arccos argument <= 1); the argument < -1
    # (r + r_eng <= tau) clips to pi: every bearing is reachable.
    reach = np.abs(r_eng - r) <= tau + tol
    den = 2.0 * r_eng * r
    num = r_eng * r_eng + r * r - tau * tau
    c = np.divide(num, den, out=np.full(np.broadcast(num, den).shape, -1.0), where=den > 0.0)
    a_sep = np.arccos(np.clip(c, -1.0, 1.0))
    return np.where(reach, a_sep + phi_eng, -np.inf)


def theta_max(
    params: GameParams, tau: np.ndarray | float, theta: np.ndarray | float, r: np.ndarray | float
) -> np.ndarray:
    """Max angular separation theta_max(tau, theta, r) (eq. Maxanglesep); ``-inf`` when the
    engagement point is out of reach (``|r_eng - r| > tau``), arccos clipped (so ``r = 0`` or
    ``r + r_eng <= tau`` give ``pi + phi_eng``)."""
    tau, theta, r = np.broadcast_arrays(
        as_array("tau", tau), as_array("theta", theta), as_array("r", r)
    )
    if (tau < 0).any() or (r < 0).any():
        raise ValueError("tau and r must be >= 0")
    r_eng, phi_eng = engagement_radius(params, tau, theta)
    return _theta_max_core(r_eng, phi_eng, tau, r, length_tol(params))


def lemma2_holds(params: GameParams, r: np.ndarray | float) -> np.ndarray:
    """Lemma 2 (lemma:sufficiency): ``r <= r0 + rho_t - rho_a`` makes eq. Maxanglesep sufficient."""
    return as_array("r", r) <= params.r_out - params.rho_a + length_tol(params)


# --------------------------------------------------------------------------- engagement sets
def _tangent_param(params: GameParams, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tangent set parametrised by ``t`` in [0, 1] -> (tau, theta >= 0), theta from
    theta_lo (tau = max(tau1*, 0)) to pi (tau = tau2*)."""
    from cone_env.theory.conditions import tangent_attacker_distance

    th_lo = _tangent_theta_lo(params)
    theta = th_lo + t * (math.pi - th_lo)
    a = tangent_attacker_distance(params, theta)
    return (params.r_out - a) / params.nu, theta


def _tangent_theta_lo(params: GameParams) -> float:
    """Smallest tangent angle with ``tau >= 0`` (0 when tau1* >= 0)."""
    if params.tau1 >= 0.0:
        return 0.0
    br = params.beta * params.rho_a
    c = params.r0 + params.ac_radius
    a = params.r_out  # solve a(theta) = r_out for theta
    cos_t = (a * a + br * br - c * c) / (2.0 * a * br)
    return float(np.arccos(np.clip(cos_t, -1.0, 1.0)))


def _full_param(params: GameParams, u: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inside-angle S_engage parametrised by (u, s) in [0, 1]^2 -> (tau, theta >= 0) with
    tau in [max(tau3*, 0), tau2*] and theta between the guard and escape boundaries."""
    lo, hi = max(params.tau3, 0.0), params.tau2
    tau = lo + u * (hi - lo)
    a = params.r_out - params.nu * tau
    br = params.beta * params.rho_a
    den = 4.0 * a * br
    low = ((params.r0 + params.ac_radius) ** 2 - (a - br) ** 2) / den
    up = ((params.r_out - params.ac_radius) ** 2 - (a - br) ** 2) / den
    th1 = 2.0 * np.arcsin(np.sqrt(np.clip(low, 0.0, 1.0)))
    th2 = 2.0 * np.arcsin(np.sqrt(np.clip(up, 0.0, 1.0)))
    return tau, th1 + s * np.maximum(th2 - th1, 0.0)


def _engagement_nonempty(params: GameParams, engagement: str) -> bool:
    ok = params.rho_t >= 2.0 * params.ac_radius * (1.0 - 1e-12) and params.tau2 > 0.0
    if engagement == "full":
        ok = ok and params.tau2 >= max(params.tau3, 0.0)
    return ok


def engagement_samples(
    params: GameParams, engagement: str, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Dense samples ``(tau, theta >= 0)`` of the engagement set (``n`` per parameter axis)."""
    check_choice("engagement", engagement, ENGAGEMENTS)
    if not _engagement_nonempty(params, engagement):
        return np.zeros(0), np.zeros(0)
    t = np.linspace(0.0, 1.0, n)
    if engagement == "tangent":
        return _tangent_param(params, t)
    u, s = np.meshgrid(t, t, indexing="ij")
    tau, theta = _full_param(params, u.ravel(), s.ravel())
    return tau, theta


# --------------------------------------------------------------------------- theta_max(r)
@dataclass(frozen=True)
class ThetaMaxTable:
    """``theta_max(r)`` of Lemma 3 on a grid of ``r``, linearly interpolated.

    ``theta_max`` is ``-inf`` (no separation reachable) outside ``[r[0], r[-1]]``.
    ``r_via_centre`` is the largest ``r`` from which some engagement point is reachable by
    going through the centre (``r + r_eng <= tau``; ``-inf`` if none): from there every
    arrival angle is capturable.
    """

    engagement: str
    r: np.ndarray
    theta_max: np.ndarray
    tau_star: np.ndarray
    theta_star: np.ndarray
    r_via_centre: float

    def __call__(self, r: np.ndarray) -> np.ndarray:
        """``theta_max(r)`` (Lemma 3, label capture_prob), ``-inf`` where unreachable."""
        if self.r.size == 0:
            return np.full(np.shape(r), -np.inf)
        tol = 1e-9 * max(self.r[-1], 1.0)
        step = (self.r[-1] - self.r[0]) / max(self.r.size - 1, 1)
        out = uniform_interp(r, self.r[0], step, self.theta_max)
        return np.where((r >= self.r[0] - tol) & (r <= self.r[-1] + tol), out, -np.inf)


def _maximise(f, lo: np.ndarray, hi: np.ndarray, n0: int, rounds: int, dims: int):
    """Vectorised grid search plus zoom over a box in [0, 1]^dims for each row of ``f``.

    ``f(t)`` takes ``t`` of shape (rows, k, dims) and returns (rows, k).
    """
    rows = lo.shape[0]
    axes = [np.linspace(0.0, 1.0, n0)] * dims
    grid = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=-1)
    t = np.broadcast_to(grid, (rows, *grid.shape))
    val = f(t)
    k = np.argmax(val, axis=1)
    best_t = t[np.arange(rows), k]
    best_v = val[np.arange(rows), k]
    h = 1.0 / (n0 - 1)
    m = 9
    off1 = np.linspace(-1.0, 1.0, m)
    off = np.stack([g.ravel() for g in np.meshgrid(*([off1] * dims), indexing="ij")], axis=-1)
    for _ in range(rounds):
        cand = np.clip(best_t[:, None, :] + h * off[None], 0.0, 1.0)
        v = f(cand)
        k = np.argmax(v, axis=1)
        better = v[np.arange(rows), k] > best_v
        best_t = np.where(better[:, None], cand[np.arange(rows), k], best_t)
        best_v = np.where(better, v[np.arange(rows), k], best_v)
        h *= 2.0 / (m - 1)
    return best_t, best_v


@functools.lru_cache(maxsize=64)
def _table_cached(key: GeometryKey, engagement: str, n_r: int) -> ThetaMaxTable:
    params = params_from_key(key)
    tol = length_tol(params)
    empty = ThetaMaxTable(engagement, np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), -math.inf)
    if not _engagement_nonempty(params, engagement):
        return empty
    tau_s, th_s = engagement_samples(params, engagement, 2049 if engagement == "tangent" else 257)
    r_eng_s, _ = engagement_radius(params, tau_s, th_s)
    r_lo = max(float(np.min(r_eng_s - tau_s)), 0.0)
    r_hi = min(float(np.max(r_eng_s + tau_s)), params.r_out)
    r_vc = float(-np.min(r_eng_s - tau_s))
    r_vc = r_vc if r_vc >= -tol else -math.inf
    if r_lo > r_hi:
        return empty
    r = np.linspace(r_lo, r_hi, n_r)

    if engagement == "tangent":

        def param(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return _tangent_param(params, t[..., 0])

        n0, dims = 257, 1
    else:

        def param(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return _full_param(params, t[..., 0], t[..., 1])

        n0, dims = 33, 2

    def f(t: np.ndarray) -> np.ndarray:
        tau, theta = param(t)
        r_eng, phi_eng = engagement_radius(params, tau, theta)
        return _theta_max_core(r_eng, phi_eng, tau, r[:, None], tol)

    best_t, best_v = _maximise(f, r, r, n0, 6, dims)
    tau_star, theta_star = param(best_t[:, None, :])
    if engagement == "full":
        # the tangent set is the guard boundary of the full set (a subset under Assumption 1):
        # its accurate 1-D maximum guards the 2-D search against the boundary's sqrt kinks
        def f_tan(t: np.ndarray) -> np.ndarray:
            tau, theta = _tangent_param(params, t[..., 0])
            r_eng, phi_eng = engagement_radius(params, tau, theta)
            return _theta_max_core(r_eng, phi_eng, tau, r[:, None], tol)

        tt, tv = _maximise(f_tan, r, r, 257, 6, 1)
        tau_t, theta_t = _tangent_param(params, tt[:, None, 0])
        use = tv > best_v
        best_v = np.where(use, tv, best_v)
        tau_star = np.where(use[:, None], tau_t, tau_star)
        theta_star = np.where(use[:, None], theta_t, theta_star)
    # the grid end points are reachable by construction up to the sampling of the set;
    # clamp the rare unreachable end entries to the neighbouring value
    bad = ~np.isfinite(best_v)
    if bad.all():
        return empty
    if bad.any():
        good = np.flatnonzero(~bad)
        r = r[good[0] : good[-1] + 1]
        sl = slice(good[0], good[-1] + 1)
        best_v, tau_star, theta_star = best_v[sl], tau_star[sl], theta_star[sl]
    for arr in (r, best_v, tau_star, theta_star):
        arr.setflags(write=False)
    return ThetaMaxTable(engagement, r, best_v, tau_star.ravel(), theta_star.ravel(), r_vc)


def theta_max_table(
    params: GameParams, engagement: str = "tangent", n_r: int = 513
) -> ThetaMaxTable:
    """The cached ``theta_max(r)`` table of Lemma 3 (label capture_prob) for ``params``."""
    check_choice("engagement", engagement, ENGAGEMENTS)
    return _table_cached(geometry_key(params), engagement, int(n_r))


def theta_max_r(
    params: GameParams, r: np.ndarray | float, engagement: str = "tangent"
) -> np.ndarray:
    """Max reachable angular separation theta_max(r) over the engagement set (Lemma 3, label
    capture_prob); ``-inf`` where no engagement point is reachable."""
    r = as_array("r", r)
    if (r < 0).any():
        raise ValueError("r must be >= 0")
    return theta_max_table(params, engagement)(r)


def approach_unsensed(
    params: GameParams,
    xd0: np.ndarray,
    theta_a0: np.ndarray | float,
    tau: np.ndarray | float,
    theta: np.ndarray | float,
) -> np.ndarray:
    """Whether the straight constant-speed approach from ``xd0`` to the engagement point
    (tau, theta) stays outside the attacker's sensing disc until ``tau`` (the premise of
    Lemma 2, lemma:sufficiency, checked directly: ``|d(t)|^2`` is a convex quadratic with
    ``|d(tau)| = rho_a``, so it holds iff ``d(tau) . d'(tau) <= 0`` and ``|d(0)| >= rho_a``)."""
    from cone_env.theory.conditions import engagement_configuration

    xd0 = np.asarray(xd0, dtype=np.float64)
    xa, xd, _ = engagement_configuration(params, tau, theta, theta_a0)
    tau_a = np.broadcast_to(as_array("tau", tau), xa.shape[:-1])
    ta = np.broadcast_to(as_array("theta_a0", theta_a0), xa.shape[:-1])
    u = np.stack((np.cos(ta), np.sin(ta)), axis=-1)
    vel = np.divide(xd - xd0, tau_a[..., None], out=np.zeros_like(xd), where=tau_a[..., None] > 0)
    d_end = xd - xa
    rate = np.sum(d_end * (vel + params.nu * u), axis=-1)
    d0 = xd0 - params.r_out * u
    tol = length_tol(params)
    return (rate <= tol) & (np.sqrt(np.sum(d0 * d0, axis=-1)) >= params.rho_a - tol)
