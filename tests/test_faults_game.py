"""Issue 19 ("Bad input and faults"), the game side: narrow cones, tiny capture radii,
parameter limits and the messages of the PettingZoo envs and the learner's options.

Each test fails on the code before the fix it covers.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from cone_env.agents import AnalyticDefender

import cone_env
from cone_env.core import BatchGame
from cone_env.evaluate import evaluate
from cone_env.gym_env import AttackerEnv, RoleGame
from cone_env.params import GameParams
from cone_env.policy import engagement_index, radial_until_sensed
from cone_env.theory import stackelberg_simplified

PAPER = GameParams()


# ------------------------------------------- item 4: the analytic defender in narrow cones
@pytest.mark.parametrize("deg", [0.25, 0.5, 1.0])
def test_narrow_cone_plan_from_the_centre_is_capturable(deg: float) -> None:
    """From the target centre every arrival is capturable (Assumption 2 holds whatever
    phi). The defender plans on the step grid; in a cone narrower than the grid's
    spacing of tangent angles near theta = pi no tangent engagement point lies in the
    cone, and the plan found nothing: the defender then sat at the centre."""
    p = PAPER.replace(phi=math.radians(deg))
    ta = np.array([0.0, 0.5, 1.0, -0.5, -1.0]) * p.phi
    res = stackelberg_simplified(
        p,
        np.zeros((ta.size, 2)),
        ta,
        refine=False,
        tau_step=p.dt,
        capture_points=False,
        unsensed=True,
        via_centre_slack=p.dt,
        sense_margin=2e-4 * p.rho_a**2 / p.dt,
        nonconvex="geodesic",
    )
    assert res.capturable.all(), f"not capturable at entry angles {ta[~res.capturable]}"
    # the engagement point is in the cone and ahead of the attacker, on the step grid
    ang = np.arctan2(res.x_eng[:, 1], res.x_eng[:, 0])
    assert (np.abs(ang) <= p.phi + 1e-12).all()
    assert np.allclose(res.tau / p.dt, np.rint(res.tau / p.dt), atol=1e-9)
    assert (res.tau <= p.tau2).all()


@pytest.mark.parametrize("deg", [0.5, 1.0])
def test_narrow_cone_analytic_defender_captures(deg: float) -> None:
    """Full dynamics: before the fix 0% (0.5 deg) and 55% (1 deg) of the arrivals were
    captured, every loss a breach with the defender idle at the centre."""
    p = PAPER.replace(phi=math.radians(deg))
    res = evaluate("analytic", "analytic", p, trials=3, attackers=6, seed=0)
    assert res.counts["captures"] == 18, res.counts
    assert res.policy_logs["defender"]["capturable"].all()


def test_a_lost_arrival_from_the_centre_warns(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where the step grid still misses the capture window from the centre (Assumption 2
    with a margin under a step: nu r0 = 7.973 vs rho_t = 8) the defender says so when
    built, instead of waiting at the centre without a word (as it did in narrow cones)."""
    import cone_env.agents.defender as defender_module

    monkeypatch.setattr(defender_module, "_WARNED", set())
    p = PAPER.replace(r0=9.38)
    assert p.assumptions().all_hold
    with pytest.warns(UserWarning, match="no capture on the step grid"):
        AnalyticDefender(p)
    res = evaluate("analytic", "analytic", p, trials=1, attackers=1, seed=0)
    assert not res.policy_logs["defender"]["capturable"].any()  # what it warned of
    # (the paper's cone and the narrow ones above build without a warning: warnings are
    # errors in this suite)
    AnalyticDefender(PAPER.replace(phi=math.radians(0.5)))


# ------------------------------------------------- item 5: a capture radius below float32
def _raises_naming(exc: pytest.ExceptionInfo, *names: str) -> None:
    msg = str(exc.value)
    for name in names:
        assert name in msg, f"{name!r} not in {msg!r}"


@pytest.mark.parametrize("radius", [1e-9, 1e-6])
def test_capture_radius_below_the_observation_resolution_is_rejected(radius: float) -> None:
    """Observations are float32 fractions of R_out = r0 + rho_t, which place each player
    to within ~2**-25 R_out per coordinate: at capture_radius = 1e-9 the analytic
    pair's captures (76%) turned into evasions (10%), the defender passing a hair beside
    an attacker parked on its capture point. With float64 observations the same runs
    gave 76% down to 1e-11, so the limit is the observations', and it scales with R_out."""
    with pytest.raises(ValueError) as exc:
        GameParams(capture_radius=radius)
    _raises_naming(exc, "capture_radius", repr(radius), "float32")
    # the limit, 2**-20 R_out, scales with the game: a game ten times smaller takes a
    # ten times smaller disc
    GameParams(capture_radius=2**-20 * 14.0)
    with pytest.raises(ValueError, match="capture_radius"):
        GameParams(capture_radius=2**-20 * 14.0 * 0.99)
    GameParams(capture_radius=2**-20 * 1.4, r0=0.6, rho_t=0.8, rho_a=0.1)


def test_the_smallest_capture_radius_plays_the_game() -> None:
    """At the limit the game is the game: no engagement ends in an evasion (at 1e-9 more
    than half did)."""
    from cone_env.params import MIN_CAPTURE_RADIUS_REL

    p = PAPER.replace(capture_radius=MIN_CAPTURE_RADIUS_REL * PAPER.r_out)
    res = evaluate("analytic", "analytic", p, trials=4, attackers=8, seed=0)
    assert res.counts["evasions"] == 0 and res.counts["timeouts"] == 0, res.counts
    assert res.counts["captures"] > 0


# ------------------------------------------ item 6: a capture disc beyond the sensing disc
def test_capture_radius_beyond_the_sensing_radius_is_rejected() -> None:
    """A capture from beyond rho_a would reveal, by its event and reward, a defender the
    attacker does not sense (it happened from distance 1.55 with the sensed flag 0)."""
    with pytest.raises(ValueError) as exc:
        GameParams(capture_radius=1.5)
    _raises_naming(exc, "capture_radius", "1.5", "rho_a", "1.0")
    with pytest.raises(ValueError, match="rho_a"):
        cone_env.parallel_env(capture_radius=1.5)
    with pytest.raises(ValueError, match="rho_a"):
        GameParams(rho_a=0.5, capture_radius=0.6)
    assert GameParams(capture_radius=1.0).capture_radius == 1.0  # on the sensing circle
    # a sensing radius below the default capture radius is fine with a smaller disc, and
    # the theory's tables (built from the geometry alone) accept it too
    p = GameParams(rho_a=0.04, capture_radius=0.01, num_attackers=1)
    res = evaluate("analytic", "analytic", p, trials=2, seed=0)
    assert res.counts["timeouts"] == 0


# ----------------------------------------------------- item 7: an upper limit of attackers
def test_num_attackers_beyond_the_float32_index_is_rejected() -> None:
    with pytest.raises(ValueError) as exc:
        GameParams(num_attackers=10**30)
    _raises_naming(exc, "num_attackers", str(10**30), "float32")
    with pytest.raises(ValueError, match="num_attackers"):
        GameParams(num_attackers=2**24 + 1)
    assert GameParams(num_attackers=2**24).num_attackers == 2**24


def test_the_engagement_index_is_exact_up_to_the_limit() -> None:
    """The reason for the limit: policies read the engagement index back from the
    float32 "attackers remaining" observation; at the limit it is still exact."""
    from cone_env.params import MAX_ATTACKERS

    n = MAX_ATTACKERS
    k = np.concatenate(
        [np.arange(0, 5000), np.arange(n // 2 - 2500, n // 2 + 2500), np.arange(n - 5000, n)]
    )
    obs = np.zeros((k.size, 7), dtype=np.float32)
    obs[:, 6] = (n - k) / n  # as BatchGame.observe writes it
    assert (engagement_index(obs, n) == k).all()


# ------------------------------------------------ item 10: messages of the PettingZoo envs
def test_parallel_step_and_render_before_reset() -> None:
    env = cone_env.parallel_env(num_attackers=2, render_mode="rgb_array")
    with pytest.raises(RuntimeError, match="before reset"):
        env.step({"defender": [0.0, 0.0], "attacker": [0.0, 0.0]})
    # as Gymnasium's order enforcing: no frame of a game that has not started
    with pytest.raises(RuntimeError, match="before reset"):
        env.render()
    env.reset(seed=0)
    assert env.render().ndim == 3
    env.close()
    # a finished episode keeps its own message
    env = cone_env.parallel_env(num_attackers=1, max_cycles=1)
    env.reset(seed=0)
    env.step({"defender": [0.0, 0.0], "attacker": [0.0, 0.0]})
    with pytest.raises(RuntimeError, match="finished episode"):
        env.step({"defender": [0.0, 0.0], "attacker": [0.0, 0.0]})
    with pytest.raises(ValueError, match="dict"):
        env.reset(seed=0)
        env.step([[0.0, 0.0], [0.0, 0.0]])


@pytest.mark.parametrize(
    "action",
    ["ab", {"defender": [0.0, 0.0]}, [1 + 2j, 0.0], np.array([0.5j, 0.1])],
    ids=["str", "dict", "complex-list", "complex-array"],
)
def test_aec_bad_action_names_the_agent_and_the_shape(action: object) -> None:
    env = cone_env.env(num_attackers=2)
    env.reset(seed=0)
    assert env.agent_selection == "defender"
    with pytest.raises(ValueError) as exc:
        env.step(action)
    _raises_naming(exc, "defender", "(2,)")
    if isinstance(action, dict):
        _raises_naming(exc, "agent_selection")


def test_parallel_complex_action_is_rejected() -> None:
    env = cone_env.parallel_env(num_attackers=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="attacker"):
        env.step({"defender": [0.0, 0.0], "attacker": [0.3 + 0.1j, 0.0]})
    # real numbers of any kind still work
    env.step({"defender": np.array([1, 0], dtype=np.int64), "attacker": [True, False]})


@pytest.mark.parametrize("make", [cone_env.env, cone_env.parallel_env], ids=["aec", "parallel"])
def test_negative_seed_names_the_seed(make) -> None:
    env = make(num_attackers=2)
    with pytest.raises(ValueError) as exc:
        env.reset(seed=-1)
    _raises_naming(exc, "seed", "-1")


@pytest.mark.parametrize("seed", [-1, 1.5, True])
def test_core_reset_rejects_bad_seeds(seed: object) -> None:
    game = BatchGame(PAPER.replace(num_attackers=2), 2)
    with pytest.raises(ValueError, match="seeds"):
        game.reset([0, seed])


# ------------------------------------------------------- item 10: the learner's options
def test_radial_until_sensed_rejects_nan_while_blind() -> None:
    """Before the fix a NaN command passed while the attacker was blind (its row was
    replaced by the radial one) and raised once it sensed the defender."""
    env = AttackerEnv(opponent="center", num_attackers=2, radial_until_sensed=True)
    obs, _ = env.reset(seed=0)
    assert obs[4] == 0.0  # blind
    for bad in ([np.nan, 0.0], [0.0, np.inf]):
        with pytest.raises(ValueError, match="finite"):
            env.step(np.array(bad))
    env.step(np.array([0.0, 0.0]))  # a good command still plays
    blind = np.zeros((2, 7))
    blind[:, 0] = 1.0
    with pytest.raises(ValueError, match="attacker action"):
        radial_until_sensed(blind, np.array([[0.0, 0.0], [np.nan, 1.0]]))
    with pytest.raises(ValueError, match=r"\(2, 2\)"):
        radial_until_sensed(blind, np.zeros(3))
    np.testing.assert_allclose(radial_until_sensed(blind, np.zeros((2, 2))), [[-1, 0], [-1, 0]])


@pytest.mark.parametrize("value", ["x", None, True, [0.1]])
def test_shaping_options_must_be_real_numbers(value: object) -> None:
    with pytest.raises(ValueError) as exc:
        RoleGame("defender", "analytic", PAPER.replace(num_attackers=2), 1, distance_shaping=value)
    _raises_naming(exc, "distance_shaping", repr(value))


# ------------------------------------------- the Gymnasium views: the same one check
@pytest.mark.parametrize("env_id", ["cone_env/Defender-v0", "cone_env/Attacker-v0"])
def test_gymnasium_views_reject_complex_and_misshaped_actions_and_bad_seeds(env_id: str) -> None:
    import gymnasium as gym

    env = gym.make(env_id, num_attackers=2)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)
    env.reset(seed=0)
    role = env_id.split("/")[1].split("-")[0].lower()
    for bad in ([0.3 + 0.1j, 0.0], [0.0, 0.0, 0.0], "ab", None):
        with pytest.raises(ValueError, match=f"{role} action"):
            env.step(bad)
    core = env.unwrapped.core
    with pytest.raises(ValueError, match=r"\(1, 2\)"):
        core.step(np.zeros(4))  # RoleGame never reshapes


def test_steps_per_engagement_are_limited_by_the_parameters() -> None:
    """``max_engagement_time / dt`` above 1e6 is refused by GameParams, so no env can
    be built that would run for days (or misread its float32 time column)."""
    from cone_env.params import MAX_ENGAGEMENT_STEPS

    GameParams(dt=50.0 / MAX_ENGAGEMENT_STEPS)
    with pytest.raises(ValueError, match=r"dt=1e-07 with max_engagement_time=50.0"):
        GameParams(dt=1e-7)
    with pytest.raises(ValueError, match="steps per engagement"):
        cone_env.parallel_env(dt=1e-9)
