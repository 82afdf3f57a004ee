"""The game's step, written once: one game at a time, in the order the rules read
(SPEC section 2), compiled with numba and called on a batch by every consumer
through :class:`cone_env.core.BatchGame`.

For each unfinished game: the commands (a row of norm > 1 acts as its unit
direction), each player's move slid along the walls (:func:`slide`) and the
defender's clamped to the outer disc, the swept events on the motion segments
(:func:`~cone_env.geometry.crossing`: capture, breach, evasion; the earliest wins, a
tie goes to capture), the timeout, then the next arrival or the end of the episode.
The geometry (:func:`~cone_env.geometry.slide`, ``crossing``, ``clamp``) is
:mod:`cone_env.geometry`'s compiled scalar functions, the same code its numpy
wrappers run; trajectories are those of the numpy core this replaced, to the bit.

``NUMBA_DISABLE_JIT=1`` runs the same functions as plain Python (for a debugger);
compiled code is cached on disk (``cache=True``), so only the first import on a
machine compiles.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cone_env.geometry import INF, clamp, crossing, slide

__all__ = ["UNIT2", "admit", "observe_games", "scale_to_unit", "step_games"]

UNIT2 = 1.0 + 1e-12
"""Commands of squared norm up to this act as given; above, as their unit direction."""

# event codes (cone_env.core.Event; repeated here as compile-time constants)
_CAPTURE, _BREACH, _EVASION, _TIMEOUT = 1, 2, 3, 4


@njit(cache=True)
def scale_to_unit(ux: float, uy: float) -> tuple[float, float]:
    """A finite command of norm > 1 divided by its norm (too large to square: first by
    its largest component); shorter ones as they are."""
    n2 = ux * ux + uy * uy
    if n2 <= UNIT2:
        return ux, uy
    if n2 < INF:
        r = math.sqrt(n2)
        return ux / r, uy / r
    m = max(abs(ux), abs(uy))
    vx, vy = ux / m, uy / m
    r = math.sqrt(vx * vx + vy * vy)
    return vx / r, vy / r


@njit(cache=True)
def admit(
    i: int,
    pos: np.ndarray,
    entry: np.ndarray,
    arrivals: np.ndarray,
    due: np.ndarray,
    s_theta: np.ndarray,
    s_active: np.ndarray,
    s_t: np.ndarray,
    spawned: np.ndarray,
    step: int,
    wave: int,
    timed: bool,
) -> None:
    """The arrivals of game ``i`` at the end of episode step ``step``, into its free slots
    in order: ``"sequential"`` (not ``timed``), a wave of ``wave`` attackers when the
    field is empty; otherwise every attacker whose arrival step ``due[i, j]`` has come.
    An attacker that finds no free slot stays due and enters when one frees."""
    n = arrivals.shape[1]
    m = s_active.shape[0]
    j = spawned[i]
    if j >= n:
        return
    if not timed:
        for q in range(m):
            if s_active[q, i]:
                return
        last = min(j + wave, n)
    else:
        last = j
        while last < n and due[i, last] <= step:
            last += 1
    for q in range(m):
        if j >= last:
            break
        if s_active[q, i]:
            continue
        s_active[q, i] = True
        s_theta[q, i] = arrivals[i, j]
        s_t[q, i] = 0
        pos[1 + q, i, 0], pos[1 + q, i, 1] = entry[i, j, 0], entry[i, j, 1]
        j += 1
    spawned[i] = j


@njit(cache=True)
def step_games(
    pos: np.ndarray,
    u: np.ndarray,
    entry: np.ndarray,
    arrivals: np.ndarray,
    due: np.ndarray,
    s_theta: np.ndarray,
    s_active: np.ndarray,
    s_t: np.ndarray,
    spawned: np.ndarray,
    engagement: np.ndarray,
    steps: np.ndarray,
    counts: np.ndarray,
    done: np.ndarray,
    remaining: np.ndarray,
    event: np.ndarray,
    event_point: np.ndarray,
    terminated: np.ndarray,
    const: tuple[
        float, float, float, float, float, int, float, float, float, float, bool, int, bool
    ],
) -> int:
    """One step of every game, in place; returns how many engagements ended, or
    ``-1 - i`` if game ``i`` has a non-finite command (then nothing moved).

    ``pos`` (1 + m, B, 2) positions (the defender, then the m attacker slots); ``u``
    the commands, alike; ``entry`` (B, n, 2), ``arrivals`` (B, n) and ``due`` (B, n)
    each episode's entry points, angles and arrival steps (see :func:`admit`); slot
    arrays ``s_*`` are (m, B); ``event`` (m, B), ``event_point`` (m, B, 2) and
    ``terminated`` (B,) are written for every game. ``const``: dt, nu dt, cos phi,
    sin phi, the apex radius, the steps of a timeout, R_out, the squared radii of the
    capture, breach and evasion tests, whether the cone is convex, the attackers
    per wave and whether arrivals are timed (not ``"sequential"``)."""
    dt, nu_dt, c, s, apex, max_steps, r_out, rc2, r02, re2, convex, wave, timed = const
    b = pos.shape[1]
    m = s_active.shape[0]
    n = entry.shape[1]
    for i in range(b):  # commands are checked before any game moves
        for k in range(1 + m):
            if not (math.isfinite(u[k, i, 0]) and math.isfinite(u[k, i, 1])):
                return -1 - i
    ended = 0
    for i in range(b):
        for q in range(m):
            event[q, i] = 0
            event_point[q, i, 0] = 0.0
            event_point[q, i, 1] = 0.0
        terminated[i] = False
        if done[i]:  # a finished game does not move and counts no steps
            continue
        # 1. commands, each player's move slid along the walls
        xd0, yd0 = pos[0, i, 0], pos[0, i, 1]
        ux, uy = scale_to_unit(u[0, i, 0], u[0, i, 1])
        xd1, yd1 = slide(xd0, yd0, xd0 + ux * dt, yd0 + uy * dt, c, s, apex, convex)
        # 2. the defender also slides along the outer arc
        xd1, yd1 = clamp(xd1, yd1, r_out)
        pos[0, i, 0], pos[0, i, 1] = xd1, yd1
        steps[i] += 1
        ended_here = False
        for q in range(m):
            if not s_active[q, i]:
                continue
            xa0, ya0 = pos[1 + q, i, 0], pos[1 + q, i, 1]
            ux, uy = scale_to_unit(u[1 + q, i, 0], u[1 + q, i, 1])
            xa1, ya1 = slide(xa0, ya0, xa0 + ux * nu_dt, ya0 + uy * nu_dt, c, s, apex, convex)
            # 3. swept events: capture (the relative position enters the capture disc),
            # breach (the attacker enters the target), evasion (it leaves the outer disc)
            lam_c = crossing(xa0 - xd0, ya0 - yd0, xa1 - xd1, ya1 - yd1, rc2, 1.0)
            lam_b = crossing(xa0, ya0, xa1, ya1, r02, 1.0)
            lam_e = crossing(xa0, ya0, xa1, ya1, re2, -1.0)
            lam = min(lam_b, lam_e)
            lam1 = min(lam, 1.0)
            pos[1 + q, i, 0], pos[1 + q, i, 1] = xa1, ya1
            s_t[q, i] += 1
            # 4. the earliest event wins, a tie goes to capture; else the timeout
            ev = 0
            if lam_c <= lam1:
                ev = _CAPTURE
                lam1 = lam_c
            elif lam <= 1.0:
                ev = _BREACH if lam_b <= lam_e else _EVASION
            elif s_t[q, i] >= max_steps:
                ev = _TIMEOUT
            if ev == 0:
                continue
            ended_here = True
            ended += 1
            event[q, i] = ev
            px = xa0 + lam1 * (xa1 - xa0)
            py = ya0 + lam1 * (ya1 - ya0)
            event_point[q, i, 0], event_point[q, i, 1] = px, py
            counts[i, ev] += 1
            engagement[i] += 1
            # the attacker stays where its engagement ended until the slot is taken
            pos[1 + q, i, 0], pos[1 + q, i, 1] = px, py
            s_active[q, i] = False
            s_t[q, i] = 0
        # 5. the next arrivals, or the end of the episode
        eng = engagement[i]
        if eng >= n:
            terminated[i] = True
            done[i] = True
            remaining[i] = 0.0
        else:
            # admit can admit only after an engagement ended or when a timed arrival is
            # due: called only then (a call, passing eight arrays, would triple the step)
            j = spawned[i]
            if ended_here or (timed and j < n and due[i, j] <= steps[i]):
                admit(i, pos, entry, arrivals, due, s_theta, s_active, s_t, spawned, steps[i],
                      wave, timed)
            if ended_here:  # (it changes with the engagement count only)
                remaining[i] = (n - eng) / n
    return ended


@njit(cache=True)
def observe_games(
    pos: np.ndarray,
    s_active: np.ndarray,
    s_t: np.ndarray,
    remaining: np.ndarray,
    rho_a2: float,
    rho_d2: float,
    obs_scale: float,
    t_scale: float,
    out_d: np.ndarray,
    out_a: np.ndarray,
) -> None:
    """Every player's observation of every game (the tables of :mod:`cone_env.core`),
    each entry computed in float64 and rounded once to float32: the defender's into
    ``out_d`` (B, 3 + 4 m), the attacker slots' into ``out_a`` (m B, 7, or 8 with the
    slot's active flag when m > 1). What a player does not sense is exactly +0.0, so
    nothing of it (not even a sign) reaches the player: the defender for an attacker
    beyond ``rho_a``, an attacker for the defender beyond ``rho_d``."""
    m = s_active.shape[0]
    flag = out_a.shape[1] > 7
    b = pos.shape[1]
    for i in range(b):
        xd, yd = pos[0, i, 0] * obs_scale, pos[0, i, 1] * obs_scale
        out_d[i, 0], out_d[i, 1] = xd, yd
        out_d[i, 2 + 4 * m] = remaining[i]
        for q in range(m):
            active = s_active[q, i]
            dx = pos[0, i, 0] - pos[1 + q, i, 0]
            dy = pos[0, i, 1] - pos[1 + q, i, 1]
            d2 = dx * dx + dy * dy
            xa, ya = pos[1 + q, i, 0] * obs_scale, pos[1 + q, i, 1] * obs_scale
            t = s_t[q, i] * t_scale
            seen = active and d2 <= rho_d2  # the defender sees this attacker
            j = 2 + 4 * q
            out_d[i, j], out_d[i, j + 1] = (xa, ya) if seen else (0.0, 0.0)
            out_d[i, j + 2] = 1.0 if seen else 0.0
            out_d[i, j + 3] = t if seen else 0.0
            sensed = active and d2 <= rho_a2  # this attacker senses the defender
            r = q * b + i  # (its row, slot-major)
            out_a[r, 0], out_a[r, 1] = xa, ya
            out_a[r, 2], out_a[r, 3] = (xd, yd) if sensed else (0.0, 0.0)
            out_a[r, 4] = 1.0 if sensed else 0.0
            out_a[r, 5] = t
            out_a[r, 6] = remaining[i]
            if flag:
                out_a[r, 7] = 1.0 if active else 0.0
