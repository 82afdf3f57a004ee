"""``cone-eval`` as a user calls it: the entry function in-process, and the console script
in a subprocess for exit codes and stderr (issue 5)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import RUN_KEYS

import cone_env
from cone_env.cli import ROLE_POLICIES, main
from cone_env.core import Event
from cone_env.evaluate import evaluate
from cone_env.figures import atomic_path
from cone_env.params import GameParams
from cone_env.registry import POLICY_NAMES, make_policy
from cone_env.theory import abstract_monte_carlo, markov_bound_curve, markov_stationary
from cone_env.theory import p_star as theory_p_star
from cone_env.theory import q_star as theory_q_star

ROOT = Path(__file__).resolve().parents[1]
PNG = b"\x89PNG\r\n\x1a\n"


def cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def no_temp_files(d: Path) -> bool:
    return not [p for p in d.iterdir() if p.name.startswith(".")]


# ------------------------------------------------------------------------- help
def test_help_lists_every_subcommand(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = cli(capsys, "--help")
    assert rc == 0
    for sub in ("run", "bounds", "abstract", "paper", "render"):
        assert f"  {sub} " in out
    for name in POLICY_NAMES:
        assert name in out


@pytest.mark.parametrize(
    ("sub", "flags"),
    [
        (
            "run",
            "--defender --attacker --trials --attackers --seed --json --plot --r0 --rho-a "
            "--rho-t --nu --phi-deg --dt --capture-radius --quiet capture_pct_ci95 env_steps",
        ),
        ("bounds", "--attackers --json --nu --phi-deg p_star stationary_upper_pct"),
        ("abstract", "--trials --attackers --seed --json --nu capture_pct_mean"),
        ("paper", "--out --trials --attackers --angles --quick --skip-convergence REPORT.md"),
        ("render", "--defender --attacker --attackers --seed --out --every .gif .mp4"),
    ],
)
def test_subcommand_help(capsys: pytest.CaptureFixture[str], sub: str, flags: str) -> None:
    rc, out, _ = cli(capsys, sub, "--help")
    assert rc == 0
    for f in flags.split():
        assert f in out, f


def test_no_command_prints_help_and_fails(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = cli(capsys)
    assert rc == 2
    assert "COMMAND" in err and out == ""


def test_role_policies_match_make_policy() -> None:
    listed = set(ROLE_POLICIES["defender"]) | set(ROLE_POLICIES["attacker"])
    assert listed == set(POLICY_NAMES)
    p = GameParams(num_attackers=2)
    for role, names in ROLE_POLICIES.items():
        for name in POLICY_NAMES:
            if name in names:
                assert make_policy(name, role, p).role == role
            else:
                with pytest.raises(ValueError):
                    make_policy(name, role, p)


# -------------------------------------------------------------------------- run
def test_run_json_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    js, png = tmp_path / "out" / "r.json", tmp_path / "r.png"
    rc, out, err = cli(
        capsys, "run", "--trials", "2", "--attackers", "3", "--seed", "5",
        "--json", str(js), "--plot", str(png), "--quiet",
    )  # fmt: skip
    assert rc == 0, err
    assert "capture %" in out and "95% CI" in out
    d = json.loads(js.read_text())
    assert set(d) >= RUN_KEYS
    assert (d["trials"], d["attackers"], d["seed"]) == (2, 3, 5)
    assert d["captures"] + d["breaches"] + d["evasions"] + d["timeouts"] == 6
    per = np.array(d["per_trial_capture_pct"])
    assert per.shape == (2,)
    assert math.isclose(d["capture_pct_mean"], per.mean())
    lo, hi = d["capture_pct_ci95"]
    assert lo <= d["capture_pct_mean"] <= hi
    assert len(d["curve_mean"]) == 3
    assert math.isclose(d["curve_mean"][-1], d["capture_pct_mean"])
    assert math.isclose(d["captures"], per.sum() * 3 / 100)
    assert d["env_steps"] > 0 and d["wall_s"] > 0
    assert d["params"] == GameParams(num_attackers=3).to_dict()
    assert d["version"] == cone_env.__version__
    assert (d["defender"], d["attacker"]) == ("analytic", "analytic")
    # the same numbers as the library call
    ref = evaluate("analytic", "analytic", trials=2, attackers=3, seed=5)
    assert d["per_trial_capture_pct"] == ref.per_trial_capture_pct.tolist()
    assert d["captures"] == int((ref.outcomes == Event.CAPTURE).sum())
    assert d["env_steps"] == ref.env_steps
    assert png.read_bytes()[:8] == PNG
    assert no_temp_files(tmp_path) and no_temp_files(js.parent)


def test_run_same_seed_same_numbers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The same seed gives the same JSON, whatever the number of worker processes."""
    docs = []
    for k, workers in enumerate(("1", "1", "2", "auto")):
        path = tmp_path / f"{k}.json"
        args = ("run", "--defender", "analytic", "--attacker", "random", "--trials", "3")
        args += ("--attackers", "3", "--seed", "7", "--workers", workers)
        rc, _, _ = cli(capsys, *args, "--json", str(path))
        assert rc == 0
        d = json.loads(path.read_text())
        auto = min(len(os.sched_getaffinity(0)), 3)
        assert d.pop("workers") == {"1": 1, "2": 2, "auto": auto}[workers]
        del d["wall_s"], d["env_steps_per_s"]
        docs.append(d)
    assert docs[0] == docs[1] == docs[2] == docs[3]


def test_run_game_flags(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "g.json"
    rc, _, err = cli(
        capsys, "run", "--defender", "center", "--attacker", "radial", "--trials", "1",
        "--attackers", "2", "--r0", "5", "--rho-a", "0.8", "--rho-t", "7", "--nu", "0.8",
        "--phi-deg", "45", "--dt", "0.1", "--capture-radius", "0.08", "--json", str(path),
    )  # fmt: skip
    assert rc == 0, err
    p = json.loads(path.read_text())["params"]
    assert (p["r0"], p["rho_a"], p["rho_t"], p["nu"]) == (5.0, 0.8, 7.0, 0.8)
    assert (p["dt"], p["capture_radius"], p["num_attackers"]) == (0.1, 0.08, 2)
    assert math.isclose(p["phi"], math.radians(45))


def test_json_to_stdout(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = cli(capsys, "bounds", "--attackers", "10", "--json", "-")
    assert rc == 0
    d = json.loads(out[out.index("{") :])
    assert d["attackers"] == 10


# ------------------------------------------------------------------------ errors
def _corrupt(tmp: Path) -> str:
    bad = tmp / "bad.zip"
    with zipfile.ZipFile(bad, "w") as zf:
        zf.writestr("data", "{ not json")
    return str(bad)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["run", "--defender", "nosuch"], "nosuch"),
        (["run", "--attacker", "pure-pursuit"], "plays defender"),
        (["run", "--defender", "pure-evader"], "plays attacker"),
        (["run", "--nu", "1.5"], "nu"),
        (["run", "--trials", "0"], "--trials"),
        (["run", "--workers", "0"], "--workers"),
        (["paper", "--out", "x", "--workers", "many"], "--workers"),
        (["run", "--attackers", "-3"], "--attackers"),
        (["run", "--trials", "two"], "--trials"),
        (["run", "--phi-deg", "200"], "--phi-deg"),
        (["run", "--rho-t", "inf"], "--rho-t"),
        (["run", "--dt", "0"], "dt"),
        (["run", "--seed", "-1"], "--seed"),
        (["run", "--defender", "{tmp}/missing.zip"], "not found"),
        (["run", "--attacker", "{tmp}/garbage.zip", "--trust-model"], "not a readable"),
        (["run", "--defender", "{corrupt}", "--trust-model"], "not a readable"),
        (["run", "--defender", "{corrupt}"], "--trust-model"),
        (["convert", "{corrupt}", "{tmp}/m.npz", "--role", "defender"], "--trust-model"),
        (["convert", "{corrupt}", "{tmp}/m.zip", "--role", "defender"], ".npz"),
        (["run", "--json", "{tmp}"], "is a directory"),
        (["run", "--plot", "{tmp}/p.xyz"], "figure format"),
        (["bounds", "--rho-a", "0"], "rho_a"),
        (["abstract", "--trials", "0"], "--trials"),
        (["render", "--out", "{tmp}/x.avi"], ".gif or .mp4"),
        (["render", "--out", "{tmp}/x.gif", "--defender", "nosuch"], "nosuch"),
        (["paper"], "--out"),
        (["paper", "--out", "{tmp}/p", "--angles", "0"], "--angles"),
        (["nosuch"], "nosuch"),
    ],
)
def test_user_errors_exit_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], needle: str
) -> None:
    (tmp_path / "garbage.zip").write_bytes(b"this is no zip file")
    argv = [a.format(tmp=tmp_path, corrupt=_corrupt(tmp_path)) for a in argv]
    rc, _, err = cli(capsys, *argv)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "error" in lines[0] and needle in lines[0]
    assert "Traceback" not in err
    assert not (tmp_path / "x.gif").exists()


def test_console_script_exit_status_in_subprocess(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    r = subprocess.run(
        [sys.executable, "-m", "cone_env.cli", "run", "--nu", "1.5"],
        capture_output=True, text=True, env=env, timeout=60,
    )  # fmt: skip
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert (
        lines[0].startswith("cone-eval: error: invalid game parameter: nu ") and "1.5" in lines[0]
    )
    script = Path(sys.executable).with_name("cone-eval")
    if script.exists():
        r = subprocess.run([str(script), "--help"], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0 and "usage: cone-eval" in r.stdout
    r = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "paper.py"), "--help"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 0 and "--skip-convergence" in r.stdout


def test_atomic_path_leaves_nothing_on_error(tmp_path: Path) -> None:
    target = tmp_path / "a.json"
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text('{"half": ')
        raise RuntimeError("crash while writing")
    assert list(tmp_path.iterdir()) == []
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("new, half")
        raise RuntimeError
    assert target.read_text() == "old" and no_temp_files(tmp_path)
    with atomic_path(target) as tmp:
        tmp.write_text("new")
    assert target.read_text() == "new" and no_temp_files(tmp_path)
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask


# --------------------------------------------------------------- bounds, abstract
def test_bounds_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "b.json"
    rc, out, _ = cli(capsys, "bounds", "--nu", "0.8", "--attackers", "50", "--json", str(path))
    assert rc == 0 and "p*" in out
    d = json.loads(path.read_text())
    p = GameParams(nu=0.8, num_attackers=50)
    ps, qs = theory_p_star(p), theory_q_star(p)
    assert math.isclose(d["p_star"], ps) and math.isclose(d["q_star"], qs)
    assert math.isclose(d["lower_pct"], markov_bound_curve(ps, 50)[-1])
    assert math.isclose(d["upper_pct"], markov_bound_curve(qs, 50)[-1])
    assert math.isclose(d["stationary_lower_pct"], markov_stationary(ps))
    assert math.isclose(d["stationary_upper_pct"], markov_stationary(qs))
    assert d["lower_pct"] < d["upper_pct"]
    assert len(d["lower_curve"]) == 50 and d["params"]["nu"] == 0.8


def test_abstract_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path, png = tmp_path / "a.json", tmp_path / "a.png"
    args = ("abstract", "--trials", "3", "--attackers", "6", "--seed", "2", "--phi-deg", "75")
    rc, _, err = cli(capsys, *args, "--json", str(path), "--plot", str(png))
    assert rc == 0, err
    d = json.loads(path.read_text())
    assert (RUN_KEYS - {"env_steps", "workers"}) <= set(d)  # no dynamics
    ref = abstract_monte_carlo(GameParams(phi=math.radians(75)), 3, 6, 2)
    assert d["per_trial_capture_pct"] == ref.percent.tolist()
    assert d["captures"] == int(ref.captures.sum())
    assert d["captures"] + d["breaches"] == 18
    assert math.isclose(d["capture_pct_mean"], ref.mean)
    assert png.read_bytes()[:8] == PNG


# ------------------------------------------------------------------------ render
def test_render_gif(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    iio = pytest.importorskip("imageio.v3")
    out = tmp_path / "ep.gif"
    rc, text, err = cli(capsys, "render", "--attackers", "1", "--every", "25", "--out", str(out))
    assert rc == 0, err
    frames = iio.imread(out, index=None)
    assert frames.ndim == 4 and frames.shape[0] >= 3 and frames.shape[-1] == 3
    assert frames[0].std() > 0 and not np.array_equal(frames[0], frames[-1])
    assert "frames" in text and no_temp_files(tmp_path)


def test_render_mp4_without_ffmpeg(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import fails
    rc, _, err = cli(capsys, "render", "--attackers", "1", "--out", str(tmp_path / "e.mp4"))
    assert rc == 2 and "imageio-ffmpeg" in err and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_render_mp4(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "e.mp4"
    rc, _, err = cli(capsys, "render", "--attackers", "1", "--every", "40", "--out", str(out))
    assert rc == 0, err
    assert out.stat().st_size > 1000 and out.read_bytes()[4:8] == b"ftyp"


# ------------------------------------------------------------------------- paper
def test_paper_quick(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "paper"
    argv = ["paper", "--out", str(out), "--quick", "--trials", "2", "--attackers", "4"]
    rc, text, err = cli(capsys, *argv, "--angles", "45", "60", "-q")
    assert rc == 0, err
    names = {p.name for p in out.iterdir()}
    figs = {
        "fig_capture_distribution.png",
        "fig_engagement_set.png",
        "fig_capture_percentage.png",
        "fig_capture_percentage_full.png",
        "fig_angle_variation.png",
        "fig_algo_compare.png",
        "fig_convergence.png",
    }
    assert names == figs | {"summary.json", "REPORT.md"}
    for f in figs:
        assert (out / f).read_bytes()[:8] == PNG
    s = json.loads((out / "summary.json").read_text())
    assert set(s["figures"]) == figs
    assert (s["trials"], s["attackers"], s["angles_deg"]) == (2, 4, [45.0, 60.0])
    assert set(s["full_dynamics"]) >= RUN_KEYS and "diagnostics" in s["full_dynamics"]
    th = s["theory"]
    assert math.isclose(th["lower_pct"], markov_bound_curve(theory_p_star(GameParams()), 4)[-1])
    assert [p["key"] for p in s["algo_compare"]["pairings"]] == [
        "ours_ours", "pp_ours", "pp_pe", "ours_pe",
    ]  # fmt: skip
    sets = s["angle_sweep"]["sets"]
    assert [st["key"] for st in sets] == ["base", "rho_a_0.9", "nu_0.8"]
    assert (
        sets[0]["full"][1]["per_trial_capture_pct"] == s["full_dynamics"]["per_trial_capture_pct"]
    )
    assert (
        sets[1]["full"][0]["params"]["rho_a"] == 0.9 and sets[2]["full"][0]["params"]["nu"] == 0.8
    )
    assert s["convergence"]["half"]["params"]["dt"] == GameParams().dt / 2
    assert all(c["holds"] in (True, False, None) for c in s["claims"])
    report = (out / "REPORT.md").read_text()
    assert "## Paper vs ours" in report
    for number in ("63.48", "80.96", "72.11"):
        assert number in report
    assert s["command"] in report and "--quick" in s["command"]
    for c in s["claims"]:
        assert c["claim"] in report
    assert "claims:" in text


def test_run_with_an_sb3_model_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sb3 = pytest.importorskip("stable_baselines3")
    import gymnasium as gym

    env = gym.make("cone_env/Defender-v0", num_attackers=2)
    model = sb3.PPO("MlpPolicy", env, n_steps=16, batch_size=16, device="cpu", seed=0)
    path = tmp_path / "defender.zip"
    model.save(path)
    env.close()
    js = tmp_path / "m.json"
    argv = ["run", "--defender", str(path), "--attacker", "radial", "--trials", "2"]
    argv.append("--trust-model")
    rc, _, err = cli(capsys, *argv, "--attackers", "2", "--json", str(js))
    assert rc == 0, err
    d = json.loads(js.read_text())
    assert d["defender"] == str(path) and d["trials"] == 2
    assert d["captures"] + d["breaches"] + d["evasions"] + d["timeouts"] == 4


def test_json_to_stdout_is_pure_json(capsys: pytest.CaptureFixture[str]) -> None:
    """``--json -`` leaves stdout parseable: the readable table goes to stderr."""
    args = ("run", "--trials", "3", "--attackers", "3", "--dt", "0.1", "-q", "--json", "-")
    rc, out, err = cli(capsys, *args)
    assert rc == 0 and "capture %" in err
    d = json.loads(out)
    assert set(d) >= RUN_KEYS and d["trials"] == 3
