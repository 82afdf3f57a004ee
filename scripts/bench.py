"""The speed benchmark: every figure measured in one run, so ratios are trustworthy.

    python scripts/bench.py [--json results/bench.json] [--quick | --smoke] [--skip NAME ...]

Sections (``--skip`` takes their names): ``envs`` (AEC and parallel env under
pre-sampled random actions, MPE simple_tag as an outside reference when
``mpe2`` is installed), ``core`` (the batched core, the compiled kernel, at batch
1, 64, 1024, 16384),
``evaluator`` (analytic vs analytic, 100 trials x 200 arrivals in one process
and shared among one forked process per core, and the same policies through
the AEC env), ``planning`` (the analytic defender's planning
time per arrival), ``theory`` (scripts/bench_theory.py), ``sb3`` (PPO on the
batched VecEnv and on DummyVecEnv, same hyperparameters). Each figure is
printed beside its goal; wall time and the process's CPU time are both given
where the machine may be shared.

Sizes: the full run (minutes), ``--quick`` (shorter runs, about a minute: the core
292 steps a round at batch 1024) and ``--smoke`` (every section's code on tiny
workloads, one round, no batch 16384; seconds: what tests/test_bench_scripts.py
runs, its figures say that the code runs, not how fast).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import cone_env
from cone_env.core import BatchGame, trial_seeds
from cone_env.params import GameParams
from cone_env.pz_env import raw_env

Row = dict[str, Any]
SIZES = ("full", "quick", "smoke")


def _pick(size: str, full: Any, quick: Any, smoke: Any) -> Any:
    """The value of a workload knob at run size ``size`` (one of :data:`SIZES`)."""
    return {"full": full, "quick": quick, "smoke": smoke}[size]


# the sibling benchmark module bench_theory
sys.path.insert(0, str(Path(__file__).resolve().parent))


def _row(name: str, value: float, unit: str, goal: str = "", **extra: Any) -> Row:
    return {"quantity": name, "value": float(value), "unit": unit, "goal": goal, **extra}


def _timed(fn: Callable[[], Any]) -> tuple[float, float, Any]:
    """(wall s, CPU s of this process, result)."""
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - w0, time.process_time() - c0, out


def _rounds_row(
    name: str,
    values: list[float],
    unit: str,
    goal: str,
    cpu: list[float] | None = None,
    **extra: Any,
) -> Row:
    """A figure measured in several rounds: the median, with every round kept (and the
    median CPU rate, for rates)."""
    if cpu is not None:
        extra["cpu_rate"] = statistics.median(cpu)
    return _row(name, statistics.median(values), unit, goal, rounds=values, **extra)


# ---------------------------------------------------------------- environments
def _env_actions(n_joint: int) -> np.ndarray:
    """Pre-sampled random actions, ``(n_joint + 1, 2 agents, 2)`` float32."""
    return np.random.default_rng(0).uniform(-1, 1, (n_joint + 1, 2, 2)).astype(np.float32)


def aec_rate(n_joint: int, make: Callable[[], Any] = cone_env.env) -> tuple[float, float, int]:
    """(wall s, CPU s, joint steps) of ``make()`` (default ``cone_env.env()``, with
    PettingZoo's wrappers) under pre-sampled random actions, finished episodes reset
    (also used by scripts/bench_versus.py)."""
    acts = _env_actions(n_joint)
    warm = make()  # the kernel's compiled code loads on the first step: not timed
    warm.reset(seed=0)
    warm.step(acts[0, 0])

    def aec() -> int:
        env = make()
        env.reset(seed=0)
        i = 0
        for _ in env.agent_iter(2 * n_joint):
            _, _, term, trunc, _ = env.last()
            env.step(None if (term or trunc) else acts[i // 2, i % 2])
            i += 1
            if not env.agents:
                env.reset()
        return i // 2

    return _timed(aec)


def bench_envs(size: str) -> list[Row]:
    """The AEC and the parallel env, alternating for three rounds (medians; every
    round in the JSON)."""
    rows = []
    n_joint = _pick(size, 100_000, 20_000, 500)
    acts = _env_actions(n_joint)

    def par() -> int:
        env = cone_env.parallel_env()
        env.reset(seed=0)
        for i in range(n_joint):
            if not env.agents:
                env.reset()
            env.step({"defender": acts[i, 0], "attacker": acts[i, 1]})
        return n_joint

    game = BatchGame(GameParams(), 1)
    game.reset(0)
    cmd = acts.astype(np.float64)

    def game_only() -> int:  # what the AEC env asks of the game per joint step
        for i in range(n_joint):
            if game.done[0]:
                game.reset(None)
            game.step(cmd[i, 0:1], cmd[i, 1:2])
            game.observe()
        return n_joint

    aec: list[tuple[float, float]] = []
    raw: list[tuple[float, float]] = []
    parallel: list[tuple[float, float]] = []
    alone: list[tuple[float, float]] = []
    for _ in range(_pick(size, 3, 3, 1)):
        for out, run in (
            (aec, lambda: aec_rate(n_joint)),
            (raw, lambda: aec_rate(n_joint, raw_env)),
            (parallel, lambda: _timed(par)),
            (alone, lambda: _timed(game_only)),
        ):
            wall, cpu, steps = run()
            out.append((steps / wall, steps / cpu))
    for name, goal, rates in (
        ("AEC env cone_env.env(), joint steps/s", ">= 60,000 (issue 21)", aec),
        ("AEC env without PettingZoo's wrappers (raw_env), joint steps/s", "", raw),
        ("parallel env, joint steps/s", "> AEC", parallel),
        ("the game alone: a batch-1 step and observation, per s", "", alone),
    ):
        rows.append(
            _rounds_row(name, [r for r, _ in rates], "steps/s", goal, [c for _, c in rates])
        )
    simple_tag = _mpe_simple_tag()
    if simple_tag is None:
        rows.append(
            _row("MPE simple_tag (mpe2 not installed)", float("nan"), "steps/s", "reference")
        )
    else:
        n = n_joint // 10
        name = simple_tag.__name__.rpartition(".")[2]

        def mpe() -> int:
            env = simple_tag.parallel_env(continuous_actions=True)
            env.reset(seed=0)
            for _ in range(n):
                if not env.agents:
                    env.reset()
                env.step({a: env.action_space(a).sample() for a in env.agents})
            return n

        wall, cpu, steps = _timed(mpe)
        rows.append(
            _row(
                f"MPE {name} parallel env (reference), joint steps/s",
                steps / wall,
                "steps/s",
                "reference",
                cpu_rate=steps / cpu,
            )
        )
    return rows


def _mpe_simple_tag() -> Any:
    """mpe2's simple_tag module, the newest version the installed mpe2 has (mpe2 1.2
    has simple_tag_v4 only; asking for v3 alone read as "mpe2 not installed"), or None."""
    import importlib

    for version in ("v4", "v3"):
        try:
            return importlib.import_module(f"mpe2.simple_tag_{version}")
        except ImportError:
            continue
    return None


# ------------------------------------------------------------------------ core
def core_rate(p: GameParams, b: int, budget: float) -> tuple[float, float, int]:
    """(wall s, CPU s, env-steps) of the batched core at batch ``b`` under pre-sampled
    random actions, finished games reset (also used by scripts/bench_versus.py)."""
    warm = BatchGame(p, 1)  # a compiled core loads its code on the first step: not timed
    warm.reset(0)
    warm.step(np.zeros((1, 2)), np.zeros((1, 2)))
    game = BatchGame(p, b)
    game.reset(trial_seeds(0, b))
    acts = np.random.default_rng(1).uniform(-1, 1, (64, 2, b, 2))
    n = max(int(budget // b), 50)

    def run() -> int:
        for i in range(n):
            if game.done.any():
                game.reset([None] * int(game.done.sum()), game.done)
            game.step(acts[i % 64, 0], acts[i % 64, 1])
        return n * b

    return _timed(run)


def bench_core(size: str) -> list[Row]:
    """The core (the compiled kernel behind ``BatchGame``) at each batch size; at 1024
    and 16384 five rounds, reported as medians with every round in the JSON: this VM's
    speed drifts within seconds."""
    rows = []
    p = GameParams()
    budget = _pick(size, 3e6, 3e5, 5e3)  # env-steps per batch size and round
    # (smoke: no 16384, whose reset alone takes seconds; 1024 runs the same code)
    for b in (1, 64, 1024) if size == "smoke" else (1, 64, 1024, 16384):
        rates, cpu_rates = [], []
        for _ in range(5 if b >= 1024 and size != "smoke" else 1):
            wall, cpu, steps = core_rate(p, b, budget)
            rates.append(steps / wall)
            cpu_rates.append(steps / cpu)
        goal = {1024: ">= 3x the numpy core (bench_versus.py)"}.get(b, "")
        rows.append(
            _rounds_row(f"batched core, batch {b}, env-steps/s", rates, "steps/s", goal, cpu_rates)
        )
    rows.append(_row("batched core, batch 1, one BatchGame.step (best of 5 x 20,000 calls)",
                     step_alone_us(_pick(size, 20_000, 20_000, 200)), "us", "<= 3 us (issue 21)"))
    return rows


def step_alone_us(n: int) -> float:
    """Microseconds of one ``BatchGame.step`` at batch 1, with nothing around it (float64
    commands of the right shape; both hold still, so an engagement ends only by timeout),
    the best of five runs of ``n`` calls."""
    game = BatchGame(GameParams(num_attackers=1000), 1)
    game.reset(0)
    u_d, u_a = np.zeros((1, 2)), np.zeros((1, 2))
    game.step(u_d, u_a)
    best = math.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            game.step(u_d, u_a)
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


# ------------------------------------------------------------------- evaluator
def bench_evaluator(size: str) -> list[Row]:
    from cone_env.evaluate import evaluate
    from cone_env.registry import make_policy

    rows = []
    trials, arrivals = _pick(size, (100, 200), (100, 20), (8, 2))
    evaluate("analytic", "analytic", trials=2, attackers=2)  # build the theory tables
    results: dict[int | str, Any] = {}
    walls: dict[int | str, list[float]] = {1: [], "auto": []}
    # one process, then the trials shared among one forked process per core (the
    # default of cone-eval run), alternating for three rounds; the result is the same
    # bit for bit
    for _ in range(_pick(size, 3, 1, 1)):
        for workers in (1, "auto"):
            wall, _, res = _timed(
                lambda w=workers: evaluate(
                    "analytic", "analytic", trials=trials, attackers=arrivals, seed=0, workers=w
                )
            )
            results[workers] = res
            walls[workers].append(wall)
    for workers in (1, "auto"):
        res = results[workers]
        wall = statistics.median(walls[workers])
        label = "1 process" if workers == 1 else f"{res.workers} worker processes"
        rows.append(
            _rounds_row(
                f"evaluator analytic vs analytic, {trials} x {arrivals}, {label}, wall time",
                walls[workers],
                "s",
                "< 10 s" if size == "full" and workers != 1 else "",
                capture_pct=res.summary()[0],
                workers=res.workers,
            )
        )
        rows.append(
            _row(
                f"evaluator analytic vs analytic, {label}, env-steps/s (median round)",
                res.env_steps / wall,
                "steps/s",
                "",
                us_per_env_step=1e6 * wall / res.env_steps,
            )
        )
    one, many = results[1], results["auto"]
    if not (
        np.array_equal(one.outcomes, many.outcomes)
        and np.array_equal(one.event_points, many.event_points)
        and one.env_steps == many.env_steps
    ):
        raise AssertionError("the worker processes changed the result")
    rows += _evaluator_parts(trials, 50 if size == "full" else arrivals)
    # the same policies through the AEC env, one game at a time
    p = GameParams(num_attackers=_pick(size, 10, 3, 1))
    pol = {r: make_policy("analytic", r, p) for r in ("defender", "attacker")}
    for q in pol.values():
        q.reset(1, [0])
    env = cone_env.env(params=p)

    def aec() -> int:
        env.reset(seed=0)
        n = 0
        for agent in env.agent_iter():
            obs, _, term, trunc, _ = env.last()
            env.step(None if (term or trunc) else pol[agent].act(obs[None])[0])
            n += 1
        return n // 2

    wall2, _, steps2 = _timed(aec)
    rows.append(
        _row(
            "analytic vs analytic through the AEC env, env-steps/s",
            steps2 / wall2,
            "steps/s",
            "",
            us_per_env_step=1e6 * wall2 / steps2,
        )
    )
    return rows


def _evaluator_parts(trials: int, arrivals: int) -> list[Row]:
    """Where an evaluator step goes: the real ``evaluate`` run with timers wrapped round
    the core's ``observe`` and ``step`` and each policy's ``act`` (planning is timed by
    the defender itself)."""
    from cone_env.agents import AnalyticAttacker, AnalyticDefender

    from cone_env.evaluate import evaluate

    p = GameParams(num_attackers=arrivals)
    pol_d, pol_a = AnalyticDefender(p), AnalyticAttacker(p)
    spent = {"observe": 0.0, "step": 0.0, "defender": 0.0, "attacker": 0.0}
    calls = {"step": 0}

    def timing(fn: Callable[..., Any], key: str) -> Callable[..., Any]:
        def wrapped(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            out = fn(*args, **kwargs)
            spent[key] += time.perf_counter() - t0
            calls[key] = calls.get(key, 0) + 1
            return out

        return wrapped

    patched = {"observe": BatchGame.observe, "step": BatchGame.step}
    try:
        BatchGame.observe = timing(patched["observe"], "observe")  # type: ignore[method-assign]
        BatchGame.step = timing(patched["step"], "step")  # type: ignore[method-assign]
        pol_d.act = timing(pol_d.act, "defender")  # type: ignore[method-assign]
        pol_a.act = timing(pol_a.act, "attacker")  # type: ignore[method-assign]
        evaluate(pol_d, pol_a, params=p, trials=trials, seed=0)
    finally:
        BatchGame.observe, BatchGame.step = patched["observe"], patched["step"]  # type: ignore[method-assign]
    n = calls["step"]
    plan = pol_d.planning_time_s
    parts = {
        "core step": spent["step"],
        "observations": spent["observe"],
        "defender act without planning": spent["defender"] - plan,
        "defender planning": plan,
        "attacker act": spent["attacker"],
    }
    return [
        _row(
            f"evaluator {trials} x {arrivals}, per lock-step step: {name}",
            1e6 * t / n,
            "us",
            "",
            steps=n,
        )
        for name, t in parts.items()
    ]


# -------------------------------------------------------------------- planning
def bench_planning(size: str) -> list[Row]:
    from cone_env.agents import AnalyticDefender

    from cone_env.theory import stackelberg_full, stackelberg_simplified

    p = GameParams()
    rng = np.random.default_rng(0)
    rows = []
    n = 100
    r = rng.uniform(0, p.capture_cone_radius, n)
    th = rng.uniform(-p.phi, p.phi, n)
    xd = np.stack((r * np.cos(th), r * np.sin(th)), axis=-1)
    ta = rng.uniform(-p.phi, p.phi, n)
    kw = {"unsensed": True, "refine": False, "tau_step": p.dt}  # what the defender calls
    stackelberg_simplified(p, xd, ta, **kw)
    for b in (100, 1):
        reps = 1 if size == "smoke" else 20 if b == 100 else 3
        wall, _, _ = _timed(
            lambda b=b, reps=reps: [
                stackelberg_simplified(p, xd[i : i + b], ta[i : i + b], **kw)
                for _ in range(reps)
                for i in range(0, n, b)
            ]
        )
        rows.append(
            _row(
                f"defender planning (eq. stackelberg2), batch {b}, per arrival",
                1e3 * wall / (reps * n),
                "ms",
                "< 1 ms (batch)" if b > 1 else "",
            )
        )
    m = _pick(size, 20, 5, 2)
    wall, _, _ = _timed(lambda: stackelberg_full(p, xd[:m], ta[:m], tau_step=p.dt))
    rows.append(
        _row(
            "defender planning, full search (eq. stackelberg), per arrival",
            1e3 * wall / m,
            "ms",
            "slow by design",
        )
    )
    # as the defender experiences it inside the evaluator (rows arrive one or two per step)
    from cone_env.evaluate import evaluate

    d = AnalyticDefender(p)
    trials, arrivals = _pick(size, (100, 20), (100, 5), (10, 2))
    evaluate(d, "analytic", trials=trials, attackers=arrivals, seed=0)
    rows.append(
        _row(
            "defender planning inside the evaluator (batch = arrivals per step)",
            d.planning_ms_per_arrival(),
            "ms",
            "",
            plans=d.plans,
        )
    )
    return rows


# ----------------------------------------------------------------------- theory
def bench_theory_section(size: str) -> list[Row]:
    import bench_theory

    # (--quick keeps the full theory figures, as before --smoke existed)
    return [_row(n, v, u, g) for n, v, u, g in bench_theory.measure(quick=size == "smoke")]


# -------------------------------------------------------------------------- sb3
def bench_sb3(size: str) -> list[Row]:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from cone_env.gym_env import DefenderEnv
    from cone_env.vec_env import ConeVecEnv

    torch.set_num_threads(1)
    n_envs, steps = _pick(size, (16, 65_536), (16, 8_192), (4, 256))
    small = size == "smoke"  # (one short rollout and one epoch of updates)
    kw = {
        "n_steps": 32 if small else 256,
        "batch_size": 64 if small else 1024,
        "n_epochs": 1 if small else 4,
        "verbose": 0,
        "seed": 0,
        "device": "cpu",
        "policy_kwargs": {"net_arch": [64, 64]},
    }
    p = {"num_attackers": 5}
    rows = []
    for name, make in (
        ("ConeVecEnv (batched core)", lambda: ConeVecEnv(n_envs, "defender", "analytic", **p)),
        (
            "DummyVecEnv of DefenderEnv",
            lambda: DummyVecEnv(
                [lambda: DefenderEnv(opponent="analytic", **p) for _ in range(n_envs)]
            ),
        ),
    ):
        venv = make()
        model = PPO("MlpPolicy", venv, **kw)
        wall, cpu, _ = _timed(lambda model=model: model.learn(steps))
        rows.append(
            _row(
                f"SB3 PPO on {name}, {n_envs} envs, env-steps/s",
                steps / wall,
                "steps/s",
                "",
                cpu_rate=steps / cpu,
            )
        )
    return rows


SECTIONS: dict[str, Callable[[str], list[Row]]] = {
    "envs": bench_envs,
    "core": bench_core,
    "evaluator": bench_evaluator,
    "planning": bench_planning,
    "theory": bench_theory_section,
    "sb3": bench_sb3,
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    size = ap.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="smaller runs (about a minute)")
    size.add_argument(
        "--smoke", action="store_true", help="tiny runs of every section (a test, seconds)"
    )
    ap.add_argument(
        "--skip", nargs="*", default=[], choices=list(SECTIONS), help="sections to skip"
    )
    args = ap.parse_args(argv)
    run_size = "smoke" if args.smoke else "quick" if args.quick else "full"
    rows: list[Row] = []
    load0 = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    for name, fn in SECTIONS.items():
        if name in args.skip:
            continue
        print(f"[{name}]", file=sys.stderr, flush=True)
        for r in fn(run_size):
            r["section"] = name
            rows.append(r)
            # (rates measured in rounds: the best round too, what the code does when the
            # VM is not slowed down, as timeit reports its best)
            rounds = r.get("rounds", [])
            pick = min if r["unit"] == "s" else max
            best = f"  (best of {len(rounds)}: {pick(rounds):,.4g})" if len(rounds) > 1 else ""
            print(
                f"  {r['quantity']:<72} {r['value']:>14,.4g} {r['unit']:<8} {r['goal']}{best}",
                flush=True,
            )
    meta = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "cone_env": cone_env.__version__,
        "cpus": os.cpu_count(),
        "load_average_at_start": load0,
        "quick": args.quick,
        "size": run_size,
        "command": " ".join(["python", "scripts/bench.py", *(argv or sys.argv[1:])]),
    }
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.json.with_suffix(".tmp")
        tmp.write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
        os.replace(tmp, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
