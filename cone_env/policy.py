"""One policy protocol for scripted, baseline and learned policies (SPEC section 4).

A policy maps a batch of its own role's observations ``(n, 7)`` to velocity
commands ``(n, 2)``. It is told the batch size and per-row seeds at ``reset``;
it sees nothing but its observations and the public :class:`GameParams`.

Names and model files become policies in :mod:`cone_env.registry`, the layer
above the policies (``make_policy``).
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from cone_env.core import as_real_actions
from cone_env.geometry import unit_rows
from cone_env.params import GameParams

__all__ = [
    "ROLES",
    "ObsView",
    "Policy",
    "SB3Adapter",
    "engagement_index",
    "policy_seeds",
    "radial_until_sensed",
]

ROLES = ("defender", "attacker")


@dataclass(frozen=True)
class ObsView:
    """A batch of observations decoded into world units (see the observation table).

    For the defender, ``other`` is the attacker; for the attacker, ``other`` is the
    defender when ``visible`` (sensed) and zero otherwise.
    """

    own: np.ndarray
    """(n, 2) own position."""
    other: np.ndarray
    """(n, 2) the other player's position (zero when not visible)."""
    visible: np.ndarray
    """(n,) bool: defender: an attacker is active; attacker: the defender is sensed."""
    t: np.ndarray
    """(n,) time since the current engagement started."""
    remaining: np.ndarray
    """(n,) attackers remaining, the active one included."""

    @classmethod
    def decode(cls, obs: np.ndarray, params: GameParams) -> ObsView:
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != 7:
            raise ValueError(f"observations must have shape (n, 7), got {obs.shape}")
        r = params.r_out
        return cls(
            own=obs[:, 0:2] * r,
            other=obs[:, 2:4] * r,
            visible=obs[:, 4] > 0.5,
            # round to the step grid: float32 cannot hold t exactly
            t=np.rint(obs[:, 5] * params.max_engagement_time / params.dt) * params.dt,
            remaining=np.rint(obs[:, 6] * params.num_attackers),
        )


def engagement_index(obs: np.ndarray, num_attackers: int) -> np.ndarray:
    """Index of the current engagement of each row, read from the observations'
    "attackers remaining" entry (column 6); clamped to the episode."""
    n = num_attackers
    # np.minimum/np.maximum rather than np.clip: the same values, less overhead
    return np.minimum(np.maximum(n - np.rint(obs[:, 6] * n), 0), n - 1).astype(np.int64)


def policy_seeds(game_seeds: Sequence[int], role: str) -> list[int]:
    """Per-row policy seeds derived from per-game seeds, so that row ``i`` of a
    batched run and a single run with ``game_seeds[i]`` draw the same numbers."""
    k = ROLES.index(role) + 1
    return [int(np.random.SeedSequence([int(s), k]).generate_state(1)[0]) for s in game_seeds]


class Policy(abc.ABC):
    """Batched policy: ``act(obs (n, 7)) -> actions (n, 2)`` for one role.

    Subclasses set ``roles`` (the roles they can play) and implement ``_act``.
    Stateful policies reset their state in ``reset`` and must treat an
    observation whose engagement time is 0 as the start of a new engagement (a
    new episode always starts with one), so they need no other episode signal.
    """

    roles: ClassVar[tuple[str, ...]] = ROLES
    name: ClassVar[str] = "policy"
    fork_safe: ClassVar[bool] = True
    """May be copied into forked worker processes (``evaluate(workers="auto")``)."""

    def __init__(self, params: GameParams, role: str) -> None:
        if role not in ROLES:
            raise ValueError(f"role must be one of {ROLES}, got {role!r}")
        if role not in self.roles:
            raise ValueError(f"policy {self.name!r} plays {' or '.join(self.roles)}, not {role}")
        self.params = params
        self.role = role
        self.batch_size = 0

    def reset(self, batch_size: int, seeds: Sequence[int | None] | None = None) -> None:
        """Prepare for a batch of ``batch_size`` games (``seeds``: one per row)."""
        if seeds is not None and len(seeds) != batch_size:
            raise ValueError(f"seeds must have {batch_size} entries, got {len(seeds)}")
        self.batch_size = batch_size

    def reset_rows(self, rows: np.ndarray, seeds: Sequence[int | None]) -> None:
        """Rows ``rows`` start new episodes (vector envs reset games one by one).

        Policies whose state is keyed on the engagement need nothing here; ones
        with per-row random streams reseed them.
        """
        return None

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Velocity commands ``(n, 2)`` (fractions of max speed) for observations ``(n, 7)``."""
        obs = np.asarray(obs)
        if obs.ndim != 2 or obs.shape[1] != 7:
            raise ValueError(f"{self.name}: observations must have shape (n, 7), got {obs.shape}")
        if obs.shape[0] != self.batch_size:
            self.reset(obs.shape[0])
        return self._act(obs)

    @abc.abstractmethod
    def _act(self, obs: np.ndarray) -> np.ndarray: ...

    def view(self, obs: np.ndarray) -> ObsView:
        return ObsView.decode(obs, self.params)


class SB3Adapter:
    """Gives a :class:`Policy` Stable-Baselines3's ``predict`` signature."""

    def __init__(self, policy: Policy) -> None:
        self.policy = policy

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        actions = self.policy.act(obs[None] if single else obs).astype(np.float32)
        return (actions[0] if single else actions), state


def radial_until_sensed(obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Attacker commands with every row that does not sense the defender (obs column 4)
    replaced by full speed toward the target centre: the paper's rule for an attacker
    without information (Section II-B, "moves radially toward the target center until
    they sense the defender"). ``obs``: (n, 7) attacker observations; ``actions``: (n, 2)."""
    obs = np.asarray(obs, dtype=np.float64)
    n = len(obs)
    # checked before any row is replaced: a NaN command must raise whether or not the
    # attacker senses the defender (the core would see only the replaced rows)
    out = as_real_actions(actions, (n, 2), "attacker action")
    blind = obs[:, 4] < 0.5
    if blind.any():
        own = obs[blind, 0:2]
        out[blind] = -unit_rows(own)
    return out
