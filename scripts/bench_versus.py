"""Speed of this tree against another checkout of cone-env, measured in one run.

    git worktree add /tmp/old <commit>
    python scripts/bench_versus.py /tmp/old [--rounds 2] [--quick]

Each round measures the evaluator (analytic vs analytic, 100 trials x 200 arrivals) and
the batched core (batch 1, 64, 1024, 16384 under the random actions of
``scripts/bench.py``, 10^6 env-steps each) once with each tree, alternating, each figure
in a fresh process that imports ``cone_env`` from that tree. The machine's speed drifts,
so only ratios measured side by side like this compare two versions fairly.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
TREE = HERE.parent

# run in the measured tree's interpreter state: its cone_env, this tree's bench helpers
WORKER = """
import json, sys, time
from cone_env.params import GameParams
what, quick = sys.argv[1], sys.argv[2] == "1"
if what == "evaluator":
    from cone_env.evaluate import evaluate
    n = 20 if quick else 200
    evaluate("analytic", "analytic", trials=2, attackers=2)  # build the theory tables
    t0 = time.perf_counter()
    res = evaluate("analytic", "analytic", trials=100, attackers=n, seed=0)
    out = {"value": time.perf_counter() - t0, "capture_pct": res.summary()[0]}
else:
    import bench
    wall, _, steps = bench.core_rate(GameParams(), int(what), 3e5 if quick else 1e6)
    out = {"value": steps / wall}
print(json.dumps(out))
"""


def measure(tree: Path, what: str, quick: bool) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tree), str(HERE)]))
    out = subprocess.run(
        [sys.executable, "-c", WORKER, what, "1" if quick else "0"],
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
    ap.add_argument("--quick", action="store_true", help="smaller runs (a smoke test)")
    args = ap.parse_args(argv)
    if not (args.other / "cone_env" / "__init__.py").is_file():
        raise SystemExit(f"error: {args.other} is not a checkout of cone-env")
    trees = {"other": args.other.resolve(), "this": TREE}
    items = ["evaluator", "1", "64", "1024", "16384"]
    for what in items:
        runs: dict[str, list[float]] = {"other": [], "this": []}
        for _ in range(args.rounds):
            for name, tree in trees.items():
                runs[name].append(measure(tree, what, args.quick)["value"])
        label = "evaluator 100 x 200, s" if what == "evaluator" else f"core batch {what}, steps/s"
        o, t = runs["other"], runs["this"]
        # time: other / this; rate: this / other (both > 1 when this tree is faster)
        ratios = [a / b if what == "evaluator" else b / a for a, b in zip(o, t, strict=True)]
        print(
            f"{label:<28} other {' / '.join(f'{v:.4g}' for v in o):<22} "
            f"this {' / '.join(f'{v:.4g}' for v in t):<22} "
            f"speed-up {' / '.join(f'{r:.2f}' for r in ratios)}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
