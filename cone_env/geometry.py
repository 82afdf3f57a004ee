"""Batched plane geometry of the conical environment (paper Section II).

Every function takes arrays with a leading batch axis (any leading shape works
where noted). Points are ``(..., 2)`` arrays in world units. The rules the game's
step applies (:func:`slide` along the walls, :func:`clamp` to the outer disc, the swept
:func:`crossing` of a circle) are compiled scalar functions, written once: the kernel
(:mod:`cone_env.kernel`) calls them per game, and :func:`slide_in_sector`,
:func:`clamp_to_disc` and :func:`segment_circle_crossing` run them over arrays.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit

from cone_env.params import GameParams

__all__ = [
    "angle",
    "apollonius",
    "apollonius_circle",
    "clamp",
    "clamp_to_disc",
    "crossing",
    "dot2",
    "first_circle_crossing",
    "first_distance_crossing",
    "in_environment",
    "in_sector",
    "in_target",
    "project_to_environment",
    "put_rows",
    "segment_circle_crossing",
    "slide",
    "slide_in_sector",
    "unit",
    "unit_rows",
    "unit_xy",
    "wall_frames",
    "wall_sides",
]

_EPS = 1e-12
_ON_WALL = 1e-9  # distance within which a point counts as on a wall line
INF = math.inf
APEX_RADIUS = 1e-6
"""Radius of the rounded apex of a non-convex cone, relative to ``r0 + rho_t``: moves that
cross a wall this close to the apex pass round it. Far below a step, above float32
rounding of positions. (In a convex cone a slide ends at the nearest point of the
sector, which needs no such rule.)"""


def unit(theta: np.ndarray | float) -> np.ndarray:
    """``u(theta) = [cos theta, sin theta]`` with a trailing axis of 2."""
    theta = np.asarray(theta, dtype=np.float64)
    out = np.empty((*theta.shape, 2))
    np.cos(theta, out=out[..., 0])
    np.sin(theta, out=out[..., 1])
    return out


def angle(x: np.ndarray) -> np.ndarray:
    """``angle x = atan2(x[1], x[0])`` (the paper's notation)."""
    x = np.asarray(x, dtype=np.float64)
    return np.arctan2(x[..., 1], x[..., 0])


@njit(cache=True)
def apollonius(
    xax: float, xay: float, xdx: float, xdy: float, nu: float, distance: float
) -> tuple[float, float, float]:
    """Centre ``alpha xa - beta xd`` and radius ``gamma |xa - xd|`` (eq. AC) of one pair;
    ``distance`` is ``|xa - xd|``."""
    alpha = 1.0 / (1.0 - nu * nu)
    gamma = nu * alpha
    beta = nu * gamma
    return alpha * xax - beta * xdx, alpha * xay - beta * xdy, gamma * distance


@njit(cache=True)
def _apollonius_rows(xa: np.ndarray, xd: np.ndarray, nu: float, dist: np.ndarray,
                     known: bool, centre: np.ndarray, radius: np.ndarray) -> None:
    for i in range(xa.shape[0]):
        if known:
            d = dist[i]
        else:  # sqrt(dot2(xa - xd, xa - xd)), the same bits
            dx, dy = xa[i, 0] - xd[i, 0], xa[i, 1] - xd[i, 1]
            d = math.sqrt(dx * dx + dy * dy)
        centre[i, 0], centre[i, 1], radius[i] = apollonius(
            xa[i, 0], xa[i, 1], xd[i, 0], xd[i, 1], nu, d
        )


def apollonius_circle(
    xa: np.ndarray, xd: np.ndarray, nu: float, distance: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Centres ``alpha xa - beta xd`` and radii ``gamma |xa - xd|`` (eq. AC; the compiled
    :func:`apollonius` over broadcast ``(..., 2)`` arrays).

    ``distance``: ``|xa - xd|`` (as ``sqrt(dot2(d, d))``) when the caller has it already.
    """
    xa, xd = np.asarray(xa, np.float64), np.asarray(xd, np.float64)
    if xa.shape != xd.shape:
        xa, xd = np.broadcast_arrays(xa, xd)
    shape = xa.shape[:-1]
    known = distance is not None
    dist = np.zeros(1)
    if known:
        dist = np.ascontiguousarray(np.broadcast_to(np.asarray(distance, np.float64), shape))
    centre, radius = np.empty((*shape, 2)), np.empty(shape)
    _apollonius_rows(_rows(xa), _rows(xd), float(nu), dist.reshape(-1), known,
                     centre.reshape(-1, 2), radius.reshape(-1))
    return centre, (radius[()] if radius.ndim == 0 else radius)


@functools.lru_cache(maxsize=64)
def wall_frames(phi: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit directions ``w`` (2, 2) of the walls at ``+phi`` and ``-phi`` and their
    inward normals ``n`` (2, 2): a point ``x`` is on the inner side of wall ``k``
    iff ``n[k] . x >= 0``. Cached; the arrays are read-only."""
    c, s = np.cos(phi), np.sin(phi)
    w = np.array([[c, s], [c, -s]])
    n = np.array([[s, -c], [s, c]])
    w.flags.writeable = False
    n.flags.writeable = False
    return w, n


@functools.lru_cache(maxsize=64)
def _wall_columns(
    phi: float,
) -> tuple[tuple[float, float], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(cos phi, sin phi)`` and the columns of :func:`wall_frames`' ``w`` and ``n`` as
    ``(2, 1)`` arrays, for the wall-major helpers below (the same values, cached:
    numpy's cos and slicing cost more than the hot loop's arithmetic)."""
    w, n = wall_frames(phi)
    cols = [np.ascontiguousarray(a[:, j : j + 1]) for a in (w, n) for j in (0, 1)]
    for a in cols:
        a.flags.writeable = False
    return (float(w[0, 0]), float(w[0, 1])), *cols


@njit(cache=True)
def unit_xy(x: float, y: float) -> tuple[float, float]:
    """``(x, y)`` scaled to unit length; the zero vector stays zero."""
    m = max(math.sqrt(x * x + y * y), 1e-300)
    return x / m, y / m


@njit(cache=True)
def _unit_rows(v: np.ndarray, out: np.ndarray) -> None:
    for i in range(v.shape[0]):
        out[i, 0], out[i, 1] = unit_xy(v[i, 0], v[i, 1])


def unit_rows(v: np.ndarray) -> np.ndarray:
    """Rows of ``v`` (..., 2) scaled to unit length; zero rows stay zero
    (:func:`unit_xy` over the rows)."""
    v = np.asarray(v, dtype=np.float64)
    out = np.empty(v.shape)
    _unit_rows(_rows(v), out.reshape(-1, 2))
    return out


def dot2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product ``a0 b0 + a1 b1`` over the trailing axis of 2: one product
    of the whole arrays, then one sum of its two columns (numpy's reductions over a
    length-2 axis are several times slower; the same bits as the written-out sum)."""
    s = a * b
    return s[..., 0] + s[..., 1]


def put_rows(dst: np.ndarray, rows: np.ndarray, src: np.ndarray) -> None:
    """``dst[rows] = src`` for float64 points ``dst`` (N, 2) and ``src`` (len(rows), 2).

    Through complex views, one item per point: numpy scatters into a 1-D array
    several times faster than into rows of a 2-D one (a copy, so the same bits).
    The gather's counterpart is ``src.take(rows, 0)``, which is fast already.
    """
    if (
        dst.ndim == src.ndim == 2
        and dst.dtype == src.dtype == np.float64
        and dst.flags.c_contiguous
        and src.flags.c_contiguous
    ):
        dst.view(np.complex128)[:, 0][rows] = src.view(np.complex128)[:, 0]
    else:
        dst[rows] = src


def wall_sides(x: np.ndarray, phi: float) -> tuple[np.ndarray, np.ndarray]:
    """Signed distances ``n_k . x`` of points to the lines of the walls at ``+phi``
    and ``-phi`` (>= 0 on the sector's side)."""
    c, s = _wall_columns(phi)[0]
    return s * x[..., 0] - c * x[..., 1], s * x[..., 0] + c * x[..., 1]


def in_sector(x: np.ndarray, phi: float, tol: float = 1e-9) -> np.ndarray:
    """``|angle x| <= phi`` (with the apex included), for convex and non-convex cones.

    For ``phi <= pi/2`` the sector is the intersection of the two walls' inner
    half-planes, for ``phi > pi/2`` their union; ``tol`` absorbs rounding of
    points that slid onto a wall.
    """
    x = np.asarray(x, dtype=np.float64)
    c, s = _wall_columns(phi)[0]
    # the wall sides are s x -+ c y; in floats their min and max are exactly
    # s x - |c y| and s x + |c y| (rounding is monotone): one product fewer
    sx, cy = s * x[..., 0], np.abs(c * x[..., 1])
    if phi <= np.pi / 2:
        return sx - cy >= -tol
    return sx + cy >= -tol


def in_target(x: np.ndarray, params: GameParams, tol: float = 1e-9) -> np.ndarray:
    """Membership of the target ``R_T = {|x| <= r0, |angle x| <= phi}``."""
    x = np.asarray(x, dtype=np.float64)
    return (np.linalg.norm(x, axis=-1) <= params.r0 + tol) & in_sector(x, params.phi, tol)


def in_environment(x: np.ndarray, params: GameParams, tol: float = 1e-9) -> np.ndarray:
    """Membership of the environment ``R_E = {|x| <= r0 + rho_t, |angle x| <= phi}``."""
    x = np.asarray(x, dtype=np.float64)
    return (np.linalg.norm(x, axis=-1) <= params.r_out + tol) & in_sector(x, params.phi, tol)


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
def clamp(qx: float, qy: float, radius: float) -> tuple[float, float]:
    """A point beyond ``radius`` moved radially onto the circle (sliding along the outer
    arc, for small steps); others as they are."""
    r2 = qx * qx + qy * qy
    if r2 > radius * radius:
        f = radius / math.sqrt(r2)
        return qx * f, qy * f
    return qx, qy


# numpy wrappers: the compiled scalars above, row by row (for the theory, the agents
# and the tests; the kernel calls the scalars directly)
@njit(cache=True)
def _slide_rows(p: np.ndarray, q: np.ndarray, c: float, s: float, apex: float, convex: bool,
                out: np.ndarray) -> None:
    for i in range(p.shape[0]):
        out[i, 0], out[i, 1] = slide(p[i, 0], p[i, 1], q[i, 0], q[i, 1], c, s, apex, convex)


@njit(cache=True)
def _crossing_rows(x0: np.ndarray, x1: np.ndarray, r2: np.ndarray, sign: np.ndarray,
                   out: np.ndarray) -> None:
    for i in range(x0.shape[0]):
        out[i] = crossing(x0[i, 0], x0[i, 1], x1[i, 0], x1[i, 1], r2[i], sign[i])


@njit(cache=True)
def _clamp_rows(q: np.ndarray, radius: float, out: np.ndarray) -> None:
    for i in range(q.shape[0]):
        out[i, 0], out[i, 1] = clamp(q[i, 0], q[i, 1], radius)


def _rows(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float64).reshape(-1, 2)


def slide_in_sector(p: np.ndarray, q: np.ndarray, phi: float, apex: float = _ON_WALL) -> np.ndarray:
    """End points of the moves ``p -> q`` (``(B, 2)``, ``p`` in the sector) when the side
    walls are impenetrable: motion into a wall slides along it (:func:`slide`).

    In a convex cone (``phi <= pi/2``) the end is the nearest point of the sector to
    ``q``. In a non-convex cone it is the projection of ``q`` onto the wall ray the
    segment crosses first (a crossing within ``apex`` of the apex passes round it: the
    corner is rounded), then the nearest point of the two wall rays if ``q`` still lies
    in the excluded wedge (moves through the apex).
    """
    q = np.asarray(q, dtype=np.float64)
    out = np.empty(q.shape)
    _slide_rows(_rows(p), _rows(q), float(np.cos(phi)), float(np.sin(phi)), float(apex),
                bool(phi <= np.pi / 2), out.reshape(-1, 2))
    return out


def clamp_to_disc(q: np.ndarray, radius: float) -> np.ndarray:
    """Points of ``q`` (B, 2) beyond ``radius`` moved radially onto the circle (:func:`clamp`)."""
    q = np.asarray(q, dtype=np.float64)
    out = np.empty(q.shape)
    _clamp_rows(_rows(q), float(radius), out.reshape(-1, 2))
    return out


def segment_circle_crossing(
    x0: np.ndarray, x1: np.ndarray, radius: np.ndarray | float, inward: np.ndarray | bool
) -> np.ndarray:
    """Earliest ``lam`` in [0, 1] at which the segment ``x0 + lam (x1 - x0)`` is inside
    the disc of ``radius`` about the origin (``inward=True``) or outside it
    (``inward=False``); ``inf`` if never. A start already there gives 0 (:func:`crossing`).

    ``x0``, ``x1``: ``(..., 2)``; ``radius`` and ``inward`` broadcast against
    ``x0[..., 0]``, so several tests on a batch run as one call. Applied to the
    players' relative position it is the swept capture test: players that pass through
    each other within a step are caught.
    """
    x0, x1 = np.broadcast_arrays(np.asarray(x0, float), np.asarray(x1, float))
    shape = x0.shape[:-1]
    r2 = np.broadcast_to(np.square(np.asarray(radius, float)), shape)
    sign = np.broadcast_to(np.where(inward, 1.0, -1.0), shape)
    out = np.empty(shape)
    _crossing_rows(_rows(x0), _rows(x1), np.ascontiguousarray(r2).reshape(-1),
                   np.ascontiguousarray(sign).reshape(-1), out.reshape(-1))
    return out


def project_to_environment(p: np.ndarray, q: np.ndarray, params: GameParams) -> np.ndarray:
    """Defender motion ``p -> q`` kept in ``R_E``: slide along the walls, then along
    the outer arc (radial projection, which is sliding for small steps)."""
    return clamp_to_disc(
        slide_in_sector(p, q, params.phi, APEX_RADIUS * params.r_out), params.r_out
    )


def first_distance_crossing(d0: np.ndarray, d1: np.ndarray, radius: float) -> np.ndarray:
    """Earliest ``lam`` in [0, 1] with ``|d0 + lam (d1 - d0)| <= radius``, else ``inf``."""
    return segment_circle_crossing(d0, d1, radius, True)


def first_circle_crossing(
    p0: np.ndarray, p1: np.ndarray, radius: float, inward: bool
) -> np.ndarray:
    """Earliest ``lam`` in [0, 1] where the segment ``p0 -> p1`` enters (``inward``) or
    leaves the disc of ``radius`` about the origin; ``inf`` if it does not."""
    return segment_circle_crossing(p0, p1, radius, inward)
