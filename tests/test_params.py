"""GameParams: validation, derived quantities and the paper's assumptions."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

from cone_env.params import PAPER_PARAMS, GameParams

REAL_FIELDS = ("r0", "rho_a", "rho_t", "nu", "phi", "dt", "capture_radius", "max_engagement_time")
POSITIVE_FIELDS = ("r0", "rho_a", "rho_t", "dt", "capture_radius", "max_engagement_time")


def _assert_names(exc: pytest.ExceptionInfo[ValueError], field: str, value: object) -> None:
    msg = str(exc.value)
    assert field in msg, msg
    shown = {str(value), repr(value)}
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        shown |= {str(float(value)), repr(float(value))}
    assert any(s in msg for s in shown), f"value {value!r} not in message {msg!r}"


def test_defaults_are_the_papers_simulation_parameters() -> None:
    p = GameParams()
    assert (p.r0, p.rho_a, p.rho_t, p.nu) == (6.0, 1.0, 8.0, 0.85)
    assert p.phi == pytest.approx(math.pi / 3)
    assert p.num_attackers == 200
    assert p.entry_angle == "uniform" and p.is_paper_game
    assert p == PAPER_PARAMS


@pytest.mark.parametrize("field", REAL_FIELDS)
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_values_rejected(field: str, value: float) -> None:
    with pytest.raises(ValueError) as exc:
        GameParams(**{field: value})
    _assert_names(exc, field, value)


@pytest.mark.parametrize("field", POSITIVE_FIELDS)
@pytest.mark.parametrize("value", [0.0, -1.0, -1e-300])
def test_non_positive_values_rejected(field: str, value: float) -> None:
    with pytest.raises(ValueError) as exc:
        GameParams(**{field: value})
    _assert_names(exc, field, value)


@pytest.mark.parametrize("field", REAL_FIELDS)
@pytest.mark.parametrize("value", ["1.0", None, True, 1 + 0j])
def test_non_real_values_rejected(field: str, value: object) -> None:
    with pytest.raises(ValueError) as exc:
        GameParams(**{field: value})
    _assert_names(exc, field, value)


@pytest.mark.parametrize("value", [0.0, 1.0, 1.5, -0.2, -1.0])
def test_nu_outside_open_unit_interval_rejected(value: float) -> None:
    with pytest.raises(ValueError) as exc:
        GameParams(nu=value)
    _assert_names(exc, "nu", value)


@pytest.mark.parametrize("value", [0.0, math.pi, -0.1, 3.2, 2 * math.pi])
def test_phi_outside_open_interval_rejected(value: float) -> None:
    with pytest.raises(ValueError) as exc:
        GameParams(phi=value)
    _assert_names(exc, "phi", value)


@pytest.mark.parametrize("value", [0, -3, 2.5, True, False, "5", None, math.nan, math.inf])
def test_bad_num_attackers_rejected(value: object) -> None:
    with pytest.raises(ValueError) as exc:
        GameParams(num_attackers=value)
    _assert_names(exc, "num_attackers", value)


@pytest.mark.parametrize("value", ["gaussian", "", None, 0])
def test_unknown_entry_angle_rejected(value: object) -> None:
    with pytest.raises(ValueError) as exc:
        GameParams(entry_angle=value)
    _assert_names(exc, "entry_angle", value)


def test_engagement_time_shorter_than_a_step_rejected() -> None:
    with pytest.raises(ValueError) as exc:
        GameParams(dt=0.1, max_engagement_time=0.05)
    _assert_names(exc, "max_engagement_time", 0.05)
    # exactly one step is allowed
    assert GameParams(dt=0.1, max_engagement_time=0.1).max_engagement_steps == 1


def test_boundary_values_just_inside_are_accepted() -> None:
    # (capture_radius: its lower limit, 2**-20 (r0 + rho_t), see MIN_CAPTURE_RADIUS_REL)
    p = GameParams(
        nu=1e-9, phi=math.pi - 1e-9, dt=1e-6, capture_radius=2**-20 * 14, num_attackers=1,
        max_engagement_time=1.0,  # (at most 1e6 steps an engagement, MAX_ENGAGEMENT_STEPS)
    )
    assert p.nu == 1e-9 and p.num_attackers == 1
    GameParams(nu=1 - 1e-12, phi=1e-9)


def test_ints_are_stored_as_floats() -> None:
    p = GameParams(r0=5, rho_a=2, rho_t=9)
    assert type(p.r0) is float and type(p.rho_a) is float and type(p.rho_t) is float
    assert p.r_out == 14.0


def test_numpy_scalars_are_accepted() -> None:
    # a parameter sweep built with numpy hands over numpy scalars: np.float64 is a
    # float subclass, np.float32 and np.int64 are not, but all are valid values
    p = GameParams(
        nu=np.float32(0.75), r0=np.float64(5.0), dt=np.float32(0.125), num_attackers=np.int64(7)
    )
    assert p.nu == 0.75 and p.dt == 0.125 and p.num_attackers == 7
    assert type(p.nu) is float and type(p.num_attackers) is int


def test_frozen_and_replace_revalidates() -> None:
    p = GameParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.nu = 0.5  # type: ignore[misc]
    q = p.replace(nu=0.5)
    assert q.nu == 0.5 and p.nu == 0.85
    with pytest.raises(ValueError, match="nu"):
        p.replace(nu=2.0)


def test_dict_round_trip_and_unknown_fields() -> None:
    p = GameParams(phi=0.4, num_attackers=3)
    assert GameParams.from_dict(p.to_dict()) == p
    with pytest.raises(ValueError, match="bogus"):
        GameParams.from_dict({**p.to_dict(), "bogus": 1})


@pytest.mark.parametrize("nu", [0.3, 0.85, 0.95])
def test_derived_quantities_follow_the_paper(nu: float) -> None:
    p = GameParams(nu=nu, r0=5.0, rho_a=0.7, rho_t=9.0)
    # eq. alpha_beta_gamma
    assert p.alpha == pytest.approx(1 / (1 - nu**2))
    assert p.gamma == pytest.approx(nu / (1 - nu**2))
    assert p.beta == pytest.approx(nu**2 / (1 - nu**2))
    assert p.r_out == pytest.approx(14.0)
    # Remark capturecone
    assert p.capture_cone_radius == pytest.approx(5.0 + 2 * nu / (1 - nu**2) * 0.7)
    # eq. critical_times and critical_times_guard
    assert p.tau1 == pytest.approx(9.0 / nu - 0.7 / (1 - nu))
    assert p.tau2 == pytest.approx(9.0 / nu - 0.7 / (1 + nu))
    assert p.tau3 == pytest.approx(0.7 / (1 + nu))
    assert p.tau4 == pytest.approx(0.7 / (1 - nu))


@pytest.mark.parametrize(
    ("t_max", "dt", "steps"), [(50.0, 0.05, 1000), (1.0, 0.125, 8), (1.0, 0.3, 4), (0.3, 0.1, 3)]
)
def test_max_engagement_steps_is_the_first_step_reaching_the_limit(
    t_max: float, dt: float, steps: int
) -> None:
    # the engagement times out at the first step k with k * dt >= max_engagement_time
    assert GameParams(dt=dt, max_engagement_time=t_max).max_engagement_steps == steps


def _paper_assumptions(r0: float, rho_a: float, rho_t: float, nu: float) -> tuple[bool, bool]:
    """Assumption 1 (eq. Asm2) and Assumption 2, written out from the paper."""
    a1 = rho_t / rho_a >= 1 + 2 * nu / (1 - nu**2)
    a2 = nu * r0 <= rho_t
    return a1, a2


@pytest.mark.parametrize(
    ("r0", "rho_a", "rho_t", "nu"),
    [
        (6.0, 1.0, 8.0, 0.85),  # the paper's: both hold (8 >= 7.13, 5.1 <= 8)
        (6.0, 1.0, 7.0, 0.85),  # small TSR: Assumption 1 fails (7 < 7.13), 2 holds
        (10.0, 1.0, 8.0, 0.85),  # large target: Assumption 2 fails (8.5 > 8), 1 holds
        (6.0, 1.0, 5.0, 0.85),  # both fail
        (6.0, 2.0, 8.0, 0.85),  # large sensing radius: 1 fails
        (8.0, 1.0, 4.0, 0.5),  # Assumption 2 with equality nu r0 == rho_t: holds
        (1.0, 0.1, 0.3, 0.2),
    ],
)
def test_assumptions_match_the_papers_inequalities(
    r0: float, rho_a: float, rho_t: float, nu: float
) -> None:
    a1, a2 = _paper_assumptions(r0, rho_a, rho_t, nu)
    rep = GameParams(r0=r0, rho_a=rho_a, rho_t=rho_t, nu=nu).assumptions()
    assert (rep.assumption1, rep.assumption2) == (a1, a2)
    assert rep.all_hold == (a1 and a2)
    assert (rep.margin1 >= 0) == a1 and (rep.margin2 >= 0) == a2
    # the paper: S_engage is non-empty iff rho_t >= 2 gamma rho_a, implied by Assumption 1
    nonempty = rho_t >= 2 * nu / (1 - nu**2) * rho_a
    assert rep.engagement_set_nonempty == nonempty
    if a1:
        assert nonempty


def test_hand_computed_assumption_cases() -> None:
    # paper values: rho_t / rho_a = 8 against 1 + 1.7 / 0.2775 = 7.126...
    assert GameParams().assumptions().assumption1
    assert not GameParams(rho_t=7.1).assumptions().assumption1
    assert GameParams(rho_t=7.2).assumptions().assumption1
    # 0.85 * 9.4 = 7.99 <= 8 but 0.85 * 9.5 = 8.075 > 8
    assert GameParams(r0=9.4).assumptions().assumption2
    assert not GameParams(r0=9.5).assumptions().assumption2


def test_warning_when_assumptions_fail() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert GameParams().warn_if_assumptions_fail("agent") is False
    with pytest.warns(UserWarning, match="Assumption 1") as rec:
        assert GameParams(rho_t=7.0).warn_if_assumptions_fail("agent") is True
    assert "Assumption 2" not in str(rec[0].message)
    with pytest.warns(UserWarning, match="Assumption 2"):
        GameParams(r0=10.0).warn_if_assumptions_fail("agent")
