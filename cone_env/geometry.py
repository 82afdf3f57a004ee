"""Batched plane geometry of the conical environment (paper Section II).

Every function takes arrays with a leading batch axis (any leading shape works
where noted) and is pure numpy. Points are ``(..., 2)`` arrays in world units.
"""

from __future__ import annotations

import functools

import numpy as np

from cone_env.params import GameParams

__all__ = [
    "angle",
    "apollonius_circle",
    "clamp_to_disc",
    "dot2",
    "first_circle_crossing",
    "first_distance_crossing",
    "in_environment",
    "in_sector",
    "in_target",
    "project_to_environment",
    "put_rows",
    "segment_circle_crossing",
    "slide_in_sector",
    "unit",
    "unit_rows",
    "wall_frames",
    "wall_sides",
]

_EPS = 1e-12
_ON_WALL = 1e-9  # distance within which a point counts as on a wall line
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


def apollonius_circle(
    xa: np.ndarray, xd: np.ndarray, nu: float, distance: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Centre ``alpha xa - beta xd`` and radius ``gamma |xa - xd|`` (eq. AC).

    ``distance``: ``|xa - xd|`` (as ``sqrt(dot2(d, d))``) when the caller has it already.
    """
    xa = np.asarray(xa, dtype=np.float64)
    xd = np.asarray(xd, dtype=np.float64)
    alpha = 1.0 / (1.0 - nu * nu)
    gamma = nu * alpha
    beta = nu * gamma
    centre = alpha * xa - beta * xd
    if distance is None:
        d = xa - xd
        distance = np.sqrt(dot2(d, d))
    return centre, gamma * distance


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


def unit_rows(v: np.ndarray) -> np.ndarray:
    """Rows of ``v`` (..., 2) scaled to unit length; zero rows stay zero."""
    return v / np.maximum(np.sqrt(dot2(v, v)), 1e-300)[..., None]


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


def slide_in_sector(p: np.ndarray, q: np.ndarray, phi: float, apex: float = _ON_WALL) -> np.ndarray:
    """End point of the move ``p -> q`` (both ``(B, 2)``, ``p`` in the sector) when
    the side walls are impenetrable: motion into a wall slides along it.

    For a straight wall, sliding (stop at the wall, keep the tangential part of
    the rest of the move) equals projecting ``q`` onto the wall's line.

    In a convex cone (``phi <= pi/2``) the end is the nearest point of the sector
    to ``q``: a move that ends beyond one wall slides along it, one that ends
    behind the apex stops at the apex or slides along the wall on its side.

    In a non-convex cone the end is the projection of ``q`` onto the wall ray the
    segment crosses first; the segment test catches a move that would tunnel
    through the thin forbidden wedge. A final projection onto the nearer wall ray
    keeps every result inside the sector (it matters only for moves through the
    apex). Only the rows whose move crosses a wall line are touched. ``apex``: a
    wall crossing closer than this to the apex passes round it (the corner is
    rounded), so a player that reached the apex up to rounding can turn round it.
    """
    if phi <= np.pi / 2:
        out = ~in_sector(q, phi, tol=0.0)
        n_out = np.count_nonzero(out)
        if not n_out:
            return q
        if n_out == len(out):  # (the core passes only such rows: no gather and scatter)
            return _nearest_in_convex_sector(q, phi)
        # (take and put_rows: numpy's fancy indexing of 2-D rows is several times slower)
        rows = out.nonzero()[0]
        q = q.copy()
        put_rows(q, rows, _nearest_in_convex_sector(q.take(rows, 0), phi))
        return q
    sp, sq = _wall_sides_rows(p, phi), _wall_sides_rows(q, phi)
    # a start that slid onto a wall may sit a rounding error outside it
    c = (sp >= -_ON_WALL) & (sq < 0.0)
    cross = c[0] | c[1]
    n_cross = np.count_nonzero(cross)
    if not n_cross:
        return q
    # the move crosses a line if it goes from the inner side (or on the line) to
    # strictly beyond it and farther out (a move ending outside, however it got
    # there, is caught by the slide's final projection)
    crossing = c & (sq < sp)
    if n_cross == len(cross):  # (the core passes only such rows: no gather and scatter)
        return _slide_rows(p, q.copy(), sp, sq, crossing, phi, apex)
    rows = cross.nonzero()[0]
    q = q.copy()
    slid = _slide_rows(
        p.take(rows, 0),
        q.take(rows, 0),
        sp.take(rows, 1),
        sq.take(rows, 1),
        crossing.take(rows, 1),
        phi,
        apex,
    )
    put_rows(q, rows, slid)
    return q


# The helpers below keep the wall axis first, ``(2, B)``: an operation between a
# row's column and a per-wall constant then runs along the batch. Along a trailing
# axis of 2, numpy's broadcasting loops cost several times more.


def _wall_sides_rows(x: np.ndarray, phi: float) -> np.ndarray:
    """:func:`wall_sides` of ``x`` (B, 2) as one ``(2, B)`` array (the same bits)."""
    _, _, _, nx, ny = _wall_columns(phi)
    return nx * x[:, 0] + ny * x[:, 1]


def _slide_rows(
    p: np.ndarray,
    q: np.ndarray,
    sp: np.ndarray,
    sq: np.ndarray,
    crossing: np.ndarray,
    phi: float,
    apex: float,
) -> np.ndarray:
    """:func:`slide_in_sector` in a non-convex cone, for rows whose move crosses a wall
    line (``sp``, ``sq``: their ``(2, B)`` wall sides; ``crossing``: which lines each
    move crosses). Overwrites and returns ``q``.

    Elementwise arithmetic only (no BLAS products), so a row's result does not
    depend on how many rows are processed with it.
    """
    _, wx, wy, _, _ = _wall_columns(phi)
    # the fraction of the move at the line (inf where it is not crossed; there
    # sp - sq may be 0, so only the crossed lines are divided)
    lam = np.full(sp.shape, np.inf)
    np.divide(np.maximum(sp, 0.0), sp - sq, out=lam, where=crossing)
    lam_c = np.minimum(lam, 1.0)
    px, py, qx, qy = p[:, 0], p[:, 1], q[:, 0], q[:, 1]
    hit_x = px + lam_c * (qx - px)
    hit_y = py + lam_c * (qy - py)
    s_hit = wx * hit_x + wy * hit_y  # coordinate along each wall ray
    # only the rays, not their extensions; a crossing at the apex itself blocks
    # nothing unless the move ends outside, which the projection below handles
    lam = np.where(s_hit > apex, lam, np.inf)
    # the wall crossed first (the first on a tie)
    k = (lam[1] < lam[0]).astype(np.intp)
    wall = np.minimum(lam[0], lam[1]) < np.inf
    if np.count_nonzero(wall):
        # (on every row and kept where a wall is hit: cheaper than picking the rows)
        cx, cy = _onto_ray(qx, qy, wx.take(k), wy.take(k))
        np.copyto(qx, cx, where=wall)
        np.copyto(qy, cy, where=wall)
    outside = ~in_sector(q, phi, tol=0.0)
    if np.count_nonzero(outside):
        o = outside.nonzero()[0]
        put_rows(q, o, _project_to_sector(q.take(o, 0), phi))
    return q


def _nearest_in_convex_sector(q: np.ndarray, phi: float) -> np.ndarray:
    """Nearest point of a convex sector (``phi <= pi/2``) to points ``q`` (B, 2) outside it.

    The nearest point of the wall ray on ``q``'s side of the axis: a point outside
    the sector with ``y > 0`` lies beyond the wall at ``+phi`` (and perhaps the
    other too), and by the sector's mirror symmetry that wall's ray is the nearer
    one (on the axis both give the apex). A nearest point of a convex set is the
    end of sliding along its walls, and never farther from a start inside it.
    """
    _, wx, wy, _, _ = _wall_columns(phi)
    k = (q[:, 1] < 0.0).astype(np.intp)
    out = np.empty_like(q)
    cx, cy = _onto_ray(q[:, 0], q[:, 1], wx.take(k), wy.take(k))
    out[:, 0] = cx
    out[:, 1] = cy
    return out


def _onto_ray(
    x: np.ndarray, y: np.ndarray, wx: np.ndarray, wy: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest point ``max(p . w, 0) w`` of the ray along the unit ``w`` to ``p = (x, y)``."""
    s = np.maximum(x * wx + y * wy, 0.0)
    return s * wx, s * wy


def _project_to_sector(x: np.ndarray, phi: float) -> np.ndarray:
    """Nearest point of the wall rays (the sector's boundary) to points outside it."""
    _, wx, wy, _, _ = _wall_columns(phi)
    x0, x1 = x[:, 0], x[:, 1]
    cx, cy = _onto_ray(x0, x1, wx, wy)  # (2, B): the nearest point of each ray
    dx, dy = cx - x0, cy - x1
    d2 = dx * dx + dy * dy
    # the nearer ray, the first on a tie (argmin's choice, without its overhead)
    k = d2[1] < d2[0]
    out = np.empty_like(x)
    out[:, 0] = np.where(k, cx[1], cx[0])
    out[:, 1] = np.where(k, cy[1], cy[0])
    return out


def project_to_environment(p: np.ndarray, q: np.ndarray, params: GameParams) -> np.ndarray:
    """Defender motion ``p -> q`` kept in ``R_E``: slide along the walls, then along
    the outer arc (radial projection, which is sliding for small steps)."""
    return clamp_to_disc(
        slide_in_sector(p, q, params.phi, APEX_RADIUS * params.r_out), params.r_out
    )


def clamp_to_disc(q: np.ndarray, radius: float) -> np.ndarray:
    """Points of ``q`` (B, 2) beyond ``radius`` moved radially onto the circle."""
    r2 = dot2(q, q)
    far = r2 > radius * radius
    if not np.count_nonzero(far):
        return q
    q = q.copy()
    rows = far.nonzero()[0]
    put_rows(q, rows, q.take(rows, 0) * (radius / np.sqrt(r2.take(rows)))[:, None])
    return q


def segment_circle_crossing(
    x0: np.ndarray, x1: np.ndarray, radius: np.ndarray | float, inward: np.ndarray | bool
) -> np.ndarray:
    """Earliest ``lam`` in [0, 1] at which the segment ``x0 + lam (x1 - x0)`` is inside
    the disc of ``radius`` about the origin (``inward=True``) or outside it
    (``inward=False``); ``inf`` if never. A start already there gives 0.

    ``x0``, ``x1``: ``(..., 2)``; ``radius`` and ``inward`` broadcast against
    ``x0[..., 0]``, so several tests on a batch run as one vectorised solve. Applied
    to the players' relative position it is the swept capture test: players that
    pass through each other within a step are caught.
    """
    sign = np.where(inward, 1.0, -1.0)
    return _crossing(np.asarray(x0, float), np.asarray(x1, float), np.square(radius), sign)


def _crossing(
    x0: np.ndarray, x1: np.ndarray, r2: np.ndarray | float, sign: np.ndarray
) -> np.ndarray:
    """:func:`segment_circle_crossing` with squared radii and signs (+1 entering,
    -1 leaving) precomputed, for the core's hot loop."""
    e = x1 - x0
    a = dot2(e, e)
    b = dot2(x0, e)
    # f(lam) = |x0 + lam e|^2 - r^2 = a lam^2 + 2 b lam + f0; we want the first lam
    # with sign * f(lam) <= 0: the smaller root when entering, the larger when leaving
    f0 = dot2(x0, x0) - r2
    disc = b * b - a * f0  # >= 0 iff the segment's line meets the circle
    lam = (-b - sign * np.sqrt(np.maximum(disc, 0.0))) / np.maximum(a, _EPS)
    root = (a > _EPS) & (disc >= 0.0) & (lam >= 0.0) & (lam <= 1.0)
    return np.where(sign * f0 <= 0.0, 0.0, np.where(root, lam, np.inf))


def first_distance_crossing(d0: np.ndarray, d1: np.ndarray, radius: float) -> np.ndarray:
    """Earliest ``lam`` in [0, 1] with ``|d0 + lam (d1 - d0)| <= radius``, else ``inf``."""
    return segment_circle_crossing(d0, d1, radius, True)


def first_circle_crossing(
    p0: np.ndarray, p1: np.ndarray, radius: float, inward: bool
) -> np.ndarray:
    """Earliest ``lam`` in [0, 1] where the segment ``p0 -> p1`` enters (``inward``) or
    leaves the disc of ``radius`` about the origin; ``inf`` if it does not."""
    return segment_circle_crossing(p0, p1, radius, inward)
