"""Simple reference policies: the paper's "Algorithm Comparison" baselines and more."""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import numpy as np

from cone_env.geometry import dot2, unit_rows
from cone_env.policy import Policy

__all__ = [
    "CenterDefender",
    "PureEvaderAttacker",
    "PurePursuitDefender",
    "RadialAttacker",
    "RandomPolicy",
]


class PurePursuitDefender(Policy):
    """Pure pursuer: always moves straight at the attacker's current position
    (paper, "Algorithm Comparison")."""

    roles: ClassVar[tuple[str, ...]] = ("defender",)
    name: ClassVar[str] = "pure-pursuit"

    def _act(self, obs: np.ndarray) -> np.ndarray:
        v = self.view(obs)
        return unit_rows(v.other - v.own) * v.visible[:, None]


class PureEvaderAttacker(Policy):
    """Pure evader: toward the target centre until it senses the defender, then
    straight away from the defender's current position (paper, "Algorithm
    Comparison")."""

    roles: ClassVar[tuple[str, ...]] = ("attacker",)
    name: ClassVar[str] = "pure-evader"

    def _act(self, obs: np.ndarray) -> np.ndarray:
        v = self.view(obs)
        inward = unit_rows(-v.own)
        away = unit_rows(v.own - v.other)
        return np.where(v.visible[:, None], away, inward)


class RadialAttacker(Policy):
    """Straight toward the target centre at full speed, whatever it senses."""

    roles: ClassVar[tuple[str, ...]] = ("attacker",)
    name: ClassVar[str] = "radial"

    def _act(self, obs: np.ndarray) -> np.ndarray:
        return unit_rows(-self.view(obs).own)


class CenterDefender(Policy):
    """Goes to the target centre and waits there."""

    roles: ClassVar[tuple[str, ...]] = ("defender",)
    name: ClassVar[str] = "center"

    def _act(self, obs: np.ndarray) -> np.ndarray:
        own = self.view(obs).own
        r = np.sqrt(dot2(own, own))[:, None]
        # full speed toward the centre, slowing on the last step so as to stop on it
        speed = np.minimum(r / self.params.dt, 1.0)
        return unit_rows(-own) * speed


class RandomPolicy(Policy):
    """Uniform random commands in the action box, for either role.

    Each row has its own generator (seeded at ``reset``), read in blocks for
    speed, so a row's actions depend on nothing but its seed.
    """

    name: ClassVar[str] = "random"
    _BLOCK = 256

    def reset(self, batch_size: int, seeds: Sequence[int | None] | None = None) -> None:
        super().reset(batch_size, seeds)
        seeds = seeds if seeds is not None else [None] * batch_size
        self._rngs = [np.random.default_rng(s) for s in seeds]
        self._buf = np.empty((batch_size, self._BLOCK, 2))
        self._next = np.full(batch_size, self._BLOCK)  # every row draws on first use

    def reset_rows(self, rows: np.ndarray, seeds: Sequence[int | None]) -> None:
        for i, s in zip(rows, seeds, strict=True):
            if s is not None:
                self._rngs[int(i)] = np.random.default_rng(s)
                self._next[int(i)] = self._BLOCK

    def _act(self, obs: np.ndarray) -> np.ndarray:
        for i in np.flatnonzero(self._next >= self._BLOCK):
            self._buf[i] = self._rngs[i].uniform(-1.0, 1.0, (self._BLOCK, 2))
            self._next[i] = 0
        a = self._buf[np.arange(self.batch_size), self._next]
        self._next += 1
        return a
