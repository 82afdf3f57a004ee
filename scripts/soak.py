"""Soak benchmark: long runs through the AEC env and the evaluator, watching memory.

    nice -n 10 python scripts/soak.py [--env-steps 1500000] [--eval-runs 12] [--json PATH]
    python scripts/soak.py --quick     # the same phases, tiny (a smoke test, seconds)

Phases (``--skip aec`` / ``--skip evaluator`` leaves one out):

* ``aec``: ``--env-steps`` calls of ``env.step`` on the PettingZoo AEC env (one agent
  turn each; two make a world step) with uniform random actions in the action box,
  episodes of ``--attackers`` engagements (``--max-cycles`` truncates), each reset
  with a new seed as it ends.
* ``evaluator``: ``--eval-runs`` repeated ``evaluate("analytic", "analytic")`` runs of
  ``--eval-trials`` x ``--eval-attackers`` (a new seed each run; the paper's
  parameters).

Memory is sampled at ``--checkpoints`` points of each phase (after ``gc.collect()``):
``tracemalloc`` current and peak (the peak since the previous sample) and the
process's resident set (VmRSS and its high-water mark VmHWM from
``/proc/self/status``, ``resource.getrusage`` where that file does not exist). The
first sample after the warm-up (10% of the phase: caches and tables are built by
then) is the baseline; the phase passes when the end is within ``--tolerance-mib``
of it (tracemalloc current) and within ``--rss-tolerance-mib`` (RSS, which also
moves with the allocator's arenas). A least-squares slope over the post-warm-up
samples is printed too, per million steps. Exit status: 0 if every phase passes.

``--no-tracemalloc`` runs about three times faster and watches RSS only.

``--quick`` changes the defaults (flags given still win) to 4,000 AEC steps, 3
evaluator runs of 2 x 2 and 3 checkpoints: it runs every phase, sample and verdict,
but says nothing about memory over long runs.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

MIB = 1024.0 * 1024.0


# ------------------------------------------------------------------------- memory
def _proc_status() -> dict[str, float]:
    """VmRSS and VmHWM in MiB (Linux), else the peak RSS from getrusage."""
    out: dict[str, float] = {}
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                key, _, rest = line.partition(":")
                if key in ("VmRSS", "VmHWM"):
                    out[key] = float(rest.split()[0]) / 1024.0  # kB -> MiB
    except OSError:
        import resource

        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        scale = 1.0 / MIB if sys.platform == "darwin" else 1.0 / 1024.0  # bytes / kB
        out = {"VmRSS": float("nan"), "VmHWM": peak * scale}
    return out


def sample(phase: str, label: str, steps: int, t0: float, traced: bool) -> dict[str, Any]:
    gc.collect()
    row: dict[str, Any] = {"phase": phase, "at": label, "steps": int(steps)}
    if traced:
        cur, peak = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        row["traced_mib"] = cur / MIB
        row["traced_peak_mib"] = peak / MIB
    status = _proc_status()
    row["rss_mib"] = status.get("VmRSS", float("nan"))
    row["hwm_mib"] = status.get("VmHWM", float("nan"))
    row["elapsed_s"] = time.perf_counter() - t0
    return row


def _slope(rows: list[dict[str, Any]], key: str) -> float:
    """Least-squares growth of ``key`` in MiB per million steps."""
    x = np.array([r["steps"] for r in rows], dtype=np.float64) / 1e6
    y = np.array([r[key] for r in rows], dtype=np.float64)
    if len(x) < 2 or np.ptp(x) == 0.0 or not np.isfinite(y).all():
        return float("nan")
    return float(np.polyfit(x, y, 1)[0])


def verdict(rows: list[dict[str, Any]], args: argparse.Namespace) -> dict[str, Any]:
    """Growth from the warm-up baseline to the end of the phase."""
    warm = [r for r in rows if r["at"] != "start"]
    base, end = warm[0], warm[-1]
    out: dict[str, Any] = {
        "baseline_at_steps": base["steps"],
        "rss_growth_mib": end["rss_mib"] - base["rss_mib"],
        "rss_slope_mib_per_M": _slope(warm, "rss_mib"),
    }
    ok = not out["rss_growth_mib"] > args.rss_tolerance_mib
    if "traced_mib" in end:
        out["traced_growth_mib"] = end["traced_mib"] - base["traced_mib"]
        out["traced_slope_mib_per_M"] = _slope(warm, "traced_mib")
        out["traced_peak_max_mib"] = max(r["traced_peak_mib"] for r in warm)
        ok = ok and out["traced_growth_mib"] <= args.tolerance_mib
    out["ok"] = bool(ok)
    return out


def _marks(total: int, n: int) -> Iterator[int]:
    """Sample points: 10% (the end of the warm-up), then evenly to the end."""
    warm = max(1, total // 10)
    yield warm
    for k in range(1, n + 1):
        mark = warm + (total - warm) * k // n
        if mark > warm:
            yield mark


# ------------------------------------------------------------------------- phases
def phase_aec(args: argparse.Namespace, traced: bool) -> dict[str, Any]:
    import cone_env

    env = cone_env.env(num_attackers=args.attackers, max_cycles=args.max_cycles)
    rng = np.random.default_rng(args.seed)
    block = 1 << 16
    acts = rng.uniform(-1.0, 1.0, (block, 2)).astype(np.float32)
    t0 = time.perf_counter()
    rows = [sample("aec", "start", 0, t0, traced)]
    marks = list(_marks(args.env_steps, args.checkpoints))
    steps = episodes = world_steps = 0
    events = {"capture": 0, "breach": 0, "evasion": 0, "timeout": 0, "truncated": 0}
    i = 0
    while steps < args.env_steps:
        env.reset(seed=args.seed + episodes)
        episodes += 1
        for agent in env.agent_iter():
            _, _, term, trunc, _ = env.last()
            if term or trunc:
                env.step(None)
            else:
                if i == block:  # a fresh block of random actions
                    acts[:] = rng.uniform(-1.0, 1.0, (block, 2))
                    i = 0
                env.step(acts[i])
                i += 1
                if agent == "attacker":  # the world stepped
                    world_steps += 1
                    ev = env.unwrapped.infos["attacker"]["event"]
                    if ev:
                        events[cone_env.EVENT_NAMES[ev]] += 1
                    if env.unwrapped.truncations.get("attacker", False):
                        events["truncated"] += 1
            steps += 1
            if marks and steps >= marks[0]:
                marks.pop(0)
                label = "warm" if len(rows) == 1 else f"{100 * steps / args.env_steps:.0f}%"
                rows.append(sample("aec", label, steps, t0, traced))
            if steps >= args.env_steps:
                break
    wall = time.perf_counter() - t0
    env.close()
    return {
        "rows": rows,
        "summary": {
            "env_step_calls": steps,
            "world_steps": world_steps,
            "episodes": episodes,
            "events": events,
            "wall_s": wall,
            "env_step_calls_per_s": steps / wall,
        },
    }


def phase_evaluator(args: argparse.Namespace, traced: bool) -> dict[str, Any]:
    from cone_env.evaluate import evaluate
    from cone_env.params import GameParams

    params = GameParams()
    t0 = time.perf_counter()
    rows = [sample("evaluator", "start", 0, t0, traced)]
    steps = captures = engagements = 0
    n = args.eval_runs
    marks = set(_marks(n, args.checkpoints))
    for run in range(1, n + 1):
        res = evaluate(
            "analytic",
            "analytic",
            params,
            trials=args.eval_trials,
            attackers=args.eval_attackers,
            seed=args.seed + run,
        )
        steps += res.env_steps
        captures += res.counts["captures"]
        engagements += res.outcomes.size
        del res
        if run in marks:
            label = "warm" if len(rows) == 1 else f"run {run}"
            rows.append(sample("evaluator", label, steps, t0, traced))
    wall = time.perf_counter() - t0
    return {
        "rows": rows,
        "summary": {
            "runs": n,
            "trials_per_run": args.eval_trials,
            "attackers_per_trial": args.eval_attackers,
            "env_steps": steps,
            "capture_pct": 100.0 * captures / max(engagements, 1),
            "wall_s": wall,
            "env_steps_per_s": steps / wall,
        },
    }


PHASES: dict[str, Callable[[argparse.Namespace, bool], dict[str, Any]]] = {
    "aec": phase_aec,
    "evaluator": phase_evaluator,
}


# ------------------------------------------------------------------------- output
def _table(rows: list[dict[str, Any]], traced: bool) -> str:
    head = ["phase", "at", "steps", "elapsed s", "RSS MiB", "HWM MiB"]
    if traced:
        head += ["traced MiB", "traced peak MiB"]
    lines = [head]
    for r in rows:
        line = [
            r["phase"],
            r["at"],
            f"{r['steps']:,}",
            f"{r['elapsed_s']:.1f}",
            f"{r['rss_mib']:.1f}",
            f"{r['hwm_mib']:.1f}",
        ]
        if traced:
            line += [f"{r['traced_mib']:.2f}", f"{r['traced_peak_mib']:.2f}"]
        lines.append(line)
    widths = [max(len(str(x[i])) for x in lines) for i in range(len(head))]
    fmt = [
        "  ".join(
            str(c).rjust(w) if j > 1 else str(c).ljust(w)
            for j, (c, w) in enumerate(zip(x, widths, strict=True))
        )
        for x in lines
    ]
    fmt.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(fmt)


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write atomically: a temporary file in the same directory, then os.replace."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(data, f, indent=2, allow_nan=True)
            f.write("\n")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


# defaults of the sizes: (full run, --quick)
SIZES = {
    "env_steps": (1_500_000, 4_000),
    "eval_runs": (12, 3),
    "eval_trials": (20, 2),
    "eval_attackers": (20, 2),
    "checkpoints": (10, 3),
}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny runs of every phase (a test)")
    ap.add_argument("--env-steps", type=int, default=None, help="AEC env.step calls (1500000)")
    ap.add_argument("--attackers", type=int, default=5, help="engagements per AEC episode")
    ap.add_argument("--max-cycles", type=int, default=2000, help="AEC truncation (world steps)")
    ap.add_argument("--eval-runs", type=int, default=None, help="repeated evaluator runs (12)")
    ap.add_argument("--eval-trials", type=int, default=None, help="default 20")
    ap.add_argument("--eval-attackers", type=int, default=None, help="default 20")
    ap.add_argument("--checkpoints", type=int, default=None, help="memory samples per phase (10)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tolerance-mib", type=float, default=1.0, help="tracemalloc growth allowed")
    ap.add_argument("--rss-tolerance-mib", type=float, default=16.0, help="RSS growth allowed")
    ap.add_argument("--no-tracemalloc", action="store_true", help="RSS only (faster)")
    ap.add_argument("--skip", nargs="*", default=[], choices=sorted(PHASES))
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = ap.parse_args(argv)
    for name, (full, quick) in SIZES.items():
        if getattr(args, name) is None:
            setattr(args, name, quick if args.quick else full)
    for name in ("env_steps", "attackers", "max_cycles", "eval_runs", "eval_trials"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1")
    if args.eval_attackers < 1 or args.checkpoints < 1:
        ap.error("--eval-attackers and --checkpoints must be >= 1")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    traced = not args.no_tracemalloc
    if traced:
        tracemalloc.start()
    t0 = time.perf_counter()
    results: dict[str, Any] = {}
    all_rows: list[dict[str, Any]] = []
    for name, fn in PHASES.items():
        if name in args.skip:
            continue
        out = fn(args, traced)
        out["verdict"] = verdict(out["rows"], args)
        results[name] = out
        all_rows += out["rows"]
    wall = time.perf_counter() - t0
    if traced:
        tracemalloc.stop()

    print(_table(all_rows, traced))
    print()
    for name, out in results.items():
        s, v = out["summary"], out["verdict"]
        print(f"{name}: " + ", ".join(f"{k}={_fmt(val)}" for k, val in s.items()))
        print(
            f"{name}: growth after warm-up: RSS {v['rss_growth_mib']:+.2f} MiB "
            f"(slope {v['rss_slope_mib_per_M']:+.3f} MiB/M steps)"
            + (
                f", tracemalloc {v['traced_growth_mib']:+.3f} MiB "
                f"(slope {v['traced_slope_mib_per_M']:+.4f} MiB/M steps)"
                if "traced_growth_mib" in v
                else ""
            )
            + f" -> {'OK' if v['ok'] else 'GROWTH'}"
        )
    ok = all(out["verdict"]["ok"] for out in results.values())
    print(f"total wall {wall:.1f} s; {'no growth beyond noise' if ok else 'MEMORY GROWTH'}")
    if args.json is not None:
        import cone_env

        write_json(
            args.json,
            {
                "command": [sys.executable, *sys.argv],
                "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
                "python": platform.python_version(),
                "numpy": np.__version__,
                "cone_env": cone_env.__version__,
                "platform": platform.platform(),
                "tracemalloc": traced,
                "wall_s": wall,
                "phases": results,
                "ok": ok,
            },
        )
        print(f"wrote {args.json}")
    return 0 if ok else 1


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:,.1f}"
    if isinstance(v, int):
        return f"{v:,}"
    return str(v)


if __name__ == "__main__":
    sys.exit(main())
