"""The paper's analytic defender as a batched, step-by-step policy.

Per engagement (paper sections Game Analysis to Game Progression):

1. **Plan** at the attacker's arrival by the max-min of eq. stackelberg2 over the
   simplified (tangent) capturable set (``mode="simplified"``), or of eq.
   stackelberg over the full capturable set (``mode="full"``, the slow search).
   Only straight approaches that stay outside the attacker's sensing disc until
   the engagement are candidates (the premise of Lemma 2, lemma:sufficiency,
   checked directly; see docs/theory.md). The engagement time is put on the
   step grid and, for the tangent set, the engagement angle re-solved there, so
   that the planned Apollonius circle is tangent to the target at a time the
   simulation actually visits.
2. **Approach** in a straight line at the constant speed that reaches the
   engagement point at the planned time, aiming each step at the point implied
   by the attacker's *observed* position (identical to the plan against a
   radial attacker, robust against others). In a non-convex cone, when the
   separation exceeds pi, the approach goes through the centre ("Non-Convex
   Conic Problem").
3. **Pursue** from the first step the attacker senses it (or the planned time)
   with the Apollonius pursuit law of Lemma 1 (eq. pursuit), built on the AC of
   that moment.
4. When nothing is capturable, **restart**: go to the target centre and wait.

The policy sees only its observation (both positions, time in the engagement,
attackers remaining) and the public game parameters.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from cone_env.geometry import apollonius_circle, unit
from cone_env.params import GameParams
from cone_env.policy import Policy
from cone_env.theory import (
    approach_unsensed,
    stackelberg_full,
    stackelberg_simplified,
    tangent_theta,
)

__all__ = ["AnalyticDefender"]

IDLE, APPROACH, PURSUE, RESTART = 0, 1, 2, 3
_AIM_INSIDE = 1e-4  # relative depth inside the sensing radius of the engagement point
_WARNED: set[tuple[float, float, float, float, float, str]] = set()


def warn_once(params: GameParams, who: str) -> None:
    """Warn once per game geometry and agent that the paper's assumptions fail."""
    key = (params.r0, params.rho_a, params.rho_t, params.nu, params.phi, who)
    if key not in _WARNED and params.warn_if_assumptions_fail(who):
        _WARNED.add(key)


def _unit_rows(v: np.ndarray) -> np.ndarray:
    n = np.sqrt((v * v).sum(-1, keepdims=True))
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0.0)


class AnalyticDefender(Policy):
    """The paper's defender (see the module docstring for the phases).

    ``mode``: ``"simplified"`` (eq. stackelberg2, real time) or ``"full"`` (eq.
    stackelberg, slow). ``epsilon``: the slack of the pursuit law of Lemma 1
    (capture within ``epsilon`` of the AC); defaults to ``capture_radius / 5``.
    ``planning_time_s`` accumulates the time spent planning, ``plans`` the
    arrivals planned.
    """

    roles: ClassVar[tuple[str, ...]] = ("defender",)
    name: ClassVar[str] = "analytic"

    def __init__(
        self,
        params: GameParams,
        role: str = "defender",
        mode: str = "simplified",
        epsilon: float | None = None,
    ) -> None:
        super().__init__(params, role)
        if mode not in ("simplified", "full"):
            raise ValueError(f"mode must be 'simplified' or 'full', got {mode!r}")
        self.mode = mode
        self.name = "analytic" if mode == "simplified" else "analytic-full"  # type: ignore[misc]
        self.epsilon = params.capture_radius / 5 if epsilon is None else float(epsilon)
        if not self.epsilon > 0:
            raise ValueError(f"epsilon must be > 0, got {epsilon!r}")
        warn_once(params, f"AnalyticDefender(mode={mode!r})")
        self.planning_time_s = 0.0
        self.plans = 0
        self.reset(0)

    # ------------------------------------------------------------------ state
    def reset(self, batch_size: int, seeds: Sequence[int | None] | None = None) -> None:
        super().reset(batch_size, seeds)
        b, n = batch_size, self.params.num_attackers
        self.phase = np.zeros(b, dtype=np.int8)
        self.k_eng = np.zeros(b, dtype=np.int64)  # planned engagement step
        self.theta_rel = np.zeros(b)
        self.theta_a0 = np.zeros(b)
        self.speed = np.zeros(b)
        self.via_centre = np.zeros(b, dtype=bool)
        self.ac_c0 = np.zeros((b, 2))
        self.ac_r0 = np.zeros(b)
        # one row of the log per engagement (see engagement_log)
        self.log_capturable = np.zeros((b, n), dtype=bool)
        self.log_tau = np.full((b, n), np.nan)
        self.log_value = np.full((b, n), np.nan)
        self.log_xd0 = np.zeros((b, n, 2))
        self.log_sensed_early = np.zeros((b, n), dtype=bool)
        self.log_t_pursuit = np.full((b, n), np.nan)
        self.log_ac_centre = np.zeros((b, n, 2))
        self.log_ac_radius = np.full((b, n), np.nan)
        self.log_snapped = np.zeros((b, n), dtype=bool)

    def engagement_log(self) -> dict[str, np.ndarray]:
        """Per (row, engagement): the plan and what happened to it.

        ``capturable``: the plan found a capture; ``tau``/``value``: planned
        engagement time and max-min value; ``xd0``: defender position at the
        arrival; ``sensed_early``: sensed before the planned time;
        ``t_pursuit``: time the pursuit started; ``ac_centre``/``ac_radius``: the
        AC the pursuit was built on; ``snapped_exactly``: the plan was put on the
        step grid without losing tangency.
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
            "snapped_exactly": self.log_snapped,
        }

    # ------------------------------------------------------------------- act
    def _act(self, obs: np.ndarray) -> np.ndarray:
        p = self.params
        v = self.view(obs)
        xd, xa = v.own, v.other
        k = np.rint(obs[:, 5] * (p.max_engagement_time / p.dt)).astype(np.int64)
        eng = (p.num_attackers - v.remaining).astype(np.int64).clip(0, p.num_attackers - 1)
        active = v.visible
        self.phase[~active] = IDLE
        new = active & (k == 0)
        if new.any():
            self._plan(np.flatnonzero(new), xd, xa, eng)

        # full information starts when the attacker senses us, or at the planned time
        d = xa - xd
        sensed = active & ((d * d).sum(1) <= p.rho_a**2 * (1.0 + 1e-9))
        start = (self.phase == APPROACH) & (sensed | (k >= self.k_eng))
        early = (self.phase == APPROACH) & sensed & (k < self.k_eng)
        self.log_sensed_early[early, eng[early]] = True
        if start.any():
            rows = np.flatnonzero(start)
            self._start_pursuit(rows, xd[rows], xa[rows], k[rows], eng[rows])

        u = np.zeros((len(obs), 2))
        m = self.phase == APPROACH
        if m.any():
            u[m] = self._approach(np.flatnonzero(m), xd[m], xa[m], k[m])
        m = self.phase == PURSUE
        if m.any():
            u[m] = self._pursue(np.flatnonzero(m), xd[m], xa[m])
        m = self.phase == RESTART
        if m.any():
            r = np.sqrt((xd[m] * xd[m]).sum(1, keepdims=True))
            u[m] = -_unit_rows(xd[m]) * np.minimum(r / p.dt, 1.0)
        return u

    # --------------------------------------------------------------- phases
    def _plan(self, rows: np.ndarray, xd: np.ndarray, xa: np.ndarray, eng: np.ndarray) -> None:
        p = self.params
        xd0 = xd[rows]
        ta0 = np.clip(np.arctan2(xa[rows, 1], xa[rows, 0]), -p.phi, p.phi)
        t0 = time.perf_counter()
        if self.mode == "simplified":
            res = stackelberg_simplified(p, xd0, ta0, unsensed=True, refine=False)
        else:
            res = stackelberg_full(p, xd0, ta0)
        k_eng, theta, ok, exact = self._snap(xd0, ta0, res.tau, res.theta, res.capturable)
        self.planning_time_s += time.perf_counter() - t0
        self.plans += len(rows)
        e = eng[rows]
        self.log_capturable[rows, e] = ok
        self.log_tau[rows, e] = np.where(ok, k_eng * p.dt, np.nan)
        self.log_value[rows, e] = np.where(ok, res.value, np.nan)
        self.log_xd0[rows, e] = xd0
        self.log_snapped[rows, e] = exact
        self.theta_a0[rows] = ta0
        self.theta_rel[rows] = theta
        self.k_eng[rows] = k_eng
        x_eng = self._engagement_point(ta0, k_eng * p.dt, theta)
        via = np.zeros(len(rows), dtype=bool)
        if p.phi > np.pi / 2:  # the paper's rule for non-convex cones
            via = np.abs(np.arctan2(xd0[:, 1], xd0[:, 0]) - ta0) > np.pi
        length = np.where(
            via,
            np.sqrt((xd0 * xd0).sum(1)) + np.sqrt((x_eng * x_eng).sum(1)),
            np.sqrt(((x_eng - xd0) ** 2).sum(1)),
        )
        tau = np.maximum(k_eng * p.dt, p.dt)
        self.speed[rows] = np.minimum(length / tau, 1.0)
        self.via_centre[rows] = via
        self.phase[rows] = np.where(ok, APPROACH, RESTART)

    def _engagement_point(self, ta0: np.ndarray, tau: np.ndarray, theta: np.ndarray) -> np.ndarray:
        p = self.params
        a = p.r_out - p.nu * tau
        return a[:, None] * unit(ta0) + p.rho_a * unit(ta0 + theta)

    def _snap(
        self,
        xd0: np.ndarray,
        ta0: np.ndarray,
        tau: np.ndarray,
        theta: np.ndarray,
        capturable: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Put the planned engagement on the step grid.

        Tries the grid times around ``tau`` (nearest first, then later ones) and,
        on the tangent set, re-solves the tangent angle there; keeps the first
        that is still reachable unsensed. Returns (step, theta, capturable,
        snapped exactly); a plan that cannot be snapped keeps the nearest grid
        time and its continuous angle.
        """
        p = self.params
        k0 = np.rint(tau / p.dt).astype(np.int64)
        k_best = np.maximum(k0, 1)
        th_best = theta.copy()
        exact = np.zeros(len(tau), dtype=bool)
        if self.mode != "simplified":
            return k_best, th_best, capturable, capturable.copy()
        todo = capturable.copy()
        sign = np.where(theta >= 0.0, 1.0, -1.0)
        for dk in (0, 1, -1, 2, 3):
            if not todo.any():
                break
            k = np.maximum(k0 + dk, 1)
            th_tan, valid = tangent_theta(p, k * p.dt)
            th = sign * th_tan
            x_eng = self._engagement_point(ta0, k * p.dt, th)
            reach = np.sqrt(((x_eng - xd0) ** 2).sum(1)) <= k * p.dt * (1.0 - 1e-9)
            if p.phi > np.pi / 2:
                th_d = np.arctan2(xd0[:, 1], xd0[:, 0])
                via = np.abs(th_d - ta0) > np.pi
                via_len = np.sqrt((xd0 * xd0).sum(1)) + np.sqrt((x_eng * x_eng).sum(1))
                reach = np.where(via, via_len <= k * p.dt * (1.0 - 1e-9), reach)
            in_cone = np.abs(np.arctan2(x_eng[:, 1], x_eng[:, 0])) <= p.phi
            quiet = approach_unsensed(p, xd0, ta0, k * p.dt, th)
            good = todo & valid & reach & in_cone & quiet
            k_best = np.where(good, k, k_best)
            th_best = np.where(good, th, th_best)
            exact |= good
            todo &= ~good
        return k_best, th_best, capturable, exact

    def _approach(
        self, rows: np.ndarray, xd: np.ndarray, xa: np.ndarray, k: np.ndarray
    ) -> np.ndarray:
        p = self.params
        remaining = np.maximum(self.k_eng[rows] - k, 1) * p.dt
        # where the attacker will be at the engagement if it keeps moving radially
        r_a = np.sqrt((xa * xa).sum(1, keepdims=True))
        xa_eng = xa * np.maximum(r_a - p.nu * remaining[:, None], 0.0) / np.maximum(r_a, 1e-12)
        # aim a hair inside the sensing radius: the attacker then senses us on the
        # planned step despite float32 observations, and the AC it sees is (slightly
        # smaller than) the planned tangent one, so never crossing the target
        target = xa_eng + p.rho_a * (1.0 - _AIM_INSIDE) * unit(
            self.theta_a0[rows] + self.theta_rel[rows]
        )
        u = (target - xd) / remaining[:, None]
        via = self.via_centre[rows]
        if via.any():
            # first leg: to the centre at the planned speed; arrive exactly on it
            r_d = np.sqrt((xd[via] * xd[via]).sum(1, keepdims=True))
            spd = self.speed[rows][via][:, None]
            u[via] = -_unit_rows(xd[via]) * np.minimum(spd, r_d / p.dt)
            arrived = r_d[:, 0] <= 1e-9
            self.via_centre[rows[via][arrived]] = False
        n = np.sqrt((u * u).sum(1, keepdims=True))
        return np.where(n > 1.0, u / np.maximum(n, 1e-300), u)

    def _start_pursuit(
        self, rows: np.ndarray, xd: np.ndarray, xa: np.ndarray, k: np.ndarray, eng: np.ndarray
    ) -> None:
        c, r = apollonius_circle(xa, xd, self.params.nu)
        self.ac_c0[rows] = c
        self.ac_r0[rows] = r
        self.phase[rows] = PURSUE
        self.log_t_pursuit[rows, eng] = k * self.params.dt
        self.log_ac_centre[rows, eng] = c
        self.log_ac_radius[rows, eng] = r

    def _pursue(self, rows: np.ndarray, xd: np.ndarray, xa: np.ndarray) -> np.ndarray:
        """eq. pursuit: (r_C(t0) + eps - r_C(t)) x_AD + nu y(t), normalised (Lemma 1).

        Within one step of the attacker the law's guard term still pulls sideways
        (y(t) tends to x_A - x_C(t0), not 0), which in discrete time can step past
        the attacker; there the defender heads straight at it.
        """
        p = self.params
        c, r = apollonius_circle(xa, xd, p.nu)
        los = _unit_rows(xa - xd)
        y = c - self.ac_c0[rows]
        w = (self.ac_r0[rows] + self.epsilon - r)[:, None] * los + p.nu * y
        u = _unit_rows(w)
        close = r / p.gamma <= p.capture_radius + (1.0 + p.nu) * p.dt
        return np.where(close[:, None], los, u)

    # convenience for benchmarks and the CLI
    def planning_ms_per_arrival(self) -> float:
        return 1000.0 * self.planning_time_s / max(self.plans, 1)

    def describe(self) -> dict[str, Any]:
        return {"mode": self.mode, "epsilon": self.epsilon}
