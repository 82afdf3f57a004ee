"""A native Gymnasium ``VectorEnv`` over the batched core: ``gym.make_vec`` uses it.

``gym.make_vec("cone_env/Defender-v0", num_envs=64)`` (or ``Attacker-v0``) builds a
:class:`RoleVectorEnv`: all games stepped by one call of the core, no copy of the
env per game. It is the ``vector_entry_point`` of both ids, so it is also what
``make_vec`` gives by default; ``vectorization_mode="sync"`` still builds a
``SyncVectorEnv`` of the single-agent view.

Autoreset is ``AutoresetMode.SAME_STEP`` (in ``metadata["autoreset_mode"]``), the
mode a batched simulator has natively, as in SB3's ``VecEnv``: a game that ends is
reset in the same ``step`` call; the returned observation is the new episode's
first one and ``infos["final_obs"]``/``infos["final_info"]`` (masked by
``infos["_final_obs"]``) hold the ended episode's last observation and info. Seeds
follow ``SyncVectorEnv``: ``reset(seed=s)`` gives game ``i`` the seed ``s + i``
(a list gives one each), and every episode of game ``i`` is the episode the
single-agent view would play, so the vector env equals, step for step and bit for
bit, ``SyncVectorEnv`` of ``gym.make(id)`` with ``autoreset_mode=SAME_STEP``.
Keyword arguments are those of the single-agent view (``opponent``, ``params``,
any :class:`~cone_env.params.GameParams` field, the options of
:data:`cone_env.gym_env.ROLE_OPTIONS`) plus ``role``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from cone_env.core import Event
from cone_env.gym_env import check_seed, make_role_game, role_spaces
from cone_env.params import GameParams
from cone_env.policy import Policy

__all__ = ["RoleVectorEnv", "make_attacker_vec", "make_defender_vec"]


class RoleVectorEnv(VectorEnv):
    """``num_envs`` games of one role against ``opponent`` (see the module docstring)."""

    metadata: ClassVar[dict[str, Any]] = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int,
        role: str = "defender",
        opponent: str | Policy = "analytic",
        params: GameParams | None = None,
        **kwargs: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or (
            num_envs < 1
        ):
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        self.core = make_role_game(role, opponent, params, int(num_envs), dict(kwargs))
        self.params = self.core.params
        self.role = role
        self.num_envs = int(num_envs)
        self.single_observation_space, self.single_action_space = role_spaces(
            role, self.params.max_active
        )
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._started = False

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed: a list needs num_envs={n} entries, got {len(seeds)}")
        seeds = [check_seed(s) for s in seeds]  # before any game is reset
        if options:
            raise ValueError(f"options: the game takes none, got {options!r}")
        obs = self.core.reset(self.core.episode_seeds(range(n), seeds))
        self._started = True
        return obs.astype(np.float32), self._infos(np.zeros(n, dtype=np.int64))

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("step() called before reset()")
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {a.shape}")
        obs, reward, term, trunc, res = self.core.step(a)
        done = term | trunc
        events = res.event
        final: dict[str, Any] = {}
        if done.any():
            rows = np.flatnonzero(done)
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in rows:
                final_obs[i] = obs[i].astype(np.float32)
            # as Gymnasium batches a dict info: arrays over all games, masked by `done`
            ended = self._infos(events, done)
            obs = self.core.reset(self.core.episode_seeds(rows, [None] * len(rows)), done)
            events = np.where(done, Event.NONE, events)  # the new episodes' first infos
            final = {"final_obs": final_obs, "_final_obs": done.copy(),
                     "final_info": ended, "_final_info": done.copy()}
        infos = {**final, **self._infos(events)}
        return obs.astype(np.float32), reward.astype(np.float64), term, trunc, infos

    def _infos(self, events: np.ndarray, mask: np.ndarray | None = None) -> dict[str, Any]:
        """Gymnasium's batched infos: one int array per key with its ``_key`` mask (the
        games in ``mask``, all by default; the others hold 0)."""
        mask = np.ones(self.num_envs, dtype=bool) if mask is None else mask
        cols = {"event": events, **self.core.game.count_columns()}  # RoleGame.info's keys
        out: dict[str, Any] = {}
        for k, v in cols.items():
            out[k], out[f"_{k}"] = np.where(mask, v, 0).astype(np.int64), mask.copy()
        return out


def make_defender_vec(num_envs: int, **kwargs: Any) -> RoleVectorEnv:
    """``vector_entry_point`` of ``cone_env/Defender-v0``."""
    return RoleVectorEnv(num_envs, "defender", **kwargs)


def make_attacker_vec(num_envs: int, **kwargs: Any) -> RoleVectorEnv:
    """``vector_entry_point`` of ``cone_env/Attacker-v0``."""
    return RoleVectorEnv(num_envs, "attacker", **kwargs)
