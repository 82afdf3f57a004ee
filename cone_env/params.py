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
    "ARRIVAL_TIMES",
    "ENTRY_ANGLES",
    "MAX_ACTIVE",
    "MAX_ATTACKERS",
    "MAX_ENGAGEMENT_STEPS",
    "MIN_CAPTURE_RADIUS_REL",
    "PAPER_PARAMS",
    "Assumptions",
    "GameParams",
]

ENTRY_ANGLES = ("uniform", "vonmises", "histogram")
ARRIVAL_TIMES = ("sequential", "periodic", "poisson")

MAX_ACTIVE = 16
"""Upper limit of ``max_active``, the attackers on the field at once (observations grow
by four entries per slot)."""

MAX_HISTOGRAM_BINS = 4096
"""Most bins of ``entry_weights``."""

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


_NOT_REAL = (
    "num_attackers", "entry_angle", "entry_weights", "arrival_times", "arrivals_at_once",
    "max_active", "rho_d",
)
"""Fields that are not finite real numbers (checked on their own)."""


def _check_int(name: str, value: Any, low: int, high: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if not low <= value <= high:
        raise ValueError(f"{name} must lie in [{low}, {high}], got {value!r}")
    return int(value)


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

    The game options of the paper's future work (docs/variants.md) default to the
    paper's game: entry angles uniform on ``[-phi, phi]`` (``entry_angle``), one
    attacker at a time, the next on the arc when an engagement ends
    (``arrival_times="sequential"``, ``arrivals_at_once=1``, ``max_active=1``), and a
    defender that sees every active attacker (``rho_d=inf``).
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
    entry_angle: str = "uniform"
    """Distribution of the attackers' entry angles on the outer arc: ``"uniform"`` on
    ``[-phi, phi]``; ``"vonmises"`` (``entry_mean``, ``entry_concentration``) truncated
    to ``[-phi, phi]``; ``"histogram"`` (``entry_weights`` over equal bins of
    ``[-phi, phi]``, uniform within a bin)."""
    entry_mean: float = 0.0
    """Mean entry angle of ``"vonmises"``, in ``[-phi, phi]``."""
    entry_concentration: float = 1.0
    """Concentration ``kappa >= 0`` of ``"vonmises"`` (0: uniform)."""
    entry_weights: tuple[float, ...] = ()
    """Weights (>= 0, not all 0) of the ``"histogram"`` bins, from ``-phi`` to ``phi``;
    only with ``entry_angle="histogram"``."""
    arrival_times: str = "sequential"
    """When attackers arrive: ``"sequential"`` (the paper: the next wave when the field
    is empty), ``"periodic"`` (a wave every ``period``, whatever is on the field),
    ``"poisson"`` (waves at rate ``arrival_rate``). The first wave arrives at t = 0; an
    attacker due while every slot is taken waits until one is free."""
    period: float = 10.0
    """Time between waves of ``"periodic"``."""
    arrival_rate: float = 0.1
    """Waves per unit time of ``"poisson"``."""
    arrivals_at_once: int = 1
    """Attackers per wave, at most ``max_active``."""
    max_active: int = 1
    """Attackers on the field at once (slots), at most :data:`MAX_ACTIVE`."""
    rho_d: float = math.inf
    """The defender's sensing radius: it observes an attacker only within it (``inf``:
    every active attacker, the paper's game)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name in _NOT_REAL:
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
        self._check_options()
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

    def _check_options(self) -> None:
        """The game options (docs/variants.md)."""
        for name, value, choices in (
            ("entry_angle", self.entry_angle, ENTRY_ANGLES),
            ("arrival_times", self.arrival_times, ARRIVAL_TIMES),
        ):
            if not isinstance(value, str) or value not in choices:
                raise ValueError(f"{name} must be one of {choices}, got {value!r}")
        if abs(self.entry_mean) > self.phi:
            raise ValueError(
                f"entry_mean must lie in [-phi, phi] = [{-self.phi:.6g}, {self.phi:.6g}], "
                f"got {self.entry_mean!r}"
            )
        if self.entry_concentration < 0:
            raise ValueError(f"entry_concentration must be >= 0, got {self.entry_concentration!r}")
        for name in ("period", "arrival_rate"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        w = self.entry_weights
        if isinstance(w, (str, bytes)) or not hasattr(w, "__len__"):
            raise ValueError(f"entry_weights must be a sequence of numbers, got {w!r}")
        weights = tuple(_check_real("entry_weights", x) for x in w)
        if self.entry_angle == "histogram":
            if not 1 <= len(weights) <= MAX_HISTOGRAM_BINS:
                raise ValueError(
                    f"entry_weights must have 1 to {MAX_HISTOGRAM_BINS} bins with "
                    f"entry_angle='histogram', got {w!r}"
                )
            if min(weights) < 0 or sum(weights) <= 0:
                raise ValueError(f"entry_weights must be >= 0 and not all 0, got {w!r}")
        elif weights:
            # weights that would be silently ignored are a mistake
            raise ValueError(
                f"entry_weights is only for entry_angle='histogram', got entry_weights={w!r} "
                f"with entry_angle={self.entry_angle!r}"
            )
        object.__setattr__(self, "entry_weights", weights)
        m = _check_int("max_active", self.max_active, 1, MAX_ACTIVE)
        object.__setattr__(self, "max_active", m)
        k = _check_int("arrivals_at_once", self.arrivals_at_once, 1, m)
        object.__setattr__(self, "arrivals_at_once", k)
        rd = self.rho_d
        if isinstance(rd, (bool, np.bool_)) or not isinstance(rd, numbers.Real) or not rd > 0:
            raise ValueError(f"rho_d must be a real number > 0 (inf: unlimited), got {rd!r}")
        object.__setattr__(self, "rho_d", float(rd))

    @property
    def is_paper_game(self) -> bool:
        """The game options are the paper's (sequential single arrivals, uniform entry
        angles, a defender that sees every attacker)."""
        return (
            self.entry_angle == "uniform"
            and self.arrival_times == "sequential"
            and self.arrivals_at_once == 1
            and self.max_active == 1
            and self.rho_d == math.inf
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
        """The fields as JSON-ready values (an unlimited ``rho_d`` as None: JSON has no inf)."""
        d = asdict(self)
        d["entry_weights"] = list(self.entry_weights)
        if math.isinf(self.rho_d):
            d["rho_d"] = None
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> GameParams:
        if "arrival" in d:  # (the entry-angle field's name up to 0.x: results files)
            d = {("entry_angle" if k == "arrival" else k): v for k, v in d.items()}
        if isinstance(d.get("entry_weights"), list):  # (JSON has no tuples)
            d = {**d, "entry_weights": tuple(d["entry_weights"])}
        if "rho_d" in d and d["rho_d"] is None:  # (unlimited, see to_dict)
            d = {**d, "rho_d": math.inf}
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
