"""``cone-eval sweep`` and ``cone-eval paper --ray`` (issue 20): a cell equals ``cone-eval
run`` bit for bit on Ray and in this process, a rerun skips it, bad grids exit 2 naming the
field and value, and the committed Φ grid is the paper's experiment 3."""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from cone_env import sweep
from cone_env.cli import main
from cone_env.params import GameParams

ROOT = Path(__file__).resolve().parents[1]
PNG = b"\x89PNG\r\n\x1a\n"
MACHINE = set(sweep.MACHINE_KEYS)  # wall_s, workers, host, ...: not the cell's numbers
SMALL = ("--trials", "3", "--attackers", "5", "-q")


def cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def lines(path: Path) -> dict[str, dict]:
    """The results file by key, without the machine-dependent keys."""
    out = {}
    for text in path.read_text(encoding="utf-8").splitlines():
        d = json.loads(text)
        out[d["key"]] = {k: v for k, v in d.items() if k not in MACHINE}
    return out


@pytest.fixture(scope="module")
def local_ray() -> Iterator[None]:
    """One local Ray instance for the module's Ray tests (2 CPUs: the 2-cell sweep runs its
    cells at once); ``cone-eval`` uses it as it is and leaves it running."""
    pytest.importorskip("ray")
    with sweep.ray_session("local", num_cpus=2):  # not $RAY_ADDRESS: a cluster of its own
        yield


# ------------------------------------------------------------------ on Ray, as run
def test_sweep_on_ray_equals_run_and_a_rerun_skips(
    local_ray: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "r.jsonl"
    argv = ["sweep", "--phi-deg", "45", "60", "--seeds", "1", *SMALL, "--out", str(out)]
    rc, text, err = cli(capsys, *argv)
    assert rc == 0, err
    assert "skipped 0" in err and "2 to run as Ray tasks" in err
    got = lines(out)
    assert len(got) == 2
    for phi in ("45", "60"):  # the same cell by `cone-eval run --json`
        js = tmp_path / f"run{phi}.json"
        rc, _, err = cli(capsys, "run", "--phi-deg", phi, "--seed", "1", *SMALL, "--json",
                         str(js))
        assert rc == 0, err
        run = {k: v for k, v in json.loads(js.read_text()).items() if k not in MACHINE}
        (line,) = [v for v in got.values() if v["cell"]["params"] == {"phi_deg": float(phi)}]
        assert {k: line[k] for k in run} == run  # every number, bit for bit
        assert line["cell"] == {"defender": "analytic", "attacker": "analytic", "seed": 1,
                                "trials": 3, "arrivals": 5, "params": {"phi_deg": float(phi)}}
    assert "phi_deg" in text and "capture % [95% CI]" in text
    assert (tmp_path / "r.md").read_text().count("\n| ") == 4  # header, rule, 2 rows

    rc, _, err = cli(capsys, *argv)  # the rerun: nothing recomputed, nothing appended
    assert rc == 0, err
    assert "skipped 2" in err and "0 to run" in err and "0 cells run" in err
    assert len(out.read_text().splitlines()) == 2

    nr = tmp_path / "nr.jsonl"  # the same cells without Ray: the same lines
    rc, _, err = cli(capsys, *argv[:-1], str(nr), "--no-ray")
    assert rc == 0, err
    assert "2 to run in this process" in err
    assert lines(nr) == got


def test_paper_with_ray_gives_the_numbers_of_the_default_path(
    local_ray: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cone_env.experiments import run_paper

    size = {"trials": 2, "attackers": 3, "angles_deg": [60.0], "convergence": False}
    default = run_paper(**size).summary
    out = tmp_path / "paper"
    rc, _, err = cli(capsys, "paper", "--out", str(out), "--trials", "2", "--attackers", "3",
                     "--angles", "60", "--skip-convergence", "--ray", "-q")
    assert rc == 0, err
    s = json.loads((out / "summary.json").read_text())
    assert s["ray"]["cpus"] == 2 and s["ray"]["nodes"] == 1
    assert "Ray task" in (out / "REPORT.md").read_text()

    def numbers(d: object) -> object:  # the summary without times, workers, command
        drop = {"wall_s", "env_steps_per_s", "workers", "command", "figures", "figures_wall_s",
                "ray"}
        if isinstance(d, dict):
            return {k: numbers(v) for k, v in d.items() if k not in drop}
        if isinstance(d, list):
            return [numbers(v) for v in d]
        return d

    assert numbers(s) == numbers(json.loads(json.dumps(default)))


# ------------------------------------------------------------------- without Ray
def test_without_ray_the_cells_run_here_and_say_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` fails
    assert not sweep.ray_available()
    out = tmp_path / "r.jsonl"
    rc, _, err = cli(capsys, "sweep", "--nu", "0.8", "--seeds", "2", *SMALL, "--out", str(out))
    assert rc == 0, err
    assert 'Ray is not installed (pip install "cone-env[cluster]"): running the 1 cell in this ' \
        "process" in err
    js = tmp_path / "run.json"
    assert cli(capsys, "run", "--nu", "0.8", "--seed", "2", *SMALL, "--json", str(js))[0] == 0
    run = {k: v for k, v in json.loads(js.read_text()).items() if k not in MACHINE}
    (line,) = lines(out).values()
    assert {k: line[k] for k in run} == run


def test_an_unfinished_last_line_is_dropped_and_its_cell_rerun(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "r.jsonl"
    argv = ["sweep", "--phi-deg", "30", "90", *SMALL, "--no-ray", "--out", str(out)]
    assert cli(capsys, *argv)[0] == 0
    whole = lines(out)
    text = out.read_text().splitlines(keepends=True)
    out.write_text(text[0] + text[1][: len(text[1]) // 2])  # killed while writing line 2
    rc, _, err = cli(capsys, *argv)
    assert rc == 0, err
    assert "dropped an unfinished last line" in err and "skipped 1" in err
    assert lines(out) == whole and len(out.read_text().splitlines()) == 2


# ---------------------------------------------------------------------- the grid
def test_grid_file_sets_flags_and_keys(tmp_path: Path) -> None:
    grid = tmp_path / "g.yaml"
    grid.write_text(
        "defender: analytic\nattacker: [analytic, pure-evader]\nseeds: [0, 1]\n"
        "trials: 4\narrivals: 6\nparams:\n  phi_deg: [30, 60]\n"
        "sets:\n  - {label: base}\n  - {label: slow, nu: 0.8}\n"
    )
    cells = sweep.grid_from_mapping(sweep.load_grid_file(grid), str(grid)).cells()
    assert len(cells) == 2 * 2 * 2 * 2  # sets x phi x attacker x seed
    assert len({c.key for c in cells}) == len(cells)
    c = cells[-1]
    assert (c.label, c.attacker, c.seed, c.values) == ("slow", "pure-evader", 1,
                                                       (("phi_deg", 60.0), ("nu", 0.8)))
    assert c.game_params() == GameParams(phi=GameParams().phi, nu=0.8, num_attackers=6)
    # the key is that of the numbers, not of the spelling: 6 or 6.0, order, label
    same = sweep.Cell("analytic", "pure-evader", 1, 4, 6, (("nu", 0.8), ("phi_deg", 60)), "x")
    assert same.key == c.key
    assert sweep.Cell("analytic", "pure-evader", 2, 4, 6, c.values).key != c.key
    # a cell named twice is one cell; JSON grids too
    js = tmp_path / "g.json"
    js.write_text(json.dumps({"params": {"nu": [0.85]}, "sets": [{}, {"label": "again"}]}))
    assert len(sweep.grid_from_mapping(sweep.load_grid_file(js)).cells()) == 1


def test_a_model_file_is_keyed_by_its_content(tmp_path: Path) -> None:
    from cone_env.registry import committed_models

    src = next(iter(committed_models().values()))
    model = tmp_path / "m.npz"
    model.write_bytes(src.read_bytes())
    cell = sweep.Grid([str(model)], ["analytic"], [0], 2, 2).cells()[0]
    model.write_bytes(src.read_bytes() + b"\0")  # retrained at the same path: another cell
    assert sweep.Grid([str(model)], ["analytic"], [0], 2, 2).cells()[0].key != cell.key


def test_the_committed_phi_grid_is_the_papers_experiment_3() -> None:
    from cone_env.experiments import ANGLE_SETS, PAPER_ANGLES_DEG, _plan

    grid = ROOT / "examples" / "sweep_phi.yaml"
    cells = sweep.grid_from_mapping(sweep.load_grid_file(grid), str(grid)).cells()
    full, _ = _plan(GameParams(), PAPER_ANGLES_DEG, False)
    # the same parameters, in the same order (sets, then angles), as run_paper's Φ runs
    assert [c.game_params() for c in cells] == [
        job[3] for name, job in full.items() if name.startswith("sweep/")
    ]
    assert {(c.defender, c.attacker, c.seed, c.trials, c.arrivals) for c in cells} == {
        ("analytic", "analytic", 0, 100, 200)
    }
    assert [c.label for c in cells[::6]] == [s.label for s in ANGLE_SETS]


def test_table_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                        monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("matplotlib")
    out, md, png = tmp_path / "r.jsonl", tmp_path / "t.md", tmp_path / "p.png"
    argv = ["sweep", "--phi-deg", "30", "60", "--attacker", "analytic", "pure-evader", *SMALL,
            "--no-ray", "--out", str(out), "--table", str(md)]
    rc, text, err = cli(capsys, *argv, "--plot", str(png), "--x", "phi_deg")
    assert rc == 0, err
    assert png.read_bytes()[:8] == PNG and "pure-evader" in text
    table = md.read_text()
    assert table.startswith("4 cells: defender analytic, seed 0, trials 3, arrivals 5")
    assert "| phi_deg | attacker | capture % [95% CI] |" in table
    assert table.count("pure-evader") == 2
    for name in [m for m in sys.modules if m.split(".")[0] == "matplotlib"]:
        monkeypatch.setitem(sys.modules, name, None)  # without the render extra
    other = tmp_path / "other.jsonl"
    rc, _, err = cli(capsys, *argv[:-4], "--out", str(other), "--plot", str(tmp_path / "q.png"))
    assert rc == 2 and 'pip install "cone-env[render]"' in err
    assert not other.exists()  # refused before any cell ran


# --------------------------------------------------------------------- bad input
BAD_GRIDS = [
    ("trails: 5\n", ["unknown key 'trails'", "trials"]),
    ("params: {phi: [30]}\n", ["unknown parameter 'phi'", "phi_deg"]),
    ("params: {phi_deg: []}\n", ["params.phi_deg is empty"]),
    ("seeds: []\n", ["seeds is empty"]),
    ("params: {nu: [0.8, 1.5]}\n", ["nu=1.5", "nu must lie in (0, 1)"]),
    ("params: {nu: abc}\n", ["params.nu = 'abc'", "a finite number"]),
    ("params: {phi_deg: [200]}\n", ["params.phi_deg[0] = 200", "(0, 180)"]),
    ("trials: 0\n", ["trials = 0", "an integer >= 1"]),
    ("seeds: [-1]\n", ["seeds[0] = -1", "non-negative"]),
    ("arrivals: 2.5\n", ["arrivals = 2.5"]),
    ("params: {nu: [0.8]}\nsets: [{nu: 0.7}]\n", ["sets[0].nu = 0.7", "also an axis"]),
    ("params: {capture_radius: 2}\n", ["capture_radius=2", "capture_radius must be <= rho_a"]),
    ("defender: nope\n", ["defender nope", "unknown policy 'nope'"]),
    ("- 1\n", ["a grid is a mapping"]),
    ("params: [\n", ["not valid YAML"]),
]


@pytest.mark.parametrize(("text", "words"), BAD_GRIDS)
def test_a_bad_grid_exits_2_naming_the_field_and_value(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, words: list[str]
) -> None:
    grid = tmp_path / "g.yaml"
    grid.write_text(text)
    out = tmp_path / "r.jsonl"
    rc, _, err = cli(capsys, "sweep", str(grid), "--out", str(out), "--no-ray", "-q")
    assert rc == 2
    assert err.startswith(f"cone-eval: error: {grid}") or err.startswith(
        "cone-eval: error: defender"
    ), err
    for w in words:
        assert w in err, (w, err)
    assert len(err.strip().splitlines()) == 1
    assert not out.exists() or out.read_text() == ""


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--phi-deg", "0"], ["--phi-deg", "(0, 180)"]),
        (["--seeds"], ["--seeds"]),
        (["--nu", "1.5"], ["cell nu=1.5", "nu must lie in (0, 1)"]),
        (["--no-ray", "--address", "auto"], ["--no-ray with --address"]),
        (["--address", "auto", "--num-cpus", "2"], ["--num-cpus"]),
        (["--phi-deg", "30", "--x", "nu"], ["--x nu", "phi_deg"]),
        (["--table", "{out}"], ["--table", "also the path of --out"]),
    ],
)
def test_bad_flags_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                          argv: list[str], words: list[str]) -> None:
    out = str(tmp_path / "r.jsonl")
    argv = [a.replace("{out}", out) for a in argv]
    rc, _, err = cli(capsys, "sweep", "--out", out, *argv, "-q")
    assert rc == 2
    for w in words:
        assert w in err, (w, err)


def test_an_address_nothing_answers_at_exits_2_at_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    ray = pytest.importorskip("ray")
    monkeypatch.setattr(ray, "is_initialized", lambda: False)  # even beside local_ray's
    argv = ["sweep", "--out", str(tmp_path / "r.jsonl"), *SMALL, "--address", "127.0.0.1:1"]
    rc, _, err = cli(capsys, *argv)
    assert rc == 2 and "--address 127.0.0.1:1: cannot join the Ray cluster" in err
    monkeypatch.setitem(sys.modules, "ray", None)
    rc, _, err = cli(capsys, *argv)
    assert rc == 2 and 'needs Ray: pip install "cone-env[cluster]"' in err


def test_a_file_that_is_not_a_results_file_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "notes.jsonl"
    out.write_text("some notes\n{}\n")
    rc, _, err = cli(capsys, "sweep", "--out", str(out), "--no-ray", *SMALL)
    assert rc == 2 and "line 1 is not a sweep result" in err
    assert out.read_text() == "some notes\n{}\n"


def test_help_names_the_command(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = cli(capsys, "--help")
    assert rc == 0 and "  sweep " in out
    rc, out, _ = cli(capsys, "sweep", "--help")
    assert rc == 0
    for word in ("--out", "--address", "--no-ray", "--plot", "sets", "phi_deg", "key"):
        assert word in out
    rc, out, _ = cli(capsys, "paper", "--help")
    assert rc == 0 and "--ray" in out


def test_the_docs_show_the_committed_phi_grid() -> None:
    yaml = pytest.importorskip("yaml")
    text = (ROOT / "docs" / "sweeps.md").read_text(encoding="utf-8")
    block = text.split("The committed grid", 1)[1].split("```yaml\n", 1)[1].split("```", 1)[0]
    assert yaml.safe_load(block) == sweep.load_grid_file(ROOT / "examples" / "sweep_phi.yaml")


def test_the_grid_axes_are_run_s_game_flags() -> None:
    # (cone_env.sweep sits below the CLI and lists the names itself: they must agree)
    from cone_env.cli.args import GAME_FLAGS, OPTION_FLAGS
    from cone_env.sweep import PARAM_NAMES

    flags = ["phi_deg" if n == "phi" else n for _, n, _ in GAME_FLAGS]
    options = ["entry_mean_deg" if n == "entry_mean" else n for _, n, _, _ in OPTION_FLAGS
               if n != "entry_weights"]
    assert list(PARAM_NAMES) == flags + options
