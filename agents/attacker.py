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

from cone_env.geometry import apollonius_circle, dot2
from cone_env.params import GameParams
from cone_env.policy import Policy, engagement_index
from cone_env.theory import capture_point, capture_table
from cone_env.theory._util import sector_max_radius, target_distance
from cone_env.theory.capture import table_point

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
def step_rows(
    o: np.ndarray,
    decided: bool,
    k: np.ndarray,
    const: tuple[float, float, float],
    state: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    out: np.ndarray,
) -> int:
    """One step of every row (``const``: steps per unit time, ``r_out``, ``nu dt``):
    unless ``decided`` (the step's decisions were taken), start the new engagements
    (:func:`start_engagements`) and return, without commands, how many rows must decide
    first; else the piecewise-constant commands ``cmd`` into ``out`` (a row holding a
    capture point slows down within a step of it, which it cannot be before ``k_near``)
    and 0."""
    spu, r_out, step = const
    mode, goal, cmd, k_near = state
    if not decided:
        n_decide = start_engagements(o, spu, r_out, mode, k_near, cmd, k)
        if n_decide:
            return n_decide
    for i in range(o.shape[0]):
        f = 1.0
        if k[i] >= k_near[i] and mode[i] == CAPTURE:
            gx, gy = goal[i, 0] - o[i, 0] * r_out, goal[i, 1] - o[i, 1] * r_out
            f = min(math.sqrt(gx * gx + gy * gy) / step, 1.0)
        out[i, 0], out[i, 1] = cmd[i, 0] * f, cmd[i, 1] * f
    return 0


_DecideConst = tuple[float, float, float, float, float, float, float, float, float, float]
"""``r0, r_out, rho_a, phi, nu, tol, capture_radius, |x_C| and r_C of a tangent AC, and
the tolerance of that test`` (see AnalyticAttacker.__init__)."""


@njit(cache=True)
def _nearest_target_point(cx: float, cy: float, ang: float, r0: float,
                          phi: float) -> tuple[float, float]:
    """Nearest point of the target R_T to the point ``c`` (at angle ``ang``) outside it."""
    bx = by = bd = math.inf
    if abs(ang) <= phi:
        bx, by = r0 * math.cos(ang), r0 * math.sin(ang)
        bd = math.sqrt((cx - bx) * (cx - bx) + (cy - by) * (cy - by))
    for sgn in (1.0, -1.0):
        wx, wy = math.cos(sgn * phi), math.sin(sgn * phi)
        s = min(max(cx * wx + cy * wy, 0.0), r0)
        qx, qy = s * wx, s * wy
        d = math.sqrt((cx - qx) * (cx - qx) + (cy - qy) * (cy - qy))
        if d < bd:
            bx, by, bd = qx, qy, d
    return bx, by


@njit(cache=True)
def _nearest_outer_point(ang: float, r_out: float, rho_a: float,
                         phi: float) -> tuple[float, float]:
    """Nearest point of the outer arc to a point at angle ``ang``, aimed ``rho_a``
    beyond it so that the straight run crosses the arc."""
    a = min(max(ang, -phi), phi)
    return (r_out + rho_a) * math.cos(a), (r_out + rho_a) * math.sin(a)


@njit(cache=True)
def _wins_race(gx: float, gy: float, xax: float, xay: float, xdx: float, xdy: float,
               nu: float, capture_radius: float) -> bool:
    """The attacker reaches ``g`` ahead of the defender's capture disc."""
    ax, ay, dx, dy = gx - xax, gy - xay, gx - xdx, gy - xdy
    return math.sqrt(dx * dx + dy * dy) - math.sqrt(ax * ax + ay * ay) / nu > capture_radius


@njit(cache=True)
def _table_capture_point(cx: float, cy: float, r: float, ang: float, table: np.ndarray,
                         const: _DecideConst) -> tuple[bool, float, float]:
    """eq. capture_point of a (near-)tangent AC (centre ``c`` at angle ``ang``, radius
    ``r``), which is what the analytic defender offers, read from the tangent-AC table
    (the same argmin up to its resolution): ``(found, x, y)``; other ACs are not found."""
    phi, c_tan, r_tan, tol = const[3], const[7], const[8], const[9]
    cn = math.sqrt(cx * cx + cy * cy)
    if abs(cn - c_tan) < tol and abs(r - r_tan) < tol:
        gx, gy = table_point(ang, table, phi)
        return True, gx, gy
    return False, 0.0, 0.0


@njit(cache=True)
def table_points(c: np.ndarray, r: np.ndarray, ang: np.ndarray, table: np.ndarray,
                 const: _DecideConst, out: np.ndarray, search: np.ndarray) -> int:
    """:func:`_table_capture_point` over rows; ``search`` marks the rows it does not
    find. Returns their number."""
    n_search = 0
    for i in range(c.shape[0]):
        found, out[i, 0], out[i, 1] = _table_capture_point(c[i, 0], c[i, 1], r[i], ang[i],
                                                           table, const)
        search[i] = not found
        n_search += not found
    return n_search


@njit(cache=True)
def decide_rows(
    xa: np.ndarray,
    xd: np.ndarray,
    c: np.ndarray,
    r: np.ndarray,
    ang: np.ndarray,
    table: np.ndarray,
    const: _DecideConst,
    aware: bool,
    own_points: bool,
    mode: np.ndarray,
    goal: np.ndarray,
    search: np.ndarray,
) -> int:
    """Each row's decision at sensing from its AC (centre ``c`` at angle ``ang``, radius
    ``r``): breach where the AC crosses the target by ``tol``, else evade where it
    crosses the outer arc, else capture (``capture_aware``: breach or evade only where
    the race is won by the capture radius). ``search`` marks the capture rows whose
    point is not in the table (every capture row with ``own_points``). Returns their
    number."""
    r0, r_out, rho_a, phi, nu, tol, cap_r = const[:7]
    # the exact tests only where cheap bounds leave the answer open (the target lies
    # in the disc of radius r0, the AC within |c| + r of the apex); the margin is far
    # above rounding, so the answers are the exact tests' own
    margin = 1e-9 * r_out
    n_search = 0
    for i in range(xa.shape[0]):
        cx, cy, ri = c[i, 0], c[i, 1], r[i]
        cn = math.sqrt(cx * cx + cy * cy)
        gx = gy = 0.0
        breach = evade = False
        if cn - r0 <= ri - tol + margin:
            breach = target_distance(cx, cy, abs(ang[i]), r0, phi) < ri - tol
            if breach:
                gx, gy = _nearest_target_point(cx, cy, ang[i], r0, phi)
                if aware:
                    breach = _wins_race(gx, gy, xa[i, 0], xa[i, 1], xd[i, 0], xd[i, 1], nu,
                                        cap_r)
        if not breach and cn + ri >= r_out + tol - margin:
            evade = sector_max_radius(cx, cy, abs(ang[i]), ri, phi) > r_out + tol
            if evade:
                gx, gy = _nearest_outer_point(ang[i], r_out, rho_a, phi)
                if aware:  # the race is to the arc itself, not to the aim point beyond it
                    f = r_out / (r_out + rho_a)
                    evade = _wins_race(gx * f, gy * f, xa[i, 0], xa[i, 1], xd[i, 0], xd[i, 1],
                                       nu, cap_r)
        search[i] = False
        if breach:
            mode[i] = BREACH
        elif evade:
            mode[i] = EVADE
        else:
            mode[i] = CAPTURE
            found = False
            if not own_points:
                found, gx, gy = _table_capture_point(cx, cy, ri, ang[i], table, const)
            search[i] = not found
            n_search += not found
        goal[i, 0], goal[i, 1] = gx, gy
    return n_search


@njit(cache=True)
def commit_decisions(
    rows: np.ndarray,
    xa: np.ndarray,
    goal: np.ndarray,
    mode: np.ndarray,
    eng: np.ndarray,
    k: np.ndarray,
    step: float,
    margin: float,
    state: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    logs: tuple[np.ndarray, np.ndarray],
) -> None:
    """The rows take their decisions: straight to the goal; a row holding a capture
    point may be within a step of it from ``k_near`` on (it closes on the goal by at
    most ``step = nu dt`` a step, and its observed position is off by float32 rounding,
    far below ``margin``)."""
    all_mode, all_goal, cmd, k_near = state
    log_mode, log_goal = logs
    for m in range(rows.shape[0]):
        i, e = rows[m], eng[m]
        gx, gy = goal[m, 0], goal[m, 1]
        all_mode[i] = mode[m]
        all_goal[i, 0], all_goal[i, 1] = gx, gy
        tx, ty = gx - xa[m, 0], gy - xa[m, 1]
        dist = math.sqrt(tx * tx + ty * ty)
        u = max(dist, 1e-300)
        cmd[i, 0], cmd[i, 1] = tx / u, ty / u
        k_near[i] = k[m] + np.floor((dist - margin) / step) if mode[m] == CAPTURE else np.inf
        log_mode[i, e] = mode[m]
        log_goal[i, e, 0], log_goal[i, e, 1] = gx, gy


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
        p = params
        self._const = (
            p.r0, p.r_out, p.rho_a, p.phi, p.nu, self.tol, p.capture_radius,
            p.r0 + p.ac_radius, p.ac_radius, 1e-3 * p.rho_a,
        )
        self._step_const = (self._steps_per_unit_time, p.r_out, p.nu * p.dt)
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
        self._state = (self.mode, self.goal, self.cmd, self.k_near)  # (compiled views)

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
        k, out = np.empty(len(o)), np.empty((len(o), 2))
        if step_rows(o, False, k, self._step_const, self._state, out):
            rows = ((self.mode == RADIAL) & (o[:, 4] > 0.5)).nonzero()[0]
            o_r = o.take(rows, 0)
            eng = engagement_index(o_r, p.num_attackers)
            self._decide(rows, o_r[:, 0:2] * p.r_out, o_r[:, 2:4] * p.r_out, eng, k[rows])
            step_rows(o, True, k, self._step_const, self._state, out)
        return out

    def _decide(
        self, rows: np.ndarray, xa: np.ndarray, xd: np.ndarray, eng: np.ndarray, k: np.ndarray
    ) -> None:
        """Rows ``rows`` (attacker at ``xa``, defender at ``xd``, engagement ``eng``, step
        ``k``) decide at sensing (:func:`decide_rows`)."""
        p = self.params
        xa, xd = np.ascontiguousarray(xa, np.float64), np.ascontiguousarray(xd, np.float64)
        c, r = apollonius_circle(xa, xd, p.nu)
        ang = np.arctan2(c[:, 1], c[:, 0])  # numpy's atan2: the goal points' bits as before
        n = len(rows)
        mode, goal, search = np.empty(n, np.int8), np.empty((n, 2)), np.empty(n, bool)
        own = type(self)._capture_points is not AnalyticAttacker._capture_points
        if decide_rows(xa, xd, c, r, ang, self._table.packed, self._const, self.capture_aware,
                       own, mode, goal, search):
            s = np.flatnonzero(search)
            cs = c[s]
            goal[s] = self._capture_points(cs, r[s], np.sqrt(dot2(cs, cs)))
        commit_decisions(np.asarray(rows, np.int64), xa, goal, mode, np.asarray(eng, np.int64),
                         np.asarray(k, np.float64), p.nu * p.dt, 1e-6 * p.r_out,
                         self._state, (self.log_mode, self.log_goal))

    def _capture_points(self, c: np.ndarray, r: np.ndarray, cn: np.ndarray) -> np.ndarray:
        """eq. capture_point for each AC (centre ``c`` at distance ``cn`` from the apex,
        radius ``r``): a (near-)tangent AC from the table (:func:`table_points`), any
        other searched (:func:`~cone_env.theory.capture_point`)."""
        c = np.ascontiguousarray(c, np.float64)
        out, search = np.empty_like(c), np.empty(len(c), bool)
        ang = np.arctan2(c[:, 1], c[:, 0])
        if table_points(c, np.asarray(r, np.float64), ang, self._table.packed, self._const,
                        out, search):
            s = np.flatnonzero(search)
            out[s], _ = capture_point(self.params, c[s], r[s])
        return out

    def compiled_parts(self) -> tuple[object, ...]:
        """What :mod:`cone_env.fastplay`'s compiled loop passes the compiled functions for
        this policy, as :meth:`_act` and :meth:`_decide` pass them (constants, state, the
        tangent-AC table, whether :meth:`_capture_points` is a subclass's own, logs)."""
        p = self.params
        own = type(self)._capture_points is not AnalyticAttacker._capture_points
        return (self._step_const, self._state, self._table.packed, self._const,
                self.capture_aware, own, p.nu * p.dt, 1e-6 * p.r_out,
                (self.log_mode, self.log_goal))
