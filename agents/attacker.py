"""The paper's analytic attacker as a batched, step-by-step policy.

Radial toward the target centre until it senses the defender (paper, Section
II-A). At the first step it senses the defender it builds the Apollonius circle
(eq. AC) of that moment and commits, as the paper's outcome analysis prescribes
(Section Game Analysis):

* the AC meets the target: go straight to a breach point (the target point
  nearest the AC's centre, the deepest one inside the circle);
* else the AC reaches beyond the outer arc: go straight to an evasion point (the
  point of the outer arc nearest the AC's centre) and on out;
* else capture is certain: go straight to the capture point that minimises the
  defender's capture probability of the next attacker (eq. capture_point), and
  wait there.

The attacker sees only its own position, the defender's position while sensed,
the time in the engagement and the attackers remaining. Its behaviour before
sensing does not depend on the defender at all.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import ClassVar

import numpy as np
from cone_env.agents.defender import warn_once
from numba import njit

from cone_env.geometry import apollonius_circle, dot2, put_rows, unit, unit_rows
from cone_env.params import GameParams
from cone_env.policy import Policy, engagement_index
from cone_env.theory import (
    capture_point,
    capture_table,
    capture_table_point,
    distance_to_target,
    max_radius_in_sector,
)

__all__ = ["AnalyticAttacker"]

RADIAL, BREACH, EVADE, CAPTURE = 0, 1, 2, 3
MODE_NAMES = ("radial", "breach", "evade", "capture")


@njit(cache=True)
def start_engagements(
    o: np.ndarray,
    steps_per_unit_time: float,
    r_out: float,
    mode: np.ndarray,
    k_near: np.ndarray,
    cmd: np.ndarray,
    k: np.ndarray,
) -> int:
    """Each row's step in the engagement into ``k`` (the float32 time column read back);
    rows at a new engagement go radial toward the centre. Returns how many rows must
    decide now (radial, and sensing the defender)."""
    n_decide = 0
    for i in range(o.shape[0]):
        k[i] = np.rint(o[i, 5] * steps_per_unit_time)
        if k[i] == 0:
            mode[i] = RADIAL
            k_near[i] = np.inf
            x, y = o[i, 0] * r_out, o[i, 1] * r_out
            m = max(math.sqrt(x * x + y * y), 1e-300)
            cmd[i, 0], cmd[i, 1] = -(x / m), -(y / m)
        if mode[i] == RADIAL and o[i, 4] > 0.5:
            n_decide += 1
    return n_decide


@njit(cache=True)
def commands(
    o: np.ndarray,
    k: np.ndarray,
    r_out: float,
    step: float,
    mode: np.ndarray,
    k_near: np.ndarray,
    goal: np.ndarray,
    cmd: np.ndarray,
    out: np.ndarray,
) -> None:
    """The piecewise-constant commands ``cmd``; a row holding a capture point slows down
    within a step (``step = nu dt``) of it, which it cannot be before ``k_near``."""
    for i in range(o.shape[0]):
        f = 1.0
        if k[i] >= k_near[i] and mode[i] == CAPTURE:
            gx, gy = goal[i, 0] - o[i, 0] * r_out, goal[i, 1] - o[i, 1] * r_out
            f = min(math.sqrt(gx * gx + gy * gy) / step, 1.0)
        out[i, 0], out[i, 1] = cmd[i, 0] * f, cmd[i, 1] * f


class AnalyticAttacker(Policy):
    """The paper's attacker (see the module docstring).

    ``tol``: how far the AC must cross the target or the outer arc to count, a
    guard against reading a tangent circle as crossing because of float32
    observations (default ``1e-6 * (r0 + rho_t)``).

    ``capture_aware`` (default off: the paper's rule): breach or evade only where the
    attacker wins the race to its goal point by more than the capture radius,
    ``|g - x_D| - |g - x_A| / nu > capture_radius``. The paper's AC is the boundary
    of a race to a *point*; with a capture radius the defender catches an attacker
    that wins that race by less, and a defender that parks just inside the target
    (so the first AC the attacker sees crosses the target by a hair) catches the
    paper's attacker on its way to the breach point nearly every time (see
    docs/training.md, "Best responses"). Where the margin is too small the
    attacker plays as if the AC did not reach the target (or the arc).
    """

    roles: ClassVar[tuple[str, ...]] = ("attacker",)
    name: ClassVar[str] = "analytic"

    def __init__(
        self,
        params: GameParams,
        role: str = "attacker",
        tol: float | None = None,
        capture_aware: bool = False,
    ) -> None:
        super().__init__(params, role)
        self.tol = 1e-6 * params.r_out if tol is None else float(tol)
        self.capture_aware = bool(capture_aware)
        if self.capture_aware:
            self.name = "analytic-aware"  # type: ignore[misc]
        self._steps_per_unit_time = params.max_engagement_time / params.dt
        self._table = capture_table(params)  # capture points of the tangent ACs
        warn_once(params, "AnalyticAttacker")
        self.reset(0)

    def reset(self, batch_size: int, seeds: Sequence[int | None] | None = None) -> None:
        super().reset(batch_size, seeds)
        n = self.params.num_attackers
        self.mode = np.zeros(batch_size, dtype=np.int8)
        self.goal = np.zeros((batch_size, 2))
        self.cmd = np.zeros((batch_size, 2))
        # first step at which a row holding a capture point may be within a step of it
        # (inf in the other modes, so the guard needs no mode test)
        self.k_near = np.full(batch_size, np.inf)
        self.log_mode = np.full((batch_size, n), -1, dtype=np.int8)
        self.log_goal = np.zeros((batch_size, n, 2))

    def describe(self) -> dict[str, object]:
        return {"tol": self.tol, "capture_aware": self.capture_aware}

    def engagement_log(self) -> dict[str, np.ndarray]:
        """Per (row, engagement): ``mode`` chosen at sensing (-1: never sensed; else an
        index into ``MODE_NAMES``) and its ``goal`` point."""
        return {"mode": self.log_mode, "goal": self.log_goal}

    def _act(self, obs: np.ndarray) -> np.ndarray:
        # The commands are piecewise constant (radial, then straight to a goal), so
        # they are set at the engagement's start and at the decision, not re-read
        # from the float32 observations every step.
        p = self.params
        o = np.asarray(obs, dtype=np.float64)
        k = np.empty(len(o))
        n_decide = start_engagements(o, self._steps_per_unit_time, p.r_out, self.mode,
                                     self.k_near, self.cmd, k)
        if n_decide:
            rows = ((self.mode == RADIAL) & (o[:, 4] > 0.5)).nonzero()[0]
            # (take and put_rows: numpy's fancy indexing of 2-D rows is several times slower)
            o_r = o.take(rows, 0)
            eng = engagement_index(o_r, p.num_attackers)
            self._decide(rows, o_r[:, 0:2] * p.r_out, o_r[:, 2:4] * p.r_out, eng, k[rows])
        out = np.empty((len(o), 2))
        commands(o, k, p.r_out, p.nu * p.dt, self.mode, self.k_near, self.goal, self.cmd, out)
        return out

    def _decide(
        self, rows: np.ndarray, xa: np.ndarray, xd: np.ndarray, eng: np.ndarray, k: np.ndarray
    ) -> None:
        p = self.params
        c, r = apollonius_circle(xa, xd, p.nu)
        # The exact tests only where cheap bounds leave the answer open (the target
        # lies in the disc of radius r0, the AC within |c| + r of the apex); the margin
        # is far above rounding, so the answers are the exact tests' own.
        cn = np.sqrt(dot2(c, c))
        margin = 1e-9 * p.r_out
        maybe_breach = np.count_nonzero(cn - p.r0 <= r - self.tol + margin)
        maybe_evade = np.count_nonzero(cn + r >= p.r_out + self.tol - margin)
        mode: np.ndarray | int
        if not (maybe_breach or maybe_evade):  # the common case: the defender offers a capture
            mode = CAPTURE
            goal = self._capture_points(c, r, cn)
        else:
            no = np.zeros(len(rows), dtype=bool)
            breach = distance_to_target(p, c) < r - self.tol if maybe_breach else no
            if self.capture_aware and np.count_nonzero(breach):
                breach[breach] = self._wins_race(_nearest_target_point(p, c[breach]),
                                                 xa[breach], xd[breach])
            evade = no
            if maybe_evade:
                evade = ~breach & (max_radius_in_sector(c, r, p.phi) > p.r_out + self.tol)
            if self.capture_aware and np.count_nonzero(evade):
                # the race is to the arc itself, not to the aim point beyond it
                arc = _nearest_outer_point(p, c[evade]) * (p.r_out / (p.r_out + p.rho_a))
                evade[evade] = self._wins_race(arc, xa[evade], xd[evade])
            capture = ~breach & ~evade
            goal = np.zeros((len(rows), 2))
            if np.count_nonzero(breach):
                goal[breach] = _nearest_target_point(p, c[breach])
            if np.count_nonzero(evade):
                goal[evade] = _nearest_outer_point(p, c[evade])
            if np.count_nonzero(capture):
                goal[capture] = self._capture_points(c[capture], r[capture], cn[capture])
            mode = np.where(breach, BREACH, np.where(evade, EVADE, CAPTURE)).astype(np.int8)
        self.mode[rows] = mode
        put_rows(self.goal, rows, goal)
        to_goal = goal - xa
        put_rows(self.cmd, rows, unit_rows(to_goal))
        # it closes on the goal by at most nu dt a step, and its observed position is
        # off by float32 rounding (far below the margin)
        step = p.nu * p.dt
        margin = 1e-6 * p.r_out
        k_near = k + np.floor((np.sqrt(dot2(to_goal, to_goal)) - margin) / step)
        self.k_near[rows] = np.where(mode == CAPTURE, k_near, np.inf)
        self.log_mode[rows, eng] = mode
        self.log_goal[rows, eng] = goal

    def _wins_race(self, goal: np.ndarray, xa: np.ndarray, xd: np.ndarray) -> np.ndarray:
        """Rows whose attacker reaches ``goal`` ahead of the defender's capture disc."""
        ga, gd = goal - xa, goal - xd
        lead = np.sqrt(dot2(gd, gd)) - np.sqrt(dot2(ga, ga)) / self.params.nu
        return lead > self.params.capture_radius

    def _capture_points(self, c: np.ndarray, r: np.ndarray, cn: np.ndarray) -> np.ndarray:
        """eq. capture_point for each AC (centre ``c`` at distance ``cn`` from the apex,
        radius ``r``); a (near-)tangent AC, which is what the analytic defender offers,
        is read from the tangent-AC table (same argmin up to the table's resolution),
        any other is searched."""
        p = self.params
        tol = 1e-3 * p.rho_a
        tangent = (np.abs(cn - (p.r0 + p.ac_radius)) < tol) & (np.abs(r - p.ac_radius) < tol)
        n_tangent = np.count_nonzero(tangent)
        if n_tangent == len(c):  # the common case, without the row picking
            return capture_table_point(self._table, np.arctan2(c[:, 1], c[:, 0]), p.phi)
        out = np.zeros_like(c)
        if n_tangent:
            out[tangent] = capture_table_point(
                self._table, np.arctan2(c[tangent, 1], c[tangent, 0]), p.phi
            )
        out[~tangent], _ = capture_point(p, c[~tangent], r[~tangent])
        return out


def _nearest_target_point(p: GameParams, c: np.ndarray) -> np.ndarray:
    """Nearest point of the target R_T to each point ``c`` outside it."""
    ang = np.arctan2(c[:, 1], c[:, 0])
    inside_angle = np.abs(ang) <= p.phi
    on_arc = p.r0 * unit(ang)
    best = np.where(inside_angle[:, None], on_arc, np.inf)
    best_d = np.where(inside_angle, np.sqrt(dot2(c - on_arc, c - on_arc)), np.inf)
    for sgn in (1.0, -1.0):
        w = unit(np.array(sgn * p.phi))
        s = np.clip(c @ w, 0.0, p.r0)
        q = s[:, None] * w
        d = np.sqrt(dot2(c - q, c - q))
        better = d < best_d
        best = np.where(better[:, None], q, best)
        best_d = np.where(better, d, best_d)
    return best


def _nearest_outer_point(p: GameParams, c: np.ndarray) -> np.ndarray:
    """Nearest point of the outer arc to each point ``c``, aimed a little beyond it so
    that the straight run crosses the arc."""
    ang = np.clip(np.arctan2(c[:, 1], c[:, 0]), -p.phi, p.phi)
    return (p.r_out + p.rho_a) * unit(ang)
