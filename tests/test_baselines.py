"""Baselines as the paper's "Algorithm Comparison" describes them, checked against the
geometry of the observations and of the simulated motion; the random policy's
distribution and per-row streams."""

from __future__ import annotations

import math

import numpy as np
import pytest
from cone_env.baselines import (
    CenterDefender,
    PureEvaderAttacker,
    PurePursuitDefender,
    RadialAttacker,
    RandomPolicy,
)

from cone_env.core import BatchGame, Event
from cone_env.geometry import unit_rows
from cone_env.params import GameParams
from cone_env.policy import policy_seeds

PAPER = GameParams()
COARSE = {"dt": 0.1, "capture_radius": 0.1}
OBS_TOL = 1e-5  # float32 observations of positions up to r0 + rho_t = 14


def _obs(own: np.ndarray, other: np.ndarray, flag: np.ndarray, p: GameParams) -> np.ndarray:
    n = len(own)
    obs = np.zeros((n, 7), dtype=np.float32)
    obs[:, 0:2] = own / p.r_out
    obs[:, 2:4] = np.where(flag[:, None], other, 0.0) / p.r_out
    obs[:, 4] = flag
    obs[:, 6] = 1.0
    return obs


def _points(rng: np.random.Generator, n: int, p: GameParams, r_max: float = 1.0) -> np.ndarray:
    r = p.r_out * rng.uniform(0.0, r_max, n)
    th = rng.uniform(-p.phi, p.phi, n)
    return np.stack((r * np.cos(th), r * np.sin(th)), axis=-1)


def _decoded(obs: np.ndarray, p: GameParams, cols: slice) -> np.ndarray:
    return obs[:, cols].astype(np.float64) * p.r_out


# -------------------------------------------------------------------- pure pursuit
def test_pure_pursuit_heads_straight_at_the_attacker() -> None:
    """PP: "always moves directly toward the attacker's current position", at full
    speed; with no attacker on the field it stays put."""
    p = PAPER
    rng = np.random.default_rng(0)
    xd, xa = _points(rng, 200, p), _points(rng, 200, p)
    active = rng.uniform(size=200) < 0.8
    obs = _obs(xd, xa, active, p)
    u = PurePursuitDefender(p, "defender").act(obs)
    d = _decoded(obs, p, slice(2, 4)) - _decoded(obs, p, slice(0, 2))
    expected = d / np.linalg.norm(d, axis=1, keepdims=True)
    np.testing.assert_allclose(u[active], expected[active], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(u[active], axis=1), 1.0, atol=1e-12)
    np.testing.assert_array_equal(u[~active], 0.0)


def test_pure_pursuit_motion_in_the_game() -> None:
    """In the game every unobstructed step moves the defender dt along the line to the
    attacker's position at the start of the step."""
    p = PAPER.replace(num_attackers=3, **COARSE)
    g = BatchGame(p, 6)
    g.reset([0, 1, 2, 3, 4, 5])
    pp, radial = PurePursuitDefender(p, "defender"), RadialAttacker(p, "attacker")
    checked = 0
    for _ in range(300):
        if g.done.all():
            break
        od, oa = g.observe()
        x0, a0, e0 = g.xd.copy(), g.xa.copy(), g.engagement.copy()
        res = g.step(pp.act(od), radial.act(oa))
        ok = (res.event == Event.NONE) & (g.engagement == e0) & ~g.done
        move = g.xd - x0
        to_a = a0 - x0
        dist = np.linalg.norm(to_a, axis=1)
        ok &= dist > 2 * p.dt
        want = p.dt * to_a / dist[:, None]
        np.testing.assert_allclose(move[ok], want[ok], atol=OBS_TOL)
        checked += ok.sum()
    assert checked > 500


# -------------------------------------------------------------------- pure evader
def test_pure_evader_inward_until_sensed_then_away() -> None:
    """PE: toward the target centre until it senses the defender, then directly away
    from the defender's current position; unit commands (full speed nu)."""
    p = PAPER
    rng = np.random.default_rng(1)
    xa = _points(rng, 300, p, r_max=1.0)
    xd = xa + rng.uniform(-1.5, 1.5, (300, 2)) * p.rho_a
    sensed = np.linalg.norm(xd - xa, axis=1) <= p.rho_a
    assert 50 < sensed.sum() < 250
    obs = _obs(xa, xd, sensed, p)
    u = PureEvaderAttacker(p, "attacker").act(obs)
    own = _decoded(obs, p, slice(0, 2))
    other = _decoded(obs, p, slice(2, 4))
    inward = -own / np.linalg.norm(own, axis=1, keepdims=True)
    away = (own - other) / np.linalg.norm(own - other, axis=1, keepdims=True)
    np.testing.assert_allclose(u[~sensed], inward[~sensed], atol=1e-12)
    np.testing.assert_allclose(u[sensed], away[sensed], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, atol=1e-12)


def test_pure_evader_motion_in_the_game() -> None:
    """Against a pure pursuer: radial inward motion at speed nu while unsensed (the
    attacker stays on its entry ray), straight away from the defender once sensed."""
    p = PAPER.replace(num_attackers=4, **COARSE)
    g = BatchGame(p, 8)
    g.reset(list(range(8)))
    pp, pe = PurePursuitDefender(p, "defender"), PureEvaderAttacker(p, "attacker")
    n_in = n_away = 0
    for _ in range(1500):
        if g.done.all():
            break
        od, oa = g.observe()
        x0, a0, e0 = g.xd.copy(), g.xa.copy(), g.engagement.copy()
        sensed = oa[:, 4] > 0.5
        res = g.step(pp.act(od), pe.act(oa))
        ok = (res.event == Event.NONE) & (g.engagement == e0) & ~g.done
        # the attacker's step did not touch a wall
        ang = np.abs(np.arctan2(g.xa[:, 1], g.xa[:, 0]))
        ok &= ang < p.phi - 1e-6
        move = g.xa - a0
        inward = -p.nu * p.dt * a0 / np.linalg.norm(a0, axis=1, keepdims=True)
        rel = a0 - x0
        away = p.nu * p.dt * rel / np.linalg.norm(rel, axis=1, keepdims=True)
        m_in, m_away = ok & ~sensed, ok & sensed
        np.testing.assert_allclose(move[m_in], inward[m_in], atol=OBS_TOL)
        np.testing.assert_allclose(move[m_away], away[m_away], atol=OBS_TOL)
        n_in += m_in.sum()
        n_away += m_away.sum()
    assert n_in > 500 and n_away > 20


# -------------------------------------------------------------------------- radial
def test_radial_attacker_always_heads_for_the_centre() -> None:
    p = PAPER
    rng = np.random.default_rng(2)
    xa = _points(rng, 200, p)
    xd = xa + rng.uniform(-1, 1, (200, 2))
    sensed = rng.uniform(size=200) < 0.5  # sensing changes nothing
    obs = _obs(xa, xd, sensed, p)
    u = RadialAttacker(p, "attacker").act(obs)
    own = _decoded(obs, p, slice(0, 2))
    np.testing.assert_allclose(u, -own / np.linalg.norm(own, axis=1, keepdims=True), atol=1e-12)
    # at the centre itself: no direction, no motion
    centre = RadialAttacker(p, "attacker").act(_obs(xa[:1] * 0, xd[:1], sensed[:1], p))
    np.testing.assert_array_equal(centre, 0.0)


def test_radial_attacker_breaches_on_its_entry_ray() -> None:
    """Unopposed (defender parked at the centre, r0 away from the breach point), a radial
    attacker breaches at r0 u(theta_A0) after (rho_t / nu) / dt steps."""
    p = PAPER.replace(num_attackers=1, **COARSE)
    g = BatchGame(p, 5)
    g.reset([10, 11, 12, 13, 14])
    theta = g.theta_a0.copy()
    radial = RadialAttacker(p, "attacker")
    steps = 0
    while not g.done.all():
        g.step(np.zeros((5, 2)), radial.act(g.observe_attacker()))
        steps += 1
    assert (g.counts[:, Event.BREACH] == 1).all()
    assert steps == math.ceil(p.rho_t / (p.nu * p.dt) - 1e-9)
    end = g.xa  # the last attacker stays at its event point
    np.testing.assert_allclose(np.linalg.norm(end, axis=1), p.r0, atol=1e-9)
    np.testing.assert_allclose(np.arctan2(end[:, 1], end[:, 0]), theta, atol=1e-6)


# -------------------------------------------------------------------------- center
def test_center_defender_reaches_the_origin_and_stays() -> None:
    """Full speed straight to the centre, on it after ceil(r / dt) steps, then still."""
    p = PAPER.replace(num_attackers=1, **COARSE)
    n = 12
    g = BatchGame(p, n)
    g.reset(list(range(n)))
    rng = np.random.default_rng(3)
    start = _points(rng, n, p, r_max=12.0 / p.r_out)
    start[0] = [0.0, 0.0]
    start[1] = 5.0 * np.array([math.cos(p.phi), math.sin(p.phi)])  # on a wall
    g.pos[0] = start
    pol = CenterDefender(p, "defender")
    r0 = np.linalg.norm(start, axis=1)
    arrive = np.ceil(r0 / p.dt - 1e-9).astype(int)
    traj = [g.xd.copy()]
    for _ in range(int(arrive.max()) + 10):
        g.step(pol.act(g.observe_defender()), np.zeros((n, 2)))  # the attackers wait
        traj.append(g.xd.copy())
    traj = np.array(traj)
    r = np.linalg.norm(traj, axis=2)
    for i in range(n):
        k = arrive[i]
        expected = np.maximum(r0[i] - p.dt * np.arange(k + 1), 0.0)
        np.testing.assert_allclose(r[: k + 1, i], expected, atol=OBS_TOL)
        assert (r[k:, i] <= OBS_TOL).all()
        # straight: every point on the segment from the start to the origin
        cross = start[i, 0] * traj[:, i, 1] - start[i, 1] * traj[:, i, 0]
        assert np.abs(cross).max() <= OBS_TOL * max(r0[i], 1.0)
    assert not g.counts[:, 1:].any()  # nothing happened meanwhile


# -------------------------------------------------------------------------- random
@pytest.mark.parametrize("role", ["defender", "attacker"])
def test_random_policy_is_uniform_in_the_action_box(role: str) -> None:
    p = PAPER
    pol = RandomPolicy(p, role)
    pol.reset(4, [1, 2, 3, 4])
    obs = np.zeros((4, 7), dtype=np.float32)
    a = np.array([pol.act(obs) for _ in range(2500)]).reshape(-1, 2)
    n = len(a)
    assert (a >= -1.0).all() and (a <= 1.0).all()
    for c in range(2):
        x = np.sort(a[:, c])
        cdf = (x + 1.0) / 2.0
        ks = max((np.arange(1, n + 1) / n - cdf).max(), (cdf - np.arange(n) / n).max())
        assert ks < 1.63 / math.sqrt(n)  # Kolmogorov-Smirnov at the 1% level
        assert abs(x.mean()) < 4 * math.sqrt(1 / 3 / n)
    assert abs(np.corrcoef(a[:, 0], a[:, 1])[0, 1]) < 4 / math.sqrt(n)


def _stream(seed: int | None, steps: int, role: str = "attacker") -> np.ndarray:
    pol = RandomPolicy(PAPER, role)
    pol.reset(1, [seed])
    obs = np.zeros((1, 7), dtype=np.float32)
    return np.array([pol.act(obs)[0] for _ in range(steps)])


def test_random_rows_do_not_depend_on_the_batch() -> None:
    """Row i with seeds s plays exactly a one-row policy seeded s_i, whatever the batch
    around it (size, order, neighbours); crossing the internal block boundary too."""
    seeds = [7, 8, 9, 10, 11]
    steps = 600
    obs = np.zeros((5, 7), dtype=np.float32)
    pol = RandomPolicy(PAPER, "attacker")
    pol.reset(5, seeds)
    batch = np.array([pol.act(obs) for _ in range(steps)])
    for i, s in enumerate(seeds):
        np.testing.assert_array_equal(batch[:, i], _stream(s, steps))
    perm = [3, 0, 4, 1, 2]
    pol.reset(5, [seeds[j] for j in perm])
    shuffled = np.array([pol.act(obs) for _ in range(steps)])
    np.testing.assert_array_equal(shuffled, batch[:, perm])
    # different seeds give different streams, the defender role as well
    assert not np.array_equal(batch[:, 0], batch[:, 1])
    np.testing.assert_array_equal(_stream(7, 50, "defender"), _stream(7, 50, "attacker"))


def test_random_reset_rows_reseeds_only_those_rows() -> None:
    seeds = [21, 22, 23, 24, 25]
    obs = np.zeros((5, 7), dtype=np.float32)
    pol = RandomPolicy(PAPER, "defender")
    pol.reset(5, seeds)
    k, more = 300, 400
    for _ in range(k):
        pol.act(obs)
    pol.reset_rows(np.array([1, 3]), [101, 103])
    after = np.array([pol.act(obs) for _ in range(more)])
    for i in (0, 2, 4):  # untouched rows continue their own streams
        np.testing.assert_array_equal(after[:, i], _stream(seeds[i], k + more)[k:])
    for i, s in ((1, 101), (3, 103)):  # reseeded rows start the new stream afresh
        np.testing.assert_array_equal(after[:, i], _stream(s, more))
    # a None seed leaves a row's stream running
    pol.reset(5, seeds)
    for _ in range(10):
        pol.act(obs)
    pol.reset_rows(np.array([2]), [None])
    np.testing.assert_array_equal(pol.act(obs)[2], _stream(seeds[2], 11)[10])


def test_random_policy_through_the_evaluator_seeds() -> None:
    """Per-game seeds map to per-row policy seeds (policy_seeds), so a row's commands
    follow from its game seed alone."""
    s = [5, 6]
    pol = RandomPolicy(PAPER, "defender")
    pol.reset(2, policy_seeds(s, "defender"))
    obs = np.zeros((2, 7), dtype=np.float32)
    a = np.array([pol.act(obs) for _ in range(20)])
    alone = _stream(policy_seeds([6], "defender")[0], 20, "defender")
    np.testing.assert_array_equal(a[:, 1], alone)


def test_unit_rows() -> None:
    # positions within the environment, the exact centre and the residue of a restart
    v = np.array([[3.0, 4.0], [-14.0, 0.0], [0.0, 0.0], [-0.0, -0.0], [-5e-45, 6e-45]])
    u = unit_rows(v)
    np.testing.assert_allclose(u[:2], [[0.6, 0.8], [-1.0, 0.0]])
    np.testing.assert_array_equal(u[2:4], 0.0)
    assert np.isfinite(u).all() and (np.linalg.norm(u, axis=1) <= 1 + 1e-12).all()
