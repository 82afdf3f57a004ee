"""A Stable-Baselines3 ``VecEnv`` that steps all its games in one call of the core.

It follows SB3's conventions: finished games reset automatically, the last
observation of an episode is in ``infos[i]["terminal_observation"]`` and
``infos[i]["TimeLimit.truncated"]`` (on every step, as ``DummyVecEnv`` sets it)
marks truncation. Seeds set with ``seed(s)`` give env ``i`` the seed ``s + i``
at the next reset, and every reset of env ``i`` draws its episode from a
per-env generator exactly as :class:`cone_env.gym_env.SingleAgentEnv` does from
its ``np_random``: env ``i`` plays, step for step, the episodes of env ``i`` of
a ``DummyVecEnv`` of the Gymnasium view seeded the same way.

Input checks: ``step`` / ``step_async`` take actions of shape ``(num_envs, 2)``
only (a ``ValueError`` names the shape expected and the one received; nothing is
reshaped) and finite; ``seed`` takes None or an integer >= 0.

Per-env calls. ``indices`` is None (every env), an int or an iterable of ints; as
in ``DummyVecEnv`` (list indexing) a negative index counts from the end and an
index may repeat. An index outside ``[-num_envs, num_envs)`` raises ``IndexError``,
one that is not an integer ``ValueError``. The games share one batched core, so:

- ``get_attr(name, indices)`` reads an attribute of this VecEnv (``role``,
  ``params``, ... are the same for every env) and returns it once per index;
- ``set_attr(name, value, indices)`` sets it only for every env at once (indices
  None or covering every env): a value for some envs only cannot be honoured, and
  raises ``ValueError``, as does setting what the game fixed at construction
  (``role``, ``params``, ``core``, ``num_envs``, the spaces, ``render_mode``);
- ``env_method`` knows the methods that make sense for a single env:
  ``"reset"`` (keywords ``seed``, ``options``, as the Gymnasium env's) starts a new
  episode of each listed env alone and returns its ``(observation, info)``, as
  ``DummyVecEnv`` does; a reset before the first ``reset()`` of the VecEnv is
  allowed, but the batch steps only once every env has been reset. ``"seed"``
  ``(s)`` sets the seed of each listed env's next ``reset()`` of the VecEnv to
  ``s`` (``seed(s)`` of the VecEnv sets ``s + i``) and returns ``s`` per index.
  Pending seeds, here as in ``DummyVecEnv``, are used by ``reset()`` only, not by
  ``env_method("reset")`` or auto-resets. Other methods of the VecEnv (``step``,
  ``close``, ``render``, ...) act on the whole batch and raise ``ValueError`` from
  ``env_method``; an unknown name raises ``AttributeError``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from cone_env.core import Event, as_real_actions
from cone_env.gym_env import check_seed, make_role_game, role_spaces
from cone_env.params import GameParams
from cone_env.policy import Policy

__all__ = ["ConeVecEnv"]

# attributes the game reads only at construction: setting them would make the
# VecEnv report a game it does not play
_FIXED_ATTRS = frozenset(
    {"role", "params", "core", "num_envs", "observation_space", "action_space", "render_mode"}
)
# env_method names that act on single envs (the module docstring says how)
_PER_ENV_METHODS = ("reset", "seed")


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
        super().__init__(num_envs, *role_spaces(role, self.params.max_active))
        self.role = role
        self._actions = np.zeros((num_envs, 2))
        # the envs that have been reset (by reset() or env_method("reset")): the batch
        # steps once they all have
        self._reset_done = np.zeros(num_envs, dtype=bool)

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        return super().seed(check_seed(seed))

    def reset(self) -> np.ndarray:
        rows = range(self.num_envs)
        obs = self.core.reset(self.core.episode_seeds(rows, self._seeds))
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [self.core.info(i, Event.NONE) for i in range(self.num_envs)]
        self._reset_done[:] = True
        return obs

    def _check_actions(self, actions: Any) -> np.ndarray:
        """``actions`` as a fresh float64 ``(num_envs, 2)`` array, or a ValueError. The
        core would reshape any array of ``2 * num_envs`` numbers, so the shape is
        checked here, where the batch is known."""
        return as_real_actions(actions, (self.num_envs, 2), "actions", " (num_envs, 2)", "env")

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = self._check_actions(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        if not self._reset_done.all():
            missing = np.flatnonzero(~self._reset_done).tolist()
            raise RuntimeError(f"step() called before reset() (envs {missing} were never reset)")
        obs, reward, term, trunc, res = self.core.step(self._actions)
        done = term | trunc
        infos = [self.core.info(i, int(res.event[i])) for i in range(self.num_envs)]
        for i in range(self.num_envs):
            infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
        if done.any():
            rows = np.flatnonzero(done)
            for i in rows:
                infos[i]["terminal_observation"] = obs[i].copy()
            seeds = self.core.episode_seeds([int(i) for i in rows], [None] * len(rows))
            obs = self.core.reset(seeds, done)
            for i in rows:
                self.reset_infos[i] = self.core.info(int(i), Event.NONE)
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        pass

    # -- the parts of the VecEnv interface that address single envs (module docstring)
    def _get_indices(self, indices: VecEnvIndices) -> list[int]:
        """The env indices ``indices`` names, each in ``range(num_envs)``."""
        n = self.num_envs
        if indices is None:
            return list(range(n))
        if isinstance(indices, (int, np.integer)) and not isinstance(indices, (bool, np.bool_)):
            items: list[Any] = [indices]
        elif isinstance(indices, (str, bytes, bool, np.bool_)):
            raise ValueError(f"indices must be None, an int or ints, got {indices!r}")
        else:
            try:
                items = list(indices)  # type: ignore[arg-type]
            except TypeError:
                raise ValueError(f"indices must be None, an int or ints, got {indices!r}") from None
        out = []
        for i in items:
            if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)):
                raise ValueError(f"indices must be integers, got {i!r} in {indices!r}")
            if not -n <= i < n:
                raise IndexError(f"env index {int(i)} out of range for num_envs={n}")
            out.append(int(i) % n)  # negative: from the end, as list indexing
        return out

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        rows = self._get_indices(indices)
        # (render_mode is read by VecEnv.__init__ before it is set; it is always None)
        value = getattr(self, attr_name) if attr_name != "render_mode" else None
        return [value for _ in rows]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        rows = self._get_indices(indices)
        if set(rows) != set(range(self.num_envs)):
            raise ValueError(
                f"set_attr({attr_name!r}): attributes are shared by all {self.num_envs} envs "
                f"of a ConeVecEnv, so one cannot be set for indices {sorted(set(rows))} only; "
                "set it for every env (indices=None)"
            )
        if attr_name in _FIXED_ATTRS:
            raise ValueError(
                f"set_attr({attr_name!r}): fixed when the ConeVecEnv was made; make a new one"
            )
        setattr(self, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **kwargs: Any
    ) -> list[Any]:
        rows = self._get_indices(indices)
        if method_name in _PER_ENV_METHODS:
            per_env = self._reset_env if method_name == "reset" else self._seed_env
            return [per_env(i, *method_args, **kwargs) for i in rows]
        if not callable(getattr(self, method_name)):  # (AttributeError if there is none)
            raise ValueError(f"env_method({method_name!r}): not a method")
        names = " and ".join(repr(m) for m in _PER_ENV_METHODS)
        raise ValueError(
            f"env_method({method_name!r}): acts on the whole batch of a ConeVecEnv, not on "
            f"single envs; per-env methods are {names}"
        )

    def _reset_env(
        self, i: int, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """``env_method("reset")`` of env ``i``: ``SingleAgentEnv.reset`` of that game
        alone (``options`` is ignored there too: the game has none)."""
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[i] = True
        obs = self.core.reset(self.core.episode_seeds([i], [seed]), mask)
        self.reset_infos[i] = self.core.info(i, Event.NONE)
        self._reset_done[i] = True
        return obs[i].copy(), dict(self.reset_infos[i])

    def _seed_env(self, i: int, seed: int | None = None) -> int | None:
        """``env_method("seed")`` of env ``i``: its seed at the next ``reset()``."""
        self._seeds[i] = check_seed(seed)
        return self._seeds[i]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
