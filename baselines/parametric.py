"""Parametrised strategy families, the search space of the gradient-free best responses.

Each family maps a parameter vector ``theta`` to a policy of the protocol, so a
search (``scripts/search_cma.py``, CMA-ES) can look for the best response of one
role to a fixed policy of the other. The families are chosen so that the paper's
strategy class is kept:

* :class:`InterceptDefender` (``"intercept"``, defender, 5 parameters): wait on the
  attacker's ray at a radius that follows the attacker, pursue at full speed with
  a lead once close. No planning at all: it asks how much of the analytic
  defender's capture rate needs the max-min of eq. stackelberg2.
* :class:`ScoredAttacker` (``"scored"``, attacker, 4 parameters): the paper's
  attacker (radial until sensed, breach or evade when the Apollonius circle allows),
  except that a certain capture goes to the point of the AC that maximises
  ``-P(x) + theta . f(x)`` (``f``: radius, |angle| / phi, their product, all
  scaled) instead of ``argmin P`` (eq. capture_point); ``theta = 0`` is the
  paper's choice up to the sampling of the disc.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from cone_env.agents.attacker import AnalyticAttacker

from cone_env.geometry import dot2, unit, unit_rows
from cone_env.params import GameParams
from cone_env.policy import Policy
from cone_env.theory import capture_probability

__all__ = ["FAMILIES", "InterceptDefender", "ScoredAttacker", "make_parametric"]


def _theta(theta: np.ndarray, n: int, family: str) -> np.ndarray:
    t = np.asarray(theta, dtype=np.float64).reshape(-1)
    if t.shape != (n,) or not np.isfinite(t).all():
        raise ValueError(f"theta of family {family!r} must be {n} finite numbers, got {theta!r}")
    return t


class InterceptDefender(Policy):
    """Wait on the attacker's ray, pursue with a lead once close (see the module docstring).

    ``theta = (r_wait, slope, d_pursue, lead, shrink)``: the waiting point is at radius
    ``r_wait + slope * (r_A - R_out)`` (clipped to [0, R_out]) on the ray at angle
    ``(1 - shrink) * angle(x_A)``; within ``d_pursue`` of the attacker it heads at full
    speed for ``x_A - lead * |x_A - x_D| * x_A / |x_A|`` (a lead toward the target).
    Stateless: the command depends only on the current observation.
    """

    roles: ClassVar[tuple[str, ...]] = ("defender",)
    name: ClassVar[str] = "intercept"
    n_params: ClassVar[int] = 5
    x0: ClassVar[tuple[float, ...]] = (6.0, 0.0, 1.3, 0.0, 0.0)
    """A start for searches: the hand-written probe of docs/training.md."""
    sigma0: ClassVar[float] = 1.0
    stds: ClassVar[tuple[float, ...]] = (0.4, 0.1, 0.2, 0.1, 0.05)
    """Per-parameter scale of a search's first steps (the ridge is narrow in some)."""

    def __init__(self, params: GameParams, role: str = "defender", theta: Any = x0) -> None:
        super().__init__(params, role)
        self.theta = _theta(theta, self.n_params, "intercept")

    def _act(self, obs: np.ndarray) -> np.ndarray:
        p = self.params
        r_wait, slope, d_pursue, lead, shrink = self.theta
        o = np.asarray(obs, dtype=np.float64)
        xd, xa = o[:, 0:2] * p.r_out, o[:, 2:4] * p.r_out
        active = o[:, 4] > 0.5
        r_a = np.sqrt(dot2(xa, xa))
        ang_a = np.arctan2(xa[:, 1], xa[:, 0])
        radius = np.clip(r_wait + slope * (r_a - p.r_out), 0.0, p.r_out)
        wait = radius[:, None] * unit((1.0 - shrink) * ang_a)
        to_wait = wait - xd
        dist_w = np.sqrt(dot2(to_wait, to_wait))
        # full speed, but land on the waiting point rather than step past it
        go = unit_rows(to_wait) * np.minimum(dist_w / p.dt, 1.0)[:, None]
        d = xa - xd
        dist = np.sqrt(dot2(d, d))
        aim = xa - (lead * dist)[:, None] * unit_rows(xa) - xd
        pursue = unit_rows(aim)
        u = np.where((dist <= d_pursue)[:, None], pursue, go)
        return np.where(active[:, None], u, 0.0)

    def describe(self) -> dict[str, Any]:
        return {"family": "intercept", "theta": self.theta.tolist()}


class ScoredAttacker(AnalyticAttacker):
    """The paper's attacker with a parametrised capture point (see the module docstring).

    ``theta = (w_r, w_ang, w_prod, w_r2)`` weighs ``f(x) = (r/R_out, |angle|/phi,
    (r/R_out)(|angle|/phi), (r/R_out)^2)`` against ``-P(x)``; the point is chosen
    among samples of the AC disc inside R_E (its boundary and three inner rings).
    """

    name: ClassVar[str] = "scored"  # type: ignore[misc]
    n_params: ClassVar[int] = 4
    x0: ClassVar[tuple[float, ...]] = (0.0, 0.0, 0.0, 0.0)
    """The paper's choice (argmin P, up to the sampling)."""
    sigma0: ClassVar[float] = 1.0
    stds: ClassVar[tuple[float, ...]] = (0.3, 0.3, 0.3, 0.3)
    _N_BOUNDARY: ClassVar[int] = 96
    _RINGS: ClassVar[tuple[float, ...]] = (1.0, 0.75, 0.5, 0.25, 0.0)

    def __init__(
        self, params: GameParams, role: str = "attacker", theta: Any = x0, tol: float | None = None
    ) -> None:
        super().__init__(params, role, tol)
        self.theta = _theta(theta, self.n_params, "scored")
        ang = np.linspace(0.0, 2.0 * np.pi, self._N_BOUNDARY, endpoint=False)
        ring = np.concatenate([f * unit(ang) for f in self._RINGS[:-1]] + [np.zeros((1, 2))])
        self._offsets = ring  # (m, 2) points of the unit disc

    def _capture_points(self, c: np.ndarray, r: np.ndarray, cn: np.ndarray) -> np.ndarray:
        p = self.params
        x = c[:, None, :] + r[:, None, None] * self._offsets[None]  # (n, m, 2)
        rr = np.sqrt(dot2(x, x))
        th = np.abs(np.arctan2(x[..., 1], x[..., 0]))
        inside = (rr <= p.r_out) & (th <= p.phi)
        score = -capture_probability(p, np.where(inside[..., None], x, 0.0), check=False)
        fr, fa = rr / p.r_out, np.minimum(th, p.phi) / p.phi
        w = self.theta
        score = score + w[0] * fr + w[1] * fa + w[2] * fr * fa + w[3] * fr * fr
        score = np.where(inside, score, -np.inf)
        best = np.argmax(score, axis=1)
        out = x[np.arange(len(c)), best]
        # a disc with no sample inside R_E: the paper's routine decides
        none = ~inside.any(axis=1)
        if none.any():
            out[none] = super()._capture_points(c[none], r[none], cn[none])
        return out

    def describe(self) -> dict[str, Any]:
        return {"family": "scored", "theta": self.theta.tolist()}


FAMILIES: dict[str, type[InterceptDefender] | type[ScoredAttacker]] = {
    "intercept": InterceptDefender,
    "scored": ScoredAttacker,
}


def make_parametric(family: str, params: GameParams, role: str, theta: Any) -> Policy:
    """The policy of ``family`` with parameters ``theta`` for ``role``."""
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {sorted(FAMILIES)}, got {family!r}")
    cls = FAMILIES[family]
    if role not in cls.roles:
        raise ValueError(f"family {family!r} plays {cls.roles[0]}, not {role}")
    return cls(params, role, theta)
