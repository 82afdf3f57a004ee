"""``cone-eval``: evaluate policies, print the paper's bounds, run Algorithm 1, reproduce the
paper's experiments, render an episode.

Each subcommand only parses its arguments, calls :mod:`cone_env.evaluate`,
:mod:`cone_env.experiments` or :mod:`cone_env.figures`, prints and writes. Files are
written to a temporary file beside the target and moved into place (``os.replace``), so a
crash or Ctrl-C never leaves a half-written JSON, figure or animation. User errors (bad
policy, model file, parameter, size) exit with status 2 and one line on stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shlex
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from gymnasium.error import DependencyNotInstalled

from cone_env import __version__
from cone_env.params import GameParams
from cone_env.registry import POLICY_NAMES

if TYPE_CHECKING:
    from cone_env.experiments import PaperRun

__all__ = ["ROLE_POLICIES", "UserError", "build_parser", "main"]

PROG = "cone-eval"


class UserError(Exception):
    """A problem with the user's input: reported as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``prog: error: message``) and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the descriptions' layout; appends real defaults (not None/False) to the help."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        d = action.default
        if (
            "%(default)" in text
            or "[default" in text
            or d is None
            or d is False
            or d is argparse.SUPPRESS
            or not action.option_strings
        ):
            return text
        return f"{text} [default: %(default)s]"


# ------------------------------------------------------------------ argument types
def _int_at_least(low: int, what: str) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"must be {what}, got {v}")
        return v

    return parse


positive_int = _int_at_least(1, "an integer >= 1")
"""argparse type for counts (the training scripts use it too)."""
_positive_int = positive_int


_worker_count = _int_at_least(1, "an integer >= 1 or 'auto'")


def _workers(text: str) -> int | str:
    return "auto" if text == "auto" else _worker_count(text)


def _add_workers(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--workers",
        type=_workers,
        default="auto",
        metavar="W",
        help="processes sharing the trials, or 'auto': one per CPU core (1 with an SB3 "
        "model); the numbers do not depend on it, only the wall time [auto]",
    )


_seed = _int_at_least(0, "a non-negative integer")


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return v


def _angle(text: str) -> float:
    v = _finite(text)
    if not 0.0 < v < 180.0:
        raise argparse.ArgumentTypeError(f"must lie in (0, 180) degrees, got {text}")
    return v


GAME_FLAGS: tuple[tuple[str, str, str], ...] = (
    ("--r0", "r0", "target radius r0"),
    ("--rho-a", "rho_a", "attacker sensing radius rho_A"),
    ("--rho-t", "rho_t", "width rho_T of the target sensing region"),
    ("--nu", "nu", "attacker/defender speed ratio, in (0, 1)"),
    ("--phi-deg", "phi", "cone half-angle Phi in degrees, in (0, 180)"),
    ("--dt", "dt", "integration step"),
    ("--capture-radius", "capture_radius", "capture distance"),
    ("--max-engagement-time", "max_engagement_time", "an engagement this long is a timeout"),
)


def _add_game_flags(p: argparse.ArgumentParser) -> None:
    d = GameParams()
    g = p.add_argument_group("game parameters (default: the paper's Simulation Results)")
    for flag, name, text in GAME_FLAGS:
        default = math.degrees(d.phi) if name == "phi" else getattr(d, name)
        g.add_argument(
            flag,
            dest=f"game_{name}",
            type=_angle if name == "phi" else _finite,
            default=None,
            metavar="X",
            help=f"{text} [default: {default:g}]",
        )


def _game_params(args: argparse.Namespace) -> GameParams:
    kw: dict[str, Any] = {}
    for _, name, _ in GAME_FLAGS:
        v = getattr(args, f"game_{name}", None)
        if v is not None:
            kw[name] = math.radians(v) if name == "phi" else v
    if getattr(args, "attackers", None) is not None:
        kw["num_attackers"] = args.attackers
    try:
        return GameParams(**kw)
    except ValueError as e:
        raise UserError(f"invalid game parameter: {e}") from None


def _common(p: argparse.ArgumentParser, *, trials: bool = True, seed: bool = True) -> None:
    if trials:
        p.add_argument(
            "--trials", type=_positive_int, default=100, metavar="T", help="independent trials"
        )
    p.add_argument(
        "--attackers", type=_positive_int, default=200, metavar="N", help="arrivals per trial"
    )
    if seed:
        p.add_argument(
            "--seed", type=_seed, default=0, metavar="S", help="seed (same seed, same numbers)"
        )


def _quiet(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        help="no progress bars (they are also off when stderr is not a terminal)",
    )


ROLE_POLICIES: dict[str, tuple[str, ...]] = {
    "defender": ("analytic", "analytic-full", "learned", "pure-pursuit", "center", "random"),
    "attacker": ("analytic", "analytic-aware", "learned", "pure-evader", "radial", "random"),
}
"""The names of ``POLICY_NAMES`` that can play each role (listed in the help)."""


def _policy_help(role: str) -> str:
    return (
        f"{role} policy: {', '.join(ROLE_POLICIES[role])}, or a model file "
        "(.npz policy file, or an SB3 .zip with --trust-model)"
    )


def _trust(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--trust-model",
        action="store_true",
        help="allow SB3 .zip models: they are unpickled, which runs any code the file "
        "holds, so only for files you trust (.npz policy files never need it)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The ``cone-eval`` argument parser (subcommands run, bounds, abstract, paper, render)."""
    ap = _Parser(
        prog=PROG,
        formatter_class=_Formatter,
        description=(
            "Evaluate policies in the conical target-defense game of Pourghorban & Maity\n"
            "(sequential attackers, one defender), and reproduce the paper's results.\n\n"
            "  run       defender vs attacker in full dynamics: capture % with a 95% CI\n"
            "  bounds    the paper's lower/upper bounds on the capture % (Lemmas 4-5)\n"
            "  abstract  the abstract Monte-Carlo of Algorithm 1 (no dynamics)\n"
            "  paper     every experiment of the paper: figures, summary.json, REPORT.md\n"
            "  render    an animation (GIF/MP4) of one episode\n"
            "  convert   an SB3 .zip as a policy file that runs no code when loaded\n\n"
            "Policies (--defender/--attacker SPEC): "
            + ", ".join(POLICY_NAMES[:4])
            + ",\n  "
            + ", ".join(POLICY_NAMES[4:])
            + ",\n  or the path of a model file (.npz policy file, or an SB3 .zip).\n"
            "Defaults: the paper's parameters (r0=6, rho_a=1, rho_t=8, nu=0.85, Phi=60deg),\n"
            "--trials 100 --attackers 200 --seed 0. Exit status 2 on bad input."
        ),
        epilog=(
            "examples:\n"
            "  cone-eval run --defender analytic --attacker analytic --json out.json\n"
            "  cone-eval run --defender pure-pursuit --attacker pure-evader --phi-deg 45\n"
            "  cone-eval bounds --nu 0.8\n"
            "  cone-eval paper --out results/paper          # long; add --quick for a smoke test\n"
            "  cone-eval render --defender analytic --attacker analytic --out episode.gif\n\n"
            "'cone-eval COMMAND --help' describes each command."
        ),
    )
    ap.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    # run
    p = sub.add_parser(
        "run",
        formatter_class=_Formatter,
        help="evaluate a defender against an attacker in full dynamics",
        description=(
            "Play T trials of N sequential arrivals (all trials stepped together) and report\n"
            "the capture percentage (mean over trials, 95% CI) and the outcomes.\n\n"
            "The 95% CI (method 'wilson-deff') is the Wilson score interval of the capture\n"
            "proportion with the effective sample size of the spread between trials and the\n"
            "Student-t quantile (T-1 df): it stays within [0, 100], is close to the Student-t\n"
            "interval of the mean for large runs, and needs >= 2 trials (else n/a, JSON null).\n\n"
            "JSON keys: defender, attacker, capture_pct_mean, capture_pct_ci95 [lo, hi] or null,\n"
            "capture_pct_ci95_method, captures, breaches, evasions, timeouts,\n"
            "per_trial_capture_pct (T values), curve_mean (capture % after each arrival,\n"
            "N values), params, seed, trials, attackers, env_steps (steps simulated, all\n"
            "trials), wall_s, workers (processes), env_steps_per_s, version."
        ),
    )
    p.add_argument("--defender", default="analytic", metavar="SPEC", help=_policy_help("defender"))
    p.add_argument("--attacker", default="analytic", metavar="SPEC", help=_policy_help("attacker"))
    _trust(p)
    _common(p)
    p.add_argument("--json", metavar="PATH", help="write the result as JSON ('-' for stdout)")
    p.add_argument(
        "--plot",
        metavar="PATH",
        help="write capture %% against arrivals (every trial faint, the mean bold); .png/.pdf/.svg",
    )
    _add_workers(p)
    _add_game_flags(p)
    _quiet(p)

    # bounds
    p = sub.add_parser(
        "bounds",
        formatter_class=_Formatter,
        help="the paper's bounds on the capture percentage",
        description=(
            "p* and q* (Lemmas 4-5) and the bounds on the capture percentage after N arrivals\n"
            "(eq. lowmarkovpercentage / highmarkovpercentage) and as N -> infinity (100/(2-p)).\n\n"
            "JSON keys: p_star, q_star, lower_pct, upper_pct, stationary_lower_pct,\n"
            "stationary_upper_pct, attackers, indexing, lower_curve, upper_curve,\n"
            "assumptions, params, version."
        ),
    )
    _common(p, trials=False, seed=False)
    p.add_argument("--json", metavar="PATH", help="write the result as JSON ('-' for stdout)")
    _add_game_flags(p)

    # abstract
    p = sub.add_parser(
        "abstract",
        formatter_class=_Formatter,
        help="the abstract Monte-Carlo of Algorithm 1",
        description=(
            "Algorithm 1 without dynamics: an arrival is captured iff its angle is within\n"
            "theta_max(r) of the defender's (Lemma 3); the defender then sits at the capture\n"
            "point of its Stackelberg engagement, and a breach restarts it at the centre.\n\n"
            "JSON keys (those of 'run' that apply; every non-capture is a breach, no env_steps):\n"
            "capture_pct_mean, capture_pct_ci95 (the CI of 'run': wilson-deff),\n"
            "capture_pct_ci95_method, captures, breaches, evasions, timeouts,\n"
            "per_trial_capture_pct, curve_mean, forced, params, seed, trials, attackers,\n"
            "wall_s, version; plus the bounds (p_star, q_star, lower_pct, upper_pct, ...)."
        ),
    )
    _common(p)
    p.add_argument("--json", metavar="PATH", help="write the result as JSON ('-' for stdout)")
    p.add_argument("--plot", metavar="PATH", help="write Fig. capture_percentage (.png/.pdf/.svg)")
    _add_game_flags(p)
    _quiet(p)

    # paper
    p = sub.add_parser(
        "paper",
        formatter_class=_Formatter,
        help="every experiment of the paper into a directory",
        description=(
            "Every experiment of the paper's Simulation Results, in theory and full dynamics,\n"
            "at the paper's parameters, each run with --trials x --attackers and --seed:\n"
            "  1 theory: p*, q*, bounds, Algorithm 1      fig_capture_distribution.png,\n"
            "                                             fig_engagement_set.png,\n"
            "                                             fig_capture_percentage.png\n"
            "  2 full dynamics, analytic vs analytic      fig_capture_percentage_full.png\n"
            "  3 capture % against Phi, 3 parameter sets  fig_angle_variation.png\n"
            "  4 the four defender/attacker pairings      fig_algo_compare.png\n"
            "  5 dt and capture_radius halved             fig_convergence.png\n"
            "into DIR with summary.json (all numbers) and REPORT.md (paper vs ours, each\n"
            "qualitative claim decided from the numbers, diagnostics, wall times, command).\n"
            "Full size takes a while (about 25 runs of tens of seconds); --quick is a smoke\n"
            "test (10 trials x 40 arrivals, 3 angles; explicit --trials/--attackers/--angles win)."
        ),
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument(
        "--trials", type=_positive_int, default=None, metavar="T", help="trials per run [100]"
    )
    p.add_argument(
        "--attackers", type=_positive_int, default=None, metavar="N", help="arrivals [200]"
    )
    p.add_argument("--seed", type=_seed, default=0, metavar="S", help="seed of every run")
    p.add_argument(
        "--angles",
        type=_angle,
        nargs="+",
        default=None,
        metavar="DEG",
        help="half-angles Phi of the sweep, degrees [15 30 45 60 75 90]",
    )
    p.add_argument("--quick", action="store_true", help="small sizes, for a smoke test")
    _add_workers(p)
    p.add_argument("--skip-convergence", action="store_true", help="skip experiment 5 (dt halved)")
    _quiet(p)

    # render
    p = sub.add_parser(
        "render",
        formatter_class=_Formatter,
        help="an animation of one episode (GIF or MP4)",
        description=(
            "Play one episode (game seed = trial 0 of 'cone-eval run' with the same --seed)\n"
            "and write an animation: the cone, target (green), TSR, capture cone (grey arc),\n"
            "defender (blue), attacker (red) with its sensing disc, the Apollonius circle\n"
            "once the defender is sensed, trails, and a cross where each engagement ended.\n"
            "A frame is kept every --every steps (default: as few as keep the animation\n"
            "under --max-frames frames). MP4 needs imageio-ffmpeg (pip install imageio-ffmpeg)."
        ),
    )
    p.add_argument("--defender", default="analytic", metavar="SPEC", help=_policy_help("defender"))
    p.add_argument("--attacker", default="analytic", metavar="SPEC", help=_policy_help("attacker"))
    _trust(p)
    p.add_argument(
        "--attackers", type=_positive_int, default=5, metavar="N", help="arrivals in the episode"
    )
    p.add_argument("--seed", type=_seed, default=0, metavar="S", help="seed of the episode")
    p.add_argument("--out", required=True, metavar="FILE", help="output file, .gif or .mp4")
    p.add_argument(
        "--every", type=_positive_int, default=None, metavar="K", help="frame every K steps"
    )
    p.add_argument(
        "--max-frames",
        type=_positive_int,
        default=300,
        metavar="M",
        help="frame budget without --every",
    )
    p.add_argument("--fps", type=_positive_int, default=20, help="frames per second")
    p.add_argument(
        "--size",
        type=_positive_int,
        default=640,
        metavar="PX",
        help="size of the drawing in pixels (its longer side)",
    )
    _add_game_flags(p)
    _quiet(p)

    # convert
    p = sub.add_parser(
        "convert",
        formatter_class=_Formatter,
        help="write a trusted SB3 .zip as a policy file that runs no code when loaded",
        description=(
            "Read an SB3 PPO/A2C model (unpickled: pass --trust-model only for a file you\n"
            "trust) and write its deterministic actor as a .npz policy file (arrays and\n"
            "JSON, nothing executed on load), which plays the same actions."
        ),
    )
    p.add_argument("model", metavar="MODEL.zip", help="the SB3 model")
    p.add_argument("out", metavar="OUT.npz", help="the policy file to write")
    p.add_argument("--role", required=True, choices=("defender", "attacker"))
    p.add_argument("--name", default="", help="the policy's name (default: OUT's stem)")
    _trust(p)
    return ap


# --------------------------------------------------------------------------- helpers
def _progress(args: argparse.Namespace) -> bool:
    return not getattr(args, "quiet", False) and sys.stderr.isatty()


def _make_policies(
    defender: str, attacker: str, params: GameParams, trusted: bool = False
) -> tuple[Any, Any]:
    from cone_env.registry import make_policy

    out = []
    for spec, role in ((defender, "defender"), (attacker, "attacker")):
        try:
            out.append(make_policy(spec, role, params, trusted=trusted))
        except ValueError as e:
            raise UserError(f"--{role} {spec}: {e}") from None
    return out[0], out[1]


def _check_output(path: str | None, flag: str, *, figure: bool = False) -> None:
    """Fail before any work if ``path`` cannot be written (a directory, an unwritable
    folder, or for a figure a format matplotlib cannot write)."""
    if path is None or path == "-":
        return
    p = Path(path)
    if p.is_dir():
        raise UserError(f"{flag} {path}: is a directory")
    parent = next((a for a in (p.parent, *p.parent.parents) if a.exists()), Path("."))
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise UserError(f"{flag} {path}: cannot write in {parent}")
    if figure:
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        kinds = FigureCanvasAgg.get_supported_filetypes()
        if p.suffix.lower().lstrip(".") not in kinds:
            raise UserError(
                f"{flag} {path}: unknown figure format {p.suffix or '(none)'!r}; "
                f"use one of {', '.join('.' + k for k in sorted(kinds))}"
            )
    if path in _RESERVED:
        raise UserError(f"{flag} {path}: also the path of {_RESERVED[path][0]}")
    # Make the temporary file beside the target now, not after the work: os.access passes
    # for root where no file can be made (/proc, a read-only mount), so only trying tells.
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=p.suffix, dir=p.parent)
    except OSError as e:
        raise UserError(
            f"{flag} {path}: cannot create a file in {p.parent} ({e.strerror or e})"
        ) from None
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it 0600; give the usual permissions
    _RESERVED[path] = (flag, Path(tmp))


_RESERVED: dict[str, tuple[str, Path]] = {}
"""Output path -> (its flag, the temporary file :func:`_check_output` made beside it), until
:func:`_output` moves the file into place or :func:`_discard_outputs` removes it."""


@contextlib.contextmanager
def _output(path: str) -> Iterator[Path]:
    """A temporary file for ``path``'s content, moved onto ``path`` (``os.replace``) when the
    block succeeds, removed when it fails: the one :func:`_check_output` made, else a new one
    (:func:`~cone_env.figures.atomic_path`). A failure to write names ``path``, not the
    temporary file."""
    if path not in _RESERVED:  # not checked up front (the files of cone-eval paper)
        from cone_env.figures import atomic_path

        with atomic_path(path) as tmp:
            yield tmp
        return
    flag, tmp = _RESERVED[path]
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as e:
        raise UserError(f"{flag} {path}: cannot write ({e.strerror or e})") from None
    finally:
        del _RESERVED[path]
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)


def _discard_outputs() -> None:
    """Remove the temporary files of outputs never written (the command failed)."""
    for _, tmp in _RESERVED.values():
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
    _RESERVED.clear()


def _check_size(params: GameParams, trials: int = 1, *, steps: bool = True) -> None:
    """Refuse a run too large for memory or time before any work
    (:func:`cone_env.evaluate.check_size`: engagements, and with ``steps`` the steps per
    engagement)."""
    from cone_env.evaluate import check_size

    try:
        check_size(params, trials, steps=steps)
    except ValueError as e:
        raise UserError(str(e)) from None


def _write_json(obj: dict[str, Any], path: str) -> None:
    text = json.dumps(obj, indent=2, allow_nan=False) + "\n"
    if path == "-":
        sys.stdout.write(text)
        return
    with _output(path) as tmp:
        tmp.write_text(text)


def _close(fig: Any) -> None:
    from cone_env.figures import close_figure

    close_figure(fig)


def _save_figure(fig: Any, path: str) -> None:
    """Save ``fig`` to ``path`` through its reserved file (as the figures' ``path=`` would)
    and close it."""
    try:
        with _output(path) as tmp:
            fig.savefig(tmp, dpi=150, bbox_inches="tight")
    finally:
        _close(fig)


def _pct(x: float) -> str:
    return f"{x:6.2f}"


def _ci_text(ci: Sequence[float] | None) -> str:
    """A capture-percentage interval as printed (None: the JSON's 'cannot be computed')."""
    return "n/a (needs >= 2 trials)" if ci is None else f"[{ci[0]:.2f}, {ci[1]:.2f}]"


# --------------------------------------------------------------------------- commands
def _table_stream(args: argparse.Namespace) -> Any:
    """Where the readable table goes: stderr when the JSON goes to stdout."""
    return sys.stderr if getattr(args, "json", None) == "-" else sys.stdout


def cmd_run(args: argparse.Namespace) -> int:
    """``cone-eval run``."""
    from cone_env.evaluate import evaluate

    params = _game_params(args)
    _check_size(params, args.trials)
    _check_output(args.json, "--json")
    _check_output(args.plot, "--plot", figure=True)
    pol_d, pol_a = _make_policies(args.defender, args.attacker, params, args.trust_model)
    res = evaluate(
        pol_d,
        pol_a,
        params,
        trials=args.trials,
        seed=args.seed,
        progress=_progress(args),
        workers=args.workers,
    )
    res.defender, res.attacker = args.defender, args.attacker
    d = res.to_dict()
    m = d["capture_pct_mean"]
    n_eng = res.trials * res.attackers
    lines = [
        f"{args.defender} (defender) vs {args.attacker} (attacker): "
        f"{res.trials} trials x {res.attackers} arrivals, seed {args.seed}",
        f"params: {params.short()}, dt={params.dt:g}, capture_radius={params.capture_radius:g}",
        "",
        f"  capture %     {_pct(m)}   95% CI {_ci_text(d['capture_pct_ci95'])}",
    ]
    for k in ("captures", "breaches", "evasions", "timeouts"):
        lines.append(f"  {k:<12}{d[k]:>8}   ({100.0 * d[k] / n_eng:.1f}% of {n_eng} engagements)")
    rate = d["env_steps_per_s"]
    lines.append(
        f"  env steps   {d['env_steps']:>8}   ({rate:,.0f} steps/s)"
        if rate
        else f"  env steps   {d['env_steps']:>8}"
    )
    lines.append(f"  wall time   {d['wall_s']:>8.2f} s")
    print("\n".join(lines), file=_table_stream(args))
    if args.json:
        _write_json(d, args.json)
    if args.plot:
        from cone_env.figures import fig_capture_percentage_full

        fig = fig_capture_percentage_full(
            params,
            res.curve,
            bounds=True,
            title=f"{args.defender} (defender) vs {args.attacker} (attacker)   [{params.short()}]",
        )
        _save_figure(fig, args.plot)
    return 0


def cmd_bounds(args: argparse.Namespace) -> int:
    """``cone-eval bounds``."""
    from cone_env.experiments import theory_bounds

    params = _game_params(args)
    _check_size(params, steps=False)  # the bound curves are N long
    _check_output(args.json, "--json")
    b = theory_bounds(params, args.attackers)
    a = params.assumptions()
    print(
        "\n".join(
            [
                f"bounds on the capture percentage (Lemmas 4-5)   [{params.short()}]",
                f"  p* (lower, capture-cone corner)   {b['p_star']:.4f}",
                f"  q* (upper, AC mid-TSR)            {b['q_star']:.4f}",
                f"  lower bound at N={args.attackers:<6}         {b['lower_pct']:.2f} %",
                f"  upper bound at N={args.attackers:<6}         {b['upper_pct']:.2f} %",
                f"  lower bound, stationary           {b['stationary_lower_pct']:.2f} %",
                f"  upper bound, stationary           {b['stationary_upper_pct']:.2f} %",
                f"  Assumption 1: {'holds' if a.assumption1 else 'does NOT hold'}; "
                f"Assumption 2: {'holds' if a.assumption2 else 'does NOT hold'}",
            ]
        ),
        file=_table_stream(args),
    )
    if args.json:
        _write_json(b, args.json)
    return 0


def cmd_abstract(args: argparse.Namespace) -> int:
    """``cone-eval abstract``."""
    from cone_env.experiments import abstract_run, abstract_to_dict, theory_bounds

    params = _game_params(args)
    _check_size(params, args.trials, steps=False)  # no dynamics: dt plays no part
    _check_output(args.json, "--json")
    _check_output(args.plot, "--plot", figure=True)
    t0 = time.perf_counter()
    mc = abstract_run(params, args.trials, args.attackers, args.seed, progress=_progress(args))
    wall = time.perf_counter() - t0
    d = abstract_to_dict(mc, params, args.seed, wall)
    b = theory_bounds(params, args.attackers)
    for k in ("p_star", "q_star", "lower_pct", "upper_pct"):
        d[k] = b[k]
    n_eng = args.trials * args.attackers
    print(
        "\n".join(
            [
                f"abstract Monte-Carlo of Algorithm 1: {args.trials} trials x {args.attackers} "
                f"arrivals, seed {args.seed}   [{params.short()}]",
                "",
                f"  capture %     {_pct(d['capture_pct_mean'])}   95% CI "
                f"{_ci_text(d['capture_pct_ci95'])}",
                f"  captures    {d['captures']:>8}   "
                f"({100.0 * d['captures'] / n_eng:.1f}% of {n_eng})",
                f"  breaches    {d['breaches']:>8}",
                f"  bounds at N   {b['lower_pct']:.2f} .. {b['upper_pct']:.2f} %",
                f"  wall time   {wall:>8.2f} s",
            ]
        ),
        file=_table_stream(args),
    )
    if args.json:
        _write_json(d, args.json)
    if args.plot:
        from cone_env.figures import fig_capture_percentage

        fig = fig_capture_percentage(
            params, n_trials=args.trials, n_arrivals=args.attackers, result=mc
        )
        _save_figure(fig, args.plot)
    return 0


def cmd_paper(args: argparse.Namespace, argv: Sequence[str]) -> int:
    """``cone-eval paper``."""
    from cone_env import figures as F
    from cone_env.experiments import PAPER_ANGLES_DEG, QUICK, report_markdown, run_paper

    trials = args.trials or (QUICK["trials"] if args.quick else 100)
    attackers = args.attackers or (QUICK["attackers"] if args.quick else 200)
    angles = args.angles or list(QUICK["angles_deg"] if args.quick else PAPER_ANGLES_DEG)
    try:  # the sizes, before the directory and the ~25 runs
        _check_size(GameParams(num_attackers=attackers), trials)
    except ValueError as e:
        raise UserError(f"invalid game parameter: {e}") from None
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"--out {out}: cannot create the directory ({e.strerror})") from None
    try:  # make a file there now (os.access passes for root where none can be made)
        tempfile.TemporaryFile(dir=out).close()
    except OSError as e:
        raise UserError(f"--out {out}: cannot write in this directory ({e.strerror})") from None
    progress = _progress(args)
    command = shlex.join([PROG, *argv])
    run = run_paper(
        trials=trials,
        attackers=attackers,
        seed=args.seed,
        angles_deg=angles,
        convergence=not args.skip_convergence,
        progress=progress,
        command=command,
        workers=args.workers,
    )
    s = run.summary
    figs: list[str] = []
    t0 = time.perf_counter()
    from tqdm import tqdm

    jobs = _paper_figures(run, args.quick)
    for name, draw in tqdm(jobs, desc="figures", unit="fig", disable=not progress, leave=False):
        fig = draw()
        with F.atomic_path(out / name) as tmp:
            fig.savefig(tmp, dpi=150, bbox_inches="tight")
        F.close_figure(fig)
        figs.append(name)
    s["figures"] = figs
    s["figures_wall_s"] = time.perf_counter() - t0
    _write_json(s, str(out / "summary.json"))
    from cone_env.figures import atomic_path

    with atomic_path(out / "REPORT.md") as tmp:
        tmp.write_text(report_markdown(s))
    _print_paper(s, out)
    return 0


def _paper_figures(run: PaperRun, quick: bool) -> list[tuple[str, Callable[[], Any]]]:
    """(file name, drawing function) of every figure of ``cone-eval paper``."""
    from cone_env import figures as F
    from cone_env.experiments import PAIRINGS

    s, params = run.summary, run.params
    trials, attackers, angles = s["trials"], s["attackers"], s["angles_deg"]
    series = [
        {
            "label": st["label"],
            "mean": [r["capture_pct_mean"] for r in st["full"]],
            # (None with one trial: nothing drawn)
            "ci_low": [(r["capture_pct_ci95"] or [math.nan] * 2)[0] for r in st["full"]],
            "ci_high": [(r["capture_pct_ci95"] or [math.nan] * 2)[1] for r in st["full"]],
            "abstract": [r["capture_pct_mean"] for r in st["abstract"]],
        }
        for st in s["angle_sweep"]["sets"]
    ]
    jobs: list[tuple[str, Callable[[], Any]]] = [
        (
            "fig_capture_distribution.png",
            lambda: F.fig_capture_distribution(params, resolution=250 if quick else 500),
        ),
        ("fig_engagement_set.png", lambda: F.fig_engagement_set(params)),
        (
            "fig_capture_percentage.png",
            lambda: F.fig_capture_percentage(
                params,
                n_trials=trials,
                n_arrivals=attackers,
                seed=s["seed"],
                result=run.abstract["main"],
            ),
        ),
        (
            "fig_capture_percentage_full.png",
            lambda: F.fig_capture_percentage_full(
                params,
                run.full["main"].curve,
                abstract_mean=s["theory"]["abstract"]["capture_pct_mean"],
                paper_mean=s["paper"]["mc_mean_pct"],
            ),
        ),
        (
            "fig_angle_variation.png",
            lambda: F.fig_angle_variation(
                angles,
                series,
                title=f"Capture percentage against Φ (Fig. angle_variation), {trials} trials × "
                f"{attackers} arrivals",
            ),
        ),
        (
            "fig_algo_compare.png",
            lambda: F.fig_algo_compare(
                params, [(label, run.full[f"pair/{key}"].curve) for key, _, _, label in PAIRINGS]
            ),
        ),
    ]
    if "half" in run.full:
        main, half = run.full["main"], run.full["half"]
        labels = (
            f"default (dt={main.params.dt:g}, capture_radius={main.params.capture_radius:g})",
            f"half (dt={half.params.dt:g}, capture_radius={half.params.capture_radius:g})",
        )
        jobs.append(
            (
                "fig_convergence.png",
                lambda: F.fig_convergence(
                    params, main.curve, half.curve, labels=labels, names=("default", "half")
                ),
            )
        )
    return jobs


def _print_paper(s: dict[str, Any], out: Path) -> None:
    lines = [f"paper vs ours ({s['trials']} trials x {s['attackers']} arrivals, seed {s['seed']}):"]
    for r in s["numbers"]:
        paper = "-" if r["paper"] is None else f"{r['paper']:.4g}"
        diff = "" if r["diff"] is None else f"  ({r['diff']:+.3g})"
        fmt = ".4f" if r["quantity"].startswith(("p*", "q*")) else ".2f"
        lines.append(f"  {r['quantity']:<62} paper {paper:>7}  ours {r['ours']:{fmt}}{diff}")
    lines.append("claims:")
    for c in s["claims"]:
        v = "not tested" if c["holds"] is None else ("holds" if c["holds"] else "does NOT hold")
        lines.append(f"  [{v}] {c['claim']}")
    lines.append(
        f"wrote {out}/REPORT.md, summary.json and {len(s['figures'])} figures "
        f"in {s['wall_s']:.0f} s"
    )
    print("\n".join(lines))


def cmd_render(args: argparse.Namespace) -> int:
    """``cone-eval render``."""
    out = Path(args.out)
    ext = out.suffix.lower()
    if ext not in (".gif", ".mp4"):
        raise UserError(f"--out {out}: the file name must end in .gif or .mp4")
    try:
        import imageio.v3 as iio
    except ImportError:
        raise UserError('rendering needs imageio: pip install "cone-env[render]"') from None
    if ext == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise UserError(
                "writing MP4 needs imageio-ffmpeg: pip install imageio-ffmpeg "
                '(or "cone-env[render]"), or write a .gif'
            ) from None
    params = _game_params(args)
    _check_size(params)
    _check_output(args.out, "--out")
    pol_d, pol_a = _make_policies(args.defender, args.attacker, params, args.trust_model)
    from cone_env.core import trial_seeds
    from cone_env.render import Renderer

    try:
        renderer = Renderer(params, "rgb_array", fps=args.fps, size=args.size)
    except DependencyNotInstalled as e:  # pygame missing
        raise UserError(str(e)) from None
    game_seed = trial_seeds(args.seed, 1)[0]
    every = args.every
    if every is None:  # a first, cheap pass without drawing counts the steps
        with _bar(args, params.num_attackers, "simulating") as bar:
            steps = _play(params, pol_d, pol_a, game_seed, None, bar)
        every = max(1, math.ceil(steps / args.max_frames))
    n_frames = 0
    with _bar(args, params.num_attackers, "rendering") as bar, _output(args.out) as tmp:
        if ext == ".gif":
            writer = iio.imopen(tmp, "w", plugin="pillow")
            kw: dict[str, Any] = {"duration": 1000.0 / args.fps, "loop": 0, "is_batch": False}
        else:
            import imageio.v2 as iio2

            writer = iio2.get_writer(
                tmp,
                format="FFMPEG",
                mode="I",
                fps=args.fps,
                codec="libx264",
                quality=7,
                macro_block_size=1,
                ffmpeg_log_level="error",
            )
            kw = {}

        def sink(img: Any) -> None:
            nonlocal n_frames
            if ext == ".gif":
                writer.write(img, **kw)
            else:
                writer.append_data(_even(img))
            n_frames += 1

        try:
            steps = _play(params, pol_d, pol_a, game_seed, (renderer, every, sink, args.fps), bar)
        finally:
            writer.close()
            renderer.close()
    print(
        f"wrote {out}: {n_frames} frames (one every {every} of {steps} steps, {args.fps} fps), "
        f"{args.defender} vs {args.attacker}, {params.num_attackers} arrivals, seed {args.seed}"
    )
    return 0


def _bar(args: argparse.Namespace, total: int, desc: str) -> Any:
    from cone_env._progress import progress_bar

    return progress_bar(total, desc, "engagement", _progress(args), leave=False)


def _even(img: Any) -> Any:
    """Pad a frame to even width and height (H.264 needs them)."""
    import numpy as np

    h, w = img.shape[:2]
    return np.pad(img, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")


def _play(
    params: GameParams,
    pol_d: Any,
    pol_a: Any,
    game_seed: int,
    render: tuple[Any, int, Any, int] | None,
    bar: Any,
) -> int:
    """Play one episode in a batch of one and return its number of steps; with ``render =
    (renderer, every, sink, fps)`` send ``sink`` a frame every ``every`` steps and at each
    engagement's end (the last frame held one second). Deterministic in ``game_seed``."""
    from cone_env.core import BatchGame
    from cone_env.policy import policy_seeds

    game = BatchGame(params, 1)
    game.reset([game_seed])
    pol_d.reset(1, policy_seeds([game_seed], "defender"))
    pol_a.reset(1, policy_seeds([game_seed], "attacker"))
    renderer: Any = None
    if render is not None:
        renderer, every, sink, fps = render
        renderer.reset(game)
        sink(renderer.render(game))
    steps = 0
    while not game.done[0]:
        obs_d, obs_a = game.observe()
        res = game.step(pol_d.act(obs_d), pol_a.act(obs_a))
        steps += 1
        ended = bool(res.event[0])
        if renderer is not None:
            renderer.record(game, res)
            if steps % every == 0 or ended:
                img = renderer.render(game)
                for _ in range(fps if game.done[0] else 1):
                    sink(img)
        if ended:
            bar.update(1)
    return steps


# ------------------------------------------------------------------------------ main
def cmd_convert(args: argparse.Namespace) -> int:
    from cone_env.baselines.sb3 import load_model, policy_file_from_sb3

    if not args.out.endswith(".npz"):
        raise UserError(f"OUT {args.out}: a policy file ends in .npz")
    try:
        model = load_model(args.model, trusted=args.trust_model)
        command = shlex.join(["cone-eval", "convert", args.model, args.out, "--role", args.role,
                              "--trust-model"])
        path = policy_file_from_sb3(model, args.out, args.role, name=args.name, command=command)
    except ValueError as e:
        raise UserError(str(e)) from None
    print(f"wrote {path}")
    return 0


# the optional packages behind each extra, for a one-line error when one is missing
EXTRAS = {
    "matplotlib": "render", "imageio": "render", "PIL": "render", "imageio_ffmpeg": "render",
    "pygame": "render", "stable_baselines3": "train", "torch": "train",
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``cone-eval`` console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help, --version and argparse errors
        return int(e.code) if isinstance(e.code, int) else (0 if e.code is None else 2)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        if args.command == "run":
            return cmd_run(args)
        if args.command == "bounds":
            return cmd_bounds(args)
        if args.command == "abstract":
            return cmd_abstract(args)
        if args.command == "paper":
            return cmd_paper(args, argv)
        if args.command == "convert":
            return cmd_convert(args)
        return cmd_render(args)
    except UserError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    except DependencyNotInstalled as e:  # gymnasium's, raised by the renderer
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as e:
        top = (e.name or "").split(".")[0]
        if top not in EXTRAS:
            raise
        print(f'{PROG}: error: this needs {top}: pip install "cone-env[{EXTRAS[top]}]"',
              file=sys.stderr)
        return 2
    except OSError as e:  # e.g. the disk filled up while writing
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    finally:
        _discard_outputs()  # the temporary files of outputs the command did not write


if __name__ == "__main__":
    sys.exit(main())
