"""Property-based tests (hypothesis): any valid parameters, any finite float32
commands, the game stays well formed."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import cone_env
from cone_env.core import BatchGame, Event
from cone_env.geometry import in_environment, in_sector, slide_in_sector
from cone_env.params import GameParams

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])

params_st = st.builds(
    GameParams,
    r0=st.floats(0.5, 10.0),
    rho_a=st.floats(0.1, 3.0),
    rho_t=st.floats(0.5, 12.0),
    nu=st.floats(0.05, 0.95),
    phi=st.floats(0.02, math.pi - 0.02),
    dt=st.floats(0.01, 0.2),
    capture_radius=st.floats(0.01, 0.1),  # <= rho_a: inside the sensing disc
    num_attackers=st.integers(1, 4),
    max_engagement_time=st.floats(0.5, 5.0),
)

# any finite float32, with the extremes the env must survive drawn often
f32 = st.one_of(
    st.floats(width=32, allow_nan=False, allow_infinity=False),
    # as float32 values: hypothesis rejects a Python float that float32 cannot hold exactly
    st.sampled_from(
        [
            np.float32(v)
            for v in (1e30, -1e30, 3.4e38, -3.4e38, 1e-45, -1e-45, 1e-40, 0.0, -0.0, 1.0)
        ]
    ),
)
actions_st = arrays(np.float32, st.tuples(st.integers(1, 40), st.just(2), st.just(2)), elements=f32)


def _warm_up(env, steps: int) -> None:
    """Bring the attacker off the arc (and the defender toward it) first, so that the
    arbitrary commands act in the middle of the game and at the walls too."""
    for _ in range(steps):
        if not env.agents:
            break
        xa, xd = env.game.xa[0], env.game.xd[0]
        to_a = xa - xd
        env.step(
            {
                "defender": (to_a / max(np.linalg.norm(to_a), 1e-9)).astype(np.float32),
                "attacker": (-xa / max(np.linalg.norm(xa), 1e-9)).astype(np.float32),
            }
        )


@SETTINGS
@given(p=params_st, seed=st.integers(0, 2**32 - 1), warm=st.integers(0, 60), acts=actions_st)
def test_parallel_env_stays_well_formed(p: GameParams, seed: int, warm: int, acts) -> None:
    env = cone_env.parallel_env(params=p)
    env.reset(seed=seed)
    _warm_up(env, warm)
    for u in acts:
        if not env.agents:
            break
        prev = env.game.pos.copy()
        obs, rew, term, trunc, info = env.step({"defender": u[0], "attacker": u[1]})
        for agent in ("defender", "attacker"):
            o = obs[agent]
            assert o.dtype == np.float32 and np.isfinite(o).all()
            assert env.observation_space(agent).contains(o)
            assert type(rew[agent]) is float and math.isfinite(rew[agent])
            assert type(term[agent]) is bool and type(trunc[agent]) is bool
        assert rew["defender"] + rew["attacker"] == 0.0
        g = env.game
        assert in_environment(g.xd, p, tol=1e-9).all()
        assert in_sector(g.xa, p.phi, tol=1e-9).all()
        assert in_environment(g.xa, p, tol=1e-9).all()
        # the defender never moves faster than 1 (the attacker may be replaced)
        assert np.linalg.norm(g.xd[0] - prev[0, 0]) <= p.dt * (1 + 1e-9)
        if info["defender"]["event"] == Event.NONE:
            assert np.linalg.norm(g.xa[0] - prev[1, 0]) <= p.nu * p.dt * (1 + 1e-9)


@SETTINGS
@given(p=params_st, seed=st.integers(0, 2**32 - 1), acts=actions_st)
def test_aec_env_stays_well_formed(p: GameParams, seed: int, acts) -> None:
    env = cone_env.env(params=p)
    env.reset(seed=seed)
    flat = acts.reshape(-1, 2)
    for k, agent in enumerate(env.agent_iter(len(flat))):
        obs, rew, term, trunc, _ = env.last()
        assert obs.dtype == np.float32 and env.observation_space(agent).contains(obs)
        assert type(rew) is float and math.isfinite(rew)
        assert type(term) is bool and type(trunc) is bool
        env.step(None if term or trunc else flat[k])
        raw = env.unwrapped
        assert in_environment(raw.game.xd, p, tol=1e-9).all()
        assert in_sector(raw.game.xa, p.phi, tol=1e-9).all()


@SETTINGS
@given(
    p=params_st,
    seed=st.integers(0, 2**32 - 1),
    acts=arrays(
        np.float64,
        st.tuples(st.integers(1, 30), st.just(2), st.just(3), st.just(2)),
        elements=st.one_of(
            st.floats(-1e300, 1e300, allow_nan=False),
            st.sampled_from([1e308, -1e308, 5e-324, -5e-324, 0.0]),
        ),
    ),
)
def test_batch_game_with_float64_commands(p: GameParams, seed: int, acts) -> None:
    g = BatchGame(p, 3)
    g.reset([seed, seed + 1, seed + 2])
    for u in acts:
        prev = g.pos.copy()
        live = ~g.done
        res = g.step(u[0], u[1])
        assert np.isfinite(g.pos).all()
        assert in_environment(g.xd, p, tol=1e-9).all()
        assert in_sector(g.xa, p.phi, tol=1e-9).all()
        step = np.linalg.norm(g.xd - prev[0], axis=1)
        assert (step[live] <= p.dt * (1 + 1e-9)).all()
        assert set(res.event.tolist()) <= {0, 1, 2, 3, 4}
        for o in g.observe():
            assert o.dtype == np.float32 and np.isfinite(o).all()
            assert (np.abs(o) <= 1.0).all()


@SETTINGS
@given(
    phi=st.floats(0.02, math.pi - 0.02),
    r=st.floats(0.0, 20.0),
    a=st.floats(-1.0, 1.0),
    step=st.floats(0.0, 5.0),
    heading=st.floats(-math.pi, math.pi),
)
def test_slide_stays_in_the_sector_and_never_lengthens_a_move(
    phi: float, r: float, a: float, step: float, heading: float
) -> None:
    p = np.array([[r * math.cos(a * phi), r * math.sin(a * phi)]])
    q = p + step * np.array([[math.cos(heading), math.sin(heading)]])
    end = slide_in_sector(p, q, phi)
    assert in_sector(end, phi, tol=1e-9).all()
    assert np.linalg.norm(end - p) <= step + 1e-12
    if np.abs(np.arctan2(q[0, 1], q[0, 0])) < phi - 1e-9 and phi <= math.pi / 2:
        # in a convex cone a move that ends inside never touched a wall
        np.testing.assert_array_equal(end, q)
