"""Training throughput: the batched ConeVecEnv against SB3's DummyVecEnv of the
Gymnasium view, same algorithm, hyperparameters, opponent, seed and step budget.

    python scripts/bench_train.py [--role defender] [--algo ppo] [--n-envs 16]
        [--timesteps 65536] [--json results/bench_train.json] [--quick]

Two figures per VecEnv: env steps per second of ``model.learn`` (rollouts and
gradient updates, what a training run pays) and of stepping the VecEnv alone with
random actions (no network). Both run with one torch thread.

``--quick``: the same runs, tiny (a smoke test, seconds; its figures mean little):
unless given, 4 envs, 128 training steps, 256 env-only steps and 2 attackers per
episode, and hyperparameters :data:`QUICK_HP` over the config's (one short rollout,
one epoch).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from train import DEFAULT_CONFIG, build_env, build_model, load_config

from cone_env.params import GameParams

# sizes: (full run, --quick) for the flags left unset
DEFAULTS = {
    "n_envs": (16, 4),
    "timesteps": (65536, 128),  # (--quick: one rollout of 32 steps x 4 envs)
    "env_steps": (65536, 256),
    "train_attackers": (10, 2),
}
# --quick: hyperparameters for a tiny run (the others stay the config's)
QUICK_HP: dict[str, dict[str, Any]] = {
    "ppo": {"n_steps": 32, "batch_size": 64, "n_epochs": 1},
    "sac": {"buffer_size": 1000, "learning_starts": 64, "batch_size": 64},
}


def _env_only(env: Any, steps: int, seed: int) -> float:
    rng = np.random.default_rng(seed)
    n = env.num_envs
    env.seed(seed)
    env.reset()
    actions = rng.uniform(-1, 1, (max(steps // n, 1), n, 2)).astype(np.float32)
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    return len(actions) * n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--role", choices=("defender", "attacker"), default="defender")
    ap.add_argument("--algo", choices=("ppo", "sac"), default="ppo")
    ap.add_argument("--opponent", default="analytic")
    ap.add_argument("--n-envs", type=int, default=None, help="default 16 (--quick: 4)")
    ap.add_argument(
        "--timesteps", type=int, default=None, help="steps of model.learn per VecEnv (65536)"
    )
    ap.add_argument(
        "--env-steps", type=int, default=None, help="steps of the env-only figure (65536)"
    )
    ap.add_argument("--train-attackers", type=int, default=None, help="default 10 (--quick: 2)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--config", default=str(DEFAULT_CONFIG))
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--quick", action="store_true", help="tiny runs (a smoke test)")
    args = ap.parse_args()
    for name, (full, quick) in DEFAULTS.items():
        if getattr(args, name) is None:
            setattr(args, name, quick if args.quick else full)
    torch.set_num_threads(1)

    hp, _ = load_config(Path(args.config), args.role, args.algo)
    if args.quick:
        hp.update(QUICK_HP[args.algo])
    params = GameParams(num_attackers=args.train_attackers)
    rows: dict[str, dict[str, float]] = {}
    for vec in ("batched", "dummy"):
        env = build_env(args.role, args.opponent, params, args.n_envs, vec=vec)
        env_sps = _env_only(env, args.env_steps, args.seed)
        env = build_env(args.role, args.opponent, params, args.n_envs, vec=vec)
        model = build_model(args.algo, env, hp, args.seed, None)
        t0 = time.perf_counter()
        model.learn(total_timesteps=args.timesteps)
        wall = time.perf_counter() - t0
        rows[vec] = {
            "train_steps_per_s": model.num_timesteps / wall,
            "train_wall_s": wall,
            "train_steps": int(model.num_timesteps),
            "env_only_steps_per_s": env_sps,
        }
        env.close()
    speedup = {
        k: rows["batched"][k] / rows["dummy"][k]
        for k in ("train_steps_per_s", "env_only_steps_per_s")
    }
    title = (
        f"{args.algo.upper()} {args.role} vs {args.opponent}, {args.n_envs} envs, "
        f"{args.train_attackers} attackers per episode, 1 torch thread"
    )
    print(title)
    print(f"{'VecEnv':<28}{'train steps/s':>15}{'env-only steps/s':>19}{'train wall [s]':>16}")
    names = {"batched": "ConeVecEnv (batched core)", "dummy": "DummyVecEnv (Gymnasium view)"}
    for vec, r in rows.items():
        print(
            f"{names[vec]:<28}{r['train_steps_per_s']:>15,.0f}{r['env_only_steps_per_s']:>19,.0f}"
            f"{r['train_wall_s']:>16.1f}"
        )
    print(
        f"{'speed-up':<28}{speedup['train_steps_per_s']:>14.1f}x"
        f"{speedup['env_only_steps_per_s']:>18.1f}x"
    )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        out = {
            "setup": vars(args) | {"json": str(args.json), "hyperparameters": hp},
            "results": rows,
            "speedup": speedup,
            "machine": {"python": platform.python_version(), "processor": platform.processor()},
        }
        args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
