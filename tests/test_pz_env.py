"""The PettingZoo AEC and parallel envs: API conformance, determinism, sensing
mask, bad input, episode bookkeeping and env-level invariants."""

from __future__ import annotations

import math
import pickle
import re
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest
from pettingzoo.utils.conversions import parallel_to_aec

import cone_env
from cone_env.core import EVENT_NAMES, Event
from cone_env.geometry import in_environment, in_sector
from cone_env.params import GameParams

with warnings.catch_warnings():
    # pettingzoo.test.api_test imports pettingzoo.classic.connect_four_v3 (for its own
    # pytest fixtures) through PettingZoo's deprecated pre-registry creation API,
    # which emits this DeprecationWarning at import time: PettingZoo's internals,
    # not this package's, and the repo's "warnings are errors" would stop collection
    warnings.filterwarnings(
        "ignore", message="The old environment creation API", category=DeprecationWarning
    )
    from pettingzoo.test import (
        api_test,
        max_cycles_test,
        parallel_api_test,
        parallel_seed_test,
        render_test,
        seed_test,
        state_test,
    )

NAME_HINT = 'We recommend agents to be named in the format <descriptor>_<number>, like "player_0"'
INFO_KEYS = {"event", "captures", "breaches", "evasions", "timeouts", "engagement"}
EVENTS = set(range(len(EVENT_NAMES)))
CONES = [math.pi / 3, 0.05, math.pi / 2, 2.5, 3.1]
CONE_IDS = ["paper", "narrow", "right", "nonconvex2.5", "nonconvex3.1"]
SMALL = {"r0": 2.0, "rho_t": 3.0, "rho_a": 0.5, "dt": 0.1}
"""A smaller cone and a longer step, so that random play reaches every outcome."""


@contextmanager
def strict_warnings() -> Iterator[None]:
    """Every warning is an error, except PettingZoo's agent-naming hint: SPEC
    section 2 fixes the names "defender" and "attacker", and api_test only
    recommends "<descriptor>_<number>" names as a style convention."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=re.escape(NAME_HINT))
        yield


# --------------------------------------------------------- PettingZoo's tests
def test_pettingzoo_api_test_aec() -> None:
    with strict_warnings():
        api_test(cone_env.env(), num_cycles=1000)


def test_pettingzoo_parallel_api_test() -> None:
    with strict_warnings():
        parallel_api_test(cone_env.parallel_env(), num_cycles=1000)


def test_pettingzoo_api_test_parallel_to_aec() -> None:
    with strict_warnings():
        api_test(parallel_to_aec(cone_env.parallel_env()), num_cycles=1000)


def test_pettingzoo_max_cycles_test() -> None:
    with strict_warnings():
        max_cycles_test(cone_env)


def test_pettingzoo_render_test() -> None:
    with strict_warnings():
        render_test(cone_env.env)
        render_test(lambda **kw: parallel_to_aec(cone_env.parallel_env(**kw)))


def test_pettingzoo_seed_tests() -> None:
    with strict_warnings():
        seed_test(lambda: cone_env.env(num_attackers=5), num_cycles=500)
        parallel_seed_test(lambda: cone_env.parallel_env(num_attackers=5), num_cycles=500)


def test_pettingzoo_state_test() -> None:
    with strict_warnings():
        state_test(cone_env.env(), cone_env.parallel_env(), num_cycles=500)


def test_module_convention_and_metadata() -> None:
    assert cone_env.env().metadata["name"] == "cone_defense_v0"
    assert cone_env.parallel_env().metadata["name"] == "cone_defense_v0"
    assert isinstance(cone_env.env().unwrapped, cone_env.raw_env)
    e = cone_env.parallel_env()
    assert e.possible_agents == ["defender", "attacker"]
    for a in e.possible_agents:
        sp = e.action_space(a)
        assert sp.shape == (2,) and sp.dtype == np.float32
        assert (sp.low == -1).all() and (sp.high == 1).all()
        assert e.observation_space(a).dtype == np.float32


# ----------------------------------------------------------------- helpers
class Policy:
    """Seeded random actions that depend on the observations only: the defender
    chases the attacker it sees or wanders, the attacker heads inward or wanders,
    both sometimes send long commands (norm > 1)."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def __call__(self, agent: str, obs: np.ndarray) -> np.ndarray:
        u = self.rng.uniform(size=2)
        noise = self.rng.uniform(-1.5, 1.5, 2)
        if agent == "defender":
            aim = obs[2:4] - obs[0:2] if obs[4] > 0 else -obs[0:2]
            a = aim / max(float(np.linalg.norm(aim)), 1e-9) if u[0] < 0.5 else noise
        else:
            inward = -obs[0:2] / max(float(np.linalg.norm(obs[0:2])), 1e-9)
            a = inward + 0.3 * noise if u[1] < 0.7 else noise
        return a.astype(np.float32)


def _record(*items: Any) -> tuple:
    """Something comparable bit for bit (observations by bytes, signed zeros kept)."""
    out = []
    for x in items:
        if isinstance(x, dict):
            out.append(tuple(sorted((k, _record(v)) for k, v in x.items())))
        elif isinstance(x, np.ndarray):
            out.append((x.dtype.str, x.shape, x.tobytes()))
        elif isinstance(x, float):
            out.append((float, x.hex()))
        else:
            out.append((type(x), x))
    return tuple(out)


def _play_parallel(env, policy: Policy, obs: dict, max_steps: int = 20_000) -> list[tuple]:
    """Play from the env's current state (observations ``obs``) to the episode's end."""
    rec = []
    for _ in range(max_steps):
        if not env.agents:
            break
        actions = {a: policy(a, obs[a]) for a in env.agents}
        obs, rew, term, trunc, info = env.step(actions)
        rec.append(_record(obs, rew, term, trunc, info))
    return rec


def _play_aec(env, policy: Policy, max_steps: int = 40_000) -> list[tuple]:
    rec = []
    for agent in env.agent_iter(max_steps):
        obs, rew, term, trunc, info = env.last()
        rec.append(_record(agent, obs, rew, term, trunc, info))
        env.step(None if term or trunc else policy(agent, obs))
    return rec


# ------------------------------------------------------------- determinism
def test_parallel_same_seed_same_episode_different_seed_different() -> None:
    runs = []
    for seed in (11, 11, 12):
        env = cone_env.parallel_env(num_attackers=5)
        obs, info = env.reset(seed=seed)
        runs.append([_record(obs, info), *_play_parallel(env, Policy(0), obs)])
        assert not env.agents  # the episode ended ...
        final = env.game.running_counts(0)
        assert final["engagement"] == 5  # ... after all five engagements
    assert runs[0] == runs[1]
    assert runs[0][0] != runs[2][0]  # a different entry angle at reset already
    assert runs[0] != runs[2]
    assert len(runs[0]) > 20


def test_aec_same_seed_same_episode_different_seed_different() -> None:
    runs = []
    for seed in (21, 21, 22):
        env = cone_env.env(num_attackers=5)
        env.reset(seed=seed)
        runs.append(_play_aec(env, Policy(1)))
        assert not env.agents
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]


def test_aec_and_parallel_play_the_same_game() -> None:
    par = cone_env.parallel_env(num_attackers=8)
    aec = cone_env.env(num_attackers=8)
    obs, _ = par.reset(seed=5)
    aec.reset(seed=5)
    pol_p, pol_a = Policy(9), Policy(9)
    steps = 0
    while par.agents:
        actions = {a: pol_p(a, obs[a]) for a in par.agents}
        obs, rew, term, trunc, info = par.step(actions)
        for agent in ("defender", "attacker"):
            assert aec.agent_selection == agent
            o, *_ = aec.last()
            aec.step(pol_a(agent, o))
        for agent in ("defender", "attacker"):
            assert aec.observe(agent).tobytes() == obs[agent].tobytes()
            assert aec.terminations[agent] == term[agent]
            assert aec.truncations[agent] == trunc[agent]
            assert aec.infos[agent] == info[agent]
        assert aec.rewards == rew
        steps += 1
    assert steps > 8


@pytest.mark.parametrize("kind", ["parallel", "aec"])
def test_unseeded_reset_continues_the_seeded_stream(kind: str) -> None:
    def second_episode() -> tuple[list, list]:
        if kind == "parallel":
            env = cone_env.parallel_env(num_attackers=3)
            obs, info = env.reset(seed=3)
            first = [_record(obs, info), *_play_parallel(env, Policy(4), obs)]
            obs, info = env.reset()
            second = [_record(obs, info), *_play_parallel(env, Policy(5), obs)]
        else:
            env = cone_env.env(num_attackers=3)
            env.reset(seed=3)
            first = _play_aec(env, Policy(4))
            env.reset()
            second = _play_aec(env, Policy(5))
        return first, second

    a_first, a_second = second_episode()
    b_first, b_second = second_episode()
    assert a_first == b_first
    assert a_second == b_second
    assert a_second[0] != a_first[0]  # the stream moved on: a new entry angle


def test_pickled_parallel_env_continues_identically() -> None:
    env = cone_env.parallel_env(num_attackers=4)
    obs, _ = env.reset(seed=8)
    pol = Policy(2)
    for _ in range(60):
        obs, *_ = env.step({a: pol(a, obs[a]) for a in env.agents})
    clone = pickle.loads(pickle.dumps(env))
    pol_state = pickle.dumps(pol)
    rec_a = _play_parallel(env, pol, obs)
    rec_b = _play_parallel(clone, pickle.loads(pol_state), obs)
    assert len(rec_a) > 10 and rec_a == rec_b
    # the generator state travelled too: the next unseeded episodes agree
    assert _record(*env.reset()) == _record(*clone.reset())


def test_pickled_aec_env_continues_identically() -> None:
    env = cone_env.env(num_attackers=4)
    env.reset(seed=9)
    pol = Policy(3)
    for _agent in env.agent_iter(81):  # stop in the middle of a cycle: defender has acted
        obs, *_ = env.last()
        env.step(pol(env.agent_selection, obs))
    clone = pickle.loads(pickle.dumps(env))
    pol_state = pickle.dumps(pol)
    rec_a = _play_aec(env, pol)
    rec_b = _play_aec(clone, pickle.loads(pol_state))
    assert len(rec_a) > 10 and rec_a == rec_b


# ------------------------------------------------------------ sensing mask
def _steer(target: np.ndarray, pos: np.ndarray) -> np.ndarray:
    d = target - pos
    n = float(np.linalg.norm(d))
    return (d / n if n > 1e-3 else np.zeros(2)).astype(np.float32)


def test_unsensed_defender_leaves_no_trace_in_the_attackers_view() -> None:
    # Two games with the same seed and the same attacker actions (straight to the
    # target centre). The defenders go to different places on either side of the
    # cone's axis, always farther than rho_a from the attacker. Everything the
    # attacker gets must be the same, bit for bit, until it senses the defender.
    p = GameParams(num_attackers=3)
    r_out = p.r_out
    views, d_positions = [], []
    for side in (+1, -1):
        env = cone_env.parallel_env(params=p)
        obs, infos = env.reset(seed=13)
        target = 3.0 * np.array([math.cos(side * 0.7), math.sin(side * 0.7)])
        view = [_record(obs["attacker"], infos["attacker"])]
        path = []
        while env.agents:
            xd = obs["defender"][0:2].astype(np.float64) * r_out
            xa = obs["attacker"][0:2].astype(np.float64) * r_out
            actions = {"defender": _steer(target, xd), "attacker": _steer(np.zeros(2), xa)}
            obs, rew, term, trunc, infos = env.step(actions)
            game = env.game
            assert np.linalg.norm(game.xd[0] - game.xa[0]) > p.rho_a  # never sensed
            assert obs["attacker"][4] == 0.0
            view.append(_record(obs["attacker"], rew["attacker"], term, trunc, infos["attacker"]))
            path.append(game.xd[0].copy())
        views.append(view)
        d_positions.append(np.array(path))
        assert env.game.counts[0, Event.BREACH] == 3
    # the defenders really were elsewhere: on opposite sides of the axis
    assert np.abs(d_positions[0] - d_positions[1]).max() > 2.0
    assert (d_positions[0][20:, 1] > 0).all() and (d_positions[1][20:, 1] < 0).all()
    assert len(views[0]) == len(views[1])
    for t, (va, vb) in enumerate(zip(*views, strict=True)):
        assert va == vb, f"attacker's view differs at step {t}"


def test_sensed_defender_appears_in_the_attackers_observation() -> None:
    p = GameParams(num_attackers=2)
    env = cone_env.parallel_env(params=p)
    obs, _ = env.reset(seed=14)
    sensed_once = False
    for _ in range(400):
        game = env.game
        xd, xa = game.xd[0].copy(), game.xa[0].copy()
        far = np.linalg.norm(xd - xa) > p.rho_a
        oa = obs["attacker"]
        if far:
            np.testing.assert_array_equal(oa[2:5], 0.0)
            assert not np.signbit(oa[2:5]).any()
        else:
            sensed_once = True
            assert oa[4] == 1.0
            np.testing.assert_array_equal(oa[2:4], (xd / p.r_out).astype(np.float32))
            np.testing.assert_array_equal(oa[2:4], obs["defender"][0:2])
            break
        # the defender walks to the attacker, which waits on the arc
        obs, *_ = env.step({"defender": _steer(xa, xd), "attacker": np.zeros(2, np.float32)})
    assert sensed_once


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("agent", ["defender", "attacker"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_parallel_non_finite_action_raises_naming_the_agent(agent: str, bad: float) -> None:
    env = cone_env.parallel_env()
    env.reset(seed=1)
    ok = np.zeros(2, np.float32)
    actions = {"defender": ok, "attacker": ok}
    actions[agent] = np.array([0.5, bad], np.float32)
    before = env.state().copy()
    with pytest.raises(ValueError, match=agent):
        env.step(actions)
    np.testing.assert_array_equal(env.state(), before)
    # nothing was consumed: the env goes on as if the bad call never happened
    ref = cone_env.parallel_env()
    ref.reset(seed=1)
    good = {"defender": np.array([0.3, 0.2], np.float32), "attacker": ok}
    assert _record(*env.step(good)) == _record(*ref.step(good))


@pytest.mark.parametrize("agent", ["defender", "attacker"])
@pytest.mark.parametrize("shape", [(), (1,), (3,), (1, 2), (2, 1), (2, 2)])
def test_wrong_action_shape_raises_naming_the_agent(agent: str, shape: tuple) -> None:
    par = cone_env.parallel_env()
    par.reset(seed=1)
    actions = {"defender": np.zeros(2), "attacker": np.zeros(2)}
    actions[agent] = np.zeros(shape)
    with pytest.raises(ValueError, match=agent):
        par.step(actions)
    aec = cone_env.env()
    aec.reset(seed=1)
    if agent == "attacker":
        aec.step(np.zeros(2))
    with pytest.raises(ValueError, match=agent):
        aec.step(np.zeros(shape))


def test_parallel_missing_action_raises() -> None:
    env = cone_env.parallel_env()
    env.reset(seed=1)
    with pytest.raises(ValueError, match="attacker"):
        env.step({"defender": np.zeros(2)})


@pytest.mark.parametrize("agent", ["defender", "attacker"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_aec_non_finite_action_raises_at_that_agents_step(agent: str, bad: float) -> None:
    env = cone_env.env()
    env.reset(seed=1)
    if agent == "attacker":
        env.step(np.zeros(2, np.float32))
    assert env.agent_selection == agent
    with pytest.raises(ValueError, match=agent):
        env.step(np.array([bad, 0.0], np.float32))


def test_aec_env_is_usable_after_a_rejected_action() -> None:
    env = cone_env.env()
    env.reset(seed=1)
    with pytest.raises(ValueError):
        env.step(np.array([np.nan, 0.0]))
        env.step(np.zeros(2))  # (where the error surfaces if validation is deferred)
    # the rejected command must not linger: a fresh cycle of valid actions works and
    # matches an env that never saw the bad one
    ref = cone_env.env()
    ref.reset(seed=1)
    for e in (env, ref):
        while e.agent_selection != "defender":
            e.step(np.zeros(2, np.float32))
    for _ in range(3):
        for e in (env, ref):
            e.step(np.array([0.2, 0.1], np.float32))
            e.step(np.array([-0.5, 0.0], np.float32))
    for a in ("defender", "attacker"):
        assert env.observe(a).tobytes() == ref.observe(a).tobytes()


@pytest.mark.parametrize(
    "action", [(1e30, -1e30), (-3.4e38, 3.4e38), (1e-45, -1e-40), (1e-38, 0.0), (0.0, 0.0)]
)
def test_extreme_float32_actions_are_handled(action: tuple) -> None:
    a = np.array(action, np.float32)
    par = cone_env.parallel_env()
    par.reset(seed=2)
    aec = cone_env.env()
    aec.reset(seed=2)
    for _ in range(5):
        obs, *_ = par.step({"defender": a, "attacker": a})
        aec.step(a)
        aec.step(a)
        for agent in ("defender", "attacker"):
            assert par.observation_space(agent).contains(obs[agent])
            assert aec.observation_space(agent).contains(aec.observe(agent))


def test_float64_huge_actions_in_the_envs() -> None:
    par = cone_env.parallel_env()
    par.reset(seed=2)
    ref = cone_env.parallel_env()
    ref.reset(seed=2)
    for a, unit in (((1e300, 0.0), (1.0, 0.0)), ((0.0, -1e200), (0.0, -1.0))):
        obs, *_ = par.step({"defender": np.array(a), "attacker": np.array(a)})
        obs_r, *_ = ref.step({"defender": np.array(unit), "attacker": np.array(unit)})
        for agent in obs:
            assert obs[agent].tobytes() == obs_r[agent].tobytes()


def test_long_commands_equal_their_direction_in_the_env() -> None:
    rng = np.random.default_rng(3)
    dirs = rng.uniform(-4, 4, (120, 2, 2))
    dirs[np.linalg.norm(dirs, axis=-1) < 1.01] = [3.0, 4.0]
    traj = []
    for cmd in (dirs, dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)):
        env = cone_env.parallel_env()
        env.reset(seed=4)
        pos = []
        for u in cmd:
            if not env.agents:
                break
            env.step({"defender": u[0], "attacker": u[1]})
            pos.append(env.game.pos.copy())
        traj.append(np.array(pos))
    assert traj[0].shape == traj[1].shape
    np.testing.assert_allclose(traj[0], traj[1], rtol=0, atol=1e-12)


@pytest.mark.parametrize("make", ["parallel", "aec", "raw"])
def test_step_before_reset_raises_a_clear_error(make: str) -> None:
    env = {"parallel": cone_env.parallel_env, "aec": cone_env.env, "raw": cone_env.raw_env}[make]()
    action = np.zeros(2, np.float32)
    with pytest.raises(Exception, match="reset") as exc:
        if make == "parallel":
            env.step({"defender": action, "attacker": action})
        else:
            env.step(action)
    assert exc.type in (RuntimeError, AssertionError, ValueError)


def test_parallel_step_after_the_end_raises() -> None:
    env = cone_env.parallel_env(num_attackers=1, max_engagement_time=0.5, dt=0.125)
    env.reset(seed=1)
    zero = {"defender": np.zeros(2, np.float32), "attacker": np.zeros(2, np.float32)}
    for k in range(4):  # standing still times out at t = 4 * 0.125 = 0.5
        _, _, term, trunc, info = env.step(zero)
        assert term == dict.fromkeys(("defender", "attacker"), k == 3)
    assert info["defender"]["event"] == Event.TIMEOUT and not any(trunc.values())
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step(zero)
    # the same after truncation
    env = cone_env.parallel_env(max_cycles=3)
    env.reset(seed=1)
    for k in range(3):
        _, _, term, trunc, _ = env.step(zero)
        assert trunc == dict.fromkeys(("defender", "attacker"), k == 2)
        assert not any(term.values())
    with pytest.raises(RuntimeError):
        env.step(zero)
    env.reset(seed=2)  # and a reset brings it back
    env.step(zero)


def test_aec_dead_steps_follow_pettingzoo() -> None:
    env = cone_env.env(num_attackers=1, max_engagement_time=0.25)
    env.reset(seed=1)
    zero = np.zeros(2, np.float32)
    while not any(env.terminations.values()):
        env.step(zero)
    assert env.terminations == {"defender": True, "attacker": True}
    assert env.truncations == {"defender": False, "attacker": False}
    assert env.agent_selection == "defender"
    _, _, term, _, info = env.last()
    assert term and info["event"] == Event.TIMEOUT
    with pytest.raises(ValueError, match="None"):
        env.step(zero)  # a dead agent may only step with None
    env.step(None)
    assert env.agents == ["attacker"] and env.agent_selection == "attacker"
    env.step(None)
    assert env.agents == []
    # and with truncation
    env = cone_env.env(max_cycles=2)
    env.reset(seed=1)
    for _ in range(4):
        env.step(zero)
    assert all(env.truncations.values()) and not any(env.terminations.values())
    env.step(None)
    env.step(None)
    assert env.agents == []


def test_aec_rewards_are_seen_at_the_next_turn() -> None:
    env = cone_env.env(num_attackers=2, dt=0.1, capture_radius=0.05)
    env.reset(seed=1)
    game = env.unwrapped.game
    game.pos[0, 0] = [8.0, 0.0]
    game.pos[1, 0] = [8.1, 0.0]
    env.step(np.array([1.0, 0.0], np.float32))  # defender, toward the attacker
    assert env.last()[1] == 0.0
    env.step(np.array([-1.0, 0.0], np.float32))  # attacker: world step, capture
    assert env.rewards == {"defender": 1.0, "attacker": -1.0}
    assert env.agent_selection == "defender"
    _, r, _, _, info = env.last()
    assert r == 1.0 and info["event"] == Event.CAPTURE and info["captures"] == 1
    env.step(np.zeros(2, np.float32))
    _, r, *_ = env.last()
    assert env.agent_selection == "attacker" and r == -1.0


def test_constructor_arguments() -> None:
    env = cone_env.parallel_env(params=GameParams(phi=0.5), num_attackers=3, max_cycles=9)
    assert env.params.phi == 0.5 and env.params.num_attackers == 3 and env.max_cycles == 9
    assert cone_env.env(nu=0.5).unwrapped.params.nu == 0.5
    with pytest.raises(ValueError, match="num_attackers"):
        cone_env.parallel_env(num_attackers=0)
    with pytest.raises(ValueError, match="nu"):
        cone_env.env(nu=1.5)
    for bad in (0, -1, 1.5, True, "5"):
        with pytest.raises(ValueError, match="max_cycles"):
            cone_env.parallel_env(max_cycles=bad)
    with pytest.raises(ValueError, match="render_mode"):
        cone_env.parallel_env(render_mode="ansi")
    with pytest.raises((TypeError, ValueError), match="num_attacker"):
        cone_env.parallel_env(num_attacker=5)  # a typo is not silently ignored
    env = cone_env.parallel_env()
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=1.5)  # type: ignore[arg-type]
    env.reset(seed=np.int64(3))


# ------------------------------------------------------- env-level invariants
def _check_step(env, obs, rew, term, trunc, info, p: GameParams) -> None:
    for agent in ("defender", "attacker"):
        o = obs[agent]
        assert isinstance(o, np.ndarray) and o.dtype == np.float32
        assert env.observation_space(agent).contains(o)
        assert type(rew[agent]) is float and math.isfinite(rew[agent])
        assert type(term[agent]) is bool and type(trunc[agent]) is bool
        assert set(info[agent]) == INFO_KEYS and info[agent]["event"] in EVENTS
    assert rew["defender"] + rew["attacker"] == 0.0
    assert rew["defender"] == (1.0 if info["defender"]["event"] == Event.CAPTURE else 0.0)
    assert info["defender"] == info["attacker"]
    c = info["defender"]
    assert c["engagement"] == c["captures"] + c["breaches"] + c["evasions"] + c["timeouts"]
    game = env.game
    assert in_environment(game.xd, p, tol=1e-9).all()
    assert in_sector(game.xa, p.phi, tol=1e-9).all()


@pytest.mark.parametrize("phi", CONES, ids=CONE_IDS)
def test_parallel_env_invariants(phi: float) -> None:
    p = GameParams(phi=phi, num_attackers=6, max_engagement_time=5.0, **SMALL)
    env = cone_env.parallel_env(params=p)
    pol = Policy(int(phi * 1000))
    seen: set = set()
    for seed in range(3):
        obs, infos = env.reset(seed=seed)
        for agent in obs:
            assert env.observation_space(agent).contains(obs[agent])
        assert infos["defender"]["event"] == Event.NONE and infos["defender"]["engagement"] == 0
        prev_eng, steps = 0, 0
        while env.agents:
            actions = {a: pol(a, obs[a]) for a in env.agents}
            obs, rew, term, trunc, info = env.step(actions)
            _check_step(env, obs, rew, term, trunc, info, p)
            ev = info["defender"]["event"]
            eng = info["defender"]["engagement"]
            assert eng == prev_eng + (ev != Event.NONE)  # exactly one outcome per engagement
            seen.add(ev)
            prev_eng = eng
            steps += 1
        assert term["defender"] and prev_eng == p.num_attackers
    assert len(seen - {Event.NONE}) >= 3, seen  # the random play met most kinds of outcome


@pytest.mark.parametrize("phi", [math.pi / 3, 2.5], ids=["paper", "nonconvex2.5"])
def test_aec_env_invariants(phi: float) -> None:
    p = GameParams(phi=phi, num_attackers=4, max_engagement_time=5.0, **SMALL)
    env = cone_env.env(params=p)
    env.reset(seed=0)
    pol = Policy(7)
    total = {"defender": 0.0, "attacker": 0.0}
    for agent in env.agent_iter(20_000):
        obs, rew, term, trunc, info = env.last()
        assert obs.dtype == np.float32 and env.observation_space(agent).contains(obs)
        assert type(rew) is float and type(term) is bool and type(trunc) is bool
        assert set(info) == INFO_KEYS
        total[agent] += rew
        raw = env.unwrapped
        assert in_environment(raw.game.xd, p, tol=1e-9).all()
        assert in_sector(raw.game.xa, p.phi, tol=1e-9).all()
        env.step(None if term or trunc else pol(agent, obs))
    assert env.agents == []
    captures = env.unwrapped.game.counts[0, Event.CAPTURE]
    assert total == {"defender": float(captures), "attacker": -float(captures)}
