"""Imitation of a scripted policy: behaviour cloning (BC) and DAgger on the batched VecEnv.

    python scripts/imitate.py --role defender --expert analytic --opponent analytic \
        --algo dagger --rounds 8 --out runs/dagger_defender

Round 0 rolls out the expert (BC's data); round i >= 1 rolls out a mixture that
plays the expert's command with probability ``beta ** i`` and the learner's
otherwise, and the expert labels every state visited (DAgger, Ross, Gordon &
Bagnell 2011). All data are kept; the network is trained on the aggregate after
every round, warm-started from the previous round, and evaluated in the paper's
game (``--eval-trials`` x ``--eval-attackers`` against ``--opponent``, seeds
``--eval-seed``). The best round's network is ``DIR/model.npz``, a policy file
(:mod:`cone_env.baselines.policy_file`: arrays and JSON, nothing executed on load) that
``cone-eval`` and ``make_policy`` read.

The defender's expert labels in closed loop (``AnalyticDefender(closed_loop=True)``:
it re-aims its approach from the learner's position every step). The loss fits a
command's direction (1 - cosine) and speed (squared error) separately, with
full-speed labels raised to speed 1.05: any command of norm > 1 is full speed, and
squared error on the vector averages conflicting labels into slower-than-full
pursuit, which loses captures. The inputs leave out the observation's column 6
(attackers remaining / num_attackers), whose scale is the training episode's
length; they are standardised inside the model.

Why not the ``imitation`` package: its release 1.0.1 pins gymnasium~=0.29 and
stable-baselines3~=2.2.1, and PettingZoo >= 1.25 needs gymnasium >= 1.0.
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

import numpy as np
import torch
from cone_env.baselines.policy_file import (
    FEATURE_SETS,
    Featurizer,
    MLPPolicy,
    layers_from_linear,
    save_policy_file,
)
from torch import nn

from cone_env.cli import positive_int
from cone_env.diagnostics import PHASES, phase_row
from cone_env.evaluate import evaluate
from cone_env.params import GameParams
from cone_env.policy import ROLES, Policy, radial_until_sensed
from cone_env.registry import make_policy
from cone_env.vec_env import ConeVecEnv

FULL_SPEED_TARGET = 1.05


def make_expert(spec: str, role: str, params: GameParams) -> Policy:
    """The labeller: the analytic defender re-aims in closed loop; anything else as named."""
    if spec == "analytic" and role == "defender":
        from cone_env.agents import AnalyticDefender

        return AnalyticDefender(params, closed_loop=True)
    return make_policy(spec, role, params)


def command_loss(pred: torch.Tensor, label: torch.Tensor) -> torch.Tensor:
    """Direction (1 - cos) plus speed (squared error, full-speed labels at 1.05)."""
    ln = label.norm(dim=1)
    pn = pred.norm(dim=1)
    speed = torch.where(ln >= 0.999, torch.full_like(ln, FULL_SPEED_TARGET), ln)
    cos = (pred * label).sum(dim=1) / (pn * ln + 1e-8)
    direction = torch.where(ln > 1e-6, 1.0 - cos, torch.zeros_like(ln))
    return (direction + (pn - speed) ** 2).mean()


def build_net(k: int, hidden: Sequence[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(k, h), nn.Tanh()]
        k = h
    layers.append(nn.Linear(k, 2))
    return nn.Sequential(*layers)


def to_policy(
    net: nn.Sequential, mean: np.ndarray, std: np.ndarray, params: GameParams, role: str,
    feature_set: str, radial: bool,
) -> MLPPolicy:
    layers = layers_from_linear(m for m in net if isinstance(m, nn.Linear))
    return MLPPolicy(params, role, layers, mean, std, feature_set, radial)


def rollout(
    env: ConeVecEnv, expert: Policy, learner: MLPPolicy | None, feat: Featurizer, beta: float,
    steps: int, rng: np.random.Generator, obs: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``steps`` steps of every env; returns (observations, model inputs, expert labels,
    last observations). ``feat`` follows the stream across rounds (its memory)."""
    os_, xs, ys = [], [], []
    n = env.num_envs
    for _ in range(steps):
        label = expert.act(obs)
        x = feat(obs)
        os_.append(obs.copy())
        xs.append(x)
        ys.append(label.copy())
        act = label
        if learner is not None and beta < 1.0:
            mine = learner.forward(x)
            if learner.radial_until_sensed:
                mine = radial_until_sensed(obs, mine)
            use_expert = rng.random(n) < beta
            act = np.where(use_expert[:, None], label, mine)
        n2 = np.sqrt(np.sum(act * act, axis=1, keepdims=True))
        act = np.where(n2 > 1.0, act / np.maximum(n2, 1e-300), act)  # as the game scales it
        obs, _, _, _ = env.step(act.astype(np.float32))
    return np.concatenate(os_), np.concatenate(xs), np.concatenate(ys), obs


def train_epochs(
    net: nn.Sequential, opt: torch.optim.Optimizer, x: torch.Tensor, y: torch.Tensor,
    epochs: int, batch: int, gen: torch.Generator,
) -> float:
    last = float("nan")
    for _ in range(epochs):
        perm = torch.randperm(len(x), generator=gen)
        total, count = 0.0, 0
        for i in range(0, len(x), batch):
            idx = perm[i : i + batch]
            loss = command_loss(net(x[idx]), y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
            count += len(idx)
        last = total / count
    return last


def imitate(args: argparse.Namespace, argv: Sequence[str]) -> dict[str, Any]:
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with (out / "command.txt").open("a") as f:
        f.write("python scripts/imitate.py " + " ".join(argv) + "\n")
    role = args.role
    other = ROLES[1 - ROLES.index(role)]
    params = GameParams()
    train_params = params.replace(num_attackers=args.train_attackers)
    radial = role == "attacker"  # learned attackers stay in the paper's class
    env = ConeVecEnv(args.n_envs, role, args.opponent, train_params)
    env.seed(args.seed)
    obs = env.reset()
    expert = make_expert(args.expert, role, train_params)
    expert.reset(args.n_envs)
    feat = Featurizer(params, args.features)
    feat.reset(args.n_envs)
    rng = np.random.default_rng(args.seed)
    gen = torch.Generator().manual_seed(args.seed)
    rounds = 1 if args.algo == "bc" else args.rounds
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    net: nn.Sequential | None = None
    opt: torch.optim.Optimizer | None = None
    mean = std = None
    learner: MLPPolicy | None = None
    best: tuple[float, int] | None = None
    sign = 1.0 if role == "defender" else -1.0
    log_path = out / "evaluations.csv"
    fields = ["round", "beta", "samples", "loss", "capture_pct", "ci_low", "ci_high",
              "captures", "breaches", "evasions", "timeouts", "wall_s", *PHASES]
    with log_path.open("w", newline="") as f:
        csv.writer(f).writerow(fields)
    t_start = time.perf_counter()
    for rnd in range(rounds):
        beta = args.beta**rnd
        obs_r, x_r, lab_r, obs = rollout(
            env, expert, learner, feat, beta, args.steps_per_round, rng, obs
        )
        if role == "attacker":  # only the sensed states are the learner's to play
            keep = obs_r[:, 4] > 0.5
            x_r, lab_r = x_r[keep], lab_r[keep]
        xs.append(x_r.astype(np.float32))
        ys.append(lab_r.astype(np.float32))
        x_all = np.concatenate(xs)
        y_all = np.concatenate(ys)
        if mean is None:
            mean = x_all.astype(np.float64).mean(axis=0)
            std = np.maximum(x_all.astype(np.float64).std(axis=0), 1e-6)
        if net is None:
            net = build_net(x_all.shape[1], args.hidden)
            opt = torch.optim.Adam(net.parameters(), lr=args.lr)
        assert opt is not None and std is not None
        x_t = torch.from_numpy(((x_all - mean) / std).astype(np.float32))
        y_t = torch.from_numpy(y_all)
        epochs = args.epochs_first if rnd == 0 else args.epochs
        loss = train_epochs(net, opt, x_t, y_t, epochs, args.batch, gen)
        learner = to_policy(net, mean, std, params, role, args.features, radial)
        if role == "defender":
            res = evaluate(learner, args.opponent, params, trials=args.eval_trials,
                           attackers=args.eval_attackers, seed=args.eval_seed)
        else:
            res = evaluate(args.opponent, learner, params, trials=args.eval_trials,
                           attackers=args.eval_attackers, seed=args.eval_seed)
        pct, (lo, hi) = res.summary()
        c = res.counts
        row = [rnd, beta, len(x_all), loss, pct, lo, hi, c["captures"], c["breaches"],
               c["evasions"], c["timeouts"], time.perf_counter() - t_start, *phase_row(res)]
        with log_path.open("a", newline="") as f:
            csv.writer(f).writerow(row)
        print(f"round {rnd}: beta {beta:.3f} samples {len(x_all)} loss {loss:.4f} "
              f"capture {pct:.2f}% [{lo:.2f}, {hi:.2f}] ({row[11]:.0f} s)", flush=True)
        meta = {
            "kind": "mlp", "role": role, "name": f"{args.algo}-{role}",
            "features": args.features, "radial_until_sensed": radial,
            "command": "python scripts/imitate.py " + " ".join(argv), "round": rnd,
            "expert": args.expert, "opponent": args.opponent,
            "eval": {"capture_pct": pct, "ci": [lo, hi], "trials": args.eval_trials,
                     "attackers": args.eval_attackers, "seed": args.eval_seed},
        }
        save_policy_file(out / f"round_{rnd}.npz", meta, learner.arrays())
        if best is None or sign * pct > sign * best[0]:
            best = (pct, rnd)
            save_policy_file(out / "model.npz", meta, learner.arrays())
    assert best is not None
    run = {"best_round": best[1], "best_capture_pct": best[0], "rounds": rounds,
           "wall_s": time.perf_counter() - t_start, "other": other}
    (out / "run.json").write_text(json.dumps(run, indent=2) + "\n")
    return run


def make_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--role", choices=ROLES, default="defender")
    ap.add_argument("--algo", choices=("bc", "dagger"), default="dagger")
    ap.add_argument("--expert", default="analytic", help="policy spec of the labeller")
    ap.add_argument("--opponent", default="analytic", help="policy spec of the other role")
    ap.add_argument("--rounds", type=positive_int, default=8)
    ap.add_argument("--beta", type=float, default=0.5, help="expert share in round i: beta**i")
    ap.add_argument("--n-envs", type=positive_int, default=256)
    ap.add_argument("--steps-per-round", type=positive_int, default=1000)
    ap.add_argument("--train-attackers", type=positive_int, default=10)
    ap.add_argument("--features", choices=FEATURE_SETS, default="memory")
    ap.add_argument("--hidden", type=int, nargs="+", default=[256, 256])
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--batch", type=positive_int, default=4096)
    ap.add_argument("--epochs", type=positive_int, default=3)
    ap.add_argument("--epochs-first", type=positive_int, default=10)
    ap.add_argument("--eval-trials", type=positive_int, default=20)
    ap.add_argument("--eval-attackers", type=positive_int, default=200)
    ap.add_argument("--eval-seed", type=int, default=1, help="selection seeds (report on 0)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=positive_int, default=1)
    ap.add_argument("--out", required=True)
    return ap


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = make_parser().parse_args(argv)
    if not 0.0 <= args.beta <= 1.0:
        raise ValueError(f"--beta must be in [0, 1], got {args.beta}")
    return imitate(args, argv)


if __name__ == "__main__":
    main()
