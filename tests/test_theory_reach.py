"""theta_max (eq. Maxanglesep), theta_max(r) (Lemma 3) and P(x) against direct searches."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cone_env.geometry import unit
from cone_env.params import GameParams
from cone_env.theory import (
    approach_unsensed,
    capture_probability,
    engagement_configuration,
    engagement_samples,
    lemma2_holds,
    theta_max,
    theta_max_r,
    theta_max_table,
)


def test_theta_max_against_distance_check() -> None:
    """Defender at r u(delta), attacker at angle 0: the point (tau, theta) is reachable
    (|x_D0 - x_eng| <= tau) exactly for |delta - phi_eng| <= arccos(...), so the largest
    reachable delta is theta_max(tau, theta, r); -inf iff none is reachable."""
    p = GameParams()
    rng = np.random.default_rng(10)
    n = 400
    tau = rng.uniform(0.0, 14.0, n)
    th = rng.uniform(-np.pi, np.pi, n)
    r = np.where(rng.random(n) < 0.1, 0.0, rng.uniform(0.0, p.r_out, n))
    tm = theta_max(p, tau, th, r)
    delta = np.linspace(-np.pi, np.pi, 20001)
    _, x_eng, _ = engagement_configuration(p, tau, th, 0.0)
    xd = r[:, None, None] * unit(delta)[None]
    reach = np.linalg.norm(xd - x_eng[:, None, :], axis=-1) <= tau[:, None]
    none = ~reach.any(axis=1)
    np.testing.assert_array_equal(np.isneginf(tm), none)
    assert (~none).sum() > 100 and none.sum() > 20
    full = reach.all(axis=1)  # every bearing: the clipped arccos, theta_max = pi + phi_eng
    _, phi_eng = (
        np.arctan2(0, 1),
        np.arctan2(p.rho_a * np.sin(th), p.r_out - p.nu * tau + p.rho_a * np.cos(th)),
    )
    np.testing.assert_allclose(tm[full], np.pi + phi_eng[full], atol=1e-12)
    part = ~none & ~full
    # largest reachable delta, unwrapped around phi_eng
    d = delta[None, :] - phi_eng[:, None]
    d = (d + np.pi) % (2 * np.pi) - np.pi
    best = np.where(reach, d, -np.inf).max(axis=1) + phi_eng
    np.testing.assert_allclose(tm[part], best[part], atol=2 * np.pi / 20000 + 1e-9)


def test_theta_max_degenerate_inputs_are_finite() -> None:
    p = GameParams()
    # r = 0: reachable iff r_eng <= tau, then every bearing (pi + phi_eng)
    v = theta_max(p, np.array([0.0, 20.0]), np.array([1.0, 1.0]), np.array([0.0, 0.0]))
    assert np.isneginf(v[0]) and np.isfinite(v[1]) and v[1] > np.pi
    # the attacker at the centre (a = rho_a, theta = pi): r_eng = 0
    tau = (p.r_out - p.rho_a) / p.nu
    v = theta_max(p, tau, np.pi, np.array([0.0, 3.0, tau + 1]))
    assert not np.isnan(v).any()
    assert np.isfinite(v[:2]).all() and np.isneginf(v[2])
    with pytest.raises(ValueError, match="r"):
        theta_max(p, 1.0, 0.0, -1.0)
    assert lemma2_holds(p, p.r_out - p.rho_a) and not lemma2_holds(p, p.r_out - p.rho_a + 0.01)


def _direct_reach(
    p: GameParams,
    xd: np.ndarray,
    theta_a0: np.ndarray,
    engagement: str,
    n: int,
    geodesic: bool = False,
) -> np.ndarray:
    """(len(xd), len(theta_a0)) bool: some engagement sample is reachable, by distances."""
    tau, th = engagement_samples(p, engagement, n)
    tau = np.concatenate((tau, tau))
    th = np.concatenate((th, -th))
    out = np.zeros((xd.shape[0], theta_a0.size), dtype=bool)
    for j, ta in enumerate(theta_a0):
        _, x_eng, _ = engagement_configuration(p, tau, th, ta)
        d = np.linalg.norm(xd[:, None, :] - x_eng[None], axis=-1)
        if geodesic:
            ang_d = np.arctan2(xd[:, 1], xd[:, 0])[:, None]
            ang_e = np.arctan2(x_eng[:, 1], x_eng[:, 0])[None]
            far = np.abs(ang_d - ang_e) > np.pi
            d = np.where(
                far, np.linalg.norm(xd, axis=-1)[:, None] + np.linalg.norm(x_eng, axis=-1)[None], d
            )
        out[:, j] = (d <= tau[None]).any(axis=1)
    return out


@pytest.mark.parametrize("engagement", ["tangent", "full"])
def test_theta_max_r_against_direct_search(engagement: str) -> None:
    """The reachable separations from radius r form the interval [-theta_max(r), theta_max(r)]."""
    p = GameParams()
    r = np.array([0.5, 3.0, 5.0, 7.0, 9.0, 10.5, 12.0, 13.0, 14.0])
    delta = np.linspace(0.0, np.pi, 721 if engagement == "tangent" else 361)
    n, tol = (1500, 0.01) if engagement == "tangent" else (70, 0.025)
    for ri in r:
        xd = ri * unit(delta)
        reach = _direct_reach(p, xd, np.zeros(1), engagement, n)[:, 0]
        tm = theta_max_r(p, ri, engagement)
        if tm >= np.pi:
            assert reach.all()
            continue
        inside = delta < tm - tol
        outside = delta > tm + tol
        assert reach[inside].all(), (ri, tm)  # no gaps
        assert not reach[outside].any(), (ri, tm)


def test_tangent_and_full_readings_coincide_at_paper_parameters() -> None:
    """At the paper's parameters the maximiser of Lemma 3 lies on the guard boundary, i.e. on
    the tangent set: both readings give the same theta_max(r)."""
    p = GameParams()
    r = np.linspace(0.0, p.r_out, 200)
    np.testing.assert_allclose(theta_max_r(p, r, "tangent"), theta_max_r(p, r, "full"), atol=2e-4)


def _random_points(p: GameParams, rng: np.random.Generator, n: int) -> np.ndarray:
    r = p.r_out * np.sqrt(rng.random(n))
    return r[:, None] * unit(rng.uniform(-p.phi, p.phi, n))


@pytest.mark.parametrize(
    ("p", "nonconvex"),
    [(GameParams(), "paper"), (GameParams(phi=0.35), "paper"), (GameParams(phi=2.2), "geodesic")],
    ids=["paper-params", "narrow", "nonconvex"],
)
def test_capture_probability_against_counting_arrivals(p: GameParams, nonconvex: str) -> None:
    """P(x) = fraction of arrival angles theta_a0 on a fine grid for which some tangent
    engagement point is reachable (direct distance search)."""
    rng = np.random.default_rng(11)
    x = np.concatenate(
        (_random_points(p, rng, 40), p.capture_cone_radius * unit(np.array([p.phi, -p.phi, 0.0])))
    )
    ta = np.linspace(-p.phi, p.phi, 801)
    reach = _direct_reach(p, x, ta, "tangent", 700, geodesic=nonconvex == "geodesic")
    frac = reach.mean(axis=1)
    P = capture_probability(p, x, nonconvex=nonconvex)
    np.testing.assert_allclose(P, frac, atol=0.004)  # grid resolution ~ 1/800 per edge


def test_capture_probability_basic_properties() -> None:
    p = GameParams()
    rng = np.random.default_rng(12)
    x = _random_points(p, rng, 5000)
    P = capture_probability(p, x)
    assert ((P >= 0) & (P <= 1)).all()
    assert capture_probability(p, np.zeros(2)) == 1.0
    # the printed one-edge formula exceeds 1 near the centre, agrees where one edge binds
    Pp = capture_probability(p, x, lemma3="paper")
    assert Pp.max() > 1.0
    one_edge = theta_max_r(p, np.linalg.norm(x, axis=1)) < p.phi
    np.testing.assert_allclose(Pp[one_edge], P[one_edge], atol=1e-12)
    with pytest.raises(ValueError, match="x"):
        capture_probability(p, np.array([p.r_out + 1.0, 0.0]))
    with pytest.raises(ValueError, match="x"):
        capture_probability(p, np.array([1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="x"):
        capture_probability(p, np.array([np.nan, 0.0]))


def test_nonconvex_readings() -> None:
    p = GameParams(phi=2.5)
    tab = theta_max_table(p)
    assert tab.r_via_centre > 0
    x = np.array([[0.5 * tab.r_via_centre, 0.0], [1e-3, 0.0]]) @ np.array(
        [[np.cos(2.4), np.sin(2.4)], [-np.sin(2.4), np.cos(2.4)]]
    )
    # through the centre every arrival is capturable ('paper'); 'cap' loses |delta| > pi
    np.testing.assert_allclose(capture_probability(p, x, nonconvex="paper"), 1.0)
    assert (capture_probability(p, x, nonconvex="cap") < 1.0).all()
    assert capture_probability(p, np.zeros(2), nonconvex="cap") == 1.0


def test_approach_unsensed_against_time_sampling() -> None:
    p = GameParams()
    rng = np.random.default_rng(13)
    n = 300
    tau = rng.uniform(p.tau1, p.tau2, n)
    th, _ = __import__("cone_env.theory", fromlist=["tangent_theta"]).tangent_theta(p, tau)
    th = th * rng.choice([-1.0, 1.0], n)
    ta = rng.uniform(-p.phi, p.phi, n)
    xd0 = _random_points(p, rng, n) * 0.9
    _, x_eng, _ = engagement_configuration(p, tau, th, ta)
    t = np.linspace(0.0, 1.0, 2001)[:-40]  # up to just before tau
    path_d = xd0[:, None] + t[None, :, None] * (x_eng - xd0)[:, None]
    path_a = (p.r_out - p.nu * tau[:, None] * t[None])[..., None] * unit(ta)[:, None]
    dmin = np.linalg.norm(path_d - path_a, axis=-1).min(axis=1)
    ok = approach_unsensed(p, xd0, ta, tau, th)
    clear = np.abs(dmin - p.rho_a) > 0.05
    np.testing.assert_array_equal(ok[clear], (dmin > p.rho_a)[clear])
    assert ok.any() and (~ok).any()


def test_theta_max_r_table_is_fast_for_new_parameters() -> None:
    import time

    p = GameParams(r0=5.123, rho_t=7.77)
    t0 = time.perf_counter()
    theta_max_table(p, "tangent")
    assert time.perf_counter() - t0 < 1.0
    assert math.isfinite(float(theta_max_r(p, 3.0)))
