"""The game's step, written once: one game at a time, in the order the rules read
(SPEC section 2), compiled with numba and called on a batch by every consumer
through :class:`cone_env.core.BatchGame`.

For each unfinished game: the commands (a row of norm > 1 acts as its unit
direction), each player's move slid along the walls (:func:`slide`) and the
defender's clamped to the outer disc, the swept events on the motion segments
(:func:`crossing`: capture, breach, evasion; the earliest wins, a tie goes to
capture), the timeout, then the next arrival or the end of the episode. The
arithmetic is that of the vectorised geometry it replaced, operation for operation,
so trajectories are the same to the bit.

``NUMBA_DISABLE_JIT=1`` runs the same functions as plain Python (for a debugger);
compiled code is cached on disk (``cache=True``), so only the first import on a
machine compiles.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cone_env.geometry import _EPS, _ON_WALL

__all__ = ["UNIT2", "crossing", "scale_to_unit", "slide", "step_games"]

UNIT2 = 1.0 + 1e-12
"""Commands of squared norm up to this act as given; above, as their unit direction."""

INF = math.inf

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
def slide(
    px: float, py: float, qx: float, qy: float, c: float, s: float, apex: float, convex: bool
) -> tuple[float, float]:
    """The move ``p -> q`` slid along the walls of the sector ``|angle| <= phi``
    (``c, s = cos phi, sin phi``): in a convex cone the sector's nearest point to ``q``;
    otherwise, for a move that crosses a wall outside the rounded apex (radius
    ``apex``), the projection of ``q`` onto the first wall crossed, then the nearest
    point of the two wall rays if ``q`` still lies in the excluded wedge."""
    if convex:  # the nearest point of the sector: the ray on q's side of the axis
        if s * qx - abs(c * qy) >= 0.0:
            return qx, qy
        wy = -s if qy < 0.0 else s
        sv = max(qx * c + qy * wy, 0.0)
        return sv * c, sv * wy
    sp0 = s * px - c * py
    sp1 = s * px + c * py
    sq0 = s * qx - c * qy
    sq1 = s * qx + c * qy
    if not ((sp0 >= -_ON_WALL and sq0 < 0.0) or (sp1 >= -_ON_WALL and sq1 < 0.0)):
        return qx, qy
    lam0 = INF
    lam1 = INF
    if sp0 >= -_ON_WALL and sq0 < min(sp0, 0.0):
        lam0 = max(sp0, 0.0) / (sp0 - sq0)
    if sp1 >= -_ON_WALL and sq1 < min(sp1, 0.0):
        lam1 = max(sp1, 0.0) / (sp1 - sq1)
    dx = qx - px
    dy = qy - py
    l0 = min(lam0, 1.0)
    l1 = min(lam1, 1.0)
    # a crossing within the rounded apex passes round it
    if not ((px + l0 * dx) * c + (py + l0 * dy) * s > apex):
        lam0 = INF
    if not ((px + l1 * dx) * c + (py + l1 * dy) * -s > apex):
        lam1 = INF
    if min(lam0, lam1) < INF:
        wy = -s if lam1 < lam0 else s
        sv = max(qx * c + qy * wy, 0.0)
        qx = sv * c
        qy = sv * wy
    # (a non-convex sector: the union of the two walls' inner half-planes)
    if max(s * qx - c * qy, s * qx + c * qy) < 0.0:  # the nearest point of the two wall rays
        s0 = max(qx * c + qy * s, 0.0)
        s1 = max(qx * c + qy * -s, 0.0)
        x0, y0, x1, y1 = s0 * c, s0 * s, s1 * c, s1 * -s
        d0 = (x0 - qx) * (x0 - qx) + (y0 - qy) * (y0 - qy)
        d1 = (x1 - qx) * (x1 - qx) + (y1 - qy) * (y1 - qy)
        if d1 < d0:
            return x1, y1
        return x0, y0
    return qx, qy


@njit(cache=True)
def crossing(x0: float, y0: float, x1: float, y1: float, r2: float, sign: float) -> float:
    """Earliest ``lam`` in [0, 1] at which the segment ``x0 -> x1`` is inside the disc of
    squared radius ``r2`` about the origin (``sign = 1``) or outside it (``sign = -1``);
    0 if it starts there, ``inf`` if never."""
    ex = x1 - x0
    ey = y1 - y0
    a = ex * ex + ey * ey
    b = x0 * ex + y0 * ey
    # f(lam) = |x0 + lam e|^2 - r^2 = a lam^2 + 2 b lam + f0: the smaller root when
    # entering, the larger when leaving
    f0 = (x0 * x0 + y0 * y0) - r2
    disc = b * b - a * f0
    lam = (-b - sign * math.sqrt(max(disc, 0.0))) / max(a, _EPS)
    if sign * f0 <= 0.0:
        return 0.0
    if a > _EPS and disc >= 0.0 and lam >= 0.0 and lam <= 1.0:
        return lam
    return INF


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
        r2 = xd1 * xd1 + yd1 * yd1
        if r2 > r_out * r_out:
            f = r_out / math.sqrt(r2)
            xd1 *= f
            yd1 *= f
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
