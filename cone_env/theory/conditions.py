"""Guard and escape conditions, critical times and the engagement set (paper Section
"Optimal Engagement Configurations").

All angles ``theta`` are *relative* engagement angles ``theta = theta_eng - theta_a0``
(see :mod:`cone_env.theory`). Engagement geometry (eq. xaxd_taue, eq. AC2)::

    a(tau)  = r0 + rho_t - nu tau
    x_A     = a u(theta_a0)
    x_D     = x_A + rho_a u(theta_a0 + theta)
    x_C     = x_A - beta rho_a u(theta_a0 + theta),  r_C = gamma rho_a

so ``|x_C|^2 = (a - beta rho_a)^2 + 4 a beta rho_a sin^2(theta / 2)``, the identity behind
the sin^2 rewritings (eq. critical_theta ... critical_theta_guard').
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from cone_env.geometry import apollonius_circle, unit
from cone_env.params import GameParams
from cone_env.theory._util import (
    as_array,
    as_points,
    check_choice,
    length_tol,
    sector_max_radii,
    target_distances,
)

__all__ = [
    "CLOSED_FORMS",
    "attacker_distance",
    "critical_theta_guard_rhs",
    "critical_theta_rhs",
    "critical_times",
    "distance_to_target",
    "engagement_configuration",
    "escape_condition",
    "escape_condition_exact",
    "escape_margin_exact",
    "guard_condition",
    "guard_condition_exact",
    "guard_margin_exact",
    "in_engagement_set",
    "m_guard",
    "m_hat_escape",
    "max_radius_in_sector",
    "tangent_attacker_distance",
    "tangent_theta",
]

CLOSED_FORMS = ("corrected", "paper", "inside")
"""Closed-form readings: ``corrected`` (our derivation, see docs/theory.md), ``paper``
(the text as printed) and ``inside`` (only the first cases, eq. critical_theta and eq.
critical_theta_guard, i.e. ignoring the walls: the reading of Lemma 3)."""


# --------------------------------------------------------------------------- geometry
def attacker_distance(params: GameParams, tau: np.ndarray | float) -> np.ndarray:
    """Attacker's distance from the centre ``a = r0 + rho_t - nu tau`` (eq. xaxd_taue)."""
    tau = as_array("tau", tau)
    return params.r_out - params.nu * tau


def engagement_configuration(
    params: GameParams,
    tau: np.ndarray | float,
    theta: np.ndarray | float,
    theta_a0: np.ndarray | float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Attacker, defender and AC centre at the engagement (eq. xaxd_taue, eq. AC2)."""
    tau, theta, theta_a0 = np.broadcast_arrays(
        as_array("tau", tau), as_array("theta", theta), as_array("theta_a0", theta_a0)
    )
    a = params.r_out - params.nu * tau
    xa = a[..., None] * unit(theta_a0)
    xd = xa + params.rho_a * unit(theta_a0 + theta)
    xc, _ = apollonius_circle(xa, xd, params.nu)
    return xa, xd, xc


def _xc_sq(params: GameParams, a: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """``|x_C|^2`` through the sin^2 identity of eq. critical_theta."""
    br = params.beta * params.rho_a
    s2 = np.sin(0.5 * theta) ** 2
    return (a - br) ** 2 + 4.0 * a * br * s2


def distance_to_target(params: GameParams, x: np.ndarray) -> np.ndarray:
    """Exact distance from points ``x`` (..., 2) to the target R_T (eq. guard_condition;
    the compiled scalar :func:`~cone_env.theory._util.target_distance` over the points)."""
    return target_distances(as_points("x", x), params.r0, params.phi)


def max_radius_in_sector(centre: np.ndarray, radius: np.ndarray | float, phi: float) -> np.ndarray:
    """Exact ``max |x|`` over the disc (centre, radius) intersected with the sector
    ``|angle x| <= phi`` (eq. escape_condition); ``-inf`` when the intersection is empty
    (the compiled scalar :func:`~cone_env.theory._util.sector_max_radius` over the discs).
    """
    return sector_max_radii(as_points("centre", centre), as_array("radius", radius), phi)


# --------------------------------------------------------------------------- exact predicates
def guard_margin_exact(
    params: GameParams, centre: np.ndarray, radius: np.ndarray | float
) -> np.ndarray:
    """``dist(x_C, R_T) - r_C``: >= 0 iff the AC misses the target (eq. guard_condition, exact)."""
    return distance_to_target(params, centre) - as_array("radius", radius)


def escape_margin_exact(
    params: GameParams, centre: np.ndarray, radius: np.ndarray | float
) -> np.ndarray:
    """``(r0 + rho_t) - max |x|`` over AC ∩ sector: >= 0 iff no escape through the outer arc
    (eq. escape_condition, exact; the walls are impenetrable, so the part of the AC beyond
    them does not count)."""
    return params.r_out - max_radius_in_sector(centre, radius, params.phi)


def guard_condition_exact(
    params: GameParams,
    tau: np.ndarray | float,
    theta: np.ndarray | float,
    theta_a0: np.ndarray | float = 0.0,
) -> np.ndarray:
    """Exact guard test of an engagement: AC (eq. AC2) misses R_T (eq. guard_condition)."""
    _, _, xc = engagement_configuration(params, tau, theta, theta_a0)
    return guard_margin_exact(params, xc, params.ac_radius) >= -length_tol(params)


def escape_condition_exact(
    params: GameParams,
    tau: np.ndarray | float,
    theta: np.ndarray | float,
    theta_a0: np.ndarray | float = 0.0,
) -> np.ndarray:
    """Exact escape-prevention test: AC ∩ sector inside radius r0 + rho_t (eq. escape_condition)."""
    _, _, xc = engagement_configuration(params, tau, theta, theta_a0)
    return escape_margin_exact(params, xc, params.ac_radius) >= -length_tol(params)


# --------------------------------------------------------------------------- closed forms
def critical_theta_rhs(params: GameParams, tau: np.ndarray | float) -> np.ndarray:
    """Rhs of eq. critical_theta (guard iff ``sin^2(theta/2) >=`` it); needs ``a > 0``."""
    a = _positive_a(params, tau)
    br = params.beta * params.rho_a
    return ((params.r0 + params.ac_radius) ** 2 - (a - br) ** 2) / (4.0 * a * br)


def critical_theta_guard_rhs(params: GameParams, tau: np.ndarray | float) -> np.ndarray:
    """Rhs of eq. critical_theta_guard (no escape iff ``sin^2(theta/2) <=`` it); ``a > 0``."""
    a = _positive_a(params, tau)
    br = params.beta * params.rho_a
    return ((params.r_out - params.ac_radius) ** 2 - (a - br) ** 2) / (4.0 * a * br)


def _positive_a(params: GameParams, tau: np.ndarray | float) -> np.ndarray:
    a = attacker_distance(params, tau)
    if (a <= 0.0).any():
        raise ValueError("tau must be < (r0 + rho_t) / nu (the attacker is past the centre)")
    return a


def m_guard(
    params: GameParams,
    tau: np.ndarray | float,
    theta: np.ndarray | float,
    theta_a0: np.ndarray | float,
    sign: np.ndarray | float,
    form: str = "corrected",
) -> np.ndarray:
    """``M`` of eq. critical_theta' (corner ``r0 u(sign Phi)``); ``form='paper'`` uses the
    printed ``cos(theta_a0 ± Phi), cos(theta_eng ± Phi)``, ``'corrected'`` the derived ``∓``."""
    return _m_corner(params, tau, theta, theta_a0, sign, params.r0, params.r0, form)


def m_hat_escape(
    params: GameParams,
    tau: np.ndarray | float,
    theta: np.ndarray | float,
    theta_a0: np.ndarray | float,
    sign: np.ndarray | float,
    form: str = "corrected",
) -> np.ndarray:
    """``M-hat`` of eq. critical_theta_guard' (corner ``(r0+rho_t) u(sign Phi)``); ``'paper'``
    is the printed form (``±`` and ``r0`` in the last term), ``'corrected'`` uses ``∓`` and
    ``r0 + rho_t``."""
    last = params.r0 if form == "paper" else params.r_out
    return _m_corner(params, tau, theta, theta_a0, sign, params.r_out, last, form)


def _m_corner(
    params: GameParams,
    tau: np.ndarray | float,
    theta: np.ndarray | float,
    theta_a0: np.ndarray | float,
    sign: np.ndarray | float,
    rad: float,
    rad_last: float,
    form: str,
) -> np.ndarray:
    check_choice("form", form, ("corrected", "paper"))
    tau, theta, theta_a0, sign = (
        as_array(n, v)
        for n, v in (("tau", tau), ("theta", theta), ("theta_a0", theta_a0), ("sign", sign))
    )
    a = params.r_out - params.nu * tau
    br = params.beta * params.rho_a
    s = -1.0 if form == "corrected" else 1.0  # corrected: theta - sign*Phi
    phi = s * np.sign(sign) * params.phi
    theta_eng = theta_a0 + theta
    return (
        params.ac_radius**2
        - rad**2
        + 2.0 * a * rad * np.cos(theta_a0 + phi)
        - 2.0 * br * rad_last * np.cos(theta_eng + phi)
    )


def _wall_sign(xc: np.ndarray) -> np.ndarray:
    return np.where(xc[..., 1] >= 0.0, 1.0, -1.0)


def _closed_form(
    params: GameParams,
    tau: np.ndarray | float,
    theta: np.ndarray | float,
    theta_a0: np.ndarray | float,
    form: str,
    inside_test: Callable[[np.ndarray, float], np.ndarray],
    wall_test: Callable[[np.ndarray, np.ndarray, np.ndarray, float], np.ndarray],
) -> np.ndarray:
    """The shape both closed forms share: the inside-angle test on ``|x_C|^2`` (as
    ``sin^2`` rewritings do) where ``|angle x_C| <= Phi``, the wall-corner test elsewhere."""
    check_choice("form", form, CLOSED_FORMS)
    tau, theta, theta_a0 = np.broadcast_arrays(
        as_array("tau", tau), as_array("theta", theta), as_array("theta_a0", theta_a0)
    )
    a = params.r_out - params.nu * tau
    lhs = _xc_sq(params, a, theta)  # = (a - beta rho_a)^2 + 4 a beta rho_a sin^2(theta/2)
    tol = length_tol(params) * params.r_out
    inside = inside_test(lhs, tol)
    if form == "inside":
        return inside
    _, _, xc = engagement_configuration(params, tau, theta, theta_a0)
    beyond = np.abs(np.arctan2(xc[..., 1], xc[..., 0])) > params.phi
    return np.where(beyond, wall_test(lhs, (tau, theta, theta_a0), _wall_sign(xc), tol), inside)


def guard_condition(
    params: GameParams,
    tau: np.ndarray | float,
    theta: np.ndarray | float,
    theta_a0: np.ndarray | float = 0.0,
    form: str = "corrected",
) -> np.ndarray:
    """Guard test in closed form: eq. critical_theta if ``|angle x_C| <= Phi``, else
    eq. critical_theta' (or only eq. critical_theta when ``form='inside'``)."""

    def wall(lhs: np.ndarray, args: tuple, sign: np.ndarray, tol: float) -> np.ndarray:
        return lhs >= m_guard(params, *args, sign, form) - tol

    c2 = (params.r0 + params.ac_radius) ** 2
    return _closed_form(params, tau, theta, theta_a0, form, lambda lhs, tol: lhs >= c2 - tol, wall)


def escape_condition(
    params: GameParams,
    tau: np.ndarray | float,
    theta: np.ndarray | float,
    theta_a0: np.ndarray | float = 0.0,
    form: str = "corrected",
) -> np.ndarray:
    """Escape-prevention test in closed form: eq. critical_theta_guard if ``|angle x_C| <= Phi``,
    else eq. critical_theta_guard' (``'paper'``: corner inside the AC, as printed;
    ``'corrected'``: corner outside it)."""

    def wall(lhs: np.ndarray, args: tuple, sign: np.ndarray, tol: float) -> np.ndarray:
        m = m_hat_escape(params, *args, sign, form)
        return (lhs <= m + tol) if form == "paper" else (lhs >= m - tol)

    lim = params.r_out - params.ac_radius
    return _closed_form(
        params,
        tau,
        theta,
        theta_a0,
        form,
        lambda lhs, tol: (lhs <= lim * lim + tol) & (lim >= 0.0),
        wall,
    )


def in_engagement_set(
    params: GameParams,
    tau: np.ndarray | float,
    theta: np.ndarray | float,
    theta_a0: np.ndarray | float = 0.0,
    form: str = "exact",
) -> np.ndarray:
    """Membership of S_engage (eq. SE): guard and escape conditions both hold. ``form`` is
    ``'exact'`` (geometric predicates) or one of :data:`CLOSED_FORMS`."""
    check_choice("form", form, ("exact", *CLOSED_FORMS))
    if form == "exact":
        _, _, xc = engagement_configuration(params, tau, theta, theta_a0)
        tol = length_tol(params)
        g = guard_margin_exact(params, xc, params.ac_radius) >= -tol
        e = escape_margin_exact(params, xc, params.ac_radius) >= -tol
        return g & e
    return guard_condition(params, tau, theta, theta_a0, form) & escape_condition(
        params, tau, theta, theta_a0, form
    )


# --------------------------------------------------------------------------- critical times
def critical_times(params: GameParams) -> tuple[float, float, float, float]:
    """``(tau1*, tau2*, tau3*, tau4*)`` (eq. critical_times, eq. critical_times_guard)."""
    return params.tau1, params.tau2, params.tau3, params.tau4


# --------------------------------------------------------------------------- simplified set
def tangent_theta(params: GameParams, tau: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """``theta_tan(tau) >= 0`` with ``|x_C| = r0 + gamma rho_a`` (eq. critical_theta with
    equality, Section Simplified Engagement) and a mask of the ``tau`` where it exists
    (``tau1* <= tau <= tau2*``); the tangent angles are ``±theta_tan``."""
    tau = as_array("tau", tau)
    a = params.r_out - params.nu * tau
    br = params.beta * params.rho_a
    c = params.r0 + params.ac_radius
    num = a * a + br * br - c * c
    den = 2.0 * a * br
    valid = (a > 0.0) & (np.abs(num) <= den * (1.0 + 1e-12))
    cos_t = np.divide(num, den, out=np.ones_like(a), where=den > 0.0)
    return np.arccos(np.clip(cos_t, -1.0, 1.0)), valid


def tangent_attacker_distance(params: GameParams, theta: np.ndarray | float) -> np.ndarray:
    """Attacker distance ``a(theta)`` on the tangent set: the positive root of
    ``a^2 - 2 a beta rho_a cos(theta) + (beta rho_a)^2 = (r0 + gamma rho_a)^2``
    (eq. critical_theta with equality, solved for ``a``; smooth in theta)."""
    theta = as_array("theta", theta)
    br = params.beta * params.rho_a
    c = params.r0 + params.ac_radius
    return br * np.cos(theta) + np.sqrt(c * c - (br * np.sin(theta)) ** 2)
