"""Capture points, Stackelberg choices, bounds, the abstract Monte-Carlo; invariances and
degenerate inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cone_env.geometry import in_environment, unit
from cone_env.params import GameParams
from cone_env.theory import (
    abstract_monte_carlo,
    capture_point,
    capture_probability,
    capture_table,
    capture_table_lookup,
    capture_table_point,
    engagement_configuration,
    in_engagement_set,
    markov_bound_curve,
    markov_stationary,
    p_star,
    q_star,
    q_star_point,
    simulate_two_state_chain,
    stackelberg_full,
    stackelberg_simplified,
    theta_max_r,
)

P0 = GameParams()


def _disc_min_bruteforce(p: GameParams, c: np.ndarray, rho: float, n: int = 400):
    f = np.sqrt(np.linspace(0.0, 1.0, n // 2))
    s = np.linspace(-np.pi, np.pi, 2 * n, endpoint=False)
    pts = (c + rho * f[:, None, None] * unit(s)[None]).reshape(-1, 2)
    pts = pts[in_environment(pts, p, tol=0.0)]
    v = capture_probability(p, pts)
    return v.min(), pts[np.argmin(v)]


@pytest.mark.parametrize(
    "p", [P0, GameParams(phi=0.2), GameParams(phi=2.0)], ids=["paper", "narrow", "nonconvex"]
)
def test_capture_point_against_dense_disc_sampling(p: GameParams) -> None:
    rng = np.random.default_rng(20)
    n = 12
    c0 = p.r0 + p.ac_radius
    psi = rng.uniform(-(p.phi + 0.2), p.phi + 0.2, n)
    cen = (c0 + rng.uniform(-1.0, 1.0, n))[:, None] * unit(psi)
    pt, val = capture_point(p, cen, p.ac_radius)
    assert np.isfinite(val).all()
    assert in_environment(pt, p, tol=1e-7).all()
    assert (np.linalg.norm(pt - cen, axis=1) <= p.ac_radius + 1e-7).all()
    np.testing.assert_allclose(capture_probability(p, pt), val, atol=1e-12)
    for i in range(n):
        bf, _ = _disc_min_bruteforce(p, cen[i], p.ac_radius)
        assert val[i] <= bf + 1e-9  # never worse than the dense sample
        assert val[i] >= bf - 5e-3  # and the sample is dense enough to be close


def test_capture_table_shape_and_bounds() -> None:
    """min P over the tangent AC is largest (q*) at psi = 0 and smallest (p*) where the
    AC centre points at a wall; so p* and q* bound every tangent-AC capture."""
    tab = capture_table(P0)
    c0 = P0.r0 + P0.ac_radius
    feas = tab.psi <= P0.phi + math.asin(P0.beta * P0.rho_a / c0)
    np.testing.assert_allclose(tab.value.max(), q_star(P0), atol=1e-9)
    np.testing.assert_allclose(tab.value[feas].min(), p_star(P0), atol=2e-3)
    assert tab.value[feas].min() >= p_star(P0) - 1e-6


@pytest.mark.parametrize("p", [P0, GameParams(phi=2.0)], ids=["paper", "nonconvex"])
def test_capture_table_lookups_match_the_exact_capture_point(p: GameParams) -> None:
    """Value and point read from the table for tangent ACs at random angles (both
    signs) against eq. capture_point solved directly: the point within the table's
    angular step, the value within its interpolation error; the point-only lookup is
    the lookup's point, bit for bit."""
    tab = capture_table(p)
    psi = np.random.default_rng(4).uniform(-tab.psi_max, tab.psi_max, 200) * 0.98
    c0 = p.r0 + p.ac_radius
    pt, val = capture_point(p, c0 * unit(psi), p.ac_radius)
    v_tab, pt_tab = capture_table_lookup(tab, psi, p.phi)
    step = tab.psi[1] - tab.psi[0]
    ok = np.isfinite(val)
    assert ok.sum() > 150
    np.testing.assert_allclose(v_tab[ok], val[ok], atol=1e-4)
    assert (np.linalg.norm(pt_tab[ok] - pt[ok], axis=1) <= (c0 + p.ac_radius) * step).all()
    np.testing.assert_array_equal(capture_table_point(tab, psi, p.phi), pt_tab)


def test_q_star_point_is_the_far_point() -> None:
    x, q = q_star_point(P0)
    np.testing.assert_allclose(np.linalg.norm(x), P0.capture_cone_radius, rtol=1e-6)
    # p* = theta_max/(2 Phi) and q* = theta_max/Phi at the capture-cone radius (one edge binds)
    tm = float(theta_max_r(P0, P0.capture_cone_radius))
    np.testing.assert_allclose(p_star(P0), tm / (2 * P0.phi), rtol=1e-9)
    np.testing.assert_allclose(q, tm / P0.phi, rtol=1e-6)


def _random_defenders(p: GameParams, rng: np.random.Generator, n: int) -> np.ndarray:
    r = rng.uniform(0.0, p.capture_cone_radius, n)
    return r[:, None] * unit(rng.uniform(-p.phi, p.phi, n))


def test_stackelberg_simplified_choice_is_feasible_and_consistent() -> None:
    rng = np.random.default_rng(21)
    B = 60
    xd = _random_defenders(P0, rng, B)
    ta = rng.uniform(-P0.phi, P0.phi, B)
    res = stackelberg_simplified(P0, xd, ta)
    c = res.capturable
    assert c.sum() > 30 and (~c).sum() > 3
    # the engagement geometry is eq. xaxd_taue / AC2 with |x_C| = r0 + gamma rho_a
    _, x_eng, xc = engagement_configuration(P0, res.tau[c], res.theta[c], ta[c])
    np.testing.assert_allclose(x_eng, res.x_eng[c], atol=1e-9)
    np.testing.assert_allclose(xc, res.ac_centre[c], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(xc, axis=1), P0.r0 + P0.ac_radius, rtol=1e-9)
    assert in_engagement_set(P0, res.tau[c], res.theta[c], ta[c], "exact").all()
    assert (np.linalg.norm(res.x_eng[c] - xd[c], axis=1) <= res.tau[c] + 1e-9).all()
    assert in_environment(res.x_eng[c], P0, tol=1e-9).all()
    # value = min P over the AC, realised at the capture point
    np.testing.assert_allclose(
        capture_probability(P0, res.capture_point[c]), res.value[c], atol=1e-9
    )
    for i in np.flatnonzero(c)[:6]:
        bf, _ = _disc_min_bruteforce(P0, res.ac_centre[i], P0.ac_radius, 200)
        assert res.value[i] <= bf + 1e-9
    # capturability agrees with the theta_max(r) test away from its boundary
    r = np.linalg.norm(xd, axis=1)
    sep = np.abs(np.arctan2(xd[:, 1], xd[:, 0]) - ta) - theta_max_r(P0, r)
    clear = np.abs(sep) > 0.01
    np.testing.assert_array_equal(c[clear], (sep <= 0)[clear])
    # batch == singles
    for i in range(0, B, 15):
        one = stackelberg_simplified(P0, xd[i : i + 1], ta[i : i + 1])
        assert one.capturable[0] == res.capturable[i]
        np.testing.assert_allclose(one.capture_point[0], res.capture_point[i], atol=1e-12)


def test_stackelberg_simplified_is_optimal_over_a_finer_candidate_grid() -> None:
    """Brute force over 4x finer tangent candidates, values from the capture-point routine."""
    rng = np.random.default_rng(22)
    xd = _random_defenders(P0, rng, 8)
    ta = rng.uniform(-P0.phi, P0.phi, 8)
    res = stackelberg_simplified(P0, xd, ta)
    fine = stackelberg_simplified(P0, xd, ta, n_candidates=1024)
    np.testing.assert_array_equal(res.capturable, fine.capturable)
    c = res.capturable
    assert (res.value[c] >= fine.value[c] - 2e-3).all()


def test_stackelberg_full_not_worse_than_simplified() -> None:
    rng = np.random.default_rng(23)
    xd = _random_defenders(P0, rng, 4)
    ta = rng.uniform(-P0.phi, P0.phi, 4)
    simp = stackelberg_simplified(P0, xd, ta)
    full = stackelberg_full(P0, xd, ta, n_tau=24, n_theta=24)
    assert (full.capturable >= simp.capturable).all()
    c = simp.capturable
    assert (full.value[c] >= simp.value[c] - 1e-4).all()
    ok = full.capturable
    assert in_engagement_set(P0, full.tau[ok], full.theta[ok], ta[ok], "exact").all()


# --------------------------------------------------------------------------- invariances
def test_mirror_symmetry_exact() -> None:
    rng = np.random.default_rng(24)
    x = _random_defenders(P0, rng, 2000)
    m = np.array([1.0, -1.0])
    np.testing.assert_array_equal(capture_probability(P0, x), capture_probability(P0, x * m))
    cen = (P0.r0 + P0.ac_radius) * unit(rng.uniform(-1.3, 1.3, 50))
    p1, v1 = capture_point(P0, cen, P0.ac_radius)
    p2, v2 = capture_point(P0, cen * m, P0.ac_radius)
    np.testing.assert_array_equal(v1, v2)
    np.testing.assert_array_equal(p1 * m, p2)
    xd = x[:50]
    ta = rng.uniform(-P0.phi, P0.phi, 50)
    s1 = stackelberg_simplified(P0, xd, ta)
    s2 = stackelberg_simplified(P0, xd * m, -ta)
    np.testing.assert_array_equal(s1.capturable, s2.capturable)
    np.testing.assert_array_equal(s1.tau, s2.tau)
    np.testing.assert_array_equal(s1.theta, -s2.theta)
    np.testing.assert_array_equal(s1.capture_point * m, s2.capture_point)
    np.testing.assert_array_equal(s1.value, s2.value)


def test_scaling_invariance() -> None:
    k = 2.5
    ps = GameParams(r0=P0.r0 * k, rho_a=P0.rho_a * k, rho_t=P0.rho_t * k, nu=P0.nu, phi=P0.phi)
    r = np.linspace(0.0, P0.r_out, 300)
    np.testing.assert_allclose(theta_max_r(ps, k * r), theta_max_r(P0, r), rtol=1e-9, atol=1e-12)
    rng = np.random.default_rng(25)
    x = _random_defenders(P0, rng, 3000)
    np.testing.assert_allclose(
        capture_probability(ps, k * x), capture_probability(P0, x), atol=1e-9
    )
    np.testing.assert_allclose(p_star(ps), p_star(P0), rtol=1e-9)
    np.testing.assert_allclose(q_star(ps), q_star(P0), rtol=1e-9)
    for ind in ("start", "end"):
        np.testing.assert_allclose(
            markov_bound_curve(p_star(ps), 50, ind),
            markov_bound_curve(p_star(P0), 50, ind),
            rtol=1e-9,
        )
    xd = x[:30]
    ta = rng.uniform(-P0.phi, P0.phi, 30)
    s1 = stackelberg_simplified(P0, xd, ta)
    s2 = stackelberg_simplified(ps, k * xd, ta)
    np.testing.assert_array_equal(s1.capturable, s2.capturable)
    np.testing.assert_allclose(s2.tau, k * s1.tau, rtol=1e-9)
    np.testing.assert_allclose(s2.value, s1.value, atol=1e-9)


# --------------------------------------------------------------------------- degenerate
BOUNDARY_A1 = GameParams(rho_t=1.0 * (1 + 2 * 0.85 / (1 - 0.85**2)))  # Assumption 1 with equality
BOUNDARY_A2 = GameParams(r0=8.0 / 0.85)  # Assumption 2 with equality: nu r0 = rho_t


@pytest.mark.parametrize(
    "p",
    [P0, BOUNDARY_A1, BOUNDARY_A2, GameParams(phi=0.05), GameParams(phi=3.0)],
    ids=["paper", "A1-boundary", "A2-boundary", "very-narrow", "nonconvex-wide"],
)
def test_degenerate_positions_are_finite_and_correct(p: GameParams) -> None:
    assert p.assumptions().assumption1 or p is not BOUNDARY_A1
    R = p.r_out
    pts = np.concatenate(
        [
            np.zeros((1, 2)),
            np.linspace(0, R, 9)[:, None] * unit(p.phi),  # on the wall
            np.linspace(0, R, 9)[:, None] * unit(-p.phi),
            R * unit(np.linspace(-p.phi, p.phi, 9)),  # on the outer arc
        ]
    )
    P = capture_probability(p, pts)
    assert np.isfinite(P).all() and ((P >= 0) & (P <= 1)).all()
    assert P[0] == 1.0  # at the centre (Assumption 2 holds, with equality for A2-boundary)
    np.testing.assert_array_equal(
        capture_probability(p, pts[10:19]), capture_probability(p, pts[1:10])
    )
    for fn in (p_star, q_star):
        v = fn(p)
        assert math.isfinite(v) and 0.0 <= v <= 1.0
    ta = np.linspace(-p.phi, p.phi, 9)
    res = stackelberg_simplified(p, np.zeros((9, 2)), ta)
    assert res.capturable.all()  # from the centre every arrival is captured
    for f in (res.tau, res.theta, res.value, res.capture_point, res.x_eng, res.ac_centre):
        assert np.isfinite(f).all()
    res = stackelberg_simplified(p, pts, np.full(len(pts), p.phi))
    assert all(np.isfinite(f).all() for f in (res.tau, res.value, res.capture_point))


def test_bad_inputs() -> None:
    with pytest.raises(ValueError, match="xd0"):
        stackelberg_simplified(P0, np.zeros((3, 3)), np.zeros(3))
    with pytest.raises(ValueError, match="xd0"):
        stackelberg_simplified(P0, np.zeros((3, 2)), np.zeros(2))
    with pytest.raises(ValueError, match="theta_a0"):
        stackelberg_simplified(P0, np.zeros((1, 2)), np.array([np.inf]))
    with pytest.raises(ValueError, match="theta_a0"):
        stackelberg_simplified(P0, np.zeros((1, 2)), np.array([2.0]))
    with pytest.raises(ValueError, match="p"):
        markov_bound_curve(1.5, 10)
    with pytest.raises(ValueError, match="engagement"):
        capture_probability(P0, np.zeros(2), engagement="nope")


# --------------------------------------------------------------------------- bounds
@pytest.mark.parametrize("indexing", ["start", "end"])
def test_markov_bound_curve_against_chain_simulation(indexing: str) -> None:
    for p in (0.2, 0.6, 0.95):
        n_runs = 20000
        curve = markov_bound_curve(p, 60, indexing)
        sim = simulate_two_state_chain(p, 60, n_runs, seed=1, indexing=indexing)
        # the per-arrival average has variance <= 1 / n_runs
        np.testing.assert_allclose(curve, sim, atol=100 * 5 / math.sqrt(n_runs))
        # and matches the explicit matrix recursion
        eta = np.array([1.0, 0.0]) if indexing == "start" else np.array([0.0, 1.0])
        T = np.array([[0.0, 1.0], [1.0 - p, p]])
        terms = []
        for _ in range(60):
            terms.append(eta @ np.array([1.0, p]))
            eta = eta @ T
        np.testing.assert_allclose(curve, 100 * np.cumsum(terms) / np.arange(1, 61), rtol=1e-12)
        assert abs(markov_bound_curve(p, 5000, indexing)[-1] - markov_stationary(p)) < 0.05


def test_bounds_order() -> None:
    ps, qs = p_star(P0), q_star(P0)
    assert 0 < ps < qs < 1
    lo, hi = markov_bound_curve(ps, 200), markov_bound_curve(qs, 200)
    assert (lo <= hi).all()


# --------------------------------------------------------------------------- Monte-Carlo
def test_abstract_monte_carlo_batch_equals_single_runs() -> None:
    seed = 123
    batch = abstract_monte_carlo(P0, 5, 40, seed=seed)
    children = np.random.SeedSequence(seed).spawn(5)
    for t in (0, 3):
        one = abstract_monte_carlo(P0, 1, 40, seed=[children[t]])
        np.testing.assert_array_equal(one.captures[0], batch.captures[t])
        np.testing.assert_array_equal(one.final_positions[0], batch.final_positions[t])
    assert batch.captures[:, 0].all()  # the first arrival meets the defender at the centre


def test_abstract_monte_carlo_within_bounds_and_matches_chain_structure() -> None:
    mc = abstract_monte_carlo(P0, 100, 200, seed=7)
    lo = markov_bound_curve(p_star(P0), 200)[-1]
    hi = markov_bound_curve(q_star(P0), 200)[-1]
    assert lo < mc.ci95[0] and mc.ci95[1] < hi
    # after a breach the next arrival is always captured (restart to the centre)
    c = mc.captures
    assert c[:, 1:][~c[:, :-1]].all()
    assert mc.forced <= 0.01 * c.sum()
    np.testing.assert_allclose(mc.curve[:, -1], mc.percent)


def test_unsensed_option_matches_approach_check() -> None:
    from cone_env.theory import approach_unsensed

    rng = np.random.default_rng(26)
    xd = _random_defenders(P0, rng, 80)
    ta = rng.uniform(-P0.phi, P0.phi, 80)
    plain = stackelberg_simplified(P0, xd, ta)
    safe = stackelberg_simplified(P0, xd, ta, unsensed=True)
    assert (safe.capturable <= plain.capturable).all()
    c = safe.capturable
    assert approach_unsensed(P0, xd[c], ta[c], safe.tau[c], safe.theta[c]).all()
    cp = plain.capturable
    assert not approach_unsensed(P0, xd[cp], ta[cp], plain.tau[cp], plain.theta[cp]).all()


def test_theta_max_r_non_increasing_and_capture_minimum_on_boundary() -> None:
    """theta_max(r) is non-increasing, so P decreases outward: interior rings of the AC never
    beat its boundary samples."""
    for p in (P0, GameParams(phi=0.2), GameParams(phi=2.0)):
        r = np.linspace(0.0, p.r_out, 500)
        assert (np.diff(theta_max_r(p, r)) <= 1e-9).all()
        rng = np.random.default_rng(27)
        cen = (p.r0 + p.ac_radius + rng.uniform(-1, 1, 100))[:, None] * unit(
            rng.uniform(-p.phi - 0.2, p.phi + 0.2, 100)
        )
        _, v4 = capture_point(p, cen, p.ac_radius, n_rings=4)
        _, v0 = capture_point(p, cen, p.ac_radius, n_rings=0)
        np.testing.assert_allclose(v0, v4, atol=1e-12)


def test_stackelberg_simplified_tie_goes_to_the_defenders_side() -> None:
    # an attacker entering on the cone's axis and a defender on (or within rounding
    # of) that ray: both signs of theta give the same value, so the choice is the side
    # the defender stands on (eq. stackelberg2's tie-break)
    for off, sign in ((0.0, 1.0), (1e-12, 1.0), (-1e-12, -1.0), (1e-9, 1.0), (-1e-9, -1.0)):
        for x in (0.0, 3.0, 5.5):
            xd = np.array([[x, off]])
            for kw in ({}, {"tau_step": P0.dt, "unsensed": True, "capture_points": False}):
                res = stackelberg_simplified(P0, xd, np.zeros(1), **kw)
                assert res.capturable[0]
                assert np.sign(res.theta[0]) == sign, (x, off, kw)
