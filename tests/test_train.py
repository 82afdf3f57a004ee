"""scripts/train.py: short runs save models that cone-eval loads, save/load keeps the
actions, --resume keeps the step count, seeds reproduce, NaN checks run clean; and
baselines.sb3.load_model's errors for bad files."""

from __future__ import annotations

import csv
import importlib.util
import json
import sys
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import yaml
from cone_env.baselines.policy_file import MLPPolicy, load_policy_file, read_policy_file
from cone_env.baselines.sb3 import SB3Policy, load_model

from cone_env.params import GameParams
from cone_env.registry import make_policy

ROOT = Path(__file__).resolve().parents[1]


def _load_train() -> Any:
    spec = importlib.util.spec_from_file_location("cone_train", ROOT / "scripts" / "train.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    sys.modules["cone_train"] = mod
    spec.loader.exec_module(mod)
    return mod


train = _load_train()

TINY = [
    "--n-envs", "4",
    "--hp", "n_steps=64",
    "--hp", "batch_size=128",
    "--hp", "n_epochs=2",
    "--hp", "policy_kwargs.net_arch=[8, 8]",
    "--train-attackers", "2",
    "--eval-trials", "2",
    "--eval-attackers", "2",
    "--eval-freq", "1024",
    "--checkpoint-freq", "1024",
    "--quiet",
]  # fmt: skip
TINY_SAC = [
    "--n-envs", "2",
    "--hp", "learning_starts=200",
    "--hp", "batch_size=64",
    "--hp", "buffer_size=5000",
    "--hp", "policy_kwargs.net_arch=[8, 8]",
    "--train-attackers", "2",
    "--eval-trials", "2",
    "--eval-attackers", "2",
    "--eval-freq", "500",
    "--checkpoint-freq", "500",
    "--quiet",
]  # fmt: skip


def _run(out: Path, *extra: str, role: str = "defender", steps: int = 2048, seed: int = 0) -> dict:
    torch.set_num_threads(1)
    argv = ["--role", role, "--timesteps", str(steps), "--seed", str(seed), "--out", str(out)]
    return train.main([*argv, *TINY, *extra])


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def defender_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("defender_run")
    _run(out)
    return out


def test_run_folder_contents(defender_run: Path) -> None:
    out = defender_run
    assert (out / "model.zip").is_file()
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["role"] == "defender" and cfg["algo"] == "ppo" and cfg["seed"] == 0
    assert cfg["hyperparameters"]["n_steps"] == 64  # --hp reached the config
    assert cfg["train_params"]["num_attackers"] == 2
    assert cfg["eval_params"]["num_attackers"] == 2
    cmd = (out / "command.txt").read_text()
    assert cmd.startswith("python scripts/train.py --role defender") and "--timesteps 2048" in cmd
    ckpts = sorted(p.name for p in (out / "checkpoints").glob("model_*_steps.zip"))
    assert ckpts == ["model_1024_steps.zip", "model_2048_steps.zip"]
    assert list((out / "tb").rglob("events.out.tfevents.*"))
    rows = _rows(out / "evaluations.csv")
    assert [int(r["timesteps"]) for r in rows] == [0, 1024, 2048]
    for r in rows:
        assert 0.0 <= float(r["capture_pct"]) <= 100.0
        assert int(r["trials"]) == 2 and int(r["attackers"]) == 2
    summary = json.loads((out / "run.json").read_text())
    assert summary["timesteps"] == 2048 and summary["train_steps_per_s"] > 0


def test_cone_eval_run_loads_the_trained_model(defender_run: Path, tmp_path: Path) -> None:
    from cone_env.cli import main as cone_eval

    js = tmp_path / "out.json"
    model = str(defender_run / "model.zip")
    argv = ["run", "--defender", model, "--attacker", "analytic", "--trust-model"]
    status = cone_eval([*argv, "--trials", "3", "--attackers", "4", "--json", str(js), "--quiet"])
    assert status == 0
    d = json.loads(js.read_text())
    assert d["defender"] == model and d["trials"] == 3 and d["attackers"] == 4
    assert d["captures"] + d["breaches"] + d["evasions"] + d["timeouts"] == 12
    # the wrong role is a one-line user error, not a traceback
    wrong = ["run", "--attacker", model, "--trials", "1", "--attackers", "1", "--trust-model"]
    assert cone_eval(wrong) == 2
    # and without --trust-model the zip is not opened at all
    assert cone_eval([*argv[:-1], "--trials", "1", "--attackers", "1"]) == 2


def test_evaluate_and_make_policy_accept_the_model_path(defender_run: Path) -> None:
    from cone_env.evaluate import evaluate

    path = str(defender_run / "model.zip")
    pol = make_policy(path, "defender", GameParams(), trusted=True)
    assert isinstance(pol, SB3Policy) and pol.radial_until_sensed is False
    res = evaluate(pol, "radial", trials=2, attackers=3, seed=1)
    assert res.outcomes.shape == (2, 3)
    with pytest.raises(ValueError, match="trained as defender"):
        make_policy(path, "attacker", GameParams(), trusted=True)
    with pytest.raises(ValueError, match="trusted=True"):
        evaluate(path, "radial", trials=1, attackers=1)


def test_save_load_gives_identical_deterministic_actions(
    defender_run: Path, tmp_path: Path
) -> None:
    model = load_model(defender_run / "model.zip", trusted=True)
    obs = np.random.default_rng(0).uniform(-1, 1, (64, 7)).astype(np.float32)
    obs[:, 4:] = np.abs(obs[:, 4:])
    a1, _ = model.predict(obs, deterministic=True)
    model.save(tmp_path / "again.zip")
    again = load_model(tmp_path / "again.zip", trusted=True)
    a2, _ = again.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a1, a2)
    # and through the policy protocol, as cone-eval plays it
    p = GameParams()
    np.testing.assert_array_equal(
        SB3Policy(model, p, "defender").act(obs),
        SB3Policy.load(tmp_path / "again.zip", p, "defender", trusted=True).act(obs),
    )
    # the in-memory model of the last checkpoint acts like the saved final model
    last = load_model(defender_run / "checkpoints" / "model_2048_steps.zip", trusted=True)
    np.testing.assert_array_equal(last.predict(obs, deterministic=True)[0], a1)


def test_resume_keeps_the_step_count(tmp_path: Path) -> None:
    out = tmp_path / "run"
    first = _run(out, steps=1024)
    assert first["timesteps"] == 1024
    resumed = _run(out, "--resume", steps=2048)
    assert resumed["resumed_from"] == 1024 and resumed["timesteps"] == 2048
    assert load_model(out / "model.zip", trusted=True).num_timesteps == 2048
    assert [int(r["timesteps"]) for r in _rows(out / "evaluations.csv")] == [0, 1024, 2048]
    assert len((out / "command.txt").read_text().splitlines()) == 2
    assert (out / "config_resume.yaml").is_file()
    assert [p.name for p in (out / "tb").iterdir()] == ["ppo_1"]  # one continued curve
    # a finished run resumed again trains no further
    assert _run(out, "--resume", steps=2048)["timesteps"] == 2048


def test_same_seed_same_result(tmp_path: Path) -> None:
    runs = [
        _run(tmp_path / name, steps=1024, seed=seed)
        for name, seed in (("a", 3), ("b", 3), ("c", 4))
    ]
    models = [load_model(tmp_path / n / "model.zip", trusted=True) for n in "abc"]
    sa, sb, sc = (m.policy.state_dict() for m in models)
    for k in sa:
        torch.testing.assert_close(sa[k], sb[k], rtol=0, atol=0)
    assert any(not torch.equal(sa[k], sc[k]) for k in sa)
    assert runs[0]["last_eval"]["capture_pct"] == runs[1]["last_eval"]["capture_pct"]

    def curve(name: str) -> list[dict[str, str]]:
        rows = _rows(tmp_path / name / "evaluations.csv")
        return [{k: v for k, v in r.items() if not k.endswith("wall_s")} for r in rows]

    assert curve("a") == curve("b")


def test_vec_check_nan_runs_clean_ppo_and_sac(tmp_path: Path) -> None:
    s = _run(tmp_path / "ppo", "--check-nan", steps=1024, role="attacker")
    assert s["timesteps"] == 1024
    argv = ["--role", "defender", "--algo", "sac", "--timesteps", "1000", "--seed", "0"]
    out = tmp_path / "sac"
    s = train.main([*argv, "--out", str(out), *TINY_SAC, "--check-nan"])
    assert s["timesteps"] == 1000
    assert list((out / "checkpoints").glob("model_replay_buffer_*_steps.pkl"))
    # SAC resumes with its replay buffer and its step count
    s = train.main([*argv[:5], "1400", *argv[6:], "--out", str(out), *TINY_SAC, "--resume"])
    assert s["resumed_from"] == 1000 and s["timesteps"] == 1400
    pol = make_policy(str(out / "model.zip"), "defender", GameParams(), trusted=True)
    assert pol.model.num_timesteps == 1400


def test_vec_check_nan_raises_on_a_nan(tmp_path: Path) -> None:
    # the wrapper is live: a NaN action is refused before it reaches the env
    env = train.build_env("defender", "analytic", GameParams(num_attackers=2), 2, check_nan=True)
    env.reset()
    with pytest.raises(ValueError, match="nan"):
        env.step(np.full((2, 2), np.nan, np.float32))


def test_attacker_options_travel_with_the_model(tmp_path: Path) -> None:
    out = tmp_path / "att"
    _run(out, "--radial-until-sensed", "--distance-shaping", "0.5", role="attacker", steps=512)
    pol = make_policy(str(out / "model.zip"), "attacker", GameParams(), trusted=True)
    assert isinstance(pol, SB3Policy) and pol.radial_until_sensed
    obs = np.zeros((1, 7), np.float32)
    obs[0, :2] = [0.6, 0.8]  # not sensing the defender: radial toward the centre
    np.testing.assert_allclose(pol.act(obs), [[-0.6, -0.8]], atol=1e-6)
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["settings"]["radial_until_sensed"] is True
    assert cfg["settings"]["distance_shaping"] == 0.5
    with pytest.raises(ValueError, match="attacker only"):
        _run(tmp_path / "bad", "--radial-until-sensed", steps=64)


def test_bad_arguments_are_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="not a GameParams field"):
        _run(tmp_path / "x", "--param", "speed=2", steps=64)
    with pytest.raises(ValueError, match="key=value"):
        _run(tmp_path / "y", "--hp", "gamma", steps=64)
    with pytest.raises(ValueError, match="no entry"):
        train.load_config(train.DEFAULT_CONFIG, "defender", "td3")


# ------------------------------------------------------------ loader errors
def test_load_model_missing_corrupt_truncated_or_foreign(
    defender_run: Path, tmp_path: Path
) -> None:
    with pytest.raises(ValueError, match="not found"):
        load_model(tmp_path / "nope.zip", trusted=True)
    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"this is not a zip file" * 10)
    with pytest.raises(ValueError, match="not a readable"):
        load_model(junk, trusted=True)
    data = (defender_run / "model.zip").read_bytes()
    cut = tmp_path / "truncated.zip"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="not a readable"):
        load_model(cut, trusted=True)
    foreign = tmp_path / "foreign.zip"
    with zipfile.ZipFile(foreign, "w") as zf:
        zf.writestr("hello.txt", "hi")
    with pytest.raises(ValueError, match="not a readable"):
        load_model(foreign, trusted=True)
    # a readable archive whose weights are damaged
    broken = tmp_path / "broken.zip"
    with zipfile.ZipFile(defender_run / "model.zip") as src, zipfile.ZipFile(broken, "w") as dst:
        for item in src.infolist():
            body = src.read(item.filename)
            dst.writestr(item, body[:10] if item.filename.endswith(".pth") else body)
    with pytest.raises(ValueError, match="could not load"):
        load_model(broken, trusted=True)
    # make_policy (what cone-eval calls) passes the ValueError on
    with pytest.raises(ValueError):
        make_policy(str(cut), "defender", GameParams(), trusted=True)


def test_init_from_starts_a_new_run_from_a_model(defender_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "stage2"
    start = str(defender_run / "model.zip")
    s = _run(out, "--init-from", start, "--trust-model", "--param", "nu=0.7", steps=1024)
    assert s["timesteps"] == 1024 and s["resumed_from"] is None  # its own step count
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["init_from"] == start and cfg["train_params"]["nu"] == 0.7
    a = load_model(defender_run / "model.zip", trusted=True).policy.state_dict()
    b = load_model(out / "model.zip", trusted=True).policy.state_dict()
    assert a.keys() == b.keys() and any(not torch.equal(a[k], b[k]) for k in a)  # trained on
    with pytest.raises(ValueError, match="a defender model"):
        _run(tmp_path / "wrong", "--init-from", start, "--trust-model", role="attacker", steps=64)


def test_init_from_needs_trust(defender_run: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="--trust-model"):
        _run(tmp_path / "t", "--init-from", str(defender_run / "model.zip"), steps=64)
    assert not (tmp_path / "t" / "model.zip").exists()


def test_the_run_exports_a_policy_file_that_plays_like_the_zip(
    defender_run: Path, tmp_path: Path
) -> None:
    """``model.npz`` (written by train.py and by ``cone-eval convert``) plays the zip's
    deterministic actions, clipped as SB3 clips them; loading it runs no code."""
    from cone_env.cli import main as cone_eval

    p = GameParams()
    sb3 = SB3Policy.load(defender_run / "model.zip", p, "defender", trusted=True)
    rng = np.random.default_rng(1)
    obs = rng.uniform(-1, 1, (256, 7)).astype(np.float32) * np.float32(3)  # some clip
    obs[:, 4:] = np.abs(obs[:, 4:])
    conv = tmp_path / "conv.npz"
    assert cone_eval(["convert", str(defender_run / "model.zip"), str(conv), "--role",
                      "defender", "--trust-model"]) == 0
    for f in (defender_run / "model.npz", conv):
        pol = load_policy_file(f, p, "defender")
        assert isinstance(pol, MLPPolicy) and pol.action_clip == 1.0
        np.testing.assert_allclose(pol.act(obs), sb3.act(obs), atol=1e-5)
    meta, _ = read_policy_file(conv)
    assert meta["architecture"]["layers"][0] == 7 and meta["architecture"]["layers"][-1] == 2
    assert meta["observation_space"]["shape"] == [7] and "--trust-model" in meta["command"]
    with pytest.raises(ValueError, match="trained as defender"):
        from cone_env.baselines.sb3 import policy_file_from_sb3

        policy_file_from_sb3(sb3.model, tmp_path / "x.npz", "attacker")


def test_init_from_honours_hp(defender_run: Path, tmp_path: Path) -> None:
    start = str(defender_run / "model.zip")
    before = load_model(start, trusted=True)
    out = tmp_path / "hp"
    _run(out, "--init-from", start, "--trust-model", "--hp", "learning_rate=0.000123",
         "--hp", "n_epochs=3", steps=256)
    after = load_model(out / "model.zip", trusted=True)
    assert after.learning_rate == pytest.approx(0.000123) != before.learning_rate
    assert after.n_epochs == 3 != before.n_epochs
    rows = _rows(out / "evaluations.csv")
    assert rows and {"never_sensed", "capture_lost"} <= rows[0].keys()  # phases logged
    with pytest.raises(ValueError, match="policy_kwargs"):
        _run(tmp_path / "arch", "--init-from", start, "--trust-model",
             "--hp", "policy_kwargs.net_arch=[4]", steps=64)


@pytest.mark.parametrize(
    ("name", "role", "radial"),
    [
        ("defender_ppo", "defender", False),
        ("attacker_ppo", "attacker", True),
        ("attacker_free_ppo", "attacker", False),
    ],
)
def test_committed_models_load_for_their_role(name: str, role: str, radial: bool) -> None:
    """The committed PPO models, converted to policy files, load by name for their role."""
    path = ROOT / "baselines" / "models" / f"{name}.npz"
    pol = make_policy(name, role, GameParams())
    assert isinstance(pol, MLPPolicy) and pol.radial_until_sensed is radial
    meta, _ = read_policy_file(path)
    assert meta["trained"]["opponent"] == "analytic" and meta["features"] == "obs"
    a = pol.act(np.array([[0.7, 0.1, 0.65, 0.12, 1.0, 0.1, 1.0]], np.float32))
    assert a.shape == (1, 2) and np.isfinite(a).all()
    other = "attacker" if role == "defender" else "defender"
    with pytest.raises(ValueError, match=f"holds a {role} policy"):
        make_policy(str(path), other, GameParams())
