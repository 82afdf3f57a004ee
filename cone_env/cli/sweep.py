"""``cone-eval sweep``: a grid of ``cone-eval run`` cells, as Ray tasks or in this process,
streamed to a JSON-lines file; a rerun skips the cells already there."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path
from typing import Any

from cone_env.cli.args import (
    GAME_FLAGS,
    OPTION_FLAGS,
    PROG,
    UserError,
    _angle,
    _finite,
    _Formatter,
    _policy_help,
    _positive_int,
    _quiet,
    _seed,
    _trust,
    _workers,
)
from cone_env.cli.io import _check_output, _output, _progress, _save_figure

# the game options as axes (docs/variants.md): run's flags, but lists; entry_weights is not
# an axis (a list of weights would read as a list of values)
_OPTION_AXES = tuple(
    (flag, "entry_mean_deg" if name == "entry_mean" else name,
     (lambda t: t) if name == "rho_d" else kind, text)
    for flag, name, kind, text in OPTION_FLAGS if name != "entry_weights"
)

DESCRIPTION = """\
Run a grid of evaluations, each exactly 'cone-eval run' (same seed, same numbers, bit for
bit), as Ray tasks: a local Ray instance by default (one task per CPU), a cluster with
--address (or $RAY_ADDRESS). Without Ray installed, or with --no-ray, the cells run one
after the other in this process (each on --workers processes).

The grid: GRID.yaml (or .json) and/or flags, a flag replacing the file's value. Keys:
  defender, attacker   a policy spec or a list            [analytic]
  seeds                a seed or a list                   [0]
  trials, arrivals     per cell                           [100, 200]
  params               parameter: value or list; the product of the lists
                       (r0 rho_a rho_t nu phi_deg dt capture_radius max_engagement_time)
  sets                 a list of overrides {label: ..., rho_a: 0.9}, crossed with params
Cells: sets x params x defender x attacker x seeds.

Each finished cell is appended to --out as one JSON line: key (a hash of everything that
determines the numbers), label, cell (the readable fields), then the JSON of
'cone-eval run --json' (capture_pct_mean, capture_pct_ci95, captures, breaches,
evasions, timeouts, per_trial_capture_pct, curve_mean, params, env_steps, wall_s, ...)
and host. A rerun skips the cells whose key is in the file, so an interrupted sweep
resumes. At the end: the summary table (printed, and as Markdown in --table) and,
with --plot, capture % against a parameter (matplotlib, the render extra)."""

EPILOG = """\
examples:
  cone-eval sweep examples/sweep_phi.yaml --out results/phi.jsonl --plot results/phi.png
  cone-eval sweep --phi-deg 30 60 90 --attacker analytic pure-evader --seeds 0 1 \\
      --trials 20 --attackers 50 --out results/small.jsonl
  cone-eval sweep grid.yaml --out results/big.jsonl --address auto   # on a Ray cluster"""


def add_sweep_parser(sub: Any) -> None:
    """Register ``sweep`` on the subcommand parsers of ``cone-eval``."""
    p = sub.add_parser(
        "sweep",
        formatter_class=_Formatter,
        help="a grid of runs (parameters x policies x seeds) on Ray, to JSON lines",
        description=DESCRIPTION,
        epilog=EPILOG,
    )
    p.add_argument("grid", nargs="?", metavar="GRID.yaml",
                   help="the grid file (YAML or JSON); give it first, before the list flags")
    p.add_argument("--out", required=True, metavar="FILE.jsonl",
                   help="results, one JSON line per cell (appended; cells in it are skipped)")
    p.add_argument("--table", metavar="PATH",
                   help="the summary table as Markdown [default: --out with .md]")
    p.add_argument("--plot", metavar="PATH",
                   help="capture %% against a parameter (.png/.pdf/.svg; needs matplotlib)")
    p.add_argument("--x", metavar="NAME",
                   help="the plot's parameter [default: the one with the most values]")
    g = p.add_argument_group("the grid (each replaces the grid file's value)")
    g.add_argument("--defender", nargs="+", metavar="SPEC", help=_policy_help("defender"))
    g.add_argument("--attacker", nargs="+", metavar="SPEC", help=_policy_help("attacker"))
    g.add_argument("--seeds", nargs="+", type=_seed, metavar="S", help="seeds [0]")
    g.add_argument("--trials", type=_positive_int, metavar="T", help="trials per cell [100]")
    g.add_argument("--attackers", "--arrivals", dest="arrivals", type=_positive_int,
                   metavar="N", help="arrivals per trial [200]")
    for flag, name, text in GAME_FLAGS:
        key = "phi_deg" if name == "phi" else name
        g.add_argument(flag, dest=f"grid_{key}", nargs="+", type=_angle if key == "phi_deg"
                       else _finite, metavar="X", help=f"{text}: values of the axis params.{key}")
    for flag, key, kind, text in _OPTION_AXES:
        g.add_argument(flag, dest=f"grid_{key}", nargs="+", type=kind, metavar="X",
                       help=f"{text}: values of the axis params.{key}")
    _trust(p)
    r = p.add_argument_group("where the cells run")
    r.add_argument("--address", metavar="ADDR",
                   help="a Ray cluster: 'auto' (the one 'ray start' joined here), HOST:6379 or "
                   "ray://HOST:10001 [default: $RAY_ADDRESS, else a new local instance]")
    r.add_argument("--num-cpus", type=_positive_int, metavar="C",
                   help="CPUs of the local Ray instance [default: all this process may use]")
    r.add_argument("--no-ray", action="store_true",
                   help="run the cells in this process, one after the other")
    r.add_argument("--workers", type=_workers, default="auto", metavar="W",
                   help="without Ray: processes sharing each cell's trials, or 'auto' (one per "
                   "core); as in 'run', the numbers do not depend on it")
    _quiet(p)


def _grid(args: argparse.Namespace) -> list[Any]:  # list[Cell]
    """The cells of the grid file and the flags (flags win), validated."""
    from cone_env.sweep import GridError, grid_from_mapping, load_grid_file

    try:
        raw: dict[str, Any] = load_grid_file(args.grid) if args.grid else {}
        source = args.grid or "grid"
        origins: dict[str, str] = {}
        for key, flag in (("defender", "--defender"), ("attacker", "--attacker"),
                          ("seeds", "--seeds"), ("trials", "--trials"),
                          ("arrivals", "--attackers")):
            v = getattr(args, key)
            if v is not None:
                raw[key], origins[key] = v, flag
        params = raw.get("params")
        axes = [(f, "phi_deg" if n == "phi" else n) for f, n, _ in GAME_FLAGS]
        for flag, key in [*axes, *((f, k) for f, k, _, _ in _OPTION_AXES)]:
            v = getattr(args, f"grid_{key}")
            if v is not None:
                params = dict(params) if isinstance(params, dict) else {}
                params[key] = v
                origins[f"params.{key}"] = flag
        if params is not None:
            raw["params"] = params
        grid = grid_from_mapping(raw, source, origins)
    except GridError as e:
        raise UserError(str(e)) from None
    try:
        return grid.cells()
    except GridError as e:  # a cell's parameters: name the file they came from, if any
        raise UserError(f"{args.grid}: {e}" if args.grid else str(e)) from None


def _check_policies(cells: list[Any], trusted: bool) -> dict[str, str]:
    """Build each policy once, before any cell runs (a bad spec fails at once), and map the
    specs that are files to absolute paths, which Ray workers find whatever their
    working directory."""
    from cone_env.registry import make_policy

    params = cells[0].game_params()
    resolved: dict[str, str] = {}
    for role in ("defender", "attacker"):
        for spec in dict.fromkeys(getattr(c, role) for c in cells):
            try:
                make_policy(spec, role, params, trusted=trusted)
            except ValueError as e:
                raise UserError(f"{role} {spec}: {e}") from None
            p = Path(spec)
            resolved[spec] = str(p.resolve()) if p.is_file() else spec
    return resolved


def _check_out(path: str) -> None:
    p = Path(path)
    if p.is_dir():
        raise UserError(f"--out {path}: is a directory")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        with p.open("a", encoding="utf-8"):
            pass
    except OSError as e:
        raise UserError(f"--out {path}: cannot write ({e.strerror or e})") from None


def cmd_sweep(args: argparse.Namespace) -> int:
    """``cone-eval sweep``."""
    from cone_env import __version__
    from cone_env._progress import progress_bar
    from cone_env.sweep import (
        GridError,
        map_unordered,
        ray_available,
        ray_info,
        ray_session,
        read_results,
        result_line,
        run_cell,
        summary_table,
        table_markdown,
        table_text,
    )

    if args.no_ray and (args.address or args.num_cpus):
        raise UserError(f"--no-ray with {'--address' if args.address else '--num-cpus'}: "
                        "choose one")
    if args.address and args.num_cpus:
        raise UserError("--num-cpus is for a local Ray instance, not with --address (the "
                        "cluster has its own CPUs)")
    cells = _grid(args)
    if args.x is not None and args.x not in {k for c in cells for k, _ in c.values}:
        names = sorted({k for c in cells for k, _ in c.values})
        raise UserError(f"--x {args.x}: not a parameter of the grid (its parameters: "
                        f"{', '.join(names) or 'none'})")
    resolved = _check_policies(cells, args.trust_model)
    table = args.table or str(Path(args.out).with_suffix(".md"))
    if Path(table).resolve() == Path(args.out).resolve():
        raise UserError(f"--table {table}: also the path of --out")
    _check_output(table, "--table")
    _check_output(args.plot, "--plot", figure=True)  # matplotlib missing: the extra's message
    _check_out(args.out)
    try:
        done, tail = read_results(args.out, repair=True)
    except GridError as e:
        raise UserError(f"--out {e}") from None
    if tail:
        print(f"{PROG} sweep: {args.out}: dropped an unfinished last line ({tail} bytes)",
              file=sys.stderr)
    todo = [c for c in cells if c.key not in done]
    skipped = len(cells) - len(todo)
    old = {done[c.key].get("version") for c in cells if c.key in done} - {__version__}
    if old:
        print(f"{PROG} sweep: note: cells in {args.out} were computed by cone-env "
              f"{', '.join(sorted(map(str, old)))}, this is {__version__}", file=sys.stderr)

    use_ray = not args.no_ray and bool(todo)
    if use_ray and args.address and not ray_available():
        raise UserError(f'--address {args.address} needs Ray: pip install "cone-env[cluster]"')
    if use_ray and not ray_available():
        use_ray = False
        print(f'{PROG} sweep: Ray is not installed (pip install "cone-env[cluster]"): '
              f"running the {_cells(len(todo))} in this process", file=sys.stderr)
    t0 = time.perf_counter()
    failures: list[tuple[Any, BaseException]] = []
    session = ray_session(args.address, num_cpus=args.num_cpus) if use_ray else (
        contextlib.nullcontext())
    try:
        with session:
            where = "in this process"
            if use_ray:
                info = ray_info()
                where = f"as Ray tasks ({info['cpus']} CPUs, {info['nodes']} node(s))"
            print(f"{PROG} sweep: {_cells(len(cells))}: skipped {skipped} already in "
                  f"{args.out}, {len(todo)} to run{' ' + where if todo else ''}", file=sys.stderr)
            workers = 1 if use_ray else args.workers  # Ray does the parallelism
            calls = [
                (c.game_params(), resolved[c.defender], resolved[c.attacker], c.seed,
                 c.trials, args.trust_model, workers, (c.defender, c.attacker))
                for c in todo
            ]
            bar = progress_bar(len(cells), f"{PROG} sweep", "cell", _progress(args),
                               initial=skipped)
            with bar, contextlib.closing(map_unordered(run_cell, calls, use_ray=use_ray)) as it, \
                    Path(args.out).open("a", encoding="utf-8") as f:
                for i, value, err in it:
                    cell = todo[i]
                    if err is not None:
                        failures.append((cell, err))
                        first = (str(err).strip().splitlines() or [type(err).__name__])[-1]
                        print(f"{PROG} sweep: cell {cell.short()} failed: {first}",
                              file=sys.stderr)
                    else:
                        line = result_line(cell, value)
                        f.write(json_line(line))
                        f.flush()  # a line per finished cell, whatever happens next
                        done[cell.key] = line
                    bar.update(1)
                    bar.set_postfix_str(cell.short())
    except ConnectionError as e:
        raise UserError(f"--address {args.address}: cannot join the Ray cluster ({e})") from None
    wall = time.perf_counter() - t0

    caption, header, rows = summary_table(cells, done)
    caption = _cells(len(rows)) + (f": {caption}" if caption else "")
    print(table_text(caption, header, rows))
    with _output(table) as tmp:
        tmp.write_text(table_markdown(caption, header, rows), encoding="utf-8")
    outputs = [args.out, table]
    if args.plot:
        from cone_env.sweep import plot_sweep

        try:
            fig = plot_sweep(cells, done, args.x)
        except GridError as e:
            raise UserError(str(e)) from None
        _save_figure(fig, args.plot)
        outputs.append(args.plot)
    print(f"{PROG} sweep: {_cells(len(todo) - len(failures))} run, {skipped} skipped in "
          f"{wall:.1f} s; wrote {', '.join(outputs)}", file=sys.stderr)
    if failures:
        print(f"{PROG} sweep: {len(failures)} of {len(todo)} cells failed (not written: a "
              "rerun retries them)", file=sys.stderr)
        return 1
    return 0


def _cells(n: int) -> str:
    return f"{n} cell" + ("" if n == 1 else "s")


def json_line(d: dict[str, Any]) -> str:
    """One line of the results file (floats as Python writes them: they read back equal)."""
    import json

    return json.dumps(d, ensure_ascii=False, allow_nan=False) + "\n"
