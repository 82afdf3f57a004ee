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

from cone_env.geometry import apollonius
from cone_env.params import GameParams
from cone_env.policy import Policy, engagement_index
from cone_env.theory import stackelberg_full, stackelberg_simplified
from cone_env.theory.stackelberg import PlanInputs, plan_inputs, plan_row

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


# constants (see AnalyticDefender.__init__): the pursuit law's, the approach events', the
# aim's, the observation reader's
_LawConst = tuple[float, float, float, float, float]
_EventConst = tuple[float, float, float, float, bool, bool]
_AimConst = tuple[float, float, float, bool]
_ReadConst = tuple[float, float]
_NO_ROWS = np.zeros(0, dtype=np.int64)  # (step_rows' engagement index, before it is read)
# the per-row state (AnalyticDefender.reset)
_State = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
               np.ndarray, np.ndarray, np.ndarray]


@njit(cache=True)
def _law(
    ph: int, xdx: float, xdy: float, xax: float, xay: float, i: int, vel: np.ndarray,
    ac_c0: np.ndarray, ac_r0: np.ndarray, const: _LawConst,
) -> tuple[float, float]:
    """Row ``i``'s command by its phase ``ph``: approach, the planned
    velocity ``vel``; pursue, eq. pursuit, ``(r_C(t0) + eps - r_C(t)) x_AD + nu y(t)``
    normalised (Lemma 1; the AC of the pursuit's start is ``ac_c0``, ``ac_r0``), or
    straight at the attacker within one step of it, where the law's guard term still
    pulls sideways (y(t) tends to x_A - x_C(t0), not 0) and could step past it in
    discrete time; restart, and idle (no attacker in sight: with the game options of
    docs/variants.md, between arrivals or beyond ``rho_d``), to the target centre at
    full speed, landing on it, where under Assumption 2 the next arrival is certain to
    be captured."""
    eps, nu, gamma, close_r, dt = const
    if ph == APPROACH:
        return vel[i, 0], vel[i, 1]
    if ph == PURSUE:
        dx, dy = xax - xdx, xay - xdy
        dist = math.sqrt(dx * dx + dy * dy)
        cx, cy, r = apollonius(xax, xay, xdx, xdy, nu, dist)
        m = max(dist, 1e-300)
        lx, ly = dx / m, dy / m  # the line of sight, unit
        if r / gamma <= close_r:
            return lx, ly
        k = ac_r0[i] + eps - r
        wx = k * lx + nu * (cx - ac_c0[i, 0])
        wy = k * ly + nu * (cy - ac_c0[i, 1])
        n = max(math.sqrt(wx * wx + wy * wy), 1e-300)
        return wx / n, wy / n
    if ph in (RESTART, IDLE):
        r = math.sqrt(xdx * xdx + xdy * xdy)
        m = max(r, 1e-300)
        f = min(r / dt, 1.0)
        return -(xdx / m) * f, -(xdy / m) * f
    return 0.0, 0.0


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
def _aim_row(
    i: int, xdx: float, xdy: float, xax: float, xay: float, k: int, const: _AimConst,
    state: _State,
) -> None:
    """Set row ``i``'s velocity to the one that reaches, at the planned step, the
    engagement point implied by the attacker's observed position (``k``: the step now)."""
    dt, nu, aim_r, _ = const
    _, k_eng, theta_rel, theta_a0, via_centre, _, vel, _, _ = state
    via = via_centre[i]
    if via and xdx * xdx + xdy * xdy <= 1e-18:
        # a path through the centre: its first leg ends when the centre is reached
        via_centre[i] = via = False
    remaining = max(k_eng[i] - k, 1) * dt
    # where the attacker will be at the engagement if it keeps moving radially
    r_a = math.sqrt(xax * xax + xay * xay)
    f, m = max(r_a - nu * remaining, 0.0), max(r_a, 1e-12)
    # aim a hair inside the sensing radius (aim_r): the attacker then senses us on
    # the planned step despite float32 observations, and the AC it sees is (slightly
    # smaller than) the planned tangent one, so never crossing the target
    ang = theta_a0[i] + theta_rel[i]
    ux = (xax * f / m + aim_r * math.cos(ang) - xdx) / remaining
    uy = (xay * f / m + aim_r * math.sin(ang) - xdy) / remaining
    if via:
        # first leg: to the centre at full speed (time saved there is slack for the
        # second leg), landing exactly on it
        r_d = math.sqrt(xdx * xdx + xdy * xdy)
        m, f = max(r_d, 1e-300), min(1.0, r_d / dt)
        ux, uy = -(xdx / m) * f, -(xdy / m) * f
    n = math.sqrt(ux * ux + uy * uy)
    if n > 1.0:
        m = max(n, 1e-300)
        ux, uy = ux / m, uy / m
    vel[i, 0], vel[i, 1] = ux, uy


@njit(cache=True)
def step_rows(
    o: np.ndarray,
    eng: np.ndarray,
    read: bool,
    x: np.ndarray,
    k: np.ndarray,
    consts: tuple[_ReadConst, _EventConst, _AimConst, _LawConst, float],
    state: _State,
    logs: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    out: np.ndarray,
) -> int:
    """One step of every row: with ``read``, read the observations and return early,
    moving no one, the number of new arrivals to plan first, or -1 if some pursuit
    starts (its log needs the engagement index ``eng``). Else, for the approaching rows,
    start the pursuit (the attacker senses the defender, or the planned step came) or
    re-aim (the attacker strayed from its predicted radial path; every step in closed
    loop; at each leg of a path through the centre), then each row's command into
    ``out``, and return 0."""
    (r_out, spu), events, aim, law, dt = consts
    rho2, _, nu_dt, tol2, closed_loop, nonconvex = events
    nu = law[1]
    phase, k_eng, _, _, via_centre, dir_a0, vel, ac_c0, ac_r0 = state
    log_sensed_early, log_t_pursuit, log_ac_centre, log_ac_radius = logs
    if read:
        n_new = read_steps(o, r_out, spu, phase, x, k)
        if n_new:
            return n_new
        for i in range(o.shape[0]):
            if phase[i] == APPROACH:
                dx, dy = x[i, 2] - x[i, 0], x[i, 3] - x[i, 1]
                if dx * dx + dy * dy <= rho2 or k[i] >= k_eng[i]:
                    return -1
    for i in range(o.shape[0]):
        xdx, xdy, xax, xay = x[i, 0], x[i, 1], x[i, 2], x[i, 3]
        if phase[i] == APPROACH:
            dx, dy = xax - xdx, xay - xdy
            sensed = dx * dx + dy * dy <= rho2
            if sensed or k[i] >= k_eng[i]:
                # full information: eq. pursuit on the AC (eq. AC) of this moment
                e = eng[i]
                if sensed and k[i] < k_eng[i]:
                    log_sensed_early[i, e] = True
                cx, cy, r = apollonius(xax, xay, xdx, xdy, nu, math.sqrt(dx * dx + dy * dy))
                ac_c0[i, 0], ac_c0[i, 1], ac_r0[i] = cx, cy, r
                phase[i] = PURSUE
                log_t_pursuit[i, e] = k[i] * dt
                log_ac_centre[i, e, 0], log_ac_centre[i, e, 1] = cx, cy
                log_ac_radius[i, e] = r
            else:
                ra = r_out - nu_dt * k[i]
                ox, oy = xax - ra * dir_a0[i, 0], xay - ra * dir_a0[i, 1]
                if ox * ox + oy * oy > tol2 or closed_loop or (nonconvex and via_centre[i]):
                    _aim_row(i, xdx, xdy, xax, xay, k[i], aim, state)
        out[i, 0], out[i, 1] = _law(phase[i], xdx, xdy, xax, xay, i, vel, ac_c0, ac_r0, law)
    return 0


@njit(cache=True)
def _commit_row(
    i: int,
    e: int,
    ok: bool,
    tau: float,
    theta: float,
    xex: float,
    xey: float,
    value: float,
    x: np.ndarray,
    ta0: float,
    const: _AimConst,
    state: _State,
    logs: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> None:
    """Row ``i`` takes its plan (engagement ``e``; the defender at ``x[i, 0:2]``, the
    attacker entering at ``ta0``): log it, set the phase and aim."""
    dt, _, _, wide = const
    phase, k_eng, theta_rel, theta_a0, via_centre, dir_a0, _, _, _ = state
    log_capturable, log_tau, log_value, log_xd0 = logs
    xdx, xdy = x[i, 0], x[i, 1]
    k = max(np.int64(np.rint(tau / dt)), 1)
    log_capturable[i, e] = ok
    log_tau[i, e] = k * dt if ok else np.nan
    log_value[i, e] = value if ok else np.nan
    log_xd0[i, e, 0], log_xd0[i, e, 1] = xdx, xdy
    theta_a0[i], theta_rel[i], k_eng[i] = ta0, theta, k
    # in a non-convex cone a straight path that would leave the cone goes via the
    # centre (at the centre itself every path is straight, whatever the sign of zero)
    via_centre[i] = wide and (
        abs(math.atan2(xdy, xdx) - math.atan2(xey, xex)) > math.pi
        and xdx * xdx + xdy * xdy > 1e-18
    )
    phase[i] = APPROACH if ok else RESTART
    dir_a0[i, 0], dir_a0[i, 1] = math.cos(ta0), math.sin(ta0)
    _aim_row(i, xdx, xdy, x[i, 2], x[i, 3], 0, const, state)


@njit(cache=True)
def plan_rows(
    rows: np.ndarray,
    x: np.ndarray,
    ta0: np.ndarray,
    eng: np.ndarray,
    inputs: PlanInputs,
    const: _AimConst,
    state: _State,
    logs: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> None:
    """Plan each new arrival of ``rows`` (the attackers' entry angles ``ta0``) by the
    compiled eq. stackelberg2 (:func:`~cone_env.theory.stackelberg.plan_row`, the search
    :func:`~cone_env.theory.stackelberg_simplified` runs), then take the plan."""
    cand, table, s_const, s_flags = inputs
    n = cand.shape[1]
    fbuf, bbuf = np.empty((2, 2, n)), np.empty((2, 2, n), dtype=np.bool_)
    for m in range(rows.shape[0]):
        i = rows[m]
        res = plan_row(x[i, 0], x[i, 1], ta0[m], cand, table, s_const, s_flags, fbuf, bbuf)
        _commit_row(i, eng[i], res[0], res[2], res[3], res[4], res[5], res[8], x, ta0[m],
                    const, state, logs)


@njit(cache=True)
def commit_plans(
    rows: np.ndarray,
    x: np.ndarray,
    ta0: np.ndarray,
    eng: np.ndarray,
    ok: np.ndarray,
    tau: np.ndarray,
    theta: np.ndarray,
    x_eng: np.ndarray,
    value: np.ndarray,
    const: _AimConst,
    state: _State,
    logs: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> None:
    """Take plans made elsewhere (the full search), one per row of ``rows``."""
    for m in range(rows.shape[0]):
        _commit_row(rows[m], eng[rows[m]], ok[m], tau[m], theta[m], x_eng[m, 0], x_eng[m, 1],
                    value[m], x, ta0[m], const, state, logs)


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
        # the pursuit law's: eps, nu, gamma, its guard (within one step of the attacker
        # it heads straight at it), the restart's step
        law = (self.epsilon, p.nu, p.gamma, p.capture_radius + (1.0 + p.nu) * p.dt, p.dt)
        # the approach events': the sensing test (with a hair of slack for float32
        # observations), the attacker's predicted radial path, the re-aim threshold
        events = (
            p.rho_a**2 * (1.0 + 1e-9), p.r_out, p.nu * p.dt, (1e-5 * p.r_out) ** 2,
            self.closed_loop, bool(p.phi > np.pi / 2),
        )
        # the aim's: step, attacker speed, the aim's depth inside the sensing circle,
        # whether paths through the centre exist (a non-convex cone)
        self._aim_const = (p.dt, p.nu, p.rho_a * (1.0 - _AIM_INSIDE), bool(p.phi > np.pi / 2))
        self._consts = ((p.r_out, self._steps_per_unit_time), events, self._aim_const, law, p.dt)
        self._inputs: PlanInputs | None = None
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
        # (the compiled functions' views of the state)
        self._state = (self.phase, self.k_eng, self.theta_rel, self.theta_a0, self.via_centre,
                       self.dir_a0, self.vel, self.ac_c0, self.ac_r0)
        self._plan_logs = (self.log_capturable, self.log_tau, self.log_value, self.log_xd0)
        self._pursuit_logs = (
            self.log_sensed_early, self.log_t_pursuit, self.log_ac_centre, self.log_ac_radius
        )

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
        # The per-step work is compiled, row by row (step_rows: read the observations,
        # change phases, each phase's law); a step with new arrivals plans them first,
        # and one where a pursuit starts reads the engagement index for its log.
        o = np.asarray(obs, dtype=np.float64)
        n = len(o)
        x, k, out = np.empty((n, 4)), np.empty(n, dtype=np.int64), np.empty((n, 2))
        args = (x, k, self._consts, self._state, self._pursuit_logs, out)
        todo = step_rows(o, _NO_ROWS, True, *args)
        if todo:
            eng = self._engagement_index(o)
            if todo > 0:
                self._plan(np.flatnonzero((o[:, 4] > 0.5) & (k == 0)), x, eng)
            step_rows(o, eng, False, *args)
        return out

    def _engagement_index(self, obs: np.ndarray) -> np.ndarray:
        return engagement_index(obs, self.params.num_attackers)

    def _retarget(self, rows: np.ndarray, obs: np.ndarray) -> None:
        """The game options' rule (docs/variants.md): a target taken mid-course (a second
        attacker on the field, or one first seen within ``rho_d``) cannot be planned on
        from its arrival, so it is pursued from this moment by eq. pursuit (Lemma 1) on
        the AC of this moment. A target at its arrival is planned as in the paper."""
        p = self.params
        o = np.asarray(obs, dtype=np.float64)[rows]
        k = np.rint(o[:, 5] * self._steps_per_unit_time).astype(np.int64)
        rows, o, k = rows[k > 0], o[k > 0], k[k > 0]
        if not len(rows):
            return
        xd, xa = o[:, 0:2] * p.r_out, o[:, 2:4] * p.r_out
        d = np.sqrt(((xa - xd) ** 2).sum(axis=1))
        eng = self._engagement_index(o)
        for j, i in enumerate(rows):
            cx, cy, r = apollonius(xa[j, 0], xa[j, 1], xd[j, 0], xd[j, 1], p.nu, d[j])
            self.ac_c0[i], self.ac_r0[i] = (cx, cy), r
            self.phase[i] = PURSUE
            self.log_t_pursuit[i, eng[j]] = k[j] * p.dt
            self.log_ac_centre[i, eng[j]] = (cx, cy)
            self.log_ac_radius[i, eng[j]] = r

    # --------------------------------------------------------------- phases
    def _plan(self, rows: np.ndarray, x: np.ndarray, eng: np.ndarray) -> None:
        """Plan the arrivals of ``rows`` (positions ``x`` (n, 4), engagements ``eng``)."""
        p = self.params
        x0 = x.take(rows, 0)
        # the entry angle by numpy's atan2, as the planner's numpy wrapper is given it
        ta0 = np.minimum(np.maximum(np.arctan2(x0[:, 3], x0[:, 2]), -p.phi), p.phi)
        t0 = time.perf_counter()
        state, logs = self._state, self._plan_logs
        if self.mode == "simplified":
            if self._inputs is None:  # (built at the first plan: a bad dt raises there)
                self._inputs = plan_inputs(p, tau_step=p.dt, **_plan_keywords(p))
            plan_rows(rows, x, ta0, eng, self._inputs, self._aim_const, state, logs)
        else:
            # the same premise and slack as the simplified set, which it includes
            res = stackelberg_full(p, x0[:, 0:2], ta0, tau_step=p.dt, **_plan_keywords(p))
            commit_plans(rows, x, ta0, eng, res.capturable, res.tau, res.theta, res.x_eng,
                         res.value, self._aim_const, state, logs)
        self.planning_time_s += time.perf_counter() - t0
        self.plans += len(rows)

    # convenience for benchmarks and the CLI
    def planning_ms_per_arrival(self) -> float:
        return 1000.0 * self.planning_time_s / max(self.plans, 1)

    def describe(self) -> dict[str, Any]:
        return {"mode": self.mode, "epsilon": self.epsilon, "closed_loop": self.closed_loop}

    def compiled_parts(self) -> tuple[Any, ...] | None:
        """What :mod:`cone_env.fastplay`'s compiled loop passes the compiled functions for
        this policy, as :meth:`_act` and :meth:`_plan` pass them (constants, state, logs, the
        planner's inputs, built here if no plan has been made); None for the full search."""
        if self.mode != "simplified":
            return None
        if self._inputs is None:
            p = self.params
            self._inputs = plan_inputs(p, tau_step=p.dt, **_plan_keywords(p))
        return (self._consts, self._state, self._pursuit_logs, self._inputs, self._aim_const,
                self._plan_logs)
