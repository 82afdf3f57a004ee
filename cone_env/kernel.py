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

__all__ = ["UNIT2", "observe_games", "scale_to_unit", "step_games"]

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
def step_games(
    pos: np.ndarray,
    u: np.ndarray,
    entry: np.ndarray,
    arrivals: np.ndarray,
    theta_a0: np.ndarray,
    engagement: np.ndarray,
    t_steps: np.ndarray,
    steps: np.ndarray,
    counts: np.ndarray,
    done: np.ndarray,
    remaining: np.ndarray,
    event: np.ndarray,
    event_point: np.ndarray,
    terminated: np.ndarray,
    const: tuple[float, float, float, float, float, int, float, float, float, float, bool],
) -> int:
    """One step of every game, in place; returns how many engagements ended, or
    ``-1 - i`` if game ``i`` has a non-finite command (then nothing moved).

    ``pos`` (2, B, 2) positions (defender, attacker); ``u`` (2, B, 2) commands;
    ``entry`` (B, n, 2) and ``arrivals`` (B, n) each episode's entry points and
    angles; ``event``, ``event_point``, ``terminated`` are written for every game.
    ``const``: dt, nu dt, cos phi, sin phi, the apex radius, the steps of a timeout,
    R_out, and the squared radii of the capture, breach and evasion tests, and
    whether the cone is convex."""
    dt, nu_dt, c, s, apex, max_steps, r_out, rc2, r02, re2, convex = const
    b = pos.shape[1]
    n = entry.shape[1]
    for i in range(b):  # commands are checked before any game moves
        for k in range(2):
            if not (math.isfinite(u[k, i, 0]) and math.isfinite(u[k, i, 1])):
                return -1 - i
    ended = 0
    for i in range(b):
        event[i] = 0
        event_point[i, 0] = 0.0
        event_point[i, 1] = 0.0
        terminated[i] = False
        if done[i]:  # a finished game does not move and counts no steps
            continue
        # 1. commands, each player's move slid along the walls
        xd0, yd0, xa0, ya0 = pos[0, i, 0], pos[0, i, 1], pos[1, i, 0], pos[1, i, 1]
        ux, uy = scale_to_unit(u[0, i, 0], u[0, i, 1])
        xd1, yd1 = slide(xd0, yd0, xd0 + ux * dt, yd0 + uy * dt, c, s, apex, convex)
        ux, uy = scale_to_unit(u[1, i, 0], u[1, i, 1])
        xa1, ya1 = slide(xa0, ya0, xa0 + ux * nu_dt, ya0 + uy * nu_dt, c, s, apex, convex)
        # 2. the defender also slides along the outer arc
        xd1, yd1 = clamp(xd1, yd1, r_out)
        # 3. swept events: capture (the relative position enters the capture disc),
        # breach (the attacker enters the target), evasion (it leaves the outer disc)
        lam_c = crossing(xa0 - xd0, ya0 - yd0, xa1 - xd1, ya1 - yd1, rc2, 1.0)
        lam_b = crossing(xa0, ya0, xa1, ya1, r02, 1.0)
        lam_e = crossing(xa0, ya0, xa1, ya1, re2, -1.0)
        lam = min(lam_b, lam_e)
        lam1 = min(lam, 1.0)
        pos[0, i, 0], pos[0, i, 1], pos[1, i, 0], pos[1, i, 1] = xd1, yd1, xa1, ya1
        steps[i] += 1
        t_steps[i] += 1
        # 4. the earliest event wins, a tie goes to capture; else the timeout
        ev = 0
        if lam_c <= lam1:
            ev = _CAPTURE
            lam1 = lam_c
        elif lam <= 1.0:
            ev = _BREACH if lam_b <= lam_e else _EVASION
        elif t_steps[i] >= max_steps:
            ev = _TIMEOUT
        if ev == 0:
            continue
        ended += 1
        event[i] = ev
        px = xa0 + lam1 * (xa1 - xa0)
        py = ya0 + lam1 * (ya1 - ya0)
        event_point[i, 0], event_point[i, 1] = px, py
        counts[i, ev] += 1
        # 5. the next arrival, or the end of the episode
        eng = engagement[i] + 1
        engagement[i] = eng
        t_steps[i] = 0
        if eng >= n:
            terminated[i] = True
            done[i] = True
            pos[1, i, 0], pos[1, i, 1] = px, py  # the last attacker stays where it ended
            remaining[i] = 0.0
        else:
            theta_a0[i] = arrivals[i, eng]
            pos[1, i, 0], pos[1, i, 1] = entry[i, eng, 0], entry[i, eng, 1]
            remaining[i] = (n - eng) / n
    return ended


@njit(cache=True)
def observe_games(
    pos: np.ndarray,
    done: np.ndarray,
    t_steps: np.ndarray,
    remaining: np.ndarray,
    rho_a2: float,
    obs_scale: float,
    t_scale: float,
    out: np.ndarray,
) -> None:
    """Both players' observations of every game into ``out`` (2, B, 7) float32 (the
    tables of :mod:`cone_env.core`): each entry computed in float64 and rounded once.
    The attacker's defender entries are exactly +0.0 unless it senses the defender,
    so nothing (not even a sign) of an unsensed defender reaches it."""
    for i in range(pos.shape[1]):
        active = not done[i]
        dx = pos[0, i, 0] - pos[1, i, 0]
        dy = pos[0, i, 1] - pos[1, i, 1]
        seen = active and dx * dx + dy * dy <= rho_a2
        xd, yd = pos[0, i, 0] * obs_scale, pos[0, i, 1] * obs_scale
        xa, ya = pos[1, i, 0] * obs_scale, pos[1, i, 1] * obs_scale
        t = t_steps[i] * t_scale
        out[0, i, 0], out[0, i, 1] = xd, yd
        out[0, i, 2], out[0, i, 3] = (xa, ya) if active else (0.0, 0.0)
        out[0, i, 4] = 1.0 if active else 0.0
        out[1, i, 0], out[1, i, 1] = xa, ya
        out[1, i, 2], out[1, i, 3] = (xd, yd) if seen else (0.0, 0.0)
        out[1, i, 4] = 1.0 if seen else 0.0
        for k in range(2):
            out[k, i, 5] = t
            out[k, i, 6] = remaining[i]
