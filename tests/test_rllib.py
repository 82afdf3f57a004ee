"""RLlib self-play (scripts/selfplay_rllib.py, cone_env.baselines.rllib): one tiny PPO
iteration of both roles, the exported policy files replay the checkpointed RLModules'
deterministic actions, and they play through cone-eval and the Gymnasium views; the
league env's matchups; the exporter refuses what it cannot represent."""

from __future__ import annotations

import csv
import importlib.util
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

ray = pytest.importorskip("ray")
pytest.importorskip("ray.rllib")

from cone_env.baselines.policy_file import MLPPolicy, load_policy_file, read_policy_file  # noqa: E402
from cone_env.baselines.rllib import (  # noqa: E402
    FROZEN,
    LeagueEnv,
    league_mapping_fn,
    matchup_names,
    mlp_layers_from_rllib,
    mlp_policy_from_rllib,
    rllib_deterministic_actions,
)

from cone_env.core import BatchGame, obs_bounds  # noqa: E402
from cone_env.params import GameParams  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _load_script() -> Any:
    spec = importlib.util.spec_from_file_location(
        "cone_selfplay", ROOT / "scripts" / "selfplay_rllib.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    sys.modules["cone_selfplay"] = mod
    spec.loader.exec_module(mod)
    return mod


sp = _load_script()

TINY = [
    "--iterations", "1",
    "--attackers", "2",
    "--train-batch", "600",
    "--minibatch", "200",
    "--epochs", "2",
    "--hidden", "16,16",
    "--num-env-runners", "0",
    "--num-envs-per-env-runner", "2",
    "--eval-trials", "2",
    "--eval-attackers", "3",
    "--snapshot-every", "1",
]  # fmt: skip


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """One PPO iteration of both roles on a local Ray of one CPU."""
    out = tmp_path_factory.mktemp("selfplay")
    ray.init(address="local", num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        assert sp.main([*TINY, "--out", str(out)]) == 0
    finally:
        ray.shutdown()
    yield out


def _module(out: Path, role: str) -> Any:
    from ray.rllib.core.rl_module.rl_module import RLModule

    path = out / "checkpoint" / "learner_group" / "learner" / "rl_module" / role
    return RLModule.from_checkpoint(path)


def _game_obs(role: str, n: int = 64) -> np.ndarray:
    """Observations of real play (random commands), both sensed and not."""
    game = BatchGame(GameParams(num_attackers=3), 8)
    game.reset(list(range(8)))
    rng = np.random.default_rng(0)
    rows = []
    for _ in range(n // 8):
        for _ in range(5):
            game.step(rng.uniform(-1, 1, (8, 2)), rng.uniform(-1, 1, (8, 2)))
        rows.append(game.observe()[0 if role == "defender" else 1])
    return np.concatenate(rows).astype(np.float32)


def test_one_iteration_writes_curves_models_and_run_json(trained: Path) -> None:
    with (trained / "curves.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 1 and rows[0]["iteration"] == "1"
    assert {"defender_return_mean", "attacker_return_mean", "env_steps",
            "eval_defender_vs_analytic", "eval_analytic_vs_attacker_lo"} <= rows[0].keys()
    assert int(rows[0]["env_steps"]) >= 600
    run = json.loads((trained / "run.json").read_text())
    assert run["final"]["iteration"] == "1" and run["command"].startswith("python scripts/")
    assert (trained / "curves.png").stat().st_size > 1000
    for role in ("defender", "attacker"):
        meta, arrays = read_policy_file(trained / f"{role}_selfplay.npz")
        assert meta["role"] == role and meta["features"] == "obs" and meta["action_clip"] == 1.0
        assert meta["architecture"]["layers"] == [7, 16, 16, 2]
        assert meta["radial_until_sensed"] is (role == "attacker")
        assert meta["trained"]["iterations"] == "1" and "selfplay_rllib.py" in meta["command"]
        assert set(arrays) == {"W0", "b0", "W1", "b1", "W2", "b2", "feat_mean", "feat_std"}


@pytest.mark.parametrize("role", ["defender", "attacker"])
def test_exported_actor_replays_the_rlmodule(trained: Path, role: str) -> None:
    """The policy file plays the checkpointed RLModule's deterministic action (its
    Gaussian mean, clipped as RLlib's env runner clips it) to float32 precision."""
    module = _module(trained, role)
    pol = load_policy_file(trained / f"{role}_selfplay.npz", GameParams(), role)
    assert isinstance(pol, MLPPolicy)
    low, high = obs_bounds()
    rand = np.random.default_rng(1).uniform(low, high, (200, 7)).astype(np.float32)
    for obs in (rand, _game_obs(role)):
        want = rllib_deterministic_actions(module, obs)
        got = pol.forward(obs.astype(np.float64))
        np.testing.assert_allclose(got, want, atol=2e-6)
        assert np.abs(want).max() <= 1.0
        # what the policy plays: the same, except the attacker's radial rule while unsensed
        pol.reset(len(obs))
        acts = pol.act(obs)
        keep = obs[:, 4] > 0.5 if role == "attacker" else np.ones(len(obs), bool)
        np.testing.assert_allclose(acts[keep], want[keep], atol=2e-6)
    if role == "attacker":
        assert (obs[:, 4] < 0.5).any()  # the rule was exercised


def test_exported_policies_run_through_cone_eval_and_the_gym_views(
    trained: Path, tmp_path: Path
) -> None:
    from cone_env.cli import main

    d, a = trained / "defender_selfplay.npz", trained / "attacker_selfplay.npz"
    for defender, attacker in ((str(d), "analytic"), ("analytic", str(a)), (str(d), str(a))):
        out = tmp_path / "r.json"
        assert main(["run", "--defender", defender, "--attacker", attacker, "--trials", "2",
                     "--attackers", "3", "--workers", "1", "--json", str(out), "-q"]) == 0
        res = json.loads(out.read_text())
        assert res["trials"] == 2 and res["attackers"] == 3
        assert sum(res[k] for k in ("captures", "breaches", "evasions", "timeouts")) == 6
    import gymnasium as gym

    for env_id, opponent in (("cone_env/Defender-v0", a), ("cone_env/Attacker-v0", d)):
        env = gym.make(env_id, opponent=str(opponent), num_attackers=2)
        obs, _ = env.reset(seed=0)
        for _ in range(20):
            obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
            assert env.observation_space.contains(obs)
            if terminated or truncated:  # (a random attacker can leave the arc at once)
                obs, _ = env.reset()
        env.close()


def test_league_env_matchups_and_the_radial_rule() -> None:
    base = {"game": {"num_attackers": 2}, "scripted_defenders": ["analytic"],
            "scripted_attackers": ["radial", "analytic"]}
    names = matchup_names(base)
    assert names[:3] == ["self_play", "defender_vs_past", "attacker_vs_past"]
    assert set(names[3:]) == {"defender_vs_radial", "defender_vs_analytic",
                              "attacker_vs_analytic"}
    seen: dict[tuple[str, ...], int] = {}
    for p_scripted, p_past, agents in ((0.0, 0.0, {("attacker", "defender")}),
                                       (0.0, 1.0, {("defender", FROZEN["attacker"]),
                                                   ("attacker", FROZEN["defender"])}),
                                       (1.0, 0.0, {("defender",), ("attacker",)})):
        env = LeagueEnv({**base, "p_scripted": p_scripted, "p_past": p_past, "seed": 3})
        for ep in range(12):
            obs, infos = env.reset(seed=ep if ep == 0 else None)
            key = tuple(sorted(obs))
            assert key in {tuple(sorted(k)) for k in agents}, key
            seen[key] = seen.get(key, 0) + 1
            assert set(infos) == set(obs) and names[infos[key[0]]["matchup"]]
            for _ in range(5):
                obs, rew, term, trunc, infos = env.step(
                    {aid: np.array([1.0, 0.0], np.float32) for aid in obs})
                assert set(rew) == set(obs) and "__all__" in term and "__all__" in trunc
        env.close()
    assert len(seen) == 5  # every kind of matchup came up
    # the learned attacker moves radially while it does not sense the defender
    env = LeagueEnv({**base, "p_scripted": 0.0, "p_past": 0.0})
    obs, _ = env.reset(seed=0)
    before = obs["attacker"][:2].astype(np.float64).copy()
    assert obs["attacker"][4] < 0.5
    obs, *_ = env.step({"defender": np.zeros(2, np.float32),
                        "attacker": np.array([0.0, 1.0], np.float32)})  # sideways, ignored
    after = obs["attacker"][:2].astype(np.float64)
    np.testing.assert_allclose(after / np.linalg.norm(after), before / np.linalg.norm(before),
                               atol=1e-5)
    assert np.linalg.norm(after) < np.linalg.norm(before)
    with pytest.raises(ValueError, match="p_scripted"):
        LeagueEnv({**base, "p_scripted": 0.8, "p_past": 0.4})
    mapping = league_mapping_fn(["defender_v0", "defender_v1"], ["attacker_v0"])
    assert mapping("defender") == "defender" and mapping("frozen_attacker") == "attacker_v0"
    assert mapping("frozen_defender") in {"defender_v0", "defender_v1"}


def _ppo_module(**model: Any) -> Any:
    import gymnasium as gym
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    low, high = obs_bounds()
    spec = PPOConfig().get_default_rl_module_spec()
    spec.observation_space = gym.spaces.Box(low, high, (7,), np.float32)
    spec.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    spec.model_config = DefaultModelConfig(**model)
    return spec.build()


def test_exporter_refuses_what_it_cannot_represent() -> None:
    params = GameParams()
    ok = _ppo_module(fcnet_hiddens=[8], fcnet_activation="tanh")
    assert [w.shape for w, _ in mlp_layers_from_rllib(ok)] == [(7, 8), (8, 2)]
    mlp_policy_from_rllib(ok, params, "defender")  # passes its own numerical check
    shared = _ppo_module(fcnet_hiddens=[8, 8], fcnet_activation="tanh", vf_share_layers=True)
    mlp_policy_from_rllib(shared, params, "attacker")
    for bad, match in (({"fcnet_activation": "relu"}, "Linear-Tanh"),
                       ({"fcnet_activation": "tanh", "head_fcnet_hiddens": [4]}, "Linear-Tanh"),
                       ({"fcnet_activation": "tanh", "fcnet_use_layernorm": True},
                        "Linear-Tanh")):
        with pytest.raises(ValueError, match=match):
            mlp_layers_from_rllib(_ppo_module(fcnet_hiddens=[8], **bad))
    with pytest.raises(ValueError, match="default PPO"):
        mlp_layers_from_rllib(object())


def test_a_wrong_export_is_caught_by_the_check(monkeypatch: pytest.MonkeyPatch) -> None:
    import cone_env.baselines.rllib as rl

    module = _ppo_module(fcnet_hiddens=[8], fcnet_activation="tanh")
    real = rl.mlp_layers_from_rllib

    def off_by_a_bit(m: Any) -> list[tuple[np.ndarray, np.ndarray]]:
        layers = real(m)
        w, b = layers[-1]
        layers[-1] = (w, b + 0.01)
        return layers

    monkeypatch.setattr(rl, "mlp_layers_from_rllib", off_by_a_bit)
    with pytest.raises(ValueError, match="differs from the RLModule"):
        rl.mlp_policy_from_rllib(module, GameParams(), "defender")



def test_league_shaping_is_role_games() -> None:
    """The defender's shaping in the league env is RoleGame's, step for step; the
    attacker's reward stays the game's."""
    from cone_env.gym_env import RoleGame

    env = LeagueEnv({"game": {"num_attackers": 2}, "scripted_attackers": ["analytic"],
                     "scripted_defenders": [], "p_scripted": 1.0, "p_past": 0.0,
                     "distance_shaping": 1.0, "path_shaping": 0.5})
    ref = RoleGame("defender", "analytic", env.params, 1, distance_shaping=1.0,
                   path_shaping=0.5)
    obs, _ = env.reset(seed=5)
    np.testing.assert_array_equal(obs["defender"], ref.reset([5])[0])
    rng = np.random.default_rng(0)
    shaped = False
    for _ in range(400):
        a = rng.uniform(-1, 1, 2).astype(np.float32)
        obs, rew, term, *_ = env.step({"defender": a})
        want = ref.step(a[None])[1][0]
        assert rew["defender"] == pytest.approx(want, abs=1e-12)
        shaped |= rew["defender"] not in (0.0, 1.0)
        if term["__all__"]:
            break
    assert shaped
    env = LeagueEnv({"game": {"num_attackers": 2}, "p_scripted": 0.0, "p_past": 0.0,
                     "distance_shaping": 1.0})
    obs, _ = env.reset(seed=1)
    _, rew, *_ = env.step({a: np.zeros(2, np.float32) for a in obs})
    assert rew["attacker"] == 0.0 and rew["defender"] != 0.0


def test_curve_row_of_an_iteration_without_episodes() -> None:
    """RLlib reports NaN episode counts for an iteration that ended no episode (a long
    episode, a small batch); the row must still be written (a crash here once ended a
    run after 27 minutes)."""
    from cone_env.baselines.rllib import LeagueCallback

    nan = float("nan")
    row = LeagueCallback()._row({
        "training_iteration": 3, "num_env_steps_sampled_lifetime": 4800.0,
        "env_runners": {"num_episodes": nan, "module_episode_returns_mean": {},
                        "captures/self_play": nan, "engagements/self_play": nan},
    })
    assert row["episodes"] == 0 and row["env_steps"] == 4800
    assert np.isnan(row["defender_return_mean"]) and np.isnan(row["train_capture_pct/self_play"])
    # per matchup: captures over engagements of all the iteration's episodes
    row = LeagueCallback()._row({
        "training_iteration": 4,
        "env_runners": {"num_episodes": 3, "captures/defender_vs_radial": 7.0,
                        "engagements/defender_vs_radial": 20.0,
                        "episodes/defender_vs_radial": 2.0,
                        "captures": {"self_play": 1.0}, "engagements": {"self_play": 10.0},
                        "episodes": {"self_play": 1.0}},
    })
    assert row["train_capture_pct/defender_vs_radial"] == 35.0
    assert row["train_episodes/defender_vs_radial"] == 2.0
    assert row["train_capture_pct/self_play"] == 10.0
