"""A Stable-Baselines3 ``VecEnv`` that steps all its games in one call of the core.

It follows SB3's conventions: finished games reset automatically, the last
observation of an episode is in ``infos[i]["terminal_observation"]`` and
``infos[i]["TimeLimit.truncated"]`` (on every step, as ``DummyVecEnv`` sets it)
marks truncation. Seeds set with ``seed(s)`` give env ``i`` the seed ``s + i``
at the next reset, and every reset of env ``i`` draws its episode from a
per-env generator exactly as :class:`cone_env.gym_env.SingleAgentEnv` does from
its ``np_random``: env ``i`` plays, step for step, the episodes of env ``i`` of
a ``DummyVecEnv`` of the Gymnasium view seeded the same way.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from cone_env.core import OBS_DIM, Event, obs_bounds
from cone_env.gym_env import make_role_game
from cone_env.params import GameParams
from cone_env.policy import Policy

__all__ = ["ConeVecEnv"]


class ConeVecEnv(VecEnv):
    """``num_envs`` games of one role (``"defender"`` or ``"attacker"``) against ``opponent``."""

    def __init__(
        self,
        num_envs: int,
        role: str = "defender",
        opponent: str | Policy = "analytic",
        params: GameParams | None = None,
        **kwargs: Any,
    ) -> None:
        # kwargs: RoleGame options (cone_env.gym_env.ROLE_OPTIONS) and GameParams fields
        self.core = make_role_game(role, opponent, params, num_envs, dict(kwargs))
        self.params = self.core.params
        low, high = obs_bounds()
        super().__init__(
            num_envs,
            spaces.Box(low, high, (OBS_DIM,), np.float32),
            spaces.Box(-1.0, 1.0, (2,), np.float32),
        )
        self.role = role
        self._actions = np.zeros((num_envs, 2))
        self._started = False
        self._np_randoms: list[np.random.Generator | None] = [None] * num_envs

    def _episode_seeds(self, rows: Sequence[int], seeds: Sequence[int | None]) -> list[int]:
        """Game seeds of new episodes, as ``SingleAgentEnv.reset(seed=...)`` derives them."""
        out = []
        for i, s in zip(rows, seeds, strict=True):
            if s is not None:
                self._np_randoms[i] = np.random.default_rng(int(s))
            elif self._np_randoms[i] is None:
                self._np_randoms[i] = np.random.default_rng()
            out.append(int(self._np_randoms[i].integers(2**63 - 1)))  # type: ignore[union-attr]
        return out

    def reset(self) -> np.ndarray:
        rows = range(self.num_envs)
        obs = self.core.reset(self._episode_seeds(rows, self._seeds))
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [self.core.info(i, Event.NONE) for i in range(self.num_envs)]
        self._started = True
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        if not self._started:
            raise RuntimeError("step() called before reset()")
        obs, reward, term, trunc, res = self.core.step(self._actions)
        done = term | trunc
        infos = [self.core.info(i, int(res.event[i])) for i in range(self.num_envs)]
        for i in range(self.num_envs):
            infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
        if done.any():
            rows = np.flatnonzero(done)
            for i in rows:
                infos[i]["terminal_observation"] = obs[i].copy()
            seeds = self._episode_seeds([int(i) for i in rows], [None] * len(rows))
            obs = self.core.reset(seeds, done)
            for i in rows:
                self.reset_infos[i] = self.core.info(int(i), Event.NONE)
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        pass

    # -- the parts of the VecEnv interface that address single envs
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self, attr_name) if attr_name != "render_mode" else None
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **kwargs: Any
    ) -> list[Any]:
        method = getattr(self, method_name)
        return [method(*method_args, **kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
