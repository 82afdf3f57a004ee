"""Simple reference policies: the paper's "Algorithm Comparison" baselines and more."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import ClassVar

import numpy as np
from numba import njit

from cone_env.geometry import unit_xy
from cone_env.policy import Policy

__all__ = [
    "CenterDefender",
    "PureEvaderAttacker",
    "PurePursuitDefender",
    "RadialAttacker",
    "RandomPolicy",
    "center_rows",
    "evader_rows",
    "pursuit_rows",
    "radial_rows",
]


# The laws, each a compiled function of rows of observations (float64 7-vectors; ``r``:
# R_out, to world units): the policies' _act and the evaluator's compiled loop
# (cone_env.fastplay) both run them.
@njit(cache=True)
def pursuit_rows(o: np.ndarray, r: float, out: np.ndarray) -> None:
    """Pure pursuit: straight at the attacker while one is active, else still."""
    for i in range(o.shape[0]):
        ux, uy = unit_xy(o[i, 2] * r - o[i, 0] * r, o[i, 3] * r - o[i, 1] * r)
        seen = 1.0 if o[i, 4] > 0.5 else 0.0
        out[i, 0], out[i, 1] = ux * seen, uy * seen


@njit(cache=True)
def center_rows(o: np.ndarray, r: float, dt: float, out: np.ndarray) -> None:
    """To the target centre at full speed, slowing on the last step to stop on it."""
    for i in range(o.shape[0]):
        ox, oy = o[i, 0] * r, o[i, 1] * r
        speed = min(math.sqrt(ox * ox + oy * oy) / dt, 1.0)
        ux, uy = unit_xy(-ox, -oy)
        out[i, 0], out[i, 1] = ux * speed, uy * speed


@njit(cache=True)
def radial_rows(o: np.ndarray, r: float, out: np.ndarray) -> None:
    """Straight toward the target centre at full speed."""
    for i in range(o.shape[0]):
        out[i, 0], out[i, 1] = unit_xy(-o[i, 0] * r, -o[i, 1] * r)


@njit(cache=True)
def evader_rows(o: np.ndarray, r: float, out: np.ndarray) -> None:
    """Toward the target centre until the defender is sensed, then straight away from it."""
    for i in range(o.shape[0]):
        ox, oy = o[i, 0] * r, o[i, 1] * r
        if o[i, 4] > 0.5:
            out[i, 0], out[i, 1] = unit_xy(ox - o[i, 2] * r, oy - o[i, 3] * r)
        else:
            out[i, 0], out[i, 1] = unit_xy(-ox, -oy)


def _commands(law: Callable[..., None], obs: np.ndarray, *args: float) -> np.ndarray:
    """``law`` run over the rows of ``obs``: the commands, (n, 2)."""
    o = np.ascontiguousarray(obs, dtype=np.float64)
    out = np.empty((o.shape[0], 2))
    law(o, *args, out)
    return out


class PurePursuitDefender(Policy):
    """Pure pursuer: always moves straight at the attacker's current position
    (paper, "Algorithm Comparison")."""

    roles: ClassVar[tuple[str, ...]] = ("defender",)
    name: ClassVar[str] = "pure-pursuit"

    def _act(self, obs: np.ndarray) -> np.ndarray:
        return _commands(pursuit_rows, obs, self.params.r_out)


class PureEvaderAttacker(Policy):
    """Pure evader: toward the target centre until it senses the defender, then
    straight away from the defender's current position (paper, "Algorithm
    Comparison")."""

    roles: ClassVar[tuple[str, ...]] = ("attacker",)
    name: ClassVar[str] = "pure-evader"

    def _act(self, obs: np.ndarray) -> np.ndarray:
        return _commands(evader_rows, obs, self.params.r_out)


class RadialAttacker(Policy):
    """Straight toward the target centre at full speed, whatever it senses."""

    roles: ClassVar[tuple[str, ...]] = ("attacker",)
    name: ClassVar[str] = "radial"

    def _act(self, obs: np.ndarray) -> np.ndarray:
        return _commands(radial_rows, obs, self.params.r_out)


class CenterDefender(Policy):
    """Goes to the target centre and waits there."""

    roles: ClassVar[tuple[str, ...]] = ("defender",)
    name: ClassVar[str] = "center"

    def _act(self, obs: np.ndarray) -> np.ndarray:
        return _commands(center_rows, obs, self.params.r_out, self.params.dt)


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
