"""Gradient-free best response: CMA-ES over a parametrised strategy family.

    python scripts/search_cma.py --role defender --family intercept --opponent analytic \
        --generations 30 --out runs/cma_defender

Every candidate of a generation plays the same ``--trials`` x ``--attackers`` games
(seeds from ``--seed``, common random numbers, so candidates are compared on equal
terms); the objective is the capture percentage (maximised by a defender,
minimised by an attacker). CMA-ES is the ``cma`` package's (Hansen). After the
search, CMA-ES's mean (its estimate of the optimum, less noisy than the best
sample) is written as ``DIR/model.npz``, a policy file of kind ``parametric``
(:mod:`cone_env.baselines.policy_file`). ``DIR/evaluations.csv`` holds one row per
generation; report figures with ``cone-eval run`` on other seeds.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cma
import numpy as np
from cone_env.baselines.parametric import FAMILIES, make_parametric
from cone_env.baselines.policy_file import save_policy_file

from cone_env.cli import positive_int
from cone_env.cli.args import add_game_flags, game_params
from cone_env.evaluate import evaluate
from cone_env.params import GameParams
from cone_env.policy import ROLES


def capture_pct(
    family: str, role: str, theta: np.ndarray, opponent: str, params: GameParams,
    trials: int, attackers: int, seed: int,
) -> float:
    pol = make_parametric(family, params, role, theta)
    d, a = (pol, opponent) if role == "defender" else (opponent, pol)
    return evaluate(d, a, params, trials=trials, attackers=attackers, seed=seed).summary()[0]


def search(args: argparse.Namespace, argv: Sequence[str]) -> dict[str, Any]:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    command = "python scripts/search_cma.py " + " ".join(argv)
    with (out / "command.txt").open("a") as f:
        f.write(command + "\n")
    cls = FAMILIES[args.family]
    if args.role not in cls.roles:
        raise ValueError(f"--family {args.family} plays {cls.roles[0]}, not {args.role}")
    params = game_params(args)  # the paper's game unless flags say otherwise
    sign = -1.0 if args.role == "defender" else 1.0  # cma minimises
    x0 = list(cls.x0)
    es = cma.CMAEvolutionStrategy(
        x0, args.sigma0 or cls.sigma0,
        {
            "popsize": args.popsize,
            "seed": args.seed + 1,
            "verbose": -9,
            "maxiter": args.generations,
            "CMA_stds": list(cls.stds),
        },
    )
    log = out / "evaluations.csv"
    with log.open("w", newline="") as f:
        csv.writer(f).writerow(
            ["generation", "evaluations", "best_pct", "median_pct", "sigma", "mean_theta",
             "best_theta", "wall_s"]
        )
    t0 = time.perf_counter()
    gen = 0
    best_ever: tuple[float, np.ndarray] | None = None
    while not es.stop():
        xs = es.ask()
        pcts = [
            capture_pct(args.family, args.role, np.asarray(x), args.opponent, params,
                        args.trials, args.attackers, args.seed)
            for x in xs
        ]
        es.tell(xs, [sign * p for p in pcts])
        i = int(np.argmin([sign * p for p in pcts]))
        best = pcts[i]
        if best_ever is None or sign * best < sign * best_ever[0]:
            best_ever = (best, np.asarray(xs[i], dtype=np.float64))
        row = [gen, es.countevals, best, float(np.median(pcts)), es.sigma,
               json.dumps([round(v, 5) for v in es.mean.tolist()]),
               json.dumps([round(float(v), 5) for v in xs[i]]), time.perf_counter() - t0]
        with log.open("a", newline="") as f:
            csv.writer(f).writerow(row)
        print(f"gen {gen}: best {best:.2f}% median {row[3]:.2f}% sigma {es.sigma:.3f} "
              f"({row[-1]:.0f} s)", flush=True)
        gen += 1
    # the final choice between CMA-ES's mean and the best sample, on games the search
    # never saw (a best sample is partly luck of the search's seeds)
    assert best_ever is not None
    finalists = {"mean": np.asarray(es.mean, dtype=np.float64), "best": best_ever[1]}
    check = {k: capture_pct(args.family, args.role, v, args.opponent, params,
                            args.check_trials, args.attackers, args.check_seed)
             for k, v in finalists.items()}
    choice = min(check, key=lambda k: sign * check[k])
    theta = finalists[choice]
    print(f"check on seed {args.check_seed}: {check}; keeping {choice}", flush=True)
    meta = {
        "kind": "parametric", "role": args.role, "family": args.family,
        "name": f"cma-{args.family}", "command": command, "opponent": args.opponent,
        "search": {"trials": args.trials, "attackers": args.attackers, "seed": args.seed,
                   "generations": gen, "evaluations": es.countevals, "kept": choice,
                   "check": {"capture_pct": check, "trials": args.check_trials,
                             "attackers": args.attackers, "seed": args.check_seed}},
    }
    save_policy_file(out / "model.npz", meta, {"theta": theta})
    run = {"theta": theta.tolist(), "kept": choice, "check_capture_pct": check,
           "generations": gen,
           "evaluations": es.countevals, "wall_s": time.perf_counter() - t0}
    (out / "run.json").write_text(json.dumps(run, indent=2) + "\n")
    return run


def make_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--role", choices=ROLES, default="defender")
    ap.add_argument("--family", choices=sorted(FAMILIES), default="intercept")
    ap.add_argument("--opponent", default="analytic")
    ap.add_argument("--generations", type=positive_int, default=30)
    ap.add_argument("--popsize", type=positive_int, default=10)
    ap.add_argument("--sigma0", type=float, default=None, help="default: the family's")
    ap.add_argument("--trials", type=positive_int, default=10)
    ap.add_argument("--attackers", type=positive_int, default=100)
    ap.add_argument("--seed", type=int, default=1000, help="seeds of the search's games")
    ap.add_argument("--check-seed", type=int, default=2000, help="seeds of the final check")
    ap.add_argument("--check-trials", type=positive_int, default=20)
    ap.add_argument("--out", required=True)
    add_game_flags(ap)  # e.g. a game option: --max-active 4 --arrival-times periodic
    return ap


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = make_parser().parse_args(argv)
    return search(args, argv)


if __name__ == "__main__":
    main()
