"""Speed figures of cone_env.theory (prints a table; ``--json PATH`` also writes them).

python scripts/bench_theory.py [--json results/bench_theory.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from cone_env.params import GameParams
from cone_env.theory import (
    abstract_monte_carlo,
    capture_probability,
    stackelberg_full,
    stackelberg_simplified,
    theta_max_table,
)


def _best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def measure() -> list[tuple[str, float, str, str]]:
    """The theory's speed figures as (quantity, value, unit, goal) rows."""
    p = GameParams()
    rng = np.random.default_rng(0)
    rows: list[tuple[str, float, str, str]] = []

    n = 1_000_000
    r = p.r_out * np.sqrt(rng.random(n))
    x = np.stack((r * np.cos(a := rng.uniform(-p.phi, p.phi, n)), r * np.sin(a)), axis=-1)
    capture_probability(p, x[:10])
    t = _best(lambda: capture_probability(p, x), 5)
    rows.append(("P(x) points per second", n / t, "pts/s", ">= 1e6"))

    fresh = [GameParams(r0=6.0 + 1e-3 * k, rho_t=8.0 + 2e-3 * k) for k in range(1, 6)]
    for eng in ("tangent", "full"):
        ts = []
        for q in fresh:
            t0 = time.perf_counter()
            theta_max_table(q, eng)
            ts.append(time.perf_counter() - t0)
        rows.append((f"theta_max(r) table build, new params ({eng})", min(ts), "s", "<< 1 s"))

    abstract_monte_carlo(p, 2, 5)
    t = _best(lambda: abstract_monte_carlo(p, 100, 200, seed=1), 3)
    rows.append(("abstract Monte-Carlo 100 x 200", t, "s", "< 1 s"))

    rr = rng.uniform(0, p.capture_cone_radius, 100)
    th = rng.uniform(-p.phi, p.phi, 100)
    xd = np.stack((rr * np.cos(th), rr * np.sin(th)), axis=-1)
    ta = rng.uniform(-p.phi, p.phi, 100)
    stackelberg_simplified(p, xd, ta)
    for refine in (True, False):
        t = _best(lambda refine=refine: stackelberg_simplified(p, xd, ta, refine=refine), 5)
        rows.append(
            (
                f"stackelberg_simplified per arrival, batch 100 (refine={refine})",
                t / 100 * 1e3,
                "ms",
                "< 1 ms",
            )
        )
    t = _best(
        lambda: [stackelberg_simplified(p, xd[i : i + 1], ta[i : i + 1]) for i in range(50)], 3
    )
    rows.append(("stackelberg_simplified per arrival, batch 1", t / 50 * 1e3, "ms", ""))
    t = _best(lambda: stackelberg_full(p, xd[:10], ta[:10]), 1)
    rows.append(("stackelberg_full per arrival (48x48 grid + tangent)", t / 10 * 1e3, "ms", "slow"))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    rows = measure()
    w = max(len(r[0]) for r in rows)
    print(f"{'quantity':<{w}}  {'value':>12}  unit    goal")
    for name, val, unit, goal in rows:
        print(f"{name:<{w}}  {val:>12.4g}  {unit:<6}  {goal}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(
            json.dumps(
                [{"quantity": a, "value": b, "unit": c, "goal": d} for a, b, c, d in rows], indent=2
            )
        )


if __name__ == "__main__":
    main()
