"""The paper's analytic defender as a batched, step-by-step policy.

Per engagement (paper sections Game Analysis to Game Progression):

1. **Plan** at the attacker's arrival by the max-min of eq. stackelberg2 over the
   simplified (tangent) capturable set (``mode="simplified"``), or of eq.
   stackelberg over the full capturable set (``mode="full"``, the slow search).
   Only straight approaches that stay outside the attacker's sensing disc until
   the engagement are candidates (the premise of Lemma 2, lemma:sufficiency,
   checked directly; see docs/theory.md). The candidate engagement times are
   the simulation's step times, so the planned Apollonius circle is exactly
   tangent to the target at a time the simulation visits.
2. **Approach** in a straight line at the constant speed that reaches the
   engagement point at the planned time, aiming each step at the point implied
   by the attacker's *observed* position (identical to the plan against a
   radial attacker, robust against others). In a non-convex cone an approach
   whose straight line would cross the excluded wedge goes through the centre:
   the paper's "Non-Convex Conic Problem" rule, applied to the engagement point
   rather than the attacker's entry angle (the shortest path in the cone).
3. **Pursue** from the first step the attacker senses it (or the planned time)
   with the Apollonius pursuit law of Lemma 1 (eq. pursuit), built on the AC of
   that moment.
4. When nothing is capturable, **restart**: go to the target centre and wait.

The policy sees only its observation (both positions, time in the engagement,
attackers remaining) and the public game parameters.
"""

from __future__ import annotations

import functools
import math
import time
import warnings
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from numba import njit

from cone_env.geometry import apollonius, apollonius_circle, dot2, put_rows, unit, unit_rows
from cone_env.params import GameParams
from cone_env.policy import Policy, engagement_index
from cone_env.theory import stackelberg_full, stackelberg_simplified

__all__ = ["AnalyticDefender"]

IDLE, APPROACH, PURSUE, RESTART = 0, 1, 2, 3
_AIM_INSIDE = 1e-4  # relative depth inside the sensing radius of the engagement point
_WARNED: set[tuple[Any, ...]] = set()


def warn_once(params: GameParams, who: str) -> None:
    """Warn once per game geometry and agent that the paper's assumptions fail."""
    key = (params.r0, params.rho_a, params.rho_t, params.nu, params.phi, who)
    # stacklevel 3: past this function and the agent's __init__, to whoever built it
    if key not in _WARNED and params.warn_if_assumptions_fail(who, stacklevel=3):
        _WARNED.add(key)


def _plan_keywords(p: GameParams) -> dict[str, Any]:
    """The planner's premise and discrete-time slack (:meth:`AnalyticDefender._plan`)."""
    return {
        "unsensed": True,
        # stopping on the centre costs up to a step; an aim a hair inside the sensing
        # circle must not be reached a step early
        "via_centre_slack": p.dt,
        "sense_margin": 2.0 * _AIM_INSIDE * p.rho_a**2 / p.dt,
        # in a non-convex cone, reach by the true shortest path: straight if the
        # segment stays in the cone, else through the centre
        "nonconvex": "geodesic",
    }


@functools.lru_cache(maxsize=64)
def _lost_from_the_centre(params: GameParams) -> tuple[int, int, float]:
    """Of 65 arrival angles spread over [-phi, phi] (walls included), how many the
    simplified plan cannot capture from the target centre, of how many, and the first."""
    ta = np.linspace(-params.phi, params.phi, 65)
    res = stackelberg_simplified(
        params,
        np.zeros((ta.size, 2)),
        ta,
        refine=False,
        tau_step=params.dt,
        capture_points=False,
        **_plan_keywords(params),
    )
    lost = np.flatnonzero(~res.capturable)
    return int(lost.size), int(ta.size), float(ta[lost[0]]) if lost.size else math.nan


def warn_if_lost_from_the_centre(params: GameParams, who: str) -> None:
    """Warn once per geometry and step when, although Assumption 2 holds (so the paper's
    defender captures every arrival from the target centre), the plan on the step grid
    finds no capture from the centre for some arrival angles: the capture window falls
    between step times (README "Known limits"; a smaller ``dt`` helps). Without it the
    defender would wait at the centre while attackers breach, and nothing would say why."""
    key = (params.r0, params.rho_a, params.rho_t, params.nu, params.phi, params.dt, who)
    if key in _WARNED or not params.assumptions().assumption2:
        return
    n_lost, n, first = _lost_from_the_centre(params.replace(num_attackers=1))
    if n_lost:
        _WARNED.add(key)
        warnings.warn(
            f"{who}: from the target centre, {n_lost} of {n} arrival angles (e.g. "
            f"{first:.6g} rad) have no capture on the step grid (dt={params.dt:g}), "
            f"although Assumption 2 holds for {params.short()}: the capture window falls "
            "between step times, and the defender waits at the centre; a smaller dt helps.",
            UserWarning,
            stacklevel=3,
        )


@njit(cache=True)
def phase_laws(
    phase: np.ndarray,
    xd: np.ndarray,
    xa: np.ndarray,
    vel: np.ndarray,
    ac_c0: np.ndarray,
    ac_r0: np.ndarray,
    const: tuple[float, float, float, float, float],
    out: np.ndarray,
) -> None:
    """Each row's command by its phase: idle, stand still; approach, the planned
    velocity ``vel``; pursue, eq. pursuit, ``(r_C(t0) + eps - r_C(t)) x_AD + nu y(t)``
    normalised (Lemma 1; the AC of the pursuit's start is ``ac_c0``, ``ac_r0``), or
    straight at the attacker within one step of it, where the law's guard term still
    pulls sideways (y(t) tends to x_A - x_C(t0), not 0) and could step past it in
    discrete time; restart, to the target centre at full speed, landing on it."""
    eps, nu, gamma, close_r, dt = const
    for i in range(phase.shape[0]):
        ph = phase[i]
        ux = uy = 0.0
        if ph == APPROACH:
            ux, uy = vel[i, 0], vel[i, 1]
        elif ph == PURSUE:
            dx, dy = xa[i, 0] - xd[i, 0], xa[i, 1] - xd[i, 1]
            dist = math.sqrt(dx * dx + dy * dy)
            cx, cy, r = apollonius(xa[i, 0], xa[i, 1], xd[i, 0], xd[i, 1], nu, dist)
            m = max(dist, 1e-300)
            lx, ly = dx / m, dy / m  # the line of sight, unit
            if r / gamma <= close_r:
                ux, uy = lx, ly
            else:
                k = ac_r0[i] + eps - r
                wx = k * lx + nu * (cx - ac_c0[i, 0])
                wy = k * ly + nu * (cy - ac_c0[i, 1])
                n = max(math.sqrt(wx * wx + wy * wy), 1e-300)
                ux, uy = wx / n, wy / n
        elif ph == RESTART:
            r = math.sqrt(xd[i, 0] * xd[i, 0] + xd[i, 1] * xd[i, 1])
            m = max(r, 1e-300)
            f = min(r / dt, 1.0)
            ux, uy = -(xd[i, 0] / m) * f, -(xd[i, 1] / m) * f
        out[i, 0], out[i, 1] = ux, uy


@njit(cache=True)
def read_steps(
    o: np.ndarray,
    r_out: float,
    steps_per_unit_time: float,
    phase: np.ndarray,
    x: np.ndarray,
    k: np.ndarray,
) -> int:
    """Both positions (``x``, (n, 4)) and the step in the engagement (``k``; float32
    cannot hold the time exactly) from the observations; rows without an attacker go
    idle. Returns how many rows start an engagement (an attacker at step 0)."""
    n_new = 0
    for i in range(o.shape[0]):
        for j in range(4):
            x[i, j] = o[i, j] * r_out
        k[i] = np.int64(np.rint(o[i, 5] * steps_per_unit_time))
        if not o[i, 4] > 0.5:
            phase[i] = IDLE
        elif k[i] == 0:
            n_new += 1
    return n_new


@njit(cache=True)
def approach_events(
    phase: np.ndarray,
    x: np.ndarray,
    k: np.ndarray,
    k_eng: np.ndarray,
    dir_a0: np.ndarray,
    via_centre: np.ndarray,
    const: tuple[float, float, float, float, bool, bool],
    start: np.ndarray,
    sensed: np.ndarray,
    redo: np.ndarray,
) -> tuple[int, int]:
    """For the approaching rows: ``start`` (pursuit begins: the attacker senses the
    defender, or the planned step came; ``sensed`` says which) and, for the others,
    ``redo`` (re-aim: the attacker strayed from its predicted radial path, every step
    in closed loop, and at each leg of a path through the centre). Returns the counts."""
    rho2, r_out, nu_dt, tol2, closed_loop, nonconvex = const
    n_start = n_redo = 0
    for i in range(phase.shape[0]):
        start[i] = sensed[i] = redo[i] = False
        if phase[i] != APPROACH:
            continue
        dx, dy = x[i, 2] - x[i, 0], x[i, 3] - x[i, 1]
        sensed[i] = dx * dx + dy * dy <= rho2
        if sensed[i] or k[i] >= k_eng[i]:
            start[i] = True
            n_start += 1
            continue
        r = r_out - nu_dt * k[i]
        ox, oy = x[i, 2] - r * dir_a0[i, 0], x[i, 3] - r * dir_a0[i, 1]
        if ox * ox + oy * oy > tol2 or closed_loop or (nonconvex and via_centre[i]):
            redo[i] = True
            n_redo += 1
    return n_start, n_redo


class AnalyticDefender(Policy):
    """The paper's defender (see the module docstring for the phases).

    ``mode``: ``"simplified"`` (eq. stackelberg2, real time) or ``"full"`` (eq.
    stackelberg, slow). ``epsilon``: the slack of the pursuit law of Lemma 1
    (capture within ``epsilon`` of the AC); defaults to ``capture_radius / 5``.
    ``planning_time_s`` accumulates the time spent planning, ``plans`` the
    arrivals planned.

    ``closed_loop``: re-aim the approach from the observed positions at every step
    (default: only when the attacker strays from its predicted radial path). The
    labeller for imitation (DAgger): another policy's states drift from the plan,
    and an open-loop approach would never correct them. On its own trajectories
    the approach is the same straight line, up to rounding.
    """

    roles: ClassVar[tuple[str, ...]] = ("defender",)
    name: ClassVar[str] = "analytic"

    def __init__(
        self,
        params: GameParams,
        role: str = "defender",
        mode: str = "simplified",
        epsilon: float | None = None,
        closed_loop: bool = False,
    ) -> None:
        super().__init__(params, role)
        self.closed_loop = bool(closed_loop)
        if mode not in ("simplified", "full"):
            raise ValueError(f"mode must be 'simplified' or 'full', got {mode!r}")
        self.mode = mode
        self.name = "analytic" if mode == "simplified" else "analytic-full"  # type: ignore[misc]
        self.epsilon = params.capture_radius / 5 if epsilon is None else float(epsilon)
        if not self.epsilon > 0:
            raise ValueError(f"epsilon must be > 0, got {epsilon!r}")
        warn_once(params, f"AnalyticDefender(mode={mode!r})")
        if mode == "simplified":  # (the full search's own set is not checked: too slow)
            warn_if_lost_from_the_centre(params, "AnalyticDefender")
        self.planning_time_s = 0.0
        self.plans = 0
        self._steps_per_unit_time = params.max_engagement_time / params.dt
        p = params
        # the constants of phase_laws: the pursuit's guard (within one step of the
        # attacker it heads straight at it) and the restart's step
        self._law_const = (
            self.epsilon, p.nu, p.gamma, p.capture_radius + (1.0 + p.nu) * p.dt, p.dt
        )
        # approach_events: the sensing test (with a hair of slack for float32
        # observations), the attacker's predicted radial path, the re-aim threshold
        self._event_const = (
            p.rho_a**2 * (1.0 + 1e-9), p.r_out, p.nu * p.dt, (1e-5 * p.r_out) ** 2,
            self.closed_loop, bool(p.phi > np.pi / 2),
        )
        self.reset(0)

    # ------------------------------------------------------------------ state
    def reset(self, batch_size: int, seeds: Sequence[int | None] | None = None) -> None:
        super().reset(batch_size, seeds)
        b, n = batch_size, self.params.num_attackers
        self.phase = np.zeros(b, dtype=np.int8)
        self.k_eng = np.zeros(b, dtype=np.int64)  # planned engagement step
        self.theta_rel = np.zeros(b)
        self.theta_a0 = np.zeros(b)
        self.via_centre = np.zeros(b, dtype=bool)
        self.ac_c0 = np.zeros((b, 2))
        self.ac_r0 = np.zeros(b)
        self.vel = np.zeros((b, 2))  # the planned approach velocity
        self.dir_a0 = np.zeros((b, 2))  # the attacker's entry direction
        # one row of the log per engagement (see engagement_log)
        self.log_capturable = np.zeros((b, n), dtype=bool)
        self.log_tau = np.full((b, n), np.nan)
        self.log_value = np.full((b, n), np.nan)
        self.log_xd0 = np.zeros((b, n, 2))
        self.log_sensed_early = np.zeros((b, n), dtype=bool)
        self.log_t_pursuit = np.full((b, n), np.nan)
        self.log_ac_centre = np.zeros((b, n, 2))
        self.log_ac_radius = np.full((b, n), np.nan)

    def engagement_log(self) -> dict[str, np.ndarray]:
        """Per (row, engagement): the plan and what happened to it.

        ``capturable``: the plan found a capture; ``tau``/``value``: planned
        engagement time and max-min value; ``xd0``: defender position at the
        arrival; ``sensed_early``: sensed before the planned time;
        ``t_pursuit``: time the pursuit started; ``ac_centre``/``ac_radius``: the
        AC the pursuit was built on.
        """
        return {
            "capturable": self.log_capturable,
            "tau": self.log_tau,
            "value": self.log_value,
            "xd0": self.log_xd0,
            "sensed_early": self.log_sensed_early,
            "t_pursuit": self.log_t_pursuit,
            "ac_centre": self.log_ac_centre,
            "ac_radius": self.log_ac_radius,
        }

    # ------------------------------------------------------------------- act
    def _act(self, obs: np.ndarray) -> np.ndarray:
        # The per-step work is compiled, row by row (read the observation, find the
        # rows whose phase changes, each phase's law); the plans and the changes of
        # phase, which few rows need in a step, are batched numpy over those rows.
        p = self.params
        o = np.asarray(obs, dtype=np.float64)
        n = len(o)
        x, k = np.empty((n, 4)), np.empty(n, dtype=np.int64)
        if read_steps(o, p.r_out, self._steps_per_unit_time, self.phase, x, k):
            new = (o[:, 4] > 0.5) & (k == 0)
            self._plan(np.flatnonzero(new), x[:, 0:2], x[:, 2:4], self._engagement_index(o))
        xd, xa = x[:, 0:2], x[:, 2:4]
        start, sensed, redo = (np.empty(n, dtype=bool) for _ in range(3))
        n_start, n_redo = approach_events(
            self.phase, x, k, self.k_eng, self.dir_a0, self.via_centre, self._event_const,
            start, sensed, redo,
        )
        if n_start:  # full information: the attacker senses us, or the planned time came
            rows = np.flatnonzero(start)
            eng = self._engagement_index(o)[rows]
            early = sensed[rows] & (k[rows] < self.k_eng[rows])
            self.log_sensed_early[rows[early], eng[early]] = True
            self._start_pursuit(rows, xd.take(rows, 0), xa.take(rows, 0), k[rows], eng)
        if n_redo:  # the attacker strayed from its predicted path: re-aim
            rows = np.flatnonzero(redo)
            self._aim(rows, xd.take(rows, 0), xa.take(rows, 0), k[rows])
        out = np.empty((n, 2))
        phase_laws(self.phase, xd, xa, self.vel, self.ac_c0, self.ac_r0, self._law_const, out)
        return out

    def _engagement_index(self, obs: np.ndarray) -> np.ndarray:
        return engagement_index(obs, self.params.num_attackers)

    # --------------------------------------------------------------- phases
    def _plan(self, rows: np.ndarray, xd: np.ndarray, xa: np.ndarray, eng: np.ndarray) -> None:
        p = self.params
        # (take and put_rows: numpy's fancy indexing of 2-D rows is several times slower)
        xd0, xa0 = xd.take(rows, 0), xa.take(rows, 0)
        ta0 = np.minimum(np.maximum(np.arctan2(xa0[:, 1], xa0[:, 0]), -p.phi), p.phi)
        t0 = time.perf_counter()
        kw = _plan_keywords(p)
        if self.mode == "simplified":
            res = stackelberg_simplified(
                p, xd0, ta0, refine=False, tau_step=p.dt, capture_points=False, **kw
            )
        else:
            # the same premise and slack as the simplified set, which it includes
            res = stackelberg_full(p, xd0, ta0, tau_step=p.dt, **kw)
        ok, theta, x_eng = res.capturable, res.theta, res.x_eng
        k_eng = np.maximum(np.rint(res.tau / p.dt).astype(np.int64), 1)
        self.planning_time_s += time.perf_counter() - t0
        self.plans += len(rows)
        e = eng[rows]
        self.log_capturable[rows, e] = ok
        self.log_tau[rows, e] = np.where(ok, k_eng * p.dt, np.nan)
        self.log_value[rows, e] = np.where(ok, res.value, np.nan)
        self.log_xd0[rows, e] = xd0
        self.theta_a0[rows] = ta0
        self.theta_rel[rows] = theta
        self.k_eng[rows] = k_eng
        if p.phi > np.pi / 2:  # a straight path that would leave the cone goes via the centre
            # (at the centre itself every path is straight, whatever the sign of zero)
            ang_eng = np.arctan2(x_eng[:, 1], x_eng[:, 0])
            ang_d = np.arctan2(xd0[:, 1], xd0[:, 0])
            self.via_centre[rows] = (np.abs(ang_d - ang_eng) > np.pi) & (dot2(xd0, xd0) > 1e-18)
        else:
            self.via_centre[rows] = False
        self.phase[rows] = np.where(ok, APPROACH, RESTART)
        put_rows(self.dir_a0, rows, unit(ta0))
        self._aim(rows, xd0, xa0, np.zeros(len(rows), dtype=np.int64))

    def _aim(self, rows: np.ndarray, xd: np.ndarray, xa: np.ndarray, k: np.ndarray) -> None:
        """Set ``vel`` of ``rows`` to the velocity that reaches the engagement point
        implied by the attacker's observed position at the planned step."""
        p = self.params
        via = self.via_centre[rows]
        if np.count_nonzero(via):
            # a path through the centre: its first leg ends when the centre is reached
            done = via & (dot2(xd, xd) <= 1e-18)
            self.via_centre[rows[done]] = False
            via &= ~done
        remaining = np.maximum(self.k_eng[rows] - k, 1) * p.dt
        # where the attacker will be at the engagement if it keeps moving radially
        r_a = np.sqrt(dot2(xa, xa))[:, None]
        xa_eng = xa * np.maximum(r_a - p.nu * remaining[:, None], 0.0) / np.maximum(r_a, 1e-12)
        # aim a hair inside the sensing radius: the attacker then senses us on the
        # planned step despite float32 observations, and the AC it sees is (slightly
        # smaller than) the planned tangent one, so never crossing the target
        target = xa_eng + p.rho_a * (1.0 - _AIM_INSIDE) * unit(
            self.theta_a0[rows] + self.theta_rel[rows]
        )
        u = (target - xd) / remaining[:, None]
        if np.count_nonzero(via):
            # first leg: to the centre at full speed (time saved there is slack for the
            # second leg), landing exactly on it
            r_d = np.sqrt(dot2(xd[via], xd[via]))[:, None]
            u[via] = -unit_rows(xd[via]) * np.minimum(1.0, r_d / p.dt)
        n = np.sqrt(dot2(u, u))[:, None]
        too_fast = n > 1.0
        if np.count_nonzero(too_fast):
            u = np.where(too_fast, u / np.maximum(n, 1e-300), u)
        put_rows(self.vel, rows, u)

    def _start_pursuit(
        self, rows: np.ndarray, xd: np.ndarray, xa: np.ndarray, k: np.ndarray, eng: np.ndarray
    ) -> None:
        c, r = apollonius_circle(xa, xd, self.params.nu)
        put_rows(self.ac_c0, rows, c)
        self.ac_r0[rows] = r
        self.phase[rows] = PURSUE
        self.log_t_pursuit[rows, eng] = k * self.params.dt
        self.log_ac_centre[rows, eng] = c
        self.log_ac_radius[rows, eng] = r

    # convenience for benchmarks and the CLI
    def planning_ms_per_arrival(self) -> float:
        return 1000.0 * self.planning_time_s / max(self.plans, 1)

    def describe(self) -> dict[str, Any]:
        return {"mode": self.mode, "epsilon": self.epsilon, "closed_loop": self.closed_loop}
