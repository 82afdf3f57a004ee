"""The batched SB3 VecEnv (cone_env.vec_env.ConeVecEnv) against DummyVecEnv of the
Gymnasium view: same seeds, same actions, the same steps, auto-resets and infos."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.vec_env import DummyVecEnv, VecCheckNan, VecMonitor

import cone_env  # noqa: F401  (registers the Gymnasium IDs)
from cone_env.core import Event
from cone_env.params import GameParams
from cone_env.policy import radial_until_sensed
from cone_env.vec_env import ConeVecEnv

ENV_IDS = {"defender": "cone_env/Defender-v0", "attacker": "cone_env/Attacker-v0"}
# short engagements and episodes, so that a few hundred steps see many auto-resets
FAST = GameParams(num_attackers=2, max_engagement_time=2.0)


def _pair(
    role: str, opponent: str, n: int, seed: int, **kw: object
) -> tuple[ConeVecEnv, DummyVecEnv]:
    vec = ConeVecEnv(n, role, opponent, params=FAST, **kw)
    dummy = DummyVecEnv([lambda: gym.make(ENV_IDS[role], opponent=opponent, params=FAST, **kw)] * n)
    vec.seed(seed)
    dummy.seed(seed)
    return vec, dummy


def _pursuit(obs: np.ndarray) -> np.ndarray:
    """Straight at the other player (a policy that captures now and then)."""
    d = obs[:, 2:4] - obs[:, 0:2]
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return np.divide(d, n, out=np.zeros_like(d), where=n > 0)


@pytest.mark.parametrize(
    ("role", "opponent", "kw"),
    [
        ("defender", "analytic", {}),
        ("defender", "random", {"max_episode_steps": 60}),
        ("attacker", "analytic", {}),
        ("attacker", "pure-pursuit", {"max_episode_steps": 70}),
    ],
)
def test_matches_dummy_vec_env_step_for_step(role: str, opponent: str, kw: dict) -> None:
    n = 4
    vec, dummy = _pair(role, opponent, n, seed=7, **kw)
    o1, o2 = vec.reset(), dummy.reset()
    np.testing.assert_array_equal(o1, o2)
    assert o1.dtype == np.float32 and o1.shape == (n, 7)
    rng = np.random.default_rng(0)
    ends = {"terminated": 0, "truncated": 0}
    for t in range(400):
        a = _pursuit(o1) if t % 3 else rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        o1, r1, d1, i1 = vec.step(a)
        o2, r2, d2, i2 = dummy.step(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        assert r1.dtype == np.float32 and d1.dtype == bool
        for a_info, b_info in zip(i1, i2, strict=True):
            assert set(a_info) == set(b_info)
            for key, val in a_info.items():
                np.testing.assert_array_equal(val, b_info[key], err_msg=key)
        for i in np.flatnonzero(d1):
            ends["truncated" if i1[i]["TimeLimit.truncated"] else "terminated"] += 1
    assert ends["terminated"] > 0
    if "max_episode_steps" in kw:
        assert ends["truncated"] > 0


def test_auto_reset_and_terminal_observation() -> None:
    vec = ConeVecEnv(3, "defender", "radial", params=FAST)
    vec.seed(1)
    obs = vec.reset()
    # the defender stays at the apex: every engagement times out (2 time units < the
    # radial travel time rho_t / nu), in step with the other games
    for _ in range(1000):
        obs, rew, done, infos = vec.step(np.zeros((3, 2), np.float32))
        if done.any():
            break
    assert done.all()  # same timing in all three games
    for i in range(3):
        term = infos[i]["terminal_observation"]
        assert term.shape == (7,) and term[6] == 0.0  # no attacker left
        assert infos[i]["TimeLimit.truncated"] is False
        assert infos[i]["engagement"] == FAST.num_attackers
        assert infos[i]["timeouts"] == FAST.num_attackers
        assert infos[i]["event"] == Event.TIMEOUT
        # the returned observation is the first of the next episode
        assert obs[i, 6] == 1.0 and obs[i, 5] == 0.0
        np.testing.assert_array_equal(obs[i, 0:2], [0.0, 0.0])
        assert vec.reset_infos[i]["engagement"] == 0
    np.testing.assert_array_equal(rew, np.zeros(3, np.float32))


def test_seed_reproduces_and_differs() -> None:
    def run(seed: int) -> np.ndarray:
        v = ConeVecEnv(2, "defender", "analytic", params=FAST)
        v.seed(seed)
        out = [v.reset()]
        for _ in range(150):
            out.append(v.step(np.full((2, 2), 0.3, np.float32))[0])
        return np.array(out)

    a, b, c = run(3), run(3), run(4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_step_before_reset_and_bad_actions() -> None:
    vec = ConeVecEnv(2, "defender", "analytic", params=FAST)
    with pytest.raises(RuntimeError, match="before reset"):
        vec.step(np.zeros((2, 2), np.float32))
    vec.reset()
    with pytest.raises(ValueError):
        vec.step(np.full((2, 2), np.nan, np.float32))
    with pytest.raises(ValueError):
        vec.step(np.zeros((3, 2), np.float32))


def test_vec_wrappers_and_attrs() -> None:
    env = VecCheckNan(VecMonitor(ConeVecEnv(2, "attacker", "analytic", params=FAST)), True)
    env.seed(0)
    env.reset()
    episodes = []
    for _ in range(600):
        _, _, done, infos = env.step(np.zeros((2, 2), np.float32))
        episodes += [infos[i]["episode"] for i in np.flatnonzero(done)]
    assert episodes and all(set(e) >= {"r", "l", "t"} for e in episodes)
    assert env.get_attr("role") == ["attacker", "attacker"]
    assert env.env_is_wrapped(gym.Wrapper) == [False, False]
    assert env.get_attr("render_mode") == [None, None]


def test_learner_options_reach_the_core() -> None:
    vec = ConeVecEnv(2, "attacker", "center", params=FAST, radial_until_sensed=True)
    vec.seed(0)
    obs = vec.reset()
    before = vec.core.game.xa.copy()
    vec.step(np.array([[1.0, 0.0], [0.0, 1.0]], np.float32))  # overridden: nothing sensed
    step = vec.core.game.xa - before
    expected = radial_until_sensed(obs, np.zeros((2, 2))) * FAST.nu * FAST.dt
    np.testing.assert_allclose(step, expected, atol=1e-12)
    with pytest.raises(ValueError, match="attacker"):
        ConeVecEnv(2, "defender", "analytic", radial_until_sensed=True)


def test_gymnasium_view_passes_sb3_checker_through_dummy() -> None:
    # the single env behind DummyVecEnv is a valid SB3 env (a cheap cross-check)
    check_env(gym.make(ENV_IDS["defender"], params=FAST).unwrapped)
