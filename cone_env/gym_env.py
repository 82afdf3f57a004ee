"""Single-agent Gymnasium views of the game: one role learns, a policy plays the other.

:class:`RoleGame` is the batched logic (learner's observations and rewards, the
scripted or trained opponent, episode ends); :class:`SingleAgentEnv` is its
Gymnasium glue with a batch of one and :class:`cone_env.vec_env.ConeVecEnv` its
SB3 ``VecEnv`` glue with a batch of many.

Registered on ``import cone_env`` as ``cone_env/Defender-v0`` and
``cone_env/Attacker-v0``. Keyword arguments: ``opponent`` (a policy name or SB3
model path, default ``"analytic"``), ``params`` and/or any :class:`GameParams`
field (e.g. ``num_attackers=10``), ``max_episode_steps`` (None: episodes end
only when all attackers have played), ``render_mode``.

Episodes *terminate* when the last attacker's engagement ends and are
*truncated* by ``max_episode_steps``. An engagement that times out is part of
the game (outcome "timeout", reward 0), not a truncation.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cone_env.core import EVENT_NAMES, OBS_DIM, BatchGame, StepResult, obs_bounds
from cone_env.params import GameParams
from cone_env.policy import ROLES, Policy, make_policy, policy_seeds

__all__ = ["AttackerEnv", "DefenderEnv", "RoleGame", "SingleAgentEnv", "register_envs"]


def _params(params: GameParams | None, overrides: dict[str, Any]) -> GameParams:
    base = params if params is not None else GameParams()
    return base.replace(**overrides) if overrides else base


class RoleGame:
    """A batch of games seen by one role, the other played by ``opponent``.

    Rewards are the zero-sum capture reward of the learner's role: +1 (defender)
    or -1 (attacker) per capture, 0 otherwise.
    """

    def __init__(
        self,
        role: str,
        opponent: str | Policy,
        params: GameParams,
        batch_size: int,
        max_episode_steps: int | None = None,
    ) -> None:
        if role not in ROLES:
            raise ValueError(f"role must be one of {ROLES}, got {role!r}")
        if max_episode_steps is not None and (
            isinstance(max_episode_steps, bool)
            or not isinstance(max_episode_steps, (int, np.integer))
            or max_episode_steps < 1
        ):
            raise ValueError(
                f"max_episode_steps must be None or an integer >= 1, got {max_episode_steps!r}"
            )
        self.role = role
        self.other = ROLES[1 - ROLES.index(role)]
        self.params = params
        self.game = BatchGame(params, batch_size)
        self.opponent = make_policy(opponent, self.other, params)
        self.opponent.reset(batch_size)
        self.max_episode_steps = max_episode_steps
        self._sign = 1.0 if role == "defender" else -1.0
        self._own = ROLES.index(role)

    @property
    def batch_size(self) -> int:
        return self.game.batch_size

    def reset(self, seeds: Sequence[int | None], mask: np.ndarray | None = None) -> np.ndarray:
        """Reset the games in ``mask`` (all by default); returns all learner observations."""
        self.game.reset(list(seeds), mask)
        rows = np.arange(self.batch_size) if mask is None else np.flatnonzero(mask)
        opp_seeds = [None if s is None else policy_seeds([int(s)], self.other)[0] for s in seeds]
        self.opponent.reset_rows(rows, opp_seeds)
        return self.observe()

    def observe(self) -> np.ndarray:
        return self.game.observe()[self._own]

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, StepResult]:
        """One step of every game: (obs, reward, terminated, truncated, core result)."""
        obs = self.game.observe()
        opp = self.opponent.act(obs[1 - self._own])
        actions = np.asarray(actions, dtype=np.float64).reshape(self.batch_size, 2)
        u_d, u_a = (actions, opp) if self._own == 0 else (opp, actions)
        res = self.game.step(u_d, u_a)
        reward = self._sign * res.reward
        terminated = res.terminated
        if self.max_episode_steps is None:
            truncated = np.zeros(self.batch_size, dtype=bool)
        else:
            truncated = ~terminated & ~self.game.done & (self.game.steps >= self.max_episode_steps)
        return self.observe(), reward, terminated, truncated, res

    def info(self, i: int, event: int | None) -> dict[str, Any]:
        return {"event": None if not event else EVENT_NAMES[event], **self.game.running_counts(i)}


class SingleAgentEnv(gym.Env):
    """One role of the game as a Gymnasium env (see the module docstring)."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"], "render_fps": 30}
    role: ClassVar[str] = "defender"

    def __init__(
        self,
        opponent: str | Policy = "analytic",
        params: GameParams | None = None,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        super().__init__()
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        self.params = _params(params, overrides)
        self.opponent_spec = opponent if isinstance(opponent, str) else opponent.name
        self.core = RoleGame(self.role, opponent, self.params, 1, max_episode_steps)
        low, high = obs_bounds()
        self.observation_space = spaces.Box(low, high, (OBS_DIM,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.render_mode = render_mode
        self._renderer: Any = None
        if render_mode is not None:
            from cone_env.render import Renderer

            self._renderer = Renderer(self.params, render_mode, self.metadata["render_fps"])

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        # the game's own generator is seeded from Gymnasium's, so reset(seed) fixes
        # the episode and later unseeded resets continue reproducibly
        game_seed = int(self.np_random.integers(2**63 - 1))
        obs = self.core.reset([game_seed])
        if self._renderer is not None:
            self._renderer.reset(self.core.game)
        return obs[0], self.core.info(0, None)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self.core.game.started:
            raise RuntimeError("step() called before reset()")
        if self.core.game.done[0]:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"{self.role} action must have shape (2,), got {a.shape}")
        obs, reward, term, trunc, res = self.core.step(a[None])
        if self._renderer is not None:
            self._renderer.record(self.core.game, res)
            if self.render_mode == "human":
                self.render()
        info = self.core.info(0, int(res.event[0]))
        return obs[0], float(reward[0]), bool(term[0]), bool(trunc[0]), info

    def render(self) -> np.ndarray | None:
        if self._renderer is None:
            gym.logger.warn("You are calling render() without specifying render_mode.")
            return None
        return self._renderer.render(self.core.game)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()


class DefenderEnv(SingleAgentEnv):
    """``cone_env/Defender-v0``: learn the defender; the attacker is ``opponent``."""

    role: ClassVar[str] = "defender"


class AttackerEnv(SingleAgentEnv):
    """``cone_env/Attacker-v0``: learn the attacker; the defender is ``opponent``."""

    role: ClassVar[str] = "attacker"


def register_envs() -> None:
    """Register the Gymnasium IDs (Gymnasium 1.x ignores entry points)."""
    ids = (("cone_env/Defender-v0", "DefenderEnv"), ("cone_env/Attacker-v0", "AttackerEnv"))
    for env_id, cls in ids:
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=f"cone_env.gym_env:{cls}")
