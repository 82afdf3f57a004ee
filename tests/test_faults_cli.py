"""Issue 19, "Bad input and faults": evaluation workers that outlive their parent (item 3),
sizes that end in a MemoryError or a run of days (item 7), output paths that fail after
the work (item 8) and capture intervals outside [0, 100] or of zero width (item 9)."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy import optimize

from cone_env.cli import main
from cone_env.evaluate import (
    CI_METHOD,
    MAX_ENGAGEMENT_STEPS,
    MAX_ENGAGEMENTS,
    capture_ci95,
    check_size,
    evaluate,
    mean_ci95,
    t_quantile_975,
)
from cone_env.experiments import abstract_run, abstract_to_dict, theory_bounds
from cone_env.params import GameParams
from cone_env.theory import markov_bound_curve, stackelberg
from cone_env.theory.stackelberg import stackelberg_simplified

ROOT = Path(__file__).resolve().parents[1]


def cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("cone-eval: error: "), err
    return lines[0]


# ------------------------------------------------ item 3: workers end with the parent
def _children(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (from /proc: field 4 of /proc/<pid>/stat)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:  # ended meanwhile
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    """Running (not ended, nor a zombie left for whoever adopted it to reap)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_workers_end_when_the_parent_is_killed(sig: signal.Signals) -> None:
    """The issue's command: a worker's share takes ~10 s, then its result fills the pipe;
    a parent killed by a signal (no cleanup runs) must not leave it playing or blocked."""
    argv = ["run", "--trials", "100", "--attackers", "200", "--workers", "2", "-q"]
    parent = subprocess.Popen(
        [sys.executable, "-m", "cone_env.cli", *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=ROOT,
    )
    kids: list[int] = []
    try:
        deadline = time.monotonic() + 60
        while not kids and time.monotonic() < deadline and parent.poll() is None:
            time.sleep(0.05)
            kids = _children(parent.pid)
        assert kids, "the run forked no worker"
        time.sleep(0.3)  # the worker is playing its share
        assert all(_alive(k) for k in kids)
        parent.send_signal(sig)
        parent.wait(timeout=10)
        deadline = time.monotonic() + 5
        while any(_alive(k) for k in kids) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not [k for k in kids if _alive(k)], "a worker outlived its parent"
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        for k in kids:  # (only if the test failed: the workers this test started)
            if _alive(k):
                os.kill(k, signal.SIGKILL)


# --------------------------------------------------------------- item 7: sizes
@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["run", "--dt", "1e-9", "--trials", "2", "--attackers", "2"], ["dt=1e-09", "steps"]),
        (
            ["run", "--dt", "1e-9", "--max-engagement-time", "1e-3", "--trials", "2"],
            ["dt=1e-09", "TSR", "steps"],
        ),
        (["render", "--dt", "1e-9", "--out", "{tmp}/e.gif", "-q"], ["dt=1e-09"]),
        (["run", "--attackers", "10000000000", "--trials", "2"], ["10000000000"]),  # (params)
        (["run", "--attackers", "1000000", "--trials", "20"], ["20 x 1000000", "GiB"]),
        (["bounds", "--attackers", "16000000"], ["attackers=16000000", "GiB"]),
        (["abstract", "--attackers", "1000000"], ["100 x 1000000", "GiB"]),
        (["paper", "--out", "{tmp}/p", "--trials", "100000", "--attackers", "200"], ["100000"]),
    ],
)
def test_too_large_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], needles: list[str]
) -> None:
    if argv[0] == "render":
        pytest.importorskip("imageio.v3")
    argv = [a.format(tmp=tmp_path) for a in argv]
    t0 = time.perf_counter()
    rc, out, err = cli(capsys, *argv)
    assert rc == 2 and out == ""
    line = one_error_line(err)
    for n in needles:
        assert n in line, line
    assert "more than" in line or "must be <=" in line
    assert time.perf_counter() - t0 < 5  # checked up front, not after a long run
    assert list(tmp_path.iterdir()) == []  # nothing made (no figure, no --out directory)


def test_check_size_limits_and_messages() -> None:
    p = GameParams(num_attackers=200)
    check_size(p, MAX_ENGAGEMENTS // 200)  # the limit itself passes
    with pytest.raises(ValueError, match=r"trials x attackers = 50001 x 200 = "):
        check_size(p, MAX_ENGAGEMENTS // 200 + 1)
    ok = GameParams(dt=50.0 / MAX_ENGAGEMENT_STEPS, max_engagement_time=50.0)
    check_size(ok)
    # the steps of an engagement are GameParams' own limit (every env is covered)
    with pytest.raises(ValueError, match=r"dt=4e-05 with max_engagement_time=50.0"):
        ok.replace(dt=4e-5)
    fast = GameParams(dt=1e-6, max_engagement_time=0.5)
    check_size(fast, steps=False)  # Algorithm 1 and the bounds: no steps
    with pytest.raises(ValueError, match=r"dt=1e-06: the attacker crosses the TSR"):
        check_size(fast)


def test_library_calls_refuse_what_does_not_fit() -> None:
    with pytest.raises(ValueError, match="dt=1e-09"):
        evaluate("analytic", "analytic", GameParams(dt=1e-9), trials=2, attackers=2)
    with pytest.raises(ValueError, match=r"20 x 1000000 = 2e\+07 engagements"):
        evaluate("random", "random", trials=20, attackers=10**6)
    with pytest.raises(ValueError, match=r"100 x 1000000 = 1e\+08 engagements"):
        abstract_run(GameParams(), 100, 10**6)
    with pytest.raises(ValueError, match="attackers=16000000"):
        theory_bounds(GameParams(), 16_000_000)
    xd0, ta = np.zeros((1, 2)), np.zeros(1)
    with pytest.raises(ValueError, match=r"tau_step=1e-09 .* tangent candidates"):
        stackelberg_simplified(GameParams(), xd0, ta, tau_step=1e-9)
    with pytest.raises(ValueError, match=r"n_candidates=10000000000"):
        stackelberg_simplified(GameParams(), xd0, ta, n_candidates=10**10)


def test_stackelberg_in_batches_is_the_same_search(monkeypatch: pytest.MonkeyPatch) -> None:
    """Many arrivals on a fine step grid are searched in parts (bounded memory): the
    result is the one of a single search, field for field."""
    p = GameParams()
    rng = np.random.default_rng(4)
    b = 40
    r, th = rng.uniform(0, p.r_out, b), rng.uniform(-p.phi, p.phi, b)
    xd0 = np.stack([r * np.cos(th), r * np.sin(th)], axis=1)
    ta = -np.sign(th) * rng.uniform(0, p.phi, b)  # on the other side: some not capturable
    kw = {"tau_step": p.dt, "refine": False, "unsensed": True, "force": True}
    whole = stackelberg_simplified(p, xd0, ta, **kw)
    monkeypatch.setattr(stackelberg, "_MAX_BATCH_ELEMENTS", 2 * 7 * 130)  # ~7 rows a batch
    parts = stackelberg_simplified(p, xd0, ta, **kw)
    assert whole.capturable.any() and whole.forced.any()  # both kinds of rows
    for name in whole.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(parts, name), getattr(whole, name), err_msg=name)


# -------------------------------------------------------- item 8: output paths
PROC = Path("/proc")
needs_proc = pytest.mark.skipif(
    not (PROC / "self").exists(), reason="needs /proc (a folder where no file can be made)"
)


@needs_proc
@pytest.mark.parametrize(
    ("argv", "target"),
    [
        (["run", "--json", "/proc/x.json", "--trials", "2", "--attackers", "2"], "/proc/x.json"),
        (["run", "--plot", "/proc/x.png", "--trials", "2", "--attackers", "2"], "/proc/x.png"),
        (["abstract", "--json", "/proc/x.json", "--trials", "2"], "/proc/x.json"),
        (["abstract", "--plot", "/proc/x.png", "--trials", "2"], "/proc/x.png"),
        (["bounds", "--json", "/proc/x.json"], "/proc/x.json"),
        (["render", "--out", "/proc/x.gif", "--attackers", "1"], "/proc/x.gif"),
        (
            ["paper", "--out", "/proc", "--quick", "--trials", "2", "--attackers", "2"],
            "/proc",
        ),
    ],
)
def test_unwritable_output_fails_before_the_work(
    capsys: pytest.CaptureFixture[str], argv: list[str], target: str
) -> None:
    """/proc passes ``os.access(W_OK)`` for root, yet no file can be made there: the
    command must fail at once (nothing printed, nothing computed), naming the user's
    path, not a temporary one."""
    if argv[0] == "render":
        pytest.importorskip("imageio.v3")
    t0 = time.perf_counter()
    rc, out, err = cli(capsys, *argv)
    assert rc == 2
    line = one_error_line(err)
    assert f" {target}: " in line and "/proc/." not in line, line
    assert out == ""  # no table: the work did not run
    assert time.perf_counter() - t0 < 5


def test_no_temporary_file_is_left_when_the_command_fails(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The files made up front are removed when the command fails after them."""
    js, png = tmp_path / "r.json", tmp_path / "r.png"
    argv = ["run", "--json", str(js), "--plot", str(png), "--defender", "nosuch"]
    rc, _, err = cli(capsys, *argv, "--trials", "2", "--attackers", "2")
    assert rc == 2 and "nosuch" in one_error_line(err)
    assert list(tmp_path.iterdir()) == []
    rc, _, err = cli(capsys, "run", "--json", str(png), "--plot", str(png), "--trials", "2")
    assert rc == 2 and "also the path of --json" in one_error_line(err)
    assert list(tmp_path.iterdir()) == []


def test_outputs_are_written_through_the_reserved_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    js, png = tmp_path / "new" / "r.json", tmp_path / "r.png"
    png.write_bytes(b"old")
    argv = ["run", "--json", str(js), "--plot", str(png), "--trials", "2", "--attackers", "2"]
    rc, _, err = cli(capsys, *argv, "--defender", "center", "--attacker", "radial")
    assert rc == 0, err
    assert json.loads(js.read_text())["trials"] == 2
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # replaced
    umask = os.umask(0)
    os.umask(umask)
    assert js.stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0600
    names = [p.name for d in (tmp_path, js.parent) for p in d.iterdir()]
    assert not [n for n in names if n.startswith(".")]


# ------------------------------------------------------------ item 9: intervals
def _wilson_independent(p: float, n: float, z: float) -> tuple[float, float]:
    """The Wilson score interval as its definition: the pi with |p - pi| = z sqrt(pi (1 -
    pi) / n), found by root search (not the closed form the package uses)."""

    def f(pi: float) -> float:
        return (p - pi) ** 2 - z * z * pi * (1.0 - pi) / n

    # f > 0 at 0 and 1 (but at p = 0 or 1 themselves), f <= 0 at p: one root each side
    lo = 0.0 if p == 0.0 else optimize.brentq(f, 0.0, min(p, 1.0 - 1e-12), xtol=1e-14)
    hi = 1.0 if p == 1.0 else optimize.brentq(f, max(p, 1e-12), 1.0, xtol=1e-14)
    return lo, hi


@pytest.mark.parametrize(
    ("per", "n"),
    [
        ([20.0, 40.0, 20.0], 5),
        ([0.0, 10.0, 0.0, 5.0, 0.0], 20),
        ([97.0, 100.0, 99.5, 100.0], 200),
        ([50.0, 60.0], 10),
    ],
)
def test_capture_ci95_against_an_independent_computation(per: list[float], n: int) -> None:
    t_n = len(per)
    p = float(np.mean(per)) / 100.0
    n_eff = p * (1 - p) / (float(np.var(np.array(per) / 100.0, ddof=1)) / t_n)
    lo, hi = _wilson_independent(p, n_eff, t_quantile_975(t_n - 1))  # (tested on its own)
    m, ci = capture_ci95(np.array(per), n)
    assert m == pytest.approx(100.0 * p)
    assert ci == pytest.approx((100.0 * lo, 100.0 * hi), abs=1e-8)
    assert 0.0 <= ci[0] < m < ci[1] <= 100.0


def test_capture_ci95_where_the_t_interval_fails() -> None:
    m, (lo, hi) = capture_ci95(np.full(5, 100.0), 20)  # no spread: n_eff = 100 engagements
    z = t_quantile_975(4)
    assert hi == 100.0 and lo == pytest.approx(100.0 * _wilson_independent(1.0, 100, z)[0])
    m, (lo, hi) = capture_ci95(np.zeros(3), 50)
    assert lo == 0.0 and 0.0 < hi < 100.0
    m, (lo, hi) = capture_ci95(np.full(4, 70.0), 10)  # equal values, rounding-size variance
    assert lo < 70.0 < hi and hi - lo > 10.0
    m, ci = capture_ci95(np.array([70.0]), 10)
    assert m == 70.0 and all(math.isnan(c) for c in ci)


def test_capture_ci95_is_the_t_interval_for_large_runs() -> None:
    """At the size of the docs' figures (100 trials x 200) the two agree to 0.01 point."""
    rng = np.random.default_rng(0)
    for p in (0.13, 0.5, 0.76):
        per = 100.0 * rng.binomial(200, p, 100) / 200
        _, ci = capture_ci95(per, 200)
        _, ci_t = mean_ci95(per)
        assert ci == pytest.approx(ci_t, abs=0.01)


def _chain_trials(rng: np.random.Generator, p: float, t_n: int, n: int, reps: int) -> np.ndarray:
    """Per-trial capture % of the paper's two-state chain (Lemmas 4-5: from the centre a
    capture is certain, elsewhere it has probability p; a breach restarts at the centre):
    engagements within a trial are dependent, as in the game."""
    s2 = np.zeros((reps, t_n), dtype=bool)
    caps = np.zeros((reps, t_n))
    for _ in range(n):
        s2 = ~s2 | (rng.random((reps, t_n)) < p)
        caps += s2
    return 100.0 * caps / n


@pytest.mark.parametrize(
    ("p", "t_n", "n"), [(0.3, 3, 5), (0.9, 3, 5), (0.3, 10, 20), (0.05, 5, 50)]
)
def test_capture_ci95_covers_the_true_mean(p: float, t_n: int, n: int) -> None:
    """Coverage of the true mean (markov_bound_curve) at least ~95% on the two-state chain,
    also where few trials often agree exactly (the t interval's zero width covers ~50%)."""
    true = markov_bound_curve(p, n)[-1]
    rows = _chain_trials(np.random.default_rng(1), p, t_n, n, 1500)
    cis = [capture_ci95(r, n)[1] for r in rows]
    assert np.mean([lo <= true <= hi for lo, hi in cis]) >= 0.93
    assert all(0.0 <= lo <= hi <= 100.0 for lo, hi in cis)


def test_run_interval_stays_within_0_100(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The issue's run printed 26.67 95% CI [-2.02, 55.35]."""
    js = tmp_path / "r.json"
    argv = ["run", "--defender", "pure-pursuit", "--attacker", "analytic", "--trials", "3"]
    rc, out, err = cli(capsys, *argv, "--attackers", "5", "--seed", "2", "--json", str(js), "-q")
    assert rc == 0, err
    d = json.loads(js.read_text())
    lo, hi = d["capture_pct_ci95"]
    assert 0.0 <= lo <= d["capture_pct_mean"] <= hi <= 100.0
    assert d["capture_pct_ci95_method"] == CI_METHOD
    assert f"[{lo:.2f}, {hi:.2f}]" in out


@pytest.mark.parametrize("sub", ["run", "abstract"])
def test_one_trial_has_no_interval(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], sub: str
) -> None:
    js = tmp_path / "r.json"
    rc, out, err = cli(capsys, sub, "--trials", "1", "--attackers", "5", "--json", str(js), "-q")
    assert rc == 0, err
    assert "95% CI n/a (needs >= 2 trials)" in out
    d = json.loads(js.read_text())
    assert d["capture_pct_ci95"] is None and d["capture_pct_ci95_method"] == CI_METHOD


def test_the_method_is_named_in_the_help(capsys: pytest.CaptureFixture[str]) -> None:
    for sub in ("run", "abstract"):
        rc, out, _ = cli(capsys, sub, "--help")
        assert rc == 0 and CI_METHOD in out and "capture_pct_ci95_method" in out
    rc, out, _ = cli(capsys, "run", "--help")
    assert "Wilson" in out and "[0, 100]" in out


def test_abstract_json_uses_the_same_interval() -> None:
    mc = abstract_run(GameParams(), 4, 6, 3)
    d = abstract_to_dict(mc, GameParams(), 3, 0.0)
    assert d["capture_pct_ci95"] == list(capture_ci95(mc.percent, 6)[1])
    assert d["capture_pct_ci95_method"] == CI_METHOD
