"""Single-agent Gymnasium views: registration, both env checkers, opponents,
termination versus truncation, rewards, seeding and the learner options."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import cone_env  # noqa: F401  (registers the Gymnasium IDs)
from cone_env.core import EVENT_NAMES, Event
from cone_env.gym_env import AttackerEnv, DefenderEnv, RoleGame, radial_until_sensed
from cone_env.params import GameParams

IDS = ("cone_env/Defender-v0", "cone_env/Attacker-v0")
SMALL = GameParams(num_attackers=3)


def _pursuit(obs: np.ndarray) -> np.ndarray:
    d = obs[2:4] - obs[0:2]
    n = float(np.linalg.norm(d))
    return (d / n if n > 0 else np.zeros(2)).astype(np.float32)


def _run(env: gym.Env, seed: int, policy=None, limit: int = 100_000) -> dict:
    obs, info = env.reset(seed=seed)
    total, steps, traj = 0.0, 0, [obs]
    while True:
        a = policy(obs) if policy else env.action_space.sample()
        obs, r, term, trunc, info = env.step(a)
        total += r
        steps += 1
        traj.append(obs)
        if term or trunc or steps >= limit:
            return {
                "reward": total,
                "steps": steps,
                "term": term,
                "trunc": trunc,
                "info": info,
                "traj": np.array(traj),
            }


@pytest.mark.parametrize("env_id", IDS)
def test_registered_and_make_from_any_project(env_id: str) -> None:
    assert env_id in gym.registry
    env = gym.make(f"cone_env:{env_id}", num_attackers=2)
    assert isinstance(env.unwrapped, DefenderEnv if "Defender" in env_id else AttackerEnv)
    assert env.observation_space.shape == (7,) and env.observation_space.dtype == np.float32
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("opponent", ["analytic", "random"])
def test_both_env_checkers_pass(env_id: str, opponent: str) -> None:
    env = gym.make(env_id, opponent=opponent, params=SMALL)
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=True)


@pytest.mark.parametrize(
    ("env_id", "opponents"),
    [
        (IDS[0], ["analytic", "pure-evader", "radial", "random"]),
        (IDS[1], ["analytic", "analytic-full", "pure-pursuit", "center", "random"]),
    ],
)
def test_opponent_is_configurable(env_id: str, opponents: list[str]) -> None:
    for opp in opponents:
        env = gym.make(env_id, opponent=opp, num_attackers=1)
        assert env.unwrapped.opponent_spec == opp
        assert env.unwrapped.core.opponent.role == (
            "attacker" if "Defender" in env_id else "defender"
        )
        out = _run(env, 0)
        assert out["term"] and not out["trunc"]


def test_bad_opponent_role_or_name_raises() -> None:
    with pytest.raises(ValueError, match="unknown policy"):
        gym.make(IDS[0], opponent="no-such-policy")
    with pytest.raises(ValueError, match="plays"):
        gym.make(IDS[0], opponent="pure-pursuit")  # a defender cannot play the attacker
    with pytest.raises(ValueError):
        gym.make(IDS[1], opponent="radial")


def test_episode_terminates_after_the_last_engagement() -> None:
    env = gym.make(IDS[0], opponent="radial", params=SMALL)
    out = _run(env, 3, _pursuit)
    assert out["term"] is True and out["trunc"] is False
    info = out["info"]
    assert info["engagement"] == SMALL.num_attackers
    assert sum(info[k] for k in ("captures", "breaches", "evasions", "timeouts")) == 3
    assert out["reward"] == info["captures"]  # +1 per capture, nothing else
    with pytest.raises(RuntimeError, match="finished"):
        env.unwrapped.step(np.zeros(2, np.float32))


def test_max_episode_steps_truncates() -> None:
    for make in (
        lambda: gym.make(IDS[0], opponent="analytic", params=SMALL, max_episode_steps=40),
        lambda: DefenderEnv(params=SMALL, max_episode_steps=40),
    ):
        out = _run(make(), 0)
        assert out["steps"] == 40
        assert out["trunc"] is True and out["term"] is False


def test_engagement_timeout_is_part_of_the_game_not_a_truncation() -> None:
    p = GameParams(num_attackers=2, max_engagement_time=1.0)  # 20 steps per engagement
    env = gym.make(IDS[1], opponent="center", params=p)
    env.reset(seed=0)
    events = []
    for _ in range(40):
        _, r, term, trunc, info = env.step(np.zeros(2, np.float32))  # the attacker waits
        events.append(EVENT_NAMES[info["event"]])
        assert not trunc and r == 0.0
    assert events[19] == "timeout" and events[39] == "timeout"
    assert events.count("timeout") == 2 and term  # terminated after the second one


def test_attacker_reward_is_minus_captures() -> None:
    env = gym.make(IDS[1], opponent="pure-pursuit", params=SMALL)
    # an attacker that heads for the centre is caught by pure pursuit now and then
    outs = [
        _run(env, s, lambda o: (-o[0:2] / np.linalg.norm(o[0:2])).astype(np.float32))
        for s in range(4)
    ]
    caught = sum(o["info"]["captures"] for o in outs)
    assert caught > 0
    assert sum(o["reward"] for o in outs) == -caught


def test_reset_seed_reproduces_episode() -> None:
    env = gym.make(IDS[0], opponent="random", params=SMALL, max_episode_steps=300)
    env.action_space.seed(5)
    a = _run(env, 11)
    env.action_space.seed(5)
    b = _run(env, 11)
    env.action_space.seed(5)
    c = _run(env, 12)
    np.testing.assert_array_equal(a["traj"], b["traj"])
    assert not np.array_equal(a["traj"], c["traj"])


def test_attacker_never_sees_an_unsensed_defender() -> None:
    env = gym.make(IDS[1], opponent="analytic", params=SMALL)
    obs, _ = env.reset(seed=2)
    for _ in range(2000):
        obs, _, term, trunc, _ = env.step(np.array([-1.0, 0.0], np.float32))
        g = env.unwrapped.core.game
        sensed = np.linalg.norm(g.xd[0] - g.xa[0]) <= SMALL.rho_a
        if not sensed:
            assert obs[4] == 0.0 and obs[2] == 0.0 and obs[3] == 0.0
        if term or trunc:
            break


def test_radial_until_sensed_overrides_blind_attacker_commands() -> None:
    env = AttackerEnv(opponent="center", params=SMALL, radial_until_sensed=True)
    obs, _ = env.reset(seed=0)
    for _ in range(50):
        before = env.core.game.xa[0].copy()
        assert obs[4] == 0.0  # the centre defender is never within rho_a this early
        obs, *_ = env.step(np.array([1.0, 1.0], np.float32))  # would leave outward
        step = env.core.game.xa[0] - before
        np.testing.assert_allclose(
            step, -before / np.linalg.norm(before) * SMALL.nu * SMALL.dt, atol=1e-6
        )
    # sensed rows keep the learner's command
    obs = np.array([[0.5, 0.1, 0.45, 0.1, 1.0, 0.0, 1.0], [0.5, 0.1, 0, 0, 0.0, 0.0, 1.0]])
    out = radial_until_sensed(obs, np.array([[0.3, 0.4], [0.3, 0.4]]))
    np.testing.assert_allclose(out[0], [0.3, 0.4])
    np.testing.assert_allclose(out[1], -obs[1, :2] / np.linalg.norm(obs[1, :2]))
    with pytest.raises(ValueError, match="attacker"):
        DefenderEnv(radial_until_sensed=True)


def test_without_the_option_an_attacker_can_leave_at_once() -> None:
    # the env allows an immediate evasion; the paper's attacker never takes it
    env = AttackerEnv(opponent="analytic", params=SMALL)
    obs, _ = env.reset(seed=0)
    _, r, _, _, info = env.step(obs[0:2] / np.linalg.norm(obs[0:2]))
    assert info["event"] == Event.EVASION and r == 0.0


def _phi(xd: np.ndarray, xa: np.ndarray, option: str) -> float:
    """Independent potential magnitude (before sign and k): distance to the attacker or
    to its radial path [r0, |x_A|] (nearest of 2000 sampled path points)."""
    if option == "distance_shaping":
        return float(np.linalg.norm(xd - xa)) / 14.0
    u = xa / np.linalg.norm(xa)
    pts = np.linspace(6.0, np.linalg.norm(xa), 2001)[:, None] * u
    return float(np.min(np.linalg.norm(pts - xd, axis=1))) / 14.0


@pytest.mark.parametrize("role", ["defender", "attacker"])
@pytest.mark.parametrize("option", ["distance_shaping", "path_shaping"])
def test_shaping_is_off_by_default_and_rewards_progress_within_engagements(
    role: str, option: str
) -> None:
    cls = DefenderEnv if role == "defender" else AttackerEnv
    opp = "radial" if role == "defender" else "pure-pursuit"
    sign = 1.0 if role == "defender" else -1.0
    k = 0.7
    plain = cls(opponent=opp, params=SMALL)
    shaped = cls(opponent=opp, params=SMALL, **{option: k})
    obs, _ = plain.reset(seed=4)
    shaped.reset(seed=4)
    total_plain = total_shaped = 0.0
    for _ in range(5000):
        g = shaped.core.game
        before = _phi(g.xd[0], g.xa[0], option)
        a = _pursuit(obs)
        obs, r0, term, _, info = plain.step(a)
        obs2, r1, _, _, info2 = shaped.step(a)
        np.testing.assert_array_equal(obs, obs2)  # shaping changes rewards only
        assert info == info2
        assert r0 == sign * (info["event"] == Event.CAPTURE)  # unshaped: +-1 per capture
        if info["event"] == Event.NONE:
            after = _phi(g.xd[0], g.xa[0], option)
            assert r1 - r0 == pytest.approx(sign * k * (before - after), abs=2e-4)
        else:
            assert r1 == r0  # no shaping across two attackers
        total_plain += r0
        total_shaped += r1
        if term:
            break
    assert term and total_plain == sign * info["captures"]
    with pytest.raises(ValueError, match=option):
        RoleGame(role, opp, SMALL, 1, **{option: -1.0})


def test_path_shaping_potential_is_the_distance_to_the_radial_path() -> None:
    g = RoleGame("defender", "radial", GameParams(), 3, path_shaping=1.0)
    g.reset([0, 1, 2])
    g.game.pos[1] = [[10.0, 0.0], [10.0, 0.0], [10.0, 0.0]]
    g.game.pos[0] = [[8.0, 1.5], [2.0, 0.0], [12.0, -2.0]]  # beside, inside r0, beyond x_A
    want = -np.array([1.5, 4.0, np.hypot(2.0, 2.0)]) / 14.0
    np.testing.assert_allclose(g._potential(), want)
