"""Benchmarks are part of the product: each script in scripts/ that measures speed (and
the soak run) runs in its quick mode, exits 0 and prints its figures.

The quick modes are tiny (seconds each), so the figures are only checked to be there
and sensible (positive, finite rates), not fast.
Results files go to ``tmp_path``; each script runs in a fresh interpreter, from a
scratch working directory, importing this checkout's ``cone_env``.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = REPO / "scripts"
NUMBER = r"([-+]?[\d,]*\.?\d+(?:e[-+]?\d+)?)"


def _run(script: str, *args: str, cwd: Path) -> str:
    """stdout of ``python scripts/<script> args`` (which must exit 0)."""
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])
    )
    proc = subprocess.run(
        [sys.executable, str(SCRIPTS / script), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, f"{script} exited {proc.returncode}:\n{proc.stderr[-3000:]}"
    return proc.stdout


def _num(text: str) -> float:
    return float(text.replace(",", ""))


def _figures(pattern: str, out: str) -> list[float]:
    """Every number that ``pattern`` (with one NUMBER group) finds in ``out``."""
    found = [_num(m) for m in re.findall(pattern, out)]
    assert found, f"no figure matching {pattern!r} in:\n{out}"
    return found


def _positive(values: list[float]) -> bool:
    return all(math.isfinite(v) and v > 0 for v in values)


def test_bench_smoke(tmp_path: Path) -> None:
    out = _run("bench.py", "--smoke", "--json", str(tmp_path / "bench.json"), cwd=tmp_path)
    data: dict[str, Any] = json.loads((tmp_path / "bench.json").read_text())
    assert data["meta"]["size"] == "smoke"
    rows = data["rows"]
    assert {r["section"] for r in rows} == {
        "envs",
        "core",
        "evaluator",
        "planning",
        "theory",
        "sb3",
    }
    # every figure is a positive number, but for references whose package is missing
    missing = [r for r in rows if "not installed" in r["quantity"]]
    assert _positive([r["value"] for r in rows if r not in missing])
    if importlib.util.find_spec("mpe2") is not None:  # (the MPE reference is measured)
        assert not missing
    # and the same figures are printed
    for r in rows:
        assert r["quantity"] in out
    assert _positive(_figures(rf"batched core, batch 1024, env-steps/s\s+{NUMBER} steps/s", out))
    assert _positive(_figures(rf"SB3 PPO on ConeVecEnv.*?env-steps/s\s+{NUMBER}", out))


def test_bench_theory_quick(tmp_path: Path) -> None:
    out = _run("bench_theory.py", "--quick", "--json", str(tmp_path / "t.json"), cwd=tmp_path)
    rows = json.loads((tmp_path / "t.json").read_text())
    assert len(rows) == 8 and _positive([r["value"] for r in rows])
    assert _positive(_figures(rf"P\(x\) points per second\s+{NUMBER}\s+pts/s", out))


def test_bench_train_quick(tmp_path: Path) -> None:
    out = _run("bench_train.py", "--quick", "--json", str(tmp_path / "t.json"), cwd=tmp_path)
    data = json.loads((tmp_path / "t.json").read_text())
    assert data["setup"]["quick"] and data["setup"]["n_envs"] == 4
    for vec in ("batched", "dummy"):
        r = data["results"][vec]
        assert r["train_steps"] >= data["setup"]["timesteps"]
        assert _positive([r["train_steps_per_s"], r["env_only_steps_per_s"]])
    assert _positive(list(data["speedup"].values()))
    assert len(_figures(rf"{NUMBER}x", out)) == 2  # the speed-up line


def test_bench_versus_smoke_against_itself(tmp_path: Path) -> None:
    # the comparison of two checkouts, here this one with itself (one round)
    out = _run("bench_versus.py", str(REPO), "--smoke", "--rounds", "1", cwd=tmp_path)
    lines = out.strip().splitlines()
    labels = ("evaluator 4 x 2", "AEC env", "core batch 1024,")
    assert len(lines) == len(labels)
    for label, line in zip(labels, lines, strict=True):
        assert line.startswith(label), line
        other, this = _figures(rf"(?:other|this) {NUMBER}", line)
        (speedup,) = _figures(rf"speed-up {NUMBER}", line)
        assert _positive([other, this, speedup])


def test_soak_quick(tmp_path: Path) -> None:
    out = _run("soak.py", "--quick", "--json", str(tmp_path / "soak.json"), cwd=tmp_path)
    data = json.loads((tmp_path / "soak.json").read_text())
    assert data["ok"] and set(data["phases"]) == {"aec", "evaluator"}
    aec = data["phases"]["aec"]["summary"]
    assert aec["env_step_calls"] == 4000 and aec["episodes"] > 0
    assert _positive([aec["env_step_calls_per_s"]])
    assert _positive([data["phases"]["evaluator"]["summary"]["env_steps_per_s"]])
    assert "no growth beyond noise" in out
