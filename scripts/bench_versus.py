"""Speed of this tree against another checkout of cone-env, measured in one run.

    git worktree add /tmp/old <commit>
    python scripts/bench_versus.py /tmp/old [--rounds 2] [--workers 1] [--only ...]
        [--quick | --smoke]

Each round measures the evaluator (analytic vs analytic, 100 trials x 200 arrivals, in
``--workers`` processes), the AEC env (10^5 joint steps) and the batched core (batch 1,
64, 1024, 16384, 10^6 env-steps each), all under the random actions of
``scripts/bench.py``, once with each tree (the order alternating between rounds), each
figure in a fresh process that imports ``cone_env`` from that tree. The machine's speed
drifts, so only ratios measured side by side like this compare two versions fairly;
with this VM's noise, take the median of several rounds.

``--quick``: 100 x 20 evaluator runs, 2 x 10^4 AEC steps, 3 x 10^5 core env-steps.
``--smoke``: tiny runs of the evaluator, the AEC env and the core at batch 1024 only
(the other batch sizes run the same code; ``--only`` still picks any) to see that
the comparison works, e.g. of this checkout with itself (``python
scripts/bench_versus.py . --smoke --rounds 1``, what tests/test_bench_scripts.py
runs); its figures mean little.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
TREE = HERE.parent

# run in the measured tree's interpreter state: its cone_env, this tree's bench helpers
WORKER = """
import json, sys, time
from cone_env.params import GameParams
what, size, workers = sys.argv[1], json.loads(sys.argv[2]), int(sys.argv[3])
if what == "evaluator":
    from cone_env.evaluate import evaluate
    evaluate("analytic", "analytic", trials=2, attackers=2)  # build the theory tables
    t0 = time.perf_counter()
    kw = {"workers": workers} if workers > 1 else {}  # (versions before workers= too)
    res = evaluate(
        "analytic", "analytic", trials=size["trials"], attackers=size["arrivals"], seed=0, **kw
    )
    out = {"value": time.perf_counter() - t0, "capture_pct": res.summary()[0]}
elif what == "aec":
    import bench
    wall, _, steps = bench.aec_rate(size["aec"])
    out = {"value": steps / wall}
else:
    import bench
    wall, _, steps = bench.core_rate(GameParams(), int(what), size["core"])
    out = {"value": steps / wall}
print(json.dumps(out))
"""


ITEMS = ("evaluator", "aec", "1", "64", "1024", "16384")
# the workload of each figure: evaluator trials x arrivals, AEC joint steps, core
# env-steps per batch size
SIZES: dict[str, dict[str, int]] = {
    "full": {"trials": 100, "arrivals": 200, "aec": 100_000, "core": 1_000_000},
    "quick": {"trials": 100, "arrivals": 20, "aec": 20_000, "core": 300_000},
    "smoke": {"trials": 4, "arrivals": 2, "aec": 200, "core": 5_000},
}


def measure(tree: Path, what: str, size: dict[str, int], workers: int = 1) -> dict:
    """One figure measured in a fresh process that imports ``cone_env`` from ``tree``."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tree), str(HERE)]))
    out = subprocess.run(
        [sys.executable, "-c", WORKER, what, json.dumps(size), str(workers)],
        env=env,
        check=True,
        capture_output=True,
        text=True,
        cwd=tree,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("other", type=Path, help="another checkout of cone-env (e.g. a git worktree)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--workers", type=int, default=1, help="evaluator processes (default 1)")
    ap.add_argument("--only", nargs="+", choices=ITEMS, help="measure only these figures")
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--quick", action="store_true", help="smaller runs")
    group.add_argument("--smoke", action="store_true", help="tiny runs (a test, seconds)")
    args = ap.parse_args(argv)
    if not (args.other / "cone_env" / "__init__.py").is_file():
        raise SystemExit(f"error: {args.other} is not a checkout of cone-env")
    if args.rounds < 1 or args.workers < 1:
        raise SystemExit("error: --rounds and --workers must be >= 1")
    size = SIZES["smoke" if args.smoke else "quick" if args.quick else "full"]
    trees = [("other", args.other.resolve()), ("this", TREE)]
    default = ("evaluator", "aec", "1024") if args.smoke else ITEMS
    for what in args.only or default:
        runs: dict[str, list[float]] = {"other": [], "this": []}
        for r in range(args.rounds):
            for name, tree in trees if r % 2 == 0 else trees[::-1]:
                runs[name].append(measure(tree, what, size, args.workers)["value"])
        if what == "evaluator":
            label = f"evaluator {size['trials']} x {size['arrivals']}, {args.workers} proc, s"
        else:
            label = "AEC env, joint steps/s" if what == "aec" else f"core batch {what}, steps/s"
        o, t = runs["other"], runs["this"]
        # time: other / this; rate: this / other (both > 1 when this tree is faster)
        ratios = [a / b if what == "evaluator" else b / a for a, b in zip(o, t, strict=True)]
        print(
            f"{label:<30} other {' / '.join(f'{v:.4g}' for v in o):<22} "
            f"this {' / '.join(f'{v:.4g}' for v in t):<22} "
            f"speed-up {' / '.join(f'{r:.2f}' for r in ratios)} "
            f"(medians {statistics.median(o):.4g} / {statistics.median(t):.4g}: "
            f"{statistics.median(ratios):.2f})",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
