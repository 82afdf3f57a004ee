"""Speed figures of cone_env.theory (prints a table; ``--json PATH`` also writes them).

python scripts/bench_theory.py [--json results/bench_theory.json] [--quick]

``--quick``: the same measurements on small inputs with one repeat (a smoke test,
seconds; the sizes are in the quantities' names).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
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


def _best(fn: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def measure(quick: bool = False) -> list[tuple[str, float, str, str]]:
    """The theory's speed figures as (quantity, value, unit, goal) rows; ``quick``: the
    same calls on small inputs, each timed once."""
    p = GameParams()
    rng = np.random.default_rng(0)
    rows: list[tuple[str, float, str, str]] = []
    rep = 1 if quick else None  # (None: each figure's own number of repeats)

    n = 10_000 if quick else 1_000_000
    r = p.r_out * np.sqrt(rng.random(n))
    x = np.stack((r * np.cos(a := rng.uniform(-p.phi, p.phi, n)), r * np.sin(a)), axis=-1)
    capture_probability(p, x[:10])
    t = _best(lambda: capture_probability(p, x), rep or 5)
    rows.append(("P(x) points per second", n / t, "pts/s", ">= 1e6"))

    fresh = [GameParams(r0=6.0 + 1e-3 * k, rho_t=8.0 + 2e-3 * k) for k in range(1, 6)]
    for eng in ("tangent", "full"):
        ts = []
        for q in fresh[:1] if quick else fresh:
            t0 = time.perf_counter()
            theta_max_table(q, eng)
            ts.append(time.perf_counter() - t0)
        rows.append((f"theta_max(r) table build, new params ({eng})", min(ts), "s", "<< 1 s"))

    trials, arrivals = (10, 20) if quick else (100, 200)
    abstract_monte_carlo(p, 2, 5)
    t = _best(lambda: abstract_monte_carlo(p, trials, arrivals, seed=1), rep or 3)
    rows.append(
        (f"abstract Monte-Carlo {trials} x {arrivals}", t, "s", "< 1 s" if not quick else "")
    )

    m = 20 if quick else 100
    rr = rng.uniform(0, p.capture_cone_radius, m)
    th = rng.uniform(-p.phi, p.phi, m)
    xd = np.stack((rr * np.cos(th), rr * np.sin(th)), axis=-1)
    ta = rng.uniform(-p.phi, p.phi, m)
    stackelberg_simplified(p, xd, ta)
    for refine in (True, False):
        t = _best(lambda refine=refine: stackelberg_simplified(p, xd, ta, refine=refine), rep or 5)
        rows.append(
            (
                f"stackelberg_simplified per arrival, batch {m} (refine={refine})",
                t / m * 1e3,
                "ms",
                "< 1 ms",
            )
        )
    k = 5 if quick else 50
    t = _best(
        lambda: [stackelberg_simplified(p, xd[i : i + 1], ta[i : i + 1]) for i in range(k)],
        rep or 3,
    )
    rows.append(("stackelberg_simplified per arrival, batch 1", t / k * 1e3, "ms", ""))
    k = 2 if quick else 10
    t = _best(lambda: stackelberg_full(p, xd[:k], ta[:k]), 1)
    rows.append(("stackelberg_full per arrival (48x48 grid + tangent)", t / k * 1e3, "ms", "slow"))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--quick", action="store_true", help="small inputs (a smoke test)")
    args = ap.parse_args()
    rows = measure(args.quick)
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
