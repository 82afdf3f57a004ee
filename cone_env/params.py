"""Game parameters: one frozen, validated dataclass (SPEC section 2).

Lengths are in the paper's units (defender speed 1, attacker speed ``nu``), so
time is measured in "time for the defender to travel one length unit".
"""

from __future__ import annotations

import math
import numbers
import warnings
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, NamedTuple

import numpy as np

__all__ = [
    "MAX_ATTACKERS",
    "MAX_ENGAGEMENT_STEPS",
    "MIN_CAPTURE_RADIUS_REL",
    "PAPER_PARAMS",
    "Assumptions",
    "GameParams",
]

ARRIVAL_DISTRIBUTIONS = ("uniform",)

MAX_ATTACKERS = 2**24
"""Upper limit of ``num_attackers``. Observations carry "attackers remaining" as a float32
fraction of ``num_attackers`` and every policy reads its engagement index back from it
(:func:`cone_env.policy.engagement_index`): exact up to 2**24 arrivals, off by whole
engagements from about 2**25. (Per-episode arrays are also sized by it.)"""

MAX_ENGAGEMENT_STEPS = 10**6
"""Upper limit of ``max_engagement_time / dt``, the steps an engagement may take: a step
costs microseconds to tens of microseconds, so 1e6 steps is already minutes per
engagement, and the time column of the observations (a float32 fraction of
``max_engagement_time``, from which the agents read their step count) is exact only to
about 2**24 steps."""

MIN_CAPTURE_RADIUS_REL = 2.0**-20
"""Lower limit of ``capture_radius``, relative to the outer radius ``r0 + rho_t``.
Observations carry positions as float32 fractions of ``r0 + rho_t``, so a policy knows
each player's position only to within ~2**-25 (r0 + rho_t) per coordinate, the relative
position to ~2**-23.5 (r0 + rho_t); this limit is 11 times that. Below about that error
no policy can aim at the capture disc: the analytic pair's captures (76% at the
defaults, the same down to 1e-6) turned into evasions (10% capture at 1e-9), as the
defender passed next to an attacker parked at its capture point, step after step."""


class Assumptions(NamedTuple):
    """Which of the paper's parametric assumptions hold, with their margins."""

    assumption1: bool
    """Assumption 1 (eq. Asm2): ``rho_t / rho_a >= 1 + 2 nu / (1 - nu^2)``."""
    assumption2: bool
    """Assumption 2: ``nu * r0 <= rho_t`` (capture is certain from the target centre)."""
    engagement_set_nonempty: bool
    """``rho_t >= 2 gamma rho_a`` (Remark on S_engage), implied by Assumption 1."""
    margin1: float
    """``rho_t / rho_a - (1 + 2 nu / (1 - nu^2))``; >= 0 iff Assumption 1 holds."""
    margin2: float
    """``rho_t - nu * r0``; >= 0 iff Assumption 2 holds."""

    @property
    def all_hold(self) -> bool:
        return self.assumption1 and self.assumption2


def _check_real(name: str, value: Any) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


@dataclass(frozen=True)
class GameParams:
    """Parameters of the conical target-defense game.

    Geometry and speeds default to the paper's Simulation Results section
    (``r0=6, rho_a=1, rho_t=8, nu=0.85, phi=pi/3``). The simulation settings are ours:

    * ``dt = 0.05``: the defender moves 5% of the attacker's sensing radius per
      step. Halving ``dt`` and ``capture_radius`` together moves the
      analytic-vs-analytic capture percentage by -0.43 points (paired, 95% CI
      [-0.53, -0.33]): under the one point asked for, though not zero (README).
      ``dt = 0.1`` moved it by about one point.
    * ``capture_radius = 0.05``: the paper's capture is ``distance == 0``; a
      simulation needs a positive radius. Events are tested on the motion
      segments, so two players that pass through each other within a step are
      captured whatever the radius.
    * ``max_engagement_time = 50``: five times the radial travel time across the
      TSR (``rho_t / nu ~ 9.4``). Every engagement of the analytic pair ends far
      sooner; the limit only stops stalling policies (e.g. an attacker that waits
      at the boundary against a defender that waits at the centre).
    * ``num_attackers = 200``: the paper's sequence length.
    """

    r0: float = 6.0
    """Target radius ``r_T`` (the paper's ``r_0``)."""
    rho_a: float = 1.0
    """Attacker sensing radius ``rho_A``."""
    rho_t: float = 8.0
    """Width of the target sensing region (TSR) ``rho_T``."""
    nu: float = 0.85
    """Attacker/defender speed ratio; the defender's speed is 1."""
    phi: float = math.pi / 3
    """Half-angle ``Phi`` of the cone, in radians, in (0, pi)."""
    dt: float = 0.05
    """Integration step."""
    capture_radius: float = 0.05
    """Capture when the players' distance during a step falls to this value; in
    ``[2**-20 (r0 + rho_t), rho_a]`` (see :data:`MIN_CAPTURE_RADIUS_REL`; at most
    ``rho_a`` so that a capture never reveals an unsensed defender)."""
    num_attackers: int = 200
    """Engagements per episode, at most :data:`MAX_ATTACKERS` (2**24)."""
    max_engagement_time: float = 50.0
    """An engagement that lasts this long ends in a timeout."""
    arrival: str = "uniform"
    """Distribution of the attackers' entry angles on the outer arc."""

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name in ("num_attackers", "arrival"):
                continue
            object.__setattr__(self, f.name, _check_real(f.name, getattr(self, f.name)))
        for name in ("r0", "rho_a", "rho_t", "dt", "capture_radius", "max_engagement_time"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        r_min = MIN_CAPTURE_RADIUS_REL * self.r_out
        if self.capture_radius < r_min:
            raise ValueError(
                f"capture_radius must be >= 2**-20 * (r0 + rho_t) = {r_min:.6g}, got "
                f"{self.capture_radius!r}: observations are float32 fractions of r0 + rho_t, "
                "which place the players only to within about a tenth of that, so no "
                "policy can aim at a smaller capture disc"
            )
        if self.capture_radius > self.rho_a:
            # a capture from beyond the sensing radius would reveal, through its event
            # and reward, a defender the attacker does not sense (SPEC: no leak)
            raise ValueError(
                f"capture_radius must be <= rho_a (the capture disc lies inside the "
                f"attacker's sensing disc), got capture_radius={self.capture_radius!r}, "
                f"rho_a={self.rho_a!r}"
            )
        if not 0.0 < self.nu < 1.0:
            raise ValueError(f"nu must lie in (0, 1) (the defender is faster), got {self.nu!r}")
        if not 0.0 < self.phi < math.pi:
            raise ValueError(f"phi must lie in (0, pi) radians, got {self.phi!r}")
        n = self.num_attackers
        if isinstance(n, (bool, np.bool_)) or not isinstance(n, numbers.Integral) or n < 1:
            raise ValueError(f"num_attackers must be an integer >= 1, got {n!r}")
        if n > MAX_ATTACKERS:
            raise ValueError(
                f"num_attackers must be <= 2**24 = {MAX_ATTACKERS}, got {n!r}: observations "
                "hold the attackers remaining as a float32 fraction of num_attackers, from "
                "which policies read the engagement index, exact only up to 2**24"
            )
        object.__setattr__(self, "num_attackers", int(n))
        if self.arrival not in ARRIVAL_DISTRIBUTIONS:
            raise ValueError(
                f"arrival must be one of {ARRIVAL_DISTRIBUTIONS}, got {self.arrival!r}"
            )
        if self.max_engagement_time < self.dt:
            raise ValueError(
                f"max_engagement_time must be >= dt ({self.dt!r}), got {self.max_engagement_time!r}"
            )
        per = self.max_engagement_time / self.dt
        if per > MAX_ENGAGEMENT_STEPS:
            raise ValueError(
                f"dt={self.dt!r} with max_engagement_time={self.max_engagement_time!r}: up to "
                f"{per:.3g} steps per engagement, more than {MAX_ENGAGEMENT_STEPS:.0e}; use a "
                "larger dt or a smaller max_engagement_time"
            )

    # -- derived quantities (eq. alpha_beta_gamma, critical_times, critical_times_guard)
    @property
    def alpha(self) -> float:
        """``alpha = 1 / (1 - nu^2)`` (eq. alpha_beta_gamma)."""
        return 1.0 / (1.0 - self.nu**2)

    @property
    def gamma(self) -> float:
        """``gamma = nu * alpha`` (eq. alpha_beta_gamma)."""
        return self.nu * self.alpha

    @property
    def beta(self) -> float:
        """``beta = nu * gamma`` (eq. alpha_beta_gamma)."""
        return self.nu * self.gamma

    @property
    def r_out(self) -> float:
        """Radius of the environment's outer arc, ``r0 + rho_t``."""
        return self.r0 + self.rho_t

    @property
    def capture_cone_radius(self) -> float:
        """Radius of the capture cone, ``r0 + 2 gamma rho_a`` (Remark capturecone)."""
        return self.r0 + 2.0 * self.gamma * self.rho_a

    @property
    def ac_radius(self) -> float:
        """Apollonius-circle radius at the start of the full-information phase, ``gamma rho_a``."""
        return self.gamma * self.rho_a

    @property
    def tau1(self) -> float:
        """``tau_1* = rho_t/nu - rho_a/(1-nu)`` (eq. critical_times)."""
        return self.rho_t / self.nu - self.rho_a / (1.0 - self.nu)

    @property
    def tau2(self) -> float:
        """``tau_2* = rho_t/nu - rho_a/(1+nu)`` (eq. critical_times)."""
        return self.rho_t / self.nu - self.rho_a / (1.0 + self.nu)

    @property
    def tau3(self) -> float:
        """``tau_3* = rho_a/(1+nu)`` (eq. critical_times_guard)."""
        return self.rho_a / (1.0 + self.nu)

    @property
    def tau4(self) -> float:
        """``tau_4* = rho_a/(1-nu)`` (eq. critical_times_guard)."""
        return self.rho_a / (1.0 - self.nu)

    @property
    def max_engagement_steps(self) -> int:
        """Steps after which an engagement times out."""
        return max(1, math.ceil(self.max_engagement_time / self.dt - 1e-9))

    # -- assumptions
    def assumptions(self) -> Assumptions:
        """Report which of the paper's Assumptions 1 and 2 hold."""
        m1 = self.rho_t / self.rho_a - (1.0 + 2.0 * self.nu / (1.0 - self.nu**2))
        m2 = self.rho_t - self.nu * self.r0
        return Assumptions(
            assumption1=m1 >= 0.0,
            assumption2=m2 >= 0.0,
            engagement_set_nonempty=self.rho_t >= 2.0 * self.gamma * self.rho_a,
            margin1=m1,
            margin2=m2,
        )

    def warn_if_assumptions_fail(self, who: str, stacklevel: int = 2) -> bool:
        """Warn that ``who``'s guarantees need the paper's assumptions, if they fail
        (``stacklevel`` as for :func:`warnings.warn`, counted from the caller)."""
        a = self.assumptions()
        if a.all_hold:
            return False
        broken = [
            name
            for name, ok in (
                ("Assumption 1 (eq. Asm2)", a.assumption1),
                ("Assumption 2", a.assumption2),
            )
            if not ok
        ]
        verb = "does" if len(broken) == 1 else "do"
        warnings.warn(
            f"{who}: {' and '.join(broken)} of the paper {verb} not hold for {self.short()}; "
            "its capture guarantees do not apply (the game still runs).",
            UserWarning,
            stacklevel=stacklevel + 1,
        )
        return True

    # -- conveniences
    def replace(self, **changes: Any) -> GameParams:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    @classmethod
    def resolve(cls, params: GameParams | None = None, **overrides: Any) -> GameParams:
        """``params`` (default: the paper's) with some fields replaced: how every env
        turns its ``params=`` and field keywords into one parameter set."""
        base = params if params is not None else cls()
        return base.replace(**overrides) if overrides else base

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> GameParams:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown GameParams fields: {sorted(unknown)}")
        return cls(**d)

    def short(self) -> str:
        return (
            f"r0={self.r0:g}, rho_a={self.rho_a:g}, rho_t={self.rho_t:g}, "
            f"nu={self.nu:g}, phi={math.degrees(self.phi):g}deg"
        )


PAPER_PARAMS = GameParams()
"""The parameters of the paper's Simulation Results section."""
