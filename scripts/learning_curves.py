"""Learning curves: capture percentage against training steps, from the periodic
evaluations that scripts/train.py writes (``RUN/evaluations.csv``).

    python scripts/learning_curves.py runs/defender_ppo runs/attacker_ppo \\
        --label "learned defender vs analytic attacker" \\
        --label "analytic defender vs learned attacker" \\
        --ref "analytic vs analytic=76.4" --out docs/learning_curves.png

One line per run with its 95% interval as a band; ``--ref LABEL=VALUE`` adds a
dashed horizontal reference line. A defender learner wants the curve up, an
attacker learner wants it down.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def read_curve(run: Path) -> dict[str, list[float]]:
    """Columns of ``run/evaluations.csv`` (or of ``run`` itself, a CSV file) as float
    lists, sorted by timesteps."""
    with open(run if run.is_file() else run / "evaluations.csv") as f:
        rows = sorted(csv.DictReader(f), key=lambda r: int(r["timesteps"]))
    cols = ("timesteps", "capture_pct", "ci_low", "ci_high")
    return {c: [float(r[c]) for r in rows] for c in cols}


def plot(
    runs: list[Path],
    labels: list[str],
    refs: list[tuple[str, float]],
    out: Path,
    title: str,
    offsets: list[float] | None = None,
) -> None:
    """One line per run; ``offsets`` (steps) shift runs along the x axis."""
    fig, ax = plt.subplots(figsize=(7.5, 4.5), dpi=120)
    offsets = offsets or [0.0] * len(runs)
    for run, label, off in zip(runs, labels, offsets, strict=True):
        c = read_curve(run)
        x = [(t + off) / 1e6 for t in c["timesteps"]]
        (line,) = ax.plot(x, c["capture_pct"], marker="o", ms=3, lw=1.5, label=label)
        ax.fill_between(x, c["ci_low"], c["ci_high"], color=line.get_color(), alpha=0.2, lw=0)
    for i, (label, value) in enumerate(refs):
        ax.axhline(value, ls="--", lw=1, color=f"C{(i + len(runs)) % 10}", label=label)
    ax.set_xlabel("training steps [millions]")
    ax.set_ylabel("capture % (periodic evaluation, 95% CI)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "runs", nargs="+", type=Path, help="run folders of scripts/train.py (or their CSVs)"
    )
    ap.add_argument("--label", action="append", default=[], help="one per run (default: folder)")
    ap.add_argument("--ref", action="append", default=[], metavar="LABEL=VALUE")
    ap.add_argument("--title", default="Capture percentage against training steps")
    ap.add_argument("--out", type=Path, default=Path("docs/learning_curves.png"))
    ap.add_argument(
        "--chain",
        action="store_true",
        help="the runs are consecutive stages of one training (a curriculum): each starts "
        "where the previous one ended on the x axis",
    )
    args = ap.parse_args()
    labels = args.label or [r.stem if r.is_file() else r.name for r in args.runs]
    if len(labels) != len(args.runs):
        ap.error("give one --label per run, or none")
    refs = []
    for item in args.ref:
        label, _, value = item.rpartition("=")
        if not label:
            ap.error(f"--ref expects LABEL=VALUE, got {item!r}")
        refs.append((label, float(value)))
    offsets = None
    if args.chain:
        offsets, total = [], 0.0
        for run in args.runs:
            offsets.append(total)
            total += max(read_curve(run)["timesteps"])
    plot(args.runs, labels, refs, args.out, args.title, offsets)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
