"""Shared helpers of the theory package: validation, parameter keys, small geometry."""

from __future__ import annotations

import math

import numpy as np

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


def wrap(angle: np.ndarray) -> np.ndarray:
    """Angle wrapped to ``(-pi, pi]``."""
    return np.pi - np.mod(np.pi - angle, 2.0 * np.pi)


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


def uniform_interp(x: np.ndarray, x0: float, step: float, values: np.ndarray) -> np.ndarray:
    """Linear interpolation on the uniform grid ``x0 + k step`` (clamped at both ends);
    faster than ``np.interp`` for large unsorted queries."""
    n = values.shape[0]
    if n == 1 or step <= 0.0:
        return np.full(np.shape(x), values[0])
    # (x - 0.0 == x exactly; np.minimum/np.maximum: np.clip without its overhead)
    u = np.minimum(np.maximum((x if x0 == 0.0 else x - x0) / step, 0.0), n - 1.0)
    k = np.minimum(u.astype(np.intp), n - 2)
    f = u - k
    v0 = values[k]
    return v0 + f * (values[k + 1] - v0)
