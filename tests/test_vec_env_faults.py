"""Bad input to ConeVecEnv and its per-env calls (issue 19): mis-shaped or non-finite
actions, seeds, and get_attr / set_attr / env_method / env_is_wrapped with indices."""

from __future__ import annotations

import re
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

import cone_env  # noqa: F401  (registers the Gymnasium IDs)
from cone_env.params import GameParams
from cone_env.vec_env import ConeVecEnv

FAST = GameParams(num_attackers=2, max_engagement_time=2.0)
N = 3


@pytest.fixture
def vec() -> ConeVecEnv:
    v = ConeVecEnv(N, "defender", "analytic", params=FAST)
    v.seed(0)
    v.reset()
    return v


def _dummy(n: int = N) -> DummyVecEnv:
    return DummyVecEnv(
        [lambda: gym.make("cone_env/Defender-v0", opponent="analytic", params=FAST)] * n
    )


# ------------------------------------------------------------------------ actions
@pytest.mark.parametrize(
    "actions",
    [
        np.zeros(6),  # all used to be reshaped to (3, 2) and stepped
        np.zeros((1, 6)),
        np.zeros((2, 3)),
        np.zeros((3, 2, 1)),
        np.zeros((6, 1)),
        np.zeros(3),  # these gave numpy's "cannot reshape"
        np.zeros((2, 2)),
        np.zeros(()),
    ],
    ids=lambda a: str(a.shape),
)
def test_misshaped_actions_name_both_shapes(vec: ConeVecEnv, actions: np.ndarray) -> None:
    expected = re.escape(f"shape (3, 2) (num_envs, 2), got shape {actions.shape}")
    with pytest.raises(ValueError, match=expected):
        vec.step(actions)
    with pytest.raises(ValueError, match=expected):
        vec.step_async(actions)  # the check is made when the actions are given


def test_none_and_non_numeric_actions(vec: ConeVecEnv) -> None:
    with pytest.raises(ValueError, match=re.escape("shape (3, 2) (num_envs, 2), got None")):
        vec.step(None)  # type: ignore[arg-type]
    for bad in (
        np.full((3, 2), "a"),
        np.array([[1 + 1j, 0], [0, 0], [0, 0]]),  # used to drop the imaginary part
        [[0.0, 0.0], [0.0], [0.0, 0.0]],  # ragged
        [[0.0, None], [0.0, 0.0], [0.0, 0.0]],
    ):
        with pytest.raises(ValueError, match="actions must be"):
            vec.step(bad)  # type: ignore[arg-type]


def test_wellformed_actions_still_step(vec: ConeVecEnv) -> None:
    # lists and float32 of the right shape are fine (what SB3's policies hand over)
    obs, rew, _, infos = vec.step([[0.1, 0.0]] * N)  # type: ignore[arg-type]
    assert obs.shape == (N, 7) and rew.shape == (N,) and len(infos) == N
    vec.step(np.zeros((N, 2), np.float32))


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("role_kw", [("defender", {}), ("attacker", {"radial_until_sensed": True})])
def test_non_finite_actions_raise(value: float, role_kw: tuple[str, dict[str, Any]]) -> None:
    role, kw = role_kw
    # (with radial_until_sensed the core never saw a NaN command before sensing: it
    # was replaced by the radial motion, so the vec env checks the learner's input)
    v = ConeVecEnv(N, role, "analytic", params=FAST, **kw)
    v.seed(1)
    v.reset()
    a = np.zeros((N, 2))
    a[1, 0] = value
    with pytest.raises(ValueError, match=r"finite.*env 1"):
        v.step(a)


def test_a_rejected_step_changes_nothing(vec: ConeVecEnv) -> None:
    before = vec.core.game.pos.copy()
    with pytest.raises(ValueError):
        vec.step(np.zeros(6))
    np.testing.assert_array_equal(vec.core.game.pos, before)


# -------------------------------------------------------------------------- seeds
@pytest.mark.parametrize("seed", [-1, 1.5, 2.0, True, False, "3", np.float64(1.0)])
def test_bad_seeds(seed: Any) -> None:
    v = ConeVecEnv(N, "defender", "analytic", params=FAST)
    msg = re.escape(f"seed must be None or an integer >= 0, got {seed!r}")
    with pytest.raises(ValueError, match=msg):
        v.seed(seed)


def test_good_seeds() -> None:
    v = ConeVecEnv(N, "defender", "analytic", params=FAST)
    assert list(v.seed(0)) == [0, 1, 2]
    assert list(v.seed(np.int64(5))) == [5, 6, 7]
    seeds = v.seed(None)  # random, as SB3's VecEnv.seed(None)
    assert all(isinstance(s, int) and s >= 0 for s in seeds)
    assert list(seeds) == [seeds[0] + i for i in range(N)]


# ------------------------------------------------------------------------ indices
@pytest.mark.parametrize("indices", [5, 3, -4, [0, 3], range(2, 5)])
def test_indices_out_of_range(vec: ConeVecEnv, indices: Any) -> None:
    msg = r"index -?\d+ .*num_envs=3"
    with pytest.raises(IndexError, match=msg):
        vec.get_attr("role", indices=indices)
    with pytest.raises(IndexError, match=msg):
        vec.set_attr("role", "defender", indices=indices)
    with pytest.raises(IndexError, match=msg):
        vec.env_method("reset", indices=indices)
    with pytest.raises(IndexError, match=msg):
        vec.env_is_wrapped(gym.Wrapper, indices=indices)


@pytest.mark.parametrize("indices", [True, 1.0, "0", [0, None], [np.bool_(True)]])
def test_indices_of_the_wrong_type(vec: ConeVecEnv, indices: Any) -> None:
    with pytest.raises(ValueError, match="indices"):
        vec.get_attr("role", indices=indices)


def test_get_attr_one_value_per_index(vec: ConeVecEnv) -> None:
    assert vec.get_attr("role", indices=[0]) == ["defender"]
    assert vec.get_attr("role", indices=2) == ["defender"]
    assert vec.get_attr("role", indices=[0, 2, 2]) == ["defender"] * 3
    assert vec.get_attr("role", indices=-1) == ["defender"]  # as DummyVecEnv's list indexing
    assert vec.get_attr("params", indices=np.array([1])) == [FAST]
    assert vec.get_attr("role", indices=[]) == []
    assert vec.env_is_wrapped(gym.Wrapper, indices=[1]) == [False]
    with pytest.raises(AttributeError):
        vec.get_attr("no_such_attribute")
    assert not vec.has_attr("no_such_attribute") and vec.has_attr("role")


def test_set_attr_for_a_subset_is_refused(vec: ConeVecEnv) -> None:
    with pytest.raises(ValueError, match=r"'tag'.*shared by all 3 envs.*indices \[0\]"):
        vec.set_attr("tag", "x", indices=[0])
    with pytest.raises(ValueError, match=r"'tag'.*indices \[0, 1\]"):
        vec.set_attr("tag", "x", indices=[0, 1, 0])
    assert not vec.has_attr("tag")  # nothing was set
    # every env at once is honoured, however the indices are spelled
    vec.set_attr("tag", "a")
    assert vec.get_attr("tag", indices=[1]) == ["a"]
    vec.set_attr("tag", "b", indices=[2, 0, 1])
    assert vec.get_attr("tag") == ["b"] * N


@pytest.mark.parametrize("name", ["role", "params", "num_envs", "core", "action_space"])
def test_set_attr_of_what_the_game_fixed_at_construction(vec: ConeVecEnv, name: str) -> None:
    before = vec.get_attr(name)
    with pytest.raises(ValueError, match=f"{name!r}.*fixed"):
        vec.set_attr(name, "attacker")
    assert vec.get_attr(name) == before


# --------------------------------------------------------------------- env_method
def test_env_method_reset_resets_that_env_only() -> None:
    vec = ConeVecEnv(N, "defender", "analytic", params=FAST)
    dummy = _dummy()
    vec.seed(4)
    dummy.seed(4)
    np.testing.assert_array_equal(vec.reset(), dummy.reset())
    rng = np.random.default_rng(0)
    for t in range(120):
        if t == 40:
            got = vec.env_method("reset", indices=[1])
            want = dummy.env_method("reset", indices=[1])
        elif t == 80:  # a seeded reset of two envs (the second listed first)
            got = vec.env_method("reset", seed=11, indices=[2, 0])
            want = dummy.env_method("reset", seed=11, indices=[2, 0])
        else:
            a = rng.uniform(-1, 1, (N, 2)).astype(np.float32)
            o1, r1, d1, _ = vec.step(a)
            o2, r2, d2, _ = dummy.step(a)
            np.testing.assert_array_equal(o1, o2)
            np.testing.assert_array_equal(r1, r2)
            np.testing.assert_array_equal(d1, d2)
            continue
        # one (observation, info) per index, as the Gymnasium env's reset returns
        assert len(got) == len(want)
        for (obs, info), (obs2, info2) in zip(got, want, strict=True):
            assert obs.shape == (7,)
            np.testing.assert_array_equal(obs, obs2)
            assert info == info2
        if t == 40:
            assert vec.reset_infos[1] == got[0][1]


def test_env_method_reset_before_reset() -> None:
    vec = ConeVecEnv(N, "defender", "analytic", params=FAST)
    [(obs, info)] = vec.env_method("reset", seed=3, indices=0)
    ref, ref_info = gym.make("cone_env/Defender-v0", params=FAST).reset(seed=3)
    np.testing.assert_array_equal(obs, ref)
    assert info == ref_info
    # the other envs have not been reset: the batch cannot step yet
    with pytest.raises(RuntimeError, match=r"before reset.*\[1, 2\]"):
        vec.step(np.zeros((N, 2)))
    vec.env_method("reset", indices=[1, 2])
    vec.step(np.zeros((N, 2)))


def test_env_method_reset_bad_seed(vec: ConeVecEnv) -> None:
    with pytest.raises(ValueError, match=re.escape("seed must be None or an integer >= 0, got -2")):
        vec.env_method("reset", seed=-2, indices=0)


def test_env_method_seed_is_per_env() -> None:
    vec = ConeVecEnv(N, "defender", "analytic", params=FAST)
    dummy = _dummy()
    vec.seed(20)
    dummy.seed(20)
    assert vec.env_method("seed", 5, indices=[1]) == [5]
    dummy._seeds[1] = 5  # what the per-env seed means: env 1's seed at the next reset()
    np.testing.assert_array_equal(vec.reset(), dummy.reset())
    assert vec.env_method("seed", 9) == [9, 9, 9]
    with pytest.raises(ValueError, match=re.escape("got 1.5")):
        vec.env_method("seed", 1.5, indices=0)


@pytest.mark.parametrize("name", ["step", "step_async", "close", "render", "set_options"])
def test_env_method_not_per_env(vec: ConeVecEnv, name: str) -> None:
    with pytest.raises(ValueError, match=f"{name!r}.*per-env methods are 'reset' and 'seed'"):
        vec.env_method(name, indices=[0])


def test_env_method_unknown(vec: ConeVecEnv) -> None:
    with pytest.raises(AttributeError, match="no_such_method"):
        vec.env_method("no_such_method")
