"""BatchGame: rules of a step, swept events, sequencing, determinism, invariants."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cone_env.core import OBS_DIM, BatchGame, Event, obs_bounds, trial_seeds
from cone_env.geometry import (
    APEX_RADIUS,
    clamp_to_disc,
    in_environment,
    in_sector,
    segment_circle_crossing,
    slide_in_sector,
)
from cone_env.params import GameParams

CONES = [math.pi / 3, 0.05, math.pi / 2, 2.5, 3.1]
CONE_IDS = ["paper", "narrow", "right", "nonconvex2.5", "nonconvex3.1"]
TOL = 1e-9


def _u(theta: float | np.ndarray) -> np.ndarray:
    return np.stack([np.cos(theta), np.sin(theta)], axis=-1)


def _one(x: float, y: float) -> np.ndarray:
    return np.array([[x, y]], dtype=np.float64)


def _game(seed: int = 0, **kw: object) -> BatchGame:
    g = BatchGame(GameParams(**kw), 1)
    g.reset(seed)
    return g


# mode weights (wall, out, in, chase/flee, still, noise) of the defender and the attacker
WEIGHTS = ((4, 1, 2, 4, 1, 2), (3, 0.3, 5, 1, 0.5, 1))
WALL_HUGGING = ((8, 1, 1, 2, 0.5, 1), (6, 0.2, 3, 0.5, 0.5, 1))
SMALL = {"r0": 2.0, "rho_t": 3.0, "rho_a": 0.5, "dt": 0.1}
"""A smaller cone and a longer step, so that random walks reach every outcome."""


class BiasedActions:
    """Seeded random commands for a batch, biased toward the walls and the arcs.

    Each game and player follows a mode that persists for a random number of steps:
    push into the nearer wall (with a random tangential part), radially out, radially
    in, chase / flee the other player, stand still, or uniform noise of norm up to
    ~2 (norms > 1 included). Every call consumes the same amount of randomness
    whatever the state, so per-game streams stay aligned.
    """

    MODES = ("wall", "out", "in", "chase", "still", "noise")

    def __init__(
        self, seed: int | list[int], batch: int, phi: float, weights: tuple = WEIGHTS
    ) -> None:
        self.rng = np.random.default_rng(seed)
        self.b = batch
        self.phi = phi
        w = np.asarray(weights, float)
        self.cdf = np.cumsum(w / w.sum(axis=1, keepdims=True), axis=1)  # (2, modes)
        self.mode = self._draw()

    def _draw(self) -> np.ndarray:
        u = self.rng.uniform(size=(2, self.b, 1))
        return np.minimum((u > self.cdf[:, None, :]).sum(axis=-1), len(self.MODES) - 1)

    def __call__(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rng, b, phi = self.rng, self.b, self.phi
        switch = rng.uniform(size=(2, b)) < 0.03
        self.mode = np.where(switch, self._draw(), self.mode)
        noise = rng.uniform(-2.0, 2.0, (2, b, 2))
        tang = rng.uniform(-0.8, 0.8, (2, b, 1))
        jitter = rng.normal(0.0, 0.15, (2, b, 2))
        ang = np.arctan2(pos[..., 1], pos[..., 0])
        sgn = np.where(ang >= 0, 1.0, -1.0)[..., None]
        wall_dir = _u(sgn[..., 0] * phi)
        out_normal = _u(sgn[..., 0] * (phi + np.pi / 2))
        radial = pos / np.maximum(np.linalg.norm(pos, axis=-1, keepdims=True), 1e-12)
        other = pos[::-1] - pos
        other = other / np.maximum(np.linalg.norm(other, axis=-1, keepdims=True), 1e-12)
        cmd = np.select(
            [
                (self.mode == 0)[..., None],
                (self.mode == 1)[..., None],
                (self.mode == 2)[..., None],
                (self.mode == 3)[..., None],
                (self.mode == 4)[..., None],
            ],
            [
                out_normal + tang * wall_dir + jitter,
                radial + jitter,
                -radial + jitter,
                np.where(np.arange(2)[:, None, None] == 0, other, -other) + jitter,
                np.zeros_like(pos),
            ],
            default=noise,
        )
        return cmd[0], cmd[1]


# ------------------------------------------------------------------- basics
def test_constructor_validation() -> None:
    for bad in (0, -1, 1.5, True, "2", None):
        with pytest.raises(ValueError, match="batch_size"):
            BatchGame(GameParams(), bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="GameParams"):
        BatchGame({"nu": 0.5}, 1)  # type: ignore[arg-type]
    BatchGame(GameParams(), np.int64(3))


def test_step_before_reset_raises() -> None:
    g = BatchGame(GameParams(), 2)
    with pytest.raises(RuntimeError, match="reset"):
        g.step(np.zeros((2, 2)), np.zeros((2, 2)))


def test_reset_seed_arguments() -> None:
    g = BatchGame(GameParams(num_attackers=3), 3)
    with pytest.raises(ValueError):
        g.reset(5)  # one int for three games
    with pytest.raises(ValueError):
        g.reset([1, 2])
    g.reset([1, 2, 3])
    g1 = BatchGame(GameParams(num_attackers=3), 1)
    g1.reset(np.int64(2))
    np.testing.assert_array_equal(g1.arrivals[0], g.arrivals[1])


@pytest.mark.parametrize("phi", CONES, ids=CONE_IDS)
def test_reset_places_players(phi: float) -> None:
    p = GameParams(phi=phi, num_attackers=50)
    g = BatchGame(p, 4)
    g.reset([10, 11, 12, 13])
    np.testing.assert_array_equal(g.xd, 0.0)  # the defender starts at the apex
    assert np.all(np.abs(g.arrivals) <= phi)
    np.testing.assert_allclose(np.linalg.norm(g.xa, axis=1), p.r_out, rtol=1e-15)
    np.testing.assert_allclose(np.arctan2(g.xa[:, 1], g.xa[:, 0]), g.arrivals[:, 0], atol=1e-15)
    assert (g.engagement == 0).all() and (g.counts == 0).all() and (g.t_steps == 0).all()
    assert not g.done.any()


def test_arrival_angles_are_uniform_on_the_arc() -> None:
    phi = 1.1
    g = BatchGame(GameParams(phi=phi, num_attackers=500), 40)
    g.reset(trial_seeds(99, 40))
    th = np.sort(g.arrivals.ravel())
    n = th.size
    assert th.min() >= -phi and th.max() <= phi
    cdf = (th + phi) / (2 * phi)
    ks = np.max(np.maximum(np.arange(1, n + 1) / n - cdf, cdf - np.arange(n) / n))
    assert ks < 1.63 / math.sqrt(n)  # Kolmogorov-Smirnov at the 1% level
    # and independent across games (different seeds give different sequences)
    assert len({tuple(r) for r in g.arrivals.round(12)}) == 40


def test_trial_seeds() -> None:
    s = trial_seeds(7, 5)
    assert s == trial_seeds(7, 5)
    assert len(set(s)) == 5 and all(isinstance(x, int) and 0 <= x < 2**63 for x in s)
    assert s != trial_seeds(8, 5)
    assert trial_seeds(7, 3) == s[:3]  # a prefix: adding trials keeps the earlier ones


def test_observation_tables() -> None:
    p = GameParams(num_attackers=4, dt=0.125, max_engagement_time=2.0)
    g = BatchGame(p, 1)
    g.reset(3)
    for _ in range(3):
        g.step(_one(0.6, 0.1), _one(-1.0, 0.0))
    od, oa = g.observe()
    assert od.shape == (1, OBS_DIM) and oa.shape == (1, OBS_DIM)
    assert od.dtype == np.float32 and oa.dtype == np.float32
    xd, xa = g.xd[0], g.xa[0]
    r = p.r_out
    assert np.linalg.norm(xd - xa) > p.rho_a  # not sensed yet
    expected_d = [xd[0] / r, xd[1] / r, xa[0] / r, xa[1] / r, 1.0, 3 * 0.125 / 2.0, 1.0]
    expected_a = [xa[0] / r, xa[1] / r, 0.0, 0.0, 0.0, 3 * 0.125 / 2.0, 1.0]
    np.testing.assert_array_equal(od[0], np.array(expected_d, dtype=np.float32))
    np.testing.assert_array_equal(oa[0], np.array(expected_a, dtype=np.float32))
    low, high = obs_bounds()
    assert low.dtype == np.float32 and high.dtype == np.float32 and low.shape == (OBS_DIM,)
    # put the defender inside the sensing disc: the attacker now sees it
    g.pos[0, 0] = xa - np.array([0.6, 0.5]) * p.rho_a
    _, oa = g.observe()
    np.testing.assert_array_equal(oa[0, 2:5], np.array([*(g.xd[0] / r), 1.0], np.float32))
    assert g.sensed()[0]
    st = g.state()
    assert st.shape == (1, 8) and st.dtype == np.float32


# -------------------------------------------------------------- swept events
def test_players_passing_through_each_other_are_captured() -> None:
    p = GameParams(dt=0.1, capture_radius=0.01, nu=0.85, num_attackers=3)
    g = _game(1, dt=0.1, capture_radius=0.01, nu=0.85, num_attackers=3)
    xd0, xa0 = np.array([10.0, 0.0]), np.array([10.12, 0.0])
    g.pos[0, 0], g.pos[1, 0] = xd0, xa0
    # head-on at full speed: 1 * dt and nu * dt per step, 0.185 closing against 0.12
    xd1 = xd0 + np.array([p.dt, 0.0])
    xa1 = xa0 - np.array([p.nu * p.dt, 0.0])
    assert np.linalg.norm(xa1 - xd1) > p.capture_radius  # the end-of-step test misses it
    res = g.step(_one(1.0, 0.0), _one(-1.0, 0.0))
    assert res.event[0] == Event.CAPTURE
    assert res.reward[0] == 1.0
    assert g.counts[0, Event.CAPTURE] == 1 and g.engagement[0] == 1
    # the event point is where the gap closed to capture_radius
    lam = (0.12 - p.capture_radius) / ((1 + p.nu) * p.dt)
    np.testing.assert_allclose(res.event_point[0], xa0 + lam * (xa1 - xa0), atol=1e-12)
    # the defender keeps its position; the next attacker is on the outer arc
    np.testing.assert_allclose(g.xd[0], xd1, atol=1e-15)
    np.testing.assert_allclose(g.xa[0], p.r_out * _u(g.arrivals[0, 1]), atol=1e-12)
    assert g.t_steps[0] == 0


def test_swept_breach_of_a_chord_through_the_target_disc() -> None:
    p = GameParams(dt=0.1, nu=0.85, num_attackers=2)
    g = _game(2, dt=0.1, nu=0.85, num_attackers=2)
    x = 5.99995  # just inside r0 = 6; the chord dips into the disc for |y| < 0.0245
    xa0, xa1 = np.array([x, -0.0425]), np.array([x, 0.0425])
    assert np.linalg.norm(xa0) > p.r0 and np.linalg.norm(xa1) > p.r0
    assert np.isclose(np.linalg.norm(xa1 - xa0), p.nu * p.dt)
    g.pos[1, 0] = xa0  # the defender stays at the apex, 6 away
    res = g.step(_one(0.0, 0.0), _one(0.0, 1.0))
    assert res.event[0] == Event.BREACH
    assert res.reward[0] == 0.0
    y_in = -math.sqrt(p.r0**2 - x**2)
    np.testing.assert_allclose(res.event_point[0], [x, y_in], atol=1e-9)
    assert g.counts[0, Event.BREACH] == 1


@pytest.mark.parametrize("wall", [None, 0, 1])
def test_evasion_through_the_outer_arc(wall: int | None) -> None:
    p = GameParams(dt=0.1, num_attackers=2)
    g = _game(3, dt=0.1, num_attackers=2)
    d = np.array([1.0, 0.0]) if wall is None else _u((1 - 2 * wall) * p.phi)
    g.pos[1, 0] = (p.r_out - 0.01) * d
    res = g.step(_one(0.0, 0.0), d[None])
    assert res.event[0] == Event.EVASION and res.reward[0] == 0.0
    np.testing.assert_allclose(res.event_point[0], p.r_out * d, atol=1e-9)
    assert in_environment(res.event_point, p).all()


def _first_lams(xd0, xd1, xa0, xa1, p: GameParams, n: int = 200001) -> dict[str, float]:
    """First sampled fraction of the step at which each event condition holds."""
    lam = np.linspace(0.0, 1.0, n)[:, None]
    xd, xa = xd0 + lam * (xd1 - xd0), xa0 + lam * (xa1 - xa0)
    conds = {
        "capture": np.linalg.norm(xa - xd, axis=1) <= p.capture_radius,
        "breach": np.linalg.norm(xa, axis=1) <= p.r0,
        "evasion": np.linalg.norm(xa, axis=1) > p.r_out,
    }
    return {k: float(lam[np.argmax(c), 0]) if c.any() else math.inf for k, c in conds.items()}


@pytest.mark.parametrize(
    ("xd0", "ud", "xa0", "ua", "radius", "first"),
    [
        # breach happens before the gap closes (it is closed at the end of the step)
        ((5.9, 0.0), (0.0, 0.0), (6.03, 0.0), (-1.0, 0.0), 0.05, "breach"),
        # the gap closes before the attacker reaches the target
        ((5.9, 0.0), (1.0, 0.0), (6.06, 0.0), (-1.0, 0.0), 0.05, "capture"),
        # captured on the way out, before the arc
        ((13.99, 0.06), (0.0, 0.0), (13.93, 0.0), (1.0, 0.0), 0.07, "capture"),
        # out through the arc before the defender closes in
        ((13.99, -0.1), (0.0, 1.0), (13.97, 0.0), (1.0, 0.0), 0.055, "evasion"),
    ],
)
def test_the_earliest_event_in_the_step_wins(xd0, ud, xa0, ua, radius, first) -> None:
    kw = {"dt": 0.1, "nu": 0.85, "capture_radius": radius, "num_attackers": 2}
    p = GameParams(**kw)
    xd0, xa0 = np.array(xd0), np.array(xa0)
    xd1 = xd0 + p.dt * np.array(ud)
    xa1 = xa0 + p.nu * p.dt * np.array(ua)
    lams = _first_lams(xd0, xd1, xa0, xa1, p)
    # both events happen within the step, in the stated order
    finite = sorted((v, k) for k, v in lams.items() if v <= 1.0)
    assert len(finite) == 2 and finite[0][1] == first and finite[0][0] < finite[1][0] - 1e-3
    g = _game(4, **kw)
    g.pos[0, 0], g.pos[1, 0] = xd0, xa0
    res = g.step(np.array(ud)[None], np.array(ua)[None])
    code = {"capture": Event.CAPTURE, "breach": Event.BREACH, "evasion": Event.EVASION}
    assert res.event[0] == code[first]
    assert res.reward[0] == (1.0 if first == "capture" else 0.0)
    np.testing.assert_allclose(res.event_point[0], xa0 + lams[first] * (xa1 - xa0), atol=1e-4)
    assert g.counts[0].sum() == 1


def test_a_tie_between_capture_and_breach_goes_to_capture() -> None:
    # defender resting at the apex, capture radius equal to the target radius: the
    # attacker reaches the capture disc and the target at the same instant (a sensing
    # radius as large, since the capture disc must lie inside the sensing disc)
    kw = {"dt": 0.1, "capture_radius": 6.0, "r0": 6.0, "rho_a": 6.0, "num_attackers": 2}
    g = _game(5, **kw)
    g.pos[1, 0] = [6.03, 0.0]
    res = g.step(_one(0.0, 0.0), _one(-1.0, 0.0))
    assert res.event[0] == Event.CAPTURE and res.reward[0] == 1.0
    np.testing.assert_allclose(res.event_point[0], [6.0, 0.0], atol=1e-12)


def test_timeout_after_max_engagement_time() -> None:
    kw = {"dt": 0.125, "max_engagement_time": 1.0, "num_attackers": 2}
    g = _game(6, **kw)
    n_steps = math.ceil(1.0 / 0.125)  # the first step at which t >= max_engagement_time
    start = g.xa.copy()
    for k in range(1, n_steps):
        res = g.step(_one(0.0, 0.0), _one(0.0, 0.0))
        assert res.event[0] == Event.NONE and g.t_steps[0] == k
        np.testing.assert_array_equal(g.xa, start)
    res = g.step(_one(0.0, 0.0), _one(0.0, 0.0))
    assert res.event[0] == Event.TIMEOUT and res.reward[0] == 0.0
    np.testing.assert_array_equal(res.event_point, start)
    assert g.counts[0, Event.TIMEOUT] == 1 and g.t_steps[0] == 0 and g.engagement[0] == 1


def test_the_last_engagement_terminates_and_freezes_the_game() -> None:
    g = _game(7, num_attackers=1, dt=0.1)
    g.pos[1, 0] = [g.params.r_out - 0.01, 0.0]
    res = g.step(_one(0.0, 0.0), _one(1.0, 0.0))
    assert res.event[0] == Event.EVASION and res.terminated[0] and g.done[0]
    pos = g.pos.copy()
    np.testing.assert_array_equal(g.xa[0], res.event_point[0])
    for _ in range(3):
        res = g.step(_one(1.0, 0.0), _one(-1.0, 0.0))
        assert res.event[0] == 0 and not res.terminated[0] and res.reward[0] == 0.0
    np.testing.assert_array_equal(g.pos, pos)
    od, oa = g.observe()
    assert od[0, 4] == 0.0 and oa[0, 4] == 0.0 and od[0, 6] == 0.0
    assert (od[0, 2:4] == 0.0).all()


def test_partial_reset_with_a_mask() -> None:
    p = GameParams(num_attackers=1, dt=0.1)
    g = BatchGame(p, 3)
    g.reset([1, 2, 3])
    g.pos[1, 0] = [p.r_out - 0.01, 0.0]  # game 0 evades and finishes
    res = g.step(np.zeros((3, 2)), np.array([[1.0, 0.0], [-1.0, 0.0], [-1.0, 0.0]]))
    assert res.terminated.tolist() == [True, False, False]
    before = g.pos[:, 1:].copy()
    g.reset([42], mask=np.array([True, False, False]))
    assert not g.done.any()
    np.testing.assert_array_equal(g.pos[:, 1:], before)
    assert g.counts[0].sum() == 0
    fresh = BatchGame(p, 1)
    fresh.reset(42)
    np.testing.assert_array_equal(g.pos[:, 0], fresh.pos[:, 0])


# ------------------------------------------------------------------ actions
@pytest.mark.parametrize("batch", [1, 3])
def test_bad_actions_raise_and_leave_the_state_alone(batch: int) -> None:
    g = BatchGame(GameParams(), batch)
    g.reset(list(range(batch)))
    ok = np.zeros((batch, 2))
    pos, steps = g.pos.copy(), g.steps.copy()
    for bad in (np.nan, np.inf, -np.inf):
        u = ok.copy()
        u[-1, 1] = bad
        with pytest.raises(ValueError, match="defender"):
            g.step(u, ok)
        with pytest.raises(ValueError, match="attacker"):
            g.step(ok, u)
    for shape in ((2,), (batch, 3), (batch + 1, 2), (batch, 2, 1), ()):
        with pytest.raises(ValueError, match="defender"):
            g.step(np.zeros(shape), ok)
        with pytest.raises(ValueError, match="attacker"):
            g.step(ok, np.zeros(shape))
    np.testing.assert_array_equal(g.pos, pos)
    np.testing.assert_array_equal(g.steps, steps)


def _trajectory(actions: list[np.ndarray], seed: int = 11, batch: int = 1, **kw) -> np.ndarray:
    g = BatchGame(GameParams(**kw), batch)
    g.reset([seed] * batch if batch > 1 else seed)
    out = []
    for a in actions:
        g.step(a, a)
        out.append(g.pos.copy())
    return np.array(out)


@pytest.mark.parametrize("batch", [1, 2])
def test_long_commands_act_as_their_unit_direction(batch: int) -> None:
    n = 150
    kw = {"num_attackers": 50, "dt": 0.1}
    # exactly representable directions: bit-identical trajectories
    for big, unit_dir in (((3.0, -4.0), (0.6, -0.8)), ((-7.0, 0.0), (-1.0, 0.0))):
        ref = _trajectory([np.tile(unit_dir, (batch, 1))] * n, batch=batch, **kw)
        for scale in (1.0, 2.0**10, 2.0**400, 1.0 + 2**-40):
            got = _trajectory([np.tile(big, (batch, 1)) * scale] * n, batch=batch, **kw)
            np.testing.assert_array_equal(got, ref)
    # powers of two leave the direction's bits alone: identical trajectories
    rng = np.random.default_rng(12)
    dirs = rng.uniform(-3, 3, (n, batch, 2))
    dirs[np.linalg.norm(dirs, axis=-1) <= 1.01] = [2.0, 1.5]
    ref = _trajectory(list(dirs), batch=batch, **kw)
    for k in (1, 200, 500):  # (huge commands near the float64 limit: see the next test)
        np.testing.assert_array_equal(_trajectory(list(dirs * 2.0**k), batch=batch, **kw), ref)
    # against the normalised command: equal up to rounding
    unit_dirs = dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)
    np.testing.assert_allclose(
        _trajectory(list(unit_dirs), batch=batch, **kw), ref, rtol=0, atol=1e-12
    )


@pytest.mark.parametrize("batch", [1, 3])
@pytest.mark.parametrize(
    "action",
    [(1e30, -1e30), (-1e300, 0.0), (1e200, 1e200), (1.7e308, -1.7e308), (0.0, 1e308)],
)
def test_huge_finite_commands_do_not_overflow(batch: int, action: tuple) -> None:
    # pytest turns warnings into errors: an "overflow encountered" RuntimeWarning fails
    a = np.tile(np.array(action), (batch, 1))
    direction = a / np.abs(a).max(axis=1, keepdims=True)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    got = _trajectory([a] * 20, batch=batch, num_attackers=5)
    ref = _trajectory([direction] * 20, batch=batch, num_attackers=5)
    assert np.isfinite(got).all()
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("batch", [1, 3])
def test_subnormal_commands(batch: int) -> None:
    tiny = np.tile(np.array([5e-324, -1e-310]), (batch, 1))
    got = _trajectory([tiny] * 5, batch=batch, num_attackers=5)
    still = _trajectory([np.zeros((batch, 2))] * 5, batch=batch, num_attackers=5)
    np.testing.assert_allclose(got, still, rtol=0, atol=1e-300)


# ------------------------------------------------------------- determinism
def _run_games(game: BatchGame, act: list[BiasedActions], max_steps: int) -> list[list[tuple]]:
    """Per game, the list of per-step records until that game is done."""
    b = game.batch_size
    rec: list[list[tuple]] = [[] for _ in range(b)]
    for _ in range(max_steps):
        if game.done.all():
            break
        u = [a(game.pos[:, i : i + 1]) for i, a in enumerate(act)]
        u_d = np.concatenate([x[0] for x in u])
        u_a = np.concatenate([x[1] for x in u])
        live = ~game.done
        res = game.step(u_d, u_a)
        od, oa = game.observe()
        for i in np.flatnonzero(live):
            rec[i].append(
                (
                    game.pos[:, i].copy(),
                    int(res.event[i]),
                    res.event_point[i].copy(),
                    float(res.reward[i]),
                    bool(res.terminated[i]),
                    game.counts[i].copy(),
                    int(game.engagement[i]),
                    od[i].copy(),
                    oa[i].copy(),
                )
            )
    return rec


def _assert_same_records(a: list[tuple], b: list[tuple]) -> None:
    assert len(a) == len(b)
    for t, (ra, rb) in enumerate(zip(a, b, strict=True)):
        for fa, fb in zip(ra, rb, strict=True):
            if isinstance(fa, np.ndarray):
                assert fa.tobytes() == fb.tobytes(), f"step {t}: {fa} != {fb}"
            else:
                assert fa == fb, f"step {t}: {fa} != {fb}"


@pytest.mark.parametrize("phi", [math.pi / 3, 2.5, 0.05], ids=["paper", "nonconvex2.5", "narrow"])
def test_batched_games_equal_single_games(phi: float) -> None:
    t = 6
    p = GameParams(phi=phi, num_attackers=4, max_engagement_time=5.0, **SMALL)
    seeds = trial_seeds(2024, t)
    batch = BatchGame(p, t)
    batch.reset(seeds)
    acts = [BiasedActions([77, i], 1, phi, WALL_HUGGING) for i in range(t)]
    rec_b = _run_games(batch, acts, 2000)
    assert batch.done.all()
    for i in range(t):
        single = BatchGame(p, 1)
        single.reset(seeds[i])
        rec_s = _run_games(single, [BiasedActions([77, i], 1, phi, WALL_HUGGING)], 2000)
        assert single.done.all()
        _assert_same_records(rec_b[i], rec_s[0])


def _fingerprint(p: GameParams, b: int, steps: int) -> bytes:
    """Positions, events and counts of ``b`` games under biased random commands."""
    g = BatchGame(p, b)
    g.reset(trial_seeds(5, b))
    act = BiasedActions(31, b, p.phi, WEIGHTS)
    out = []
    for _ in range(steps):
        u_d, u_a = act(g.pos)
        r = g.step(u_d, u_a)
        out += [g.pos.tobytes(), r.event.tobytes(), r.event_point.tobytes()]
        if g.done.all():
            g.reset([None] * b)
    return b"".join([*out, g.counts.tobytes(), g.t_steps.tobytes(), g.steps.tobytes()])


def test_the_compiled_kernel_plays_as_its_python_source() -> None:
    """``NUMBA_DISABLE_JIT=1`` runs the kernel as plain Python (for debugging): the same
    games, bit for bit, as the compiled code."""
    import hashlib
    import os
    import subprocess
    import sys

    code = (
        "import hashlib, sys\n"
        f"sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
        "from test_core import _fingerprint, GameParams, SMALL\n"
        "p = GameParams(num_attackers=3, max_engagement_time=2.0, **SMALL)\n"
        "w = GameParams(phi=2.5, num_attackers=3, max_engagement_time=2.0, **SMALL)\n"
        "print(hashlib.sha256(_fingerprint(p, 3, 150) + _fingerprint(w, 2, 150)).hexdigest())\n"
    )
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    p = GameParams(num_attackers=3, max_engagement_time=2.0, **SMALL)
    w = GameParams(phi=2.5, num_attackers=3, max_engagement_time=2.0, **SMALL)
    compiled = hashlib.sha256(_fingerprint(p, 3, 150) + _fingerprint(w, 2, 150)).hexdigest()
    assert out.stdout.strip() == compiled


@pytest.mark.parametrize("phi", CONES, ids=CONE_IDS)
def test_the_kernel_moves_as_the_vectorised_geometry_says(phi: float) -> None:
    """Each game's step (kernel) against the numpy geometry that the theory and the
    agents use: the slide along the walls, the defender's clamp to the outer disc and
    the swept capture, breach and evasion tests, on moves that hug walls and arcs."""
    p = GameParams(phi=phi, num_attackers=10_000, max_engagement_time=5.0, **SMALL)
    b = 64
    g = BatchGame(p, b)
    g.reset(trial_seeds(9, b))
    act = BiasedActions(13, b, phi, WALL_HUGGING)
    apex = APEX_RADIUS * p.r_out
    seen = np.zeros(5, dtype=np.int64)
    for _ in range(300):
        u_d, u_a = act(g.pos)
        p0 = g.pos.copy()
        eng0 = g.engagement.copy()
        u = np.stack([u_d, u_a])
        n = np.linalg.norm(u, axis=2, keepdims=True)
        u = np.where(n**2 > 1 + 1e-12, u / np.maximum(n, 1e-300), u)
        q = p0 + u * np.array([p.dt, p.nu * p.dt])[:, None, None]
        q = slide_in_sector(p0.reshape(-1, 2), q.reshape(-1, 2), phi, apex).reshape(2, b, 2)
        q[0] = clamp_to_disc(q[0], p.r_out)
        res = g.step(u_d, u_a)
        lam_c = segment_circle_crossing(p0[1] - p0[0], q[1] - q[0], p.capture_radius, True)
        lam_b = segment_circle_crossing(p0[1], q[1], p.r0, True)
        lam_e = segment_circle_crossing(p0[1], q[1], p.r_out * (1 + 1e-12), False)
        lam = np.minimum(lam_b, lam_e)
        want = np.where(lam_c <= np.minimum(lam, 1.0), Event.CAPTURE,
                        np.where(lam > 1.0, 0, np.where(lam_b <= lam_e, Event.BREACH,
                                                        Event.EVASION)))
        timeout = (res.event == Event.TIMEOUT) & (want == 0)
        np.testing.assert_array_equal(np.where(timeout, Event.TIMEOUT, want), res.event)
        moved = res.event == 0
        np.testing.assert_allclose(g.pos[:, moved], q[:, moved], rtol=0, atol=1e-12)
        np.testing.assert_allclose(g.pos[0], q[0], rtol=0, atol=1e-12)  # defenders always
        assert (g.engagement - eng0 == (res.event > 0)).all()
        seen += np.bincount(res.event, minlength=5)
    assert (seen[1:4] > 0).sum() >= 2, seen  # the event tests were exercised


def test_finished_games_neither_move_nor_count_steps() -> None:
    p = GameParams(num_attackers=3, max_engagement_time=5.0, **SMALL)
    b = 6
    g = BatchGame(p, b)
    g.reset(trial_seeds(11, b))
    act = BiasedActions(7, b, p.phi, WEIGHTS)
    tail = 0
    for _ in range(2000):
        done0, pos0, steps0 = g.done.copy(), g.pos.copy(), g.steps.copy()
        res = g.step(*act(g.pos))
        assert (g.pos[:, done0] == pos0[:, done0]).all()
        assert (g.steps[done0] == steps0[done0]).all() and not res.event[done0].any()
        assert (g.steps[~done0] == steps0[~done0] + 1).all()
        tail += int(done0.any() and not done0.all())
        if g.done.all():
            break
    assert g.done.all() and tail > 20


def test_a_step_without_events_returns_the_shared_read_only_result() -> None:
    p = GameParams(num_attackers=3)
    for b in (1, 8):
        g = BatchGame(p, b)
        g.reset(trial_seeds(0, b))
        # one game within a step of the target but not reaching it: no event
        g.pos[1, 0] = (p.r0 + 0.05, 0.0)
        u_d, u_a = np.zeros((b, 2)), np.tile([[-0.5, 0.0]], (b, 1))
        res = g.step(u_d, u_a)
        assert not res.event.any() and res.n_ended == 0
        for a in (res.event, res.event_point, res.reward, res.terminated):
            assert not a.flags.writeable and not a.any()
        with pytest.raises(ValueError):
            res.reward[0] = 1.0


# --------------------------------------------------------------- invariants
@pytest.mark.parametrize("phi", CONES, ids=CONE_IDS)
def test_invariants_over_random_episodes(phi: float) -> None:
    b = 8
    p = GameParams(phi=phi, num_attackers=25, max_engagement_time=5.0, **SMALL)
    g = BatchGame(p, b)
    g.reset(trial_seeds(17, b))
    act = BiasedActions(3, b, phi)
    tally = np.zeros((b, 5), dtype=np.int64)
    d_max, a_max = p.dt * (1 + TOL), p.nu * p.dt * (1 + TOL)
    for step in range(3000):
        if g.done.all():
            break
        prev = g.pos.copy()
        live = ~g.done
        eng = g.engagement.copy()
        u_d, u_a = act(g.pos)
        res = g.step(u_d, u_a)
        xd, xa = g.xd, g.xa
        assert in_environment(xd, p, tol=TOL).all(), f"defender left R_E at step {step}: {xd}"
        assert in_sector(xa, p.phi, tol=TOL).all(), f"attacker crossed a wall at step {step}"
        assert in_environment(xa, p, tol=TOL).all()
        # speeds
        assert (np.linalg.norm(xd - prev[0], axis=1)[live] <= d_max).all()
        quiet = live & (res.event == 0)
        assert (np.linalg.norm(xa - prev[1], axis=1)[quiet] <= a_max).all()
        ended = res.event > 0
        assert (np.linalg.norm(res.event_point - prev[1], axis=1)[ended] <= a_max).all()
        assert in_environment(res.event_point[ended], p, tol=TOL).all()
        # finished games do not move or report anything
        np.testing.assert_array_equal(g.pos[:, ~live], prev[:, ~live])
        assert (res.event[~live] == 0).all()
        # events and sequencing
        assert set(np.unique(res.event)) <= {0, 1, 2, 3, 4}
        np.testing.assert_array_equal(g.engagement, eng + ended)
        np.testing.assert_array_equal(res.reward, (res.event == Event.CAPTURE).astype(float))
        tally[np.flatnonzero(ended), res.event[ended]] += 1
        go = ended & ~g.done
        np.testing.assert_allclose(
            g.xa[go], p.r_out * _u(g.arrivals[go, g.engagement[go]]), atol=1e-12
        )
        assert (g.t_steps[ended] == 0).all()
        np.testing.assert_array_equal(res.terminated, ended & (g.engagement == p.num_attackers))
        # observations
        for o in g.observe():
            assert o.dtype == np.float32 and np.isfinite(o).all()
            low, high = obs_bounds()
            assert (o >= low).all() and (o <= high).all()
    assert g.done.all()
    np.testing.assert_array_equal(g.counts, tally)
    assert (g.counts.sum(axis=1) == p.num_attackers).all()
    assert (g.engagement == p.num_attackers).all()
    # the random policies produce every kind of outcome
    assert (tally.sum(axis=0)[1:] > 0).all(), tally.sum(axis=0)


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
@pytest.mark.parametrize("max_active", [1, 3])
def test_a_copied_game_takes_its_own_commands(how: str, max_active: int) -> None:
    """A pickled or deep-copied game steps as the original: its commands reach its own
    state (the command rows are views, rebuilt on the copy), not the original's."""
    import copy
    import pickle

    p = GameParams(max_active=max_active, arrival_times="periodic", period=1.0)
    game = BatchGame(p, 3)
    game.reset([1, 2, 3])
    clone = pickle.loads(pickle.dumps(game)) if how == "pickle" else copy.deepcopy(game)
    rng = np.random.default_rng(0)
    for _ in range(40):
        u_d, u_a = rng.uniform(-1, 1, (3, 2)), rng.uniform(-1, 1, (3 * max_active, 2))
        game.step(u_d, u_a)
        clone.step(u_d, u_a)
    np.testing.assert_array_equal(clone.pos, game.pos)
    assert np.abs(game.pos[0]).max() > 0.1  # (the defenders moved)
