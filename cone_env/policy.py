"""One policy protocol for scripted, baseline and learned policies (SPEC section 4).

A policy maps a batch of its own role's observations ``(n, 7)`` to velocity
commands ``(n, 2)``. It is told the batch size and per-row seeds at ``reset``;
it sees nothing but its observations and the public :class:`GameParams`.

With the game options of several attackers (``max_active > 1``) or a sensing
defender (``rho_d < inf``), :meth:`Policy.act` takes the role's wider observation
and, for a policy that plays one attacker at a time (all of ours), focuses it
(:class:`Focus`): an attacker row keeps its first 7 entries; a defender row
becomes the 7-vector of its target, the most urgent attacker it sees (nearest the
target centre), kept until its engagement ends or it is lost from sight.

Names and model files become policies in :mod:`cone_env.registry`, the layer
above the policies (``make_policy``).
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numba import njit

from cone_env.core import OBS_DIM, as_real_actions, attacker_obs_dim, defender_obs_dim
from cone_env.geometry import unit_rows
from cone_env.params import GameParams

__all__ = [
    "ROLES",
    "Focus",
    "ObsView",
    "Policy",
    "SB3Adapter",
    "engagement_index",
    "engagement_of",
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


class Focus:
    """The defender's target per row among the attackers it sees, as the 7-vector of
    the paper's game (own position, the target's position, seen, its time, remaining).

    A row keeps its target while the target stays seen and its engagement goes on (its
    time does not go back); otherwise it takes the seen attacker nearest the target
    centre, the one with the least time to breach (before sensing, attackers move
    radially at one speed). ``changed`` marks the rows whose target is new this step.
    """

    def __init__(self, max_active: int) -> None:
        self.m = max_active
        self.reset(0)

    def reset(self, n: int) -> None:
        self.target = np.full(n, -1, dtype=np.int64)
        self.t_last = np.zeros(n)
        self.changed = np.zeros(n, dtype=bool)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        n, m = len(obs), self.m
        if len(self.target) != n:
            self.reset(n)
        slots = obs[:, 2 : 2 + 4 * m].reshape(n, m, 4)
        seen = slots[:, :, 2] > 0.5
        rows = np.arange(n)
        cur = self.target
        keep = cur >= 0
        tq = np.where(keep, cur, 0)
        keep &= seen[rows, tq] & (slots[rows, tq, 3] >= self.t_last)
        r2 = np.where(seen, slots[:, :, 0] ** 2 + slots[:, :, 1] ** 2, np.inf)
        best = np.argmin(r2, axis=1)
        new = np.where(seen.any(axis=1), best, -1)
        target = np.where(keep, cur, new)
        self.changed = ~keep & (target >= 0)  # (a new attacker may take the same slot)
        self.target = target
        out = np.zeros((n, OBS_DIM), dtype=obs.dtype)
        out[:, 0:2] = obs[:, 0:2]
        on = target >= 0
        pick = slots[rows, np.where(on, target, 0)]
        out[:, 2:6] = np.where(on[:, None], pick, 0.0)
        out[:, 6] = obs[:, -1]
        self.t_last = np.where(on, out[:, 5], 0.0)
        return out


@njit(cache=True)
def engagement_of(remaining: float, n: int) -> int:
    """Index of the current engagement from a row's "attackers remaining" entry
    (``remaining``, observation column 6) in an episode of ``n``; clamped to it."""
    return np.int64(min(max(n - np.rint(remaining * n), 0.0), n - 1.0))


@njit(cache=True)
def _engagement_rows(obs: np.ndarray, n: int, out: np.ndarray) -> None:
    for i in range(obs.shape[0]):
        out[i] = engagement_of(obs[i, 6], n)


def engagement_index(obs: np.ndarray, num_attackers: int) -> np.ndarray:
    """Index of the current engagement of each row (:func:`engagement_of` over the rows
    of the observations)."""
    o = np.ascontiguousarray(obs, dtype=np.float64)
    out = np.empty(o.shape[0], dtype=np.int64)
    _engagement_rows(o, int(num_attackers), out)
    return out


def policy_seeds(game_seeds: Sequence[int], role: str, slots: int = 1) -> list[int]:
    """Per-row policy seeds derived from per-game seeds, so that row ``i`` of a
    batched run and a single run with ``game_seeds[i]`` draw the same numbers; with
    several attacker ``slots``, one per slot row (slot-major, the core's order)."""
    k = ROLES.index(role) + 1
    return [
        int(np.random.SeedSequence([int(s), k, *([q] if q else [])]).generate_state(1)[0])
        for q in range(slots)
        for s in game_seeds
    ]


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
        m = params.max_active
        self.obs_dim = defender_obs_dim(m) if role == "defender" else attacker_obs_dim(m)
        """The width of the observations :meth:`act` takes (7 in the paper's game)."""
        # a defender that may not see every attacker plays a focused 7-vector
        self._focus = (
            Focus(m) if role == "defender" and (m > 1 or params.rho_d < np.inf) else None
        )

    def reset(self, batch_size: int, seeds: Sequence[int | None] | None = None) -> None:
        """Prepare for a batch of ``batch_size`` rows (``seeds``: one per row)."""
        if seeds is not None and len(seeds) != batch_size:
            raise ValueError(f"seeds must have {batch_size} entries, got {len(seeds)}")
        self.batch_size = batch_size
        if self._focus is not None:
            self._focus.reset(batch_size)

    def reset_rows(self, rows: np.ndarray, seeds: Sequence[int | None]) -> None:
        """Rows ``rows`` start new episodes (vector envs reset games one by one).

        Policies whose state is keyed on the engagement need nothing here; ones
        with per-row random streams reseed them.
        """
        return None

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Velocity commands ``(n, 2)`` (fractions of max speed) for observations
        ``(n, obs_dim)`` (7 in the paper's game; see the module docstring for the rest)."""
        obs = np.asarray(obs)
        d = self.obs_dim
        if obs.ndim != 2 or obs.shape[1] != d:
            raise ValueError(f"{self.name}: observations must have shape (n, {d}), got {obs.shape}")
        if obs.shape[0] != self.batch_size:
            self.reset(obs.shape[0])
        if d == OBS_DIM and self._focus is None:
            return self._act(obs)
        if self._focus is None:  # an attacker slot: its own 7 entries
            return self._act(obs[:, :OBS_DIM])
        focused = self._focus(obs)
        if self._focus.changed.any():
            self._retarget(np.flatnonzero(self._focus.changed), focused)
        return self._act(focused)

    def _retarget(self, rows: np.ndarray, obs: np.ndarray) -> None:
        """Rows ``rows`` took a new target this step (``obs``: the focused 7-vectors);
        a stateful defender may start its engagement with it here."""
        return None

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
