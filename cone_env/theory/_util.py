"""Shared helpers of the theory package: validation, parameter keys, small geometry.

The scalar helpers the compiled planners call (:func:`wrap_angle`, :func:`interp_step`,
:func:`target_distance`, :func:`sector_max_radius`) are numba functions of one point;
:func:`wrap` and :func:`uniform_interp` run them over arrays.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cone_env.geometry import dot2
from cone_env.params import GameParams

__all__ = [
    "GeometryKey",
    "as_array",
    "as_points",
    "geometry_key",
    "params_from_key",
]

GeometryKey = tuple[float, float, float, float, float]

REL_TOL = 1e-9
"""Relative tolerance (times the length scale ``r0 + rho_t``) of the geometric tests."""


def geometry_key(params: GameParams) -> GeometryKey:
    """The geometry fields ``(r0, rho_a, rho_t, nu, phi)`` that every theory table depends on."""
    if not isinstance(params, GameParams):
        raise ValueError(f"params must be a GameParams, got {type(params).__name__}")
    return (params.r0, params.rho_a, params.rho_t, params.nu, params.phi)


def params_from_key(key: GeometryKey) -> GameParams:
    r0, rho_a, rho_t, nu, phi = key
    # the tables depend on the geometry only; capture_radius = rho_a is valid for every
    # geometry that some valid GameParams has (the default 0.05 is not when rho_a < 0.05)
    return GameParams(r0=r0, rho_a=rho_a, rho_t=rho_t, nu=nu, phi=phi, capture_radius=rho_a)


def as_array(name: str, x: object, *, allow_inf: bool = False) -> np.ndarray:
    """``x`` as a float64 array; non-finite entries (or NaN when ``allow_inf``) raise."""
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of real numbers: {exc}") from None
    good = ~np.isnan(arr) if allow_inf else np.isfinite(arr)
    if np.count_nonzero(good) < good.size:
        bad = ~good
        raise ValueError(f"{name} must be finite, got {arr[bad].ravel()[:3]} ...")
    return arr


def as_points(name: str, x: object) -> np.ndarray:
    """``x`` as a finite float64 array of shape ``(..., 2)``."""
    arr = as_array(name, x)
    if arr.ndim == 0 or arr.shape[-1] != 2:
        raise ValueError(f"{name} must have shape (..., 2), got {arr.shape}")
    return arr


def length_tol(params: GameParams) -> float:
    """Absolute length tolerance, scale invariant."""
    return REL_TOL * (params.r0 + params.rho_t)


@njit(cache=True)
def wrap_angle(a: float) -> float:
    """One angle wrapped to ``(-pi, pi]`` (float ``%`` is numpy's ``mod``, to the bit)."""
    t = math.pi - a
    if 0.0 <= t < 2.0 * math.pi:  # t % 2 pi is t itself: skip the (slow) fmod
        return math.pi - t
    return math.pi - t % (2.0 * math.pi)


@njit(cache=True)
def _wrap_rows(x: np.ndarray, out: np.ndarray) -> None:
    for i in range(x.shape[0]):
        out[i] = wrap_angle(x[i])


def wrap(angle: np.ndarray | float) -> np.ndarray:
    """Angles wrapped to ``(-pi, pi]`` (:func:`wrap_angle` over an array)."""
    x = np.asarray(angle, dtype=np.float64)
    out = np.empty(x.shape)
    _wrap_rows(np.ascontiguousarray(x).reshape(-1), out.reshape(-1))
    return out[()] if out.ndim == 0 else out


def rot(points: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotate ``(..., 2)`` points by ``angle`` (broadcast over the leading axes)."""
    c, s = np.cos(angle), np.sin(angle)
    x, y = points[..., 0], points[..., 1]
    return np.stack((c * x - s * y, s * x + c * y), axis=-1)


def hypot2(p: np.ndarray) -> np.ndarray:
    return np.sqrt(dot2(p, p))


def check_choice(name: str, value: str, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")
    return value


def half_pi() -> float:
    return math.pi / 2


@njit(cache=True)
def interp_step(x: float, x0: float, step: float, values: np.ndarray) -> float:
    """``values`` on the uniform grid ``x0 + k step`` linearly interpolated at ``x``
    (clamped at both ends)."""
    n = values.shape[0]
    if n == 1 or step <= 0.0:
        return values[0]
    u = min(max((x - x0) / step, 0.0), n - 1.0)  # (x - 0.0 == x exactly)
    k = min(int(u), n - 2)
    v0 = values[k]
    return v0 + (u - k) * (values[k + 1] - v0)


@njit(cache=True)
def _interp_rows(x: np.ndarray, x0: float, step: float, values: np.ndarray,
                 out: np.ndarray) -> None:
    for i in range(x.shape[0]):
        out[i] = interp_step(x[i], x0, step, values)


def uniform_interp(x: np.ndarray, x0: float, step: float, values: np.ndarray) -> np.ndarray:
    """Linear interpolation on the uniform grid ``x0 + k step`` (clamped at both ends;
    :func:`interp_step` over an array); faster than ``np.interp`` for unsorted queries."""
    xa = np.asarray(x, dtype=np.float64)
    out = np.empty(xa.shape)
    _interp_rows(np.ascontiguousarray(xa).reshape(-1), float(x0), float(step),
                 np.ascontiguousarray(values, dtype=np.float64), out.reshape(-1))
    return out[()] if out.ndim == 0 else out


@njit(cache=True)
def target_distance(x: float, y: float, abs_angle: float, r0: float, phi: float) -> float:
    """Exact distance from the point ``(x, y)`` (``abs_angle = |angle x|``, from the
    caller's atan2) to the target R_T (eq. guard_condition): the arc if the point is in
    the sector, else the nearer wall segment."""
    d = max(math.sqrt(x * x + y * y) - r0, 0.0) if abs_angle <= phi else math.inf
    for sgn in (1.0, -1.0):
        wx, wy = math.cos(sgn * phi), math.sin(sgn * phi)
        s = min(max(x * wx + y * wy, 0.0), r0)
        d = min(d, math.hypot(x - s * wx, y - s * wy))
    return d


@njit(cache=True)
def sector_max_radius(
    cx: float, cy: float, abs_angle: float, rho: float, phi: float
) -> float:
    """Exact ``max |x|`` over the disc (centre ``(cx, cy)``, ``abs_angle = |angle c|``,
    radius ``rho``) intersected with the sector ``|angle x| <= phi`` (eq.
    escape_condition); ``-inf`` when empty. The maximum of the convex ``|x|`` is on the
    intersection's boundary: the disc's farthest point if in the sector, else the far
    end of a wall chord, or (degenerately) the apex."""
    cn = math.sqrt(cx * cx + cy * cy)
    best = cn + rho if abs_angle <= phi else -math.inf
    for sgn in (1.0, -1.0):
        cw = cx * math.cos(sgn * phi) + cy * math.sin(sgn * phi)
        disc = cw * cw - cn * cn + rho * rho
        s_hi = cw + math.sqrt(max(disc, 0.0))
        if disc >= 0.0 and s_hi >= 0.0:
            best = max(best, s_hi)
    return max(best, 0.0) if cn <= rho else best


@njit(cache=True)
def _target_distance_rows(x: np.ndarray, ang: np.ndarray, r0: float, phi: float,
                          out: np.ndarray) -> None:
    for i in range(x.shape[0]):
        out[i] = target_distance(x[i, 0], x[i, 1], ang[i], r0, phi)


@njit(cache=True)
def _sector_max_radius_rows(c: np.ndarray, ang: np.ndarray, rho: np.ndarray, phi: float,
                            out: np.ndarray) -> None:
    for i in range(c.shape[0]):
        out[i] = sector_max_radius(c[i, 0], c[i, 1], ang[i], rho[i], phi)


def _abs_angle(p: np.ndarray) -> np.ndarray:
    """``|angle p|`` of rows ``p`` (N, 2), numpy's ``arctan2`` (the callers' bits)."""
    return np.ascontiguousarray(np.abs(np.arctan2(p[:, 1], p[:, 0])))


def target_distances(x: np.ndarray, r0: float, phi: float) -> np.ndarray:
    """:func:`target_distance` of each point of ``x`` (..., 2), shape (...)."""
    rows = np.ascontiguousarray(x, dtype=np.float64).reshape(-1, 2)
    out = np.empty(x.shape[:-1])
    _target_distance_rows(rows, _abs_angle(rows), float(r0), float(phi), out.reshape(-1))
    return out[()] if out.ndim == 0 else out


def sector_max_radii(c: np.ndarray, rho: np.ndarray, phi: float) -> np.ndarray:
    """:func:`sector_max_radius` of each disc (centres ``c`` (..., 2), radii ``rho``
    broadcast against them), shape the broadcast of ``c[..., 0]`` and ``rho``."""
    shape = np.broadcast_shapes(c.shape[:-1], np.shape(rho))
    rows = np.ascontiguousarray(np.broadcast_to(c, (*shape, 2)), dtype=np.float64).reshape(-1, 2)
    rr = np.ascontiguousarray(np.broadcast_to(rho, shape), dtype=np.float64).reshape(-1)
    out = np.empty(shape)
    _sector_max_radius_rows(rows, _abs_angle(rows), rr, float(phi), out.reshape(-1))
    return out[()] if out.ndim == 0 else out
