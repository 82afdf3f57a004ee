"""Guard/escape conditions, critical times and the tangent set against brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cone_env.geometry import in_sector, in_target, unit
from cone_env.params import GameParams
from cone_env.theory import (
    critical_theta_guard_rhs,
    critical_theta_rhs,
    distance_to_target,
    engagement_configuration,
    escape_condition,
    escape_margin_exact,
    guard_condition,
    guard_margin_exact,
    in_engagement_set,
    m_guard,
    m_hat_escape,
    max_radius_in_sector,
    tangent_attacker_distance,
    tangent_theta,
)

PHIS = [0.08, 0.3, math.pi / 3, 1.5, 2.4]


def _disc_samples(c: np.ndarray, rho: np.ndarray, n_r: int = 40, n_a: int = 256) -> np.ndarray:
    """(B, k, 2) polar samples of each disc, boundary included."""
    f = np.sqrt(np.linspace(0.0, 1.0, n_r))
    s = np.linspace(-np.pi, np.pi, n_a, endpoint=False)
    off = (f[:, None, None] * unit(s)[None]).reshape(-1, 2)
    return c[:, None, :] + rho[:, None, None] * off[None]


def _random_circles(rng: np.random.Generator, n: int, phi: float, r_max: float = 16.0):
    r = rng.uniform(0.0, r_max, n)
    ang = rng.uniform(-min(np.pi, phi + 1.2), min(np.pi, phi + 1.2), n)
    return r[:, None] * unit(ang), rng.uniform(0.3, 4.0, n)


@pytest.mark.parametrize("phi", PHIS)
def test_distance_to_target_matches_sampled_target(phi: float) -> None:
    p = GameParams(phi=phi)
    rng = np.random.default_rng(1)
    x, _ = _random_circles(rng, 200, phi)
    # dense samples of R_T (its boundary suffices for outside points, interior for inside)
    rr = np.linspace(0.0, p.r0, 300)
    aa = np.linspace(-phi, phi, 600)
    tgt = np.concatenate(
        [
            (rr[:, None, None] * unit(aa)[None, [0, -1]]).reshape(-1, 2),
            p.r0 * unit(aa),
        ]
    )
    bf = np.min(np.linalg.norm(x[:, None, :] - tgt[None], axis=-1), axis=1)
    bf = np.where(in_target(x, p), 0.0, bf)
    np.testing.assert_allclose(distance_to_target(p, x), bf, atol=0.03)


@pytest.mark.parametrize("phi", PHIS)
def test_exact_guard_and_escape_predicates_against_disc_sampling(phi: float) -> None:
    p = GameParams(phi=phi)
    rng = np.random.default_rng(2)
    c, rho = _random_circles(rng, 150, phi)
    pts = _disc_samples(c, rho)
    # guard: no sample of the disc lies in R_T
    breach_bf = in_target(pts, p, tol=0.0).any(axis=1)
    margin = guard_margin_exact(p, c, rho)
    clear = np.abs(margin) > 0.05 * rho
    assert clear.sum() > 100
    np.testing.assert_array_equal((margin >= 0)[clear], ~breach_bf[clear])
    # escape: the sampled max |x| over disc ∩ sector
    ins = in_sector(pts, phi, tol=0.0)
    rad = np.where(ins, np.linalg.norm(pts, axis=-1), -np.inf).max(axis=1)
    exact = max_radius_in_sector(c, rho, phi)
    has = np.isfinite(rad)
    assert (exact[has] >= rad[has] - 1e-9).all()  # sampled points never exceed the max
    assert np.allclose(exact[has], rad[has], atol=0.06 * rho[has].max())
    esc = escape_margin_exact(p, c, rho)
    np.testing.assert_allclose(esc[has], p.r_out - exact[has])


def _engagement_batch(p: GameParams, rng: np.random.Generator, n: int):
    tau = rng.uniform(0.0, p.rho_t / p.nu, n)
    th = rng.uniform(-np.pi, np.pi, n)
    ta = rng.uniform(-p.phi, p.phi, n)
    return tau, th, ta


PARAM_SETS = [
    GameParams(),
    GameParams(phi=0.1),
    GameParams(phi=0.25, nu=0.7, rho_a=1.3),
    GameParams(phi=2.3, rho_t=9.0, r0=4.0),
    GameParams(phi=0.05, nu=0.6, rho_a=2.0, rho_t=10.0),
]


@pytest.mark.parametrize("p", PARAM_SETS, ids=lambda p: p.short())
def test_corrected_closed_forms_match_exact_predicates(p: GameParams) -> None:
    """eq. critical_theta/critical_theta' and critical_theta_guard/critical_theta_guard' with
    the corrections (∓ in M and M-hat, r0+rho_t in M-hat, >= in escape case 2) agree with
    the exact geometry on engagement configurations, walls crossed or not."""
    rng = np.random.default_rng(3)
    tau, th, ta = _engagement_batch(p, rng, 40000)
    _, _, xc = engagement_configuration(p, tau, th, ta)
    gm = guard_margin_exact(p, xc, p.ac_radius)
    em = escape_margin_exact(p, xc, p.ac_radius)
    beyond = np.abs(np.arctan2(xc[:, 1], xc[:, 0])) > p.phi
    assert beyond.sum() > 300  # the wall cases are exercised
    g = guard_condition(p, tau, th, ta, "corrected")
    e = escape_condition(p, tau, th, ta, "corrected")
    gc, ec = np.abs(gm) > 1e-6, np.abs(em) > 1e-6
    np.testing.assert_array_equal(g[gc], (gm >= 0)[gc])
    np.testing.assert_array_equal(e[ec], (em >= 0)[ec])
    both = gc & ec
    exact = in_engagement_set(p, tau, th, ta, "exact")
    np.testing.assert_array_equal(in_engagement_set(p, tau, th, ta, "corrected")[both], exact[both])


def test_printed_closed_forms_are_wrong_beyond_the_walls() -> None:
    """The printed signs / r0 / <= disagree with the geometry once x_C is beyond a wall."""
    p = GameParams()
    rng = np.random.default_rng(4)
    tau, th, ta = _engagement_batch(p, rng, 40000)
    _, _, xc = engagement_configuration(p, tau, th, ta)
    beyond = np.abs(np.arctan2(xc[:, 1], xc[:, 0])) > p.phi
    gm = guard_margin_exact(p, xc, p.ac_radius) >= 0
    em = escape_margin_exact(p, xc, p.ac_radius) >= 0
    g = guard_condition(p, tau, th, ta, "paper")
    e = escape_condition(p, tau, th, ta, "paper")
    assert np.mean(g[beyond] != gm[beyond]) > 0.1
    assert np.mean(e[beyond] != em[beyond]) > 0.3
    # inside the walls the printed first cases are exact
    np.testing.assert_array_equal(g[~beyond], gm[~beyond])


def test_m_forms_equal_corner_distances() -> None:
    """M (corrected) is the corner-distance inequality rewritten: check it numerically."""
    p = GameParams(phi=0.4)
    rng = np.random.default_rng(5)
    tau, th, ta = _engagement_batch(p, rng, 2000)
    sign = rng.choice([-1.0, 1.0], 2000)
    a = p.r_out - p.nu * tau
    br = p.beta * p.rho_a
    lhs = (a - br) ** 2 + 4 * a * br * np.sin(th / 2) ** 2
    _, _, xc = engagement_configuration(p, tau, th, ta)
    for rad, m in (
        (p.r0, m_guard(p, tau, th, ta, sign)),
        (p.r_out, m_hat_escape(p, tau, th, ta, sign)),
    ):
        corner = rad * unit(sign * p.phi)
        d2 = np.sum((xc - corner) ** 2, axis=-1)
        np.testing.assert_allclose(lhs - m, d2 - p.ac_radius**2, atol=1e-9)
    # the printed forms differ from it
    corner = p.r0 * unit(sign * p.phi)
    d2 = np.sum((xc - corner) ** 2, axis=-1)
    assert (
        np.max(np.abs(lhs - m_guard(p, tau, th, ta, sign, "paper") - (d2 - p.ac_radius**2))) > 1.0
    )


@pytest.mark.parametrize("p", PARAM_SETS[:3], ids=lambda p: p.short())
def test_critical_times_from_the_rhs(p: GameParams) -> None:
    """tau1*, tau2* are where eq. critical_theta's rhs crosses 0 and 1; tau3*, tau4* those of
    eq. critical_theta_guard (Remarks critical_tau and the one after critical_theta_guard')."""
    np.testing.assert_allclose(critical_theta_rhs(p, p.tau1), 0.0, atol=1e-12)
    np.testing.assert_allclose(critical_theta_rhs(p, p.tau2), 1.0, atol=1e-12)
    np.testing.assert_allclose(critical_theta_guard_rhs(p, p.tau3), 0.0, atol=1e-12)
    np.testing.assert_allclose(critical_theta_guard_rhs(p, p.tau4), 1.0, atol=1e-12)
    t = np.linspace(0.0, 0.999 * p.rho_t / p.nu, 500)
    rhs = critical_theta_rhs(p, t)
    assert np.all(np.diff(rhs) > 0)  # monotone, so the crossings are unique


def test_tangent_set() -> None:
    p = GameParams()
    tau = np.linspace(0.0, p.rho_t / p.nu * 0.999, 2000)
    th, valid = tangent_theta(p, tau)
    np.testing.assert_array_equal(valid, (tau >= p.tau1 - 1e-9) & (tau <= p.tau2 + 1e-9))
    for sgn in (1.0, -1.0):
        _, _, xc = engagement_configuration(p, tau[valid], sgn * th[valid], 0.3)
        np.testing.assert_allclose(np.linalg.norm(xc, axis=-1), p.r0 + p.ac_radius, rtol=1e-9)
    # a(theta) inverts tau -> theta_tan
    a = tangent_attacker_distance(p, th[valid])
    np.testing.assert_allclose(a, p.r_out - p.nu * tau[valid], rtol=1e-7, atol=1e-7)
    # tangent points are in S_engage (exactly, walls included) under Assumption 1
    rng = np.random.default_rng(6)
    ta = rng.uniform(-p.phi, p.phi, valid.sum())
    sg = rng.choice([-1.0, 1.0], valid.sum())
    assert in_engagement_set(p, tau[valid], sg * th[valid], ta, "exact").all()
    assert in_engagement_set(p, tau[valid], sg * th[valid], ta, "corrected").all()
    # while the printed escape case 2 rejects those whose AC centre is beyond a wall
    _, _, xc = engagement_configuration(p, tau[valid], sg * th[valid], ta)
    beyond = np.abs(np.arctan2(xc[:, 1], xc[:, 0])) > p.phi
    assert beyond.any()
    assert not in_engagement_set(p, tau[valid], sg * th[valid], ta, "paper")[beyond].any()


def test_bad_inputs_raise() -> None:
    p = GameParams()
    with pytest.raises(ValueError, match="tau"):
        guard_condition(p, np.nan, 0.0)
    with pytest.raises(ValueError, match="centre"):
        max_radius_in_sector(np.zeros(3), 1.0, 0.5)
    with pytest.raises(ValueError, match="form"):
        escape_condition(p, 1.0, 0.0, 0.0, "bogus")
    with pytest.raises(ValueError, match="tau"):
        critical_theta_rhs(p, p.r_out / p.nu + 1.0)
