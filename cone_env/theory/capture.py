"""Capture probability P(x) (Lemma 3, label capture_prob) and capture points
(eq. capture_point)."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from cone_env.geometry import dot2, unit
from cone_env.params import GameParams
from cone_env.theory._util import (
    GeometryKey,
    as_array,
    as_points,
    check_choice,
    geometry_key,
    hypot2,
    length_tol,
    params_from_key,
    uniform_interp,
)
from cone_env.theory.reach import ENGAGEMENTS, ThetaMaxTable, theta_max_table

__all__ = [
    "LEMMA3",
    "NONCONVEX",
    "CaptureTable",
    "PModel",
    "capture_point",
    "capture_probability",
    "capture_table",
    "capture_table_lookup",
    "capture_table_point",
    "p_model",
]

LEMMA3 = ("exact", "paper")
"""Readings of Lemma 3: ``exact`` (capturable arrivals ``|theta_a0 - theta_d0| <= theta_max(r)``
intersected with [-Phi, Phi], both edges, so P <= 1) and ``paper`` (the printed one-edge
formula ``(theta_max + Phi - |theta_d0|) / (2 Phi)``, not clipped at 1)."""

NONCONVEX = ("paper", "cap", "geodesic")
"""Readings of the Non-Convex rule (only matter for ``phi > pi/2``): ``paper`` (for
``|theta_d0 - theta_a0| > pi`` the defender goes through the centre, so those arrivals are
capturable iff ``r <= r_via_centre``), ``cap`` (such arrivals are lost) and ``geodesic``
(straight line when the bearing difference to the engagement point is <= pi, else
through the centre: the exact reachability)."""


@dataclass(frozen=True)
class PModel:
    """A capture-probability model: the theta_max(r) table and the readings."""

    params: GameParams
    table: ThetaMaxTable
    lemma3: str
    nonconvex: str

    def half_width(self, r: np.ndarray) -> np.ndarray:
        """Half-width of the capturable arrival interval about theta_d0; ``inf`` = all."""
        h = self.table(r)
        if self.params.phi > math.pi / 2:
            if self.nonconvex in ("paper", "cap"):
                h = np.minimum(h, math.pi)
            if self.nonconvex in ("paper", "geodesic"):
                tol = length_tol(self.params)
                h = np.where(r <= self.table.r_via_centre + tol, np.inf, h)
        return h

    def __call__(self, r: np.ndarray, abs_theta: np.ndarray) -> np.ndarray:
        """P at polar coordinates (r, |theta_d0|)."""
        phi = self.params.phi
        h = self.half_width(r)
        if self.lemma3 == "exact":
            length = np.minimum(phi, abs_theta + h) - np.maximum(-phi, abs_theta - h)
            return np.clip(length, 0.0, 2.0 * phi) / (2.0 * phi)
        hc = np.minimum(h, 4.0 * phi)  # the 'inf' of the via-centre rule: P = 1 there
        p = np.where(abs_theta <= phi - hc, hc / phi, (hc + phi - abs_theta) / (2.0 * phi))
        p = np.where(np.isinf(h), 1.0, p)
        return np.maximum(p, 0.0)


@functools.lru_cache(maxsize=64)
def _p_model_cached(key: GeometryKey, engagement: str, lemma3: str, nonconvex: str) -> PModel:
    params = params_from_key(key)
    return PModel(params, theta_max_table(params, engagement), lemma3, nonconvex)


def p_model(
    params: GameParams, engagement: str = "tangent", lemma3: str = "exact", nonconvex: str = "paper"
) -> PModel:
    """The cached capture-probability model (Lemma 3, label capture_prob) for the readings."""
    check_choice("engagement", engagement, ENGAGEMENTS)
    check_choice("lemma3", lemma3, LEMMA3)
    check_choice("nonconvex", nonconvex, NONCONVEX)
    return _p_model_cached(geometry_key(params), engagement, lemma3, nonconvex)


def capture_probability(
    params: GameParams,
    x: np.ndarray,
    *,
    engagement: str = "tangent",
    lemma3: str = "exact",
    nonconvex: str = "paper",
    check: bool = True,
) -> np.ndarray:
    """Capture probability P(x) of a defender at ``x`` (..., 2) in R_E (Lemma 3, label
    capture_prob); points outside R_E raise ``ValueError`` when ``check``."""
    x = as_points("x", x)
    model = p_model(params, engagement, lemma3, nonconvex)
    r = np.sqrt(dot2(x, x))
    th = np.abs(np.arctan2(x[..., 1], x[..., 0]))
    if check:
        tol = 1e-7 * params.r_out
        bad = (r > params.r_out + tol) | ((th > params.phi + 1e-7) & (r > tol))
        if bad.any():
            raise ValueError(f"x: {int(bad.sum())} point(s) outside R_E, e.g. {x[bad][0]}")
    return model(r, np.minimum(th, params.phi))


# --------------------------------------------------------------------------- capture points
def _ring_offsets(n_boundary: int, n_rings: int) -> np.ndarray:
    """Unit-disc sample offsets, mirror-symmetric about the x axis."""
    pts = []
    k = np.arange(n_boundary)
    s = (k + 0.5) * 2.0 * np.pi / n_boundary - np.pi
    pts.append(np.stack((np.cos(s), np.sin(s)), axis=-1))
    for j in range(1, n_rings + 1):
        f = 1.0 - j / (n_rings + 1)
        m = max(8, int(n_boundary * f) // 2 * 2)
        s = (np.arange(m) + 0.5) * 2.0 * np.pi / m - np.pi
        pts.append(f * np.stack((np.cos(s), np.sin(s)), axis=-1))
    pts.append(np.zeros((1, 2)))
    return np.concatenate(pts)


def _feasible(params: GameParams, x: np.ndarray, c: np.ndarray, rho: np.ndarray) -> np.ndarray:
    tol = length_tol(params)
    r = hypot2(x)
    th = np.abs(np.arctan2(x[..., 1], x[..., 0]))
    in_e = (r <= params.r_out + tol) & ((th <= params.phi + 1e-12) | (r <= tol))
    return in_e & (hypot2(x - c) <= rho + tol)


def _boundary_extras(params: GameParams, c: np.ndarray, rho: np.ndarray, m: int) -> np.ndarray:
    """Samples of the wall chords and of the outer arc inside each disc, (B, k, 2)."""
    out = []
    t = np.linspace(0.0, 1.0, m)
    cn2 = c[:, 0] ** 2 + c[:, 1] ** 2
    for sgn in (1.0, -1.0):
        w = unit(sgn * params.phi)
        cw = c[:, 0] * w[0] + c[:, 1] * w[1]
        disc = np.maximum(cw * cw - cn2 + rho * rho, 0.0)
        lo = np.clip(cw - np.sqrt(disc), 0.0, params.r_out)
        hi = np.clip(cw + np.sqrt(disc), 0.0, params.r_out)
        s = lo[:, None] + t[None] * (hi - lo)[:, None]
        out.append(s[..., None] * w)
    # outer arc |x| = R between the circle-circle intersections
    cn = np.sqrt(cn2)
    big = params.r_out
    cos_d = np.clip((big * big + cn2 - rho * rho) / np.maximum(2.0 * big * cn, 1e-300), -1.0, 1.0)
    half = np.arccos(cos_d)
    ang = np.arctan2(c[:, 1], c[:, 0])
    a0 = np.clip(ang - half, -params.phi, params.phi)
    a1 = np.clip(ang + half, -params.phi, params.phi)
    arc = a0[:, None] + t[None] * (a1 - a0)[:, None]
    out.append(big * np.stack((np.cos(arc), np.sin(arc)), axis=-1))
    return np.concatenate(out, axis=1)


def capture_point(
    params: GameParams,
    centre: np.ndarray,
    radius: np.ndarray | float,
    *,
    engagement: str = "tangent",
    lemma3: str = "exact",
    nonconvex: str = "paper",
    n_boundary: int = 128,
    n_rings: int = 4,
    refine: int = 5,
) -> tuple[np.ndarray, np.ndarray]:
    """Capture point ``argmin P`` over the AC disc ∩ R_E (eq. capture_point) for a batch of
    circles (centre (..., 2), radius (...)); returns ``(point (..., 2), min P (...))``.

    The disc is sampled on its boundary, on interior rings, along the wall chords and the
    outer arc inside it, then the best sample is refined by shrinking local patches. An
    empty intersection gives ``P = +inf`` and the point of R_E nearest the centre.
    """
    c = as_points("centre", centre)
    rho = np.broadcast_to(as_array("radius", radius), c.shape[:-1])
    shape = c.shape[:-1]
    c = c.reshape(-1, 2)
    rho = rho.reshape(-1).astype(np.float64)
    if (rho < 0).any():
        raise ValueError("radius must be >= 0")
    model = p_model(params, engagement, lemma3, nonconvex)
    flip = c[:, 1] < 0.0  # canonical frame: centre in the upper half-plane (exact mirror symmetry)
    c = np.where(flip[:, None], c * np.array([1.0, -1.0]), c)
    n = c.shape[0]

    def evaluate(x: np.ndarray) -> np.ndarray:
        ok = _feasible(params, x, c[:, None, :], rho[:, None])
        r = hypot2(x)
        th = np.minimum(np.abs(np.arctan2(x[..., 1], x[..., 0])), params.phi)
        return np.where(ok, model(r, th), np.inf)

    base = _ring_offsets(n_boundary, n_rings)
    x = c[:, None, :] + rho[:, None, None] * base[None]
    x = np.concatenate((x, _boundary_extras(params, c, rho, 17)), axis=1)
    v = evaluate(x)
    k = np.argmin(v, axis=1)
    rows = np.arange(n)
    best_x = x[rows, k]
    best_v = v[rows, k]
    g = np.linspace(-1.0, 1.0, 7)
    patch = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    h = rho * (2.0 * np.pi / n_boundary)
    for _ in range(refine):
        cand = best_x[:, None, :] + h[:, None, None] * patch[None]
        # pull candidates outside the disc back onto its circle
        d = cand - c[:, None, :]
        dn = hypot2(d)
        scale = np.where(dn > rho[:, None], rho[:, None] / np.maximum(dn, 1e-300), 1.0)
        cand = c[:, None, :] + d * scale[..., None]
        cv = evaluate(cand)
        kk = np.argmin(cv, axis=1)
        better = cv[rows, kk] < best_v
        best_x = np.where(better[:, None], cand[rows, kk], best_x)
        best_v = np.where(better, cv[rows, kk], best_v)
        h = h / 3.0
    empty = ~np.isfinite(best_v)
    if empty.any():
        best_x[empty] = _nearest_in_environment(params, c[empty])
    best_x = np.where(flip[:, None], best_x * np.array([1.0, -1.0]), best_x)
    return best_x.reshape(*shape, 2), best_v.reshape(shape)


def _nearest_in_environment(params: GameParams, x: np.ndarray) -> np.ndarray:
    r = hypot2(x)
    ang = np.clip(np.arctan2(x[:, 1], x[:, 0]), -params.phi, params.phi)
    rr = np.minimum(r * np.maximum(np.cos(np.arctan2(x[:, 1], x[:, 0]) - ang), 0.0), params.r_out)
    return rr[:, None] * unit(ang)


# --------------------------------------------------------------------------- tangent-AC table
@dataclass(frozen=True)
class CaptureTable:
    """min P and the capture point for the tangent AC centred at ``(r0 + gamma rho_a) u(psi)``
    (radius ``gamma rho_a``), tabulated for ``psi`` in ``[0, psi_max]`` (mirror-symmetric)."""

    psi: np.ndarray
    value: np.ndarray
    point: np.ndarray

    @property
    def psi_max(self) -> float:
        return float(self.psi[-1])

    @functools.cached_property
    def packed(self) -> np.ndarray:
        """(4, n) rows ``psi, value, |point|, angle(point)`` for the compiled readers
        (:func:`table_point`): numpy's own atan2 of the entries, computed once."""
        pt = self.point
        out = np.stack((self.psi, self.value, hypot2(pt), np.arctan2(pt[:, 1], pt[:, 0])))
        out.setflags(write=False)
        return out


@functools.lru_cache(maxsize=64)
def _capture_table_cached(
    key: GeometryKey, engagement: str, lemma3: str, nonconvex: str, n: int
) -> CaptureTable:
    params = params_from_key(key)
    c0 = params.r0 + params.ac_radius
    rho = params.ac_radius
    psi_max = params.phi + math.asin(min(1.0, rho / c0)) if c0 > rho else math.pi
    psi_max = min(psi_max, math.pi)
    psi = np.linspace(0.0, psi_max, n)
    centres = c0 * unit(psi)
    pt, val = capture_point(
        params, centres, rho, engagement=engagement, lemma3=lemma3, nonconvex=nonconvex
    )
    val = np.where(np.isfinite(val), val, 1.0)  # empty at psi_max itself: never chosen
    for arr in (psi, val, pt):
        arr.setflags(write=False)
    return CaptureTable(psi, val, pt)


def capture_table(
    params: GameParams,
    engagement: str = "tangent",
    lemma3: str = "exact",
    nonconvex: str = "paper",
    n: int = 1025,
) -> CaptureTable:
    """The cached table of capture points and values of the tangent ACs (eq. capture_point
    on the simplified set of Section Simplified Engagement)."""
    check_choice("engagement", engagement, ENGAGEMENTS)
    check_choice("lemma3", lemma3, LEMMA3)
    check_choice("nonconvex", nonconvex, NONCONVEX)
    return _capture_table_cached(geometry_key(params), engagement, lemma3, nonconvex, int(n))


def capture_table_lookup(
    table: CaptureTable, psi: np.ndarray, phi: float
) -> tuple[np.ndarray, np.ndarray]:
    """(value, capture point) of the tangent AC at angle ``psi`` from the table: value by
    linear interpolation, point by :func:`capture_table_point`."""
    step = table.psi[1] - table.psi[0]
    value = uniform_interp(np.abs(psi), 0.0, step, table.value)
    return value, capture_table_point(table, psi, phi)


@njit(cache=True)
def table_point(psi: float, packed: np.ndarray, phi: float) -> tuple[float, float]:
    """Capture point (eq. capture_point) of the tangent AC at angle ``psi`` from the
    table (``CaptureTable.packed``): the nearest entry rotated to ``psi`` (angle clamped
    to the cone), mirrored for ``psi < 0``."""
    a = abs(psi)
    k = min(int(np.rint(a / (packed[0, 1] - packed[0, 0]))), packed.shape[1] - 1)  # a >= 0
    ang = min(max(packed[3, k] + (a - packed[0, k]), -phi), phi)
    if psi < 0.0:
        ang = -ang
    return packed[2, k] * math.cos(ang), packed[2, k] * math.sin(ang)


@njit(cache=True)
def _table_point_rows(psi: np.ndarray, packed: np.ndarray, phi: float, out: np.ndarray) -> None:
    for i in range(psi.shape[0]):
        out[i, 0], out[i, 1] = table_point(psi[i], packed, phi)


def capture_table_point(table: CaptureTable, psi: np.ndarray, phi: float) -> np.ndarray:
    """Capture point (eq. capture_point) of the tangent AC at angle ``psi`` from the
    table (:func:`table_point` over an array)."""
    psi = np.asarray(psi, dtype=np.float64)
    out = np.empty((*psi.shape, 2))
    _table_point_rows(np.ascontiguousarray(psi).reshape(-1), table.packed, float(phi),
                      out.reshape(-1, 2))
    return out
