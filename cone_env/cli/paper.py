"""``cone-eval paper``: every experiment of the paper, its figures and report."""

from __future__ import annotations

import argparse
import contextlib
import math
import shlex
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cone_env.params import GameParams

if TYPE_CHECKING:
    from cone_env.experiments import PaperRun

from cone_env.cli.args import (
    PROG,
    UserError,
)
from cone_env.cli.io import (
    _check_size,
    _progress,
    _write_json,
)


def cmd_paper(args: argparse.Namespace, argv: Sequence[str]) -> int:
    """``cone-eval paper``."""
    from cone_env import figures as F
    from cone_env.experiments import PAPER_ANGLES_DEG, QUICK, run_paper
    from cone_env.report import report_markdown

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
    session: Any = contextlib.nullcontext()
    if getattr(args, "ray", False):
        from cone_env.ray_tasks import ray_available, ray_session

        if not ray_available():
            raise UserError('--ray needs Ray: pip install "cone-env[cluster]"')
        session = ray_session()  # a new local instance, or the cluster of $RAY_ADDRESS
    try:
        with session:
            run = run_paper(
                trials=trials,
                attackers=attackers,
                seed=args.seed,
                angles_deg=angles,
                convergence=not args.skip_convergence,
                progress=progress,
                command=command,
                workers=args.workers,
                ray=getattr(args, "ray", False),
            )
    except ConnectionError as e:  # $RAY_ADDRESS names no cluster
        raise UserError(f"--ray: cannot join the Ray cluster ({e})") from None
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
