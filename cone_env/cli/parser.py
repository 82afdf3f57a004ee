"""The ``cone-eval`` argument parser, every subcommand and flag."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from cone_env import __version__
from cone_env.registry import POLICY_NAMES

if TYPE_CHECKING:
    pass

from cone_env.cli.args import (
    PROG,
    _add_game_flags,
    _add_workers,
    _angle,
    _common,
    _Formatter,
    _Parser,
    _policy_help,
    _positive_int,
    _quiet,
    _seed,
    _trust,
)
from cone_env.cli.sweep import add_sweep_parser


def build_parser() -> argparse.ArgumentParser:
    """The ``cone-eval`` argument parser (subcommands run, bounds, abstract, paper, sweep,
    render, convert)."""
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
            "  sweep     a grid of runs (parameters x policies x seeds) on Ray, to JSON lines\n"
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
    p.add_argument(
        "--ray",
        action="store_true",
        help="run the experiments' runs as Ray tasks (one CPU each), on a new local Ray "
        "instance or the cluster of $RAY_ADDRESS; the same numbers (needs the cluster extra)",
    )
    _quiet(p)

    # sweep
    add_sweep_parser(sub)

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
