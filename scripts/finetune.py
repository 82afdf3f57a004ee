"""PPO fine-tuning of an imitation policy that improves on its start instead of erasing it.

    python scripts/finetune.py --init-from runs/dagger_defender/model.npz --opponent analytic \
        --timesteps 2000000 --out runs/finetune_defender

The start is an MLP policy file (``scripts/imitate.py``). SB3's PPO trains a copy of
it on the batched VecEnv, with three guards against the collapse seen when PPO
started from a cloned policy (67% -> 0.3% in 500k steps, docs/training.md):

1. **Critic warm-up**: for ``--warmup-steps`` only the value function learns (the
   actor's parameters are frozen), so the first policy gradients use a critic
   that knows the policy rather than a random one.
2. **A KL regulariser toward the start policy**: the loss gains
   ``--kl-coef * KL(pi || pi_start)`` averaged over each minibatch (both Gaussian,
   the start's mean from the frozen start network and the learner's log-std).
   SB3's PPO has no hook for an extra loss term; it enters through the entropy
   term (``evaluate_actions`` returns ``entropy - kl_coef / ent_coef * KL``, so
   ``ent_coef * entropy_loss`` carries ``+kl_coef * KL``), and the KL is logged on
   its own as ``train/kl_start``.
3. **A small, fixed exploration noise** (``--log-std``, default -2.5): the start
   is a deterministic policy whose full-speed commands have norm ~1.05; unit noise
   would turn full-speed pursuit into slower pursuit, which loses captures.

The model inputs are the start's (``Featurizer``, the memory features included:
a VecEnv wrapper computes them from the observation stream) and are standardised
inside the policy. ``--hp key=value`` sets any PPO argument. Every ``--eval-freq``
steps the deterministic policy plays the paper's game (``--eval-trials`` x 200
arrivals against ``--opponent``) with the analytic defender's phase diagnostics
where the learner is an attacker; the best evaluation's policy is
``DIR/model.npz`` (a policy file, like the start's).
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

import gymnasium as gym
import numpy as np
import torch
from cone_env.baselines.policy_file import (
    Featurizer,
    MLPPolicy,
    layers_from_linear,
    load_policy_file,
    read_policy_file,
    save_policy_file,
)
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import VecEnvWrapper
from torch import nn

from cone_env.cli import positive_int
from cone_env.diagnostics import PHASES, phase_row
from cone_env.evaluate import evaluate
from cone_env.params import GameParams
from cone_env.vec_env import ConeVecEnv


class FeatureVecEnv(VecEnvWrapper):
    """Observations replaced by a :class:`Featurizer`'s model inputs (memory kept per env)."""

    def __init__(self, venv: ConeVecEnv, featurizer: Featurizer) -> None:
        self.featurizer = featurizer
        featurizer.reset(venv.num_envs)
        k = featurizer.size
        space = gym.spaces.Box(-np.inf, np.inf, (k,), np.float32)
        super().__init__(venv, observation_space=space)

    def reset(self) -> np.ndarray:
        self.featurizer.reset(self.venv.num_envs)
        return self.featurizer(self.venv.reset()).astype(np.float32)

    def step_wait(self) -> Any:
        obs, rew, done, infos = self.venv.step_wait()
        for i in np.flatnonzero(done):  # SB3 bootstraps truncated episodes from these
            term = infos[i]["terminal_observation"]
            infos[i]["terminal_observation"] = self.featurizer(term[None], update=False)[0]
        return self.featurizer(obs).astype(np.float32), rew, done, infos


class Standardise(BaseFeaturesExtractor):
    """``(x - mean) / std`` with the start policy's statistics (kept in the model)."""

    def __init__(self, space: gym.spaces.Box, mean: list[float], std: list[float]) -> None:
        super().__init__(space, features_dim=int(space.shape[0]))
        self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32))
        self.register_buffer("std", torch.tensor(std, dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return (obs - self.mean) / self.std


class AnchoredPolicy(ActorCriticPolicy):
    """An actor-critic whose entropy output carries a KL penalty toward a frozen start."""

    kl_scale: float = 0.0
    start_mean: nn.Module | None = None
    last_kl: float = 0.0

    def evaluate_actions(self, obs: Any, actions: torch.Tensor) -> Any:
        values, log_prob, entropy = super().evaluate_actions(obs, actions)
        if self.start_mean is None or self.kl_scale == 0.0:
            return values, log_prob, entropy
        feats = self.extract_features(obs)
        mu = self.action_net(self.mlp_extractor.forward_actor(feats))
        with torch.no_grad():
            mu0 = self.start_mean(feats)
        var = torch.exp(2.0 * self.log_std)
        # KL of two Gaussians with the same (learner's) covariance: the mean term only
        kl = (((mu - mu0) ** 2) / (2.0 * var)).sum(dim=1)
        self.last_kl = float(kl.mean().detach())
        return values, log_prob, entropy - self.kl_scale * kl


def actor_modules(policy: ActorCriticPolicy) -> list[nn.Module]:
    return [policy.mlp_extractor.policy_net, policy.action_net]


def actor_linears(policy: ActorCriticPolicy) -> list[nn.Linear]:
    """The actor's linear layers in order: the hidden ones, then the action head."""
    lin = [m for m in policy.mlp_extractor.policy_net if isinstance(m, nn.Linear)]
    return [*lin, policy.action_net]


def set_actor_trainable(policy: ActorCriticPolicy, on: bool) -> None:
    for m in actor_modules(policy):
        for prm in m.parameters():
            prm.requires_grad_(on)
    policy.log_std.requires_grad_(on)


def load_start(policy: ActorCriticPolicy, start: MLPPolicy) -> nn.Sequential:
    """Copy the start's layers into the actor; return a frozen copy of the start."""
    lin = actor_linears(policy)
    if len(lin) != len(start.layers):
        raise ValueError(f"--hidden must match the start's {len(start.layers) - 1} hidden layers")
    frozen: list[nn.Module] = []
    for i, (m, (w, b)) in enumerate(zip(lin, start.layers, strict=True)):
        if tuple(m.weight.shape) != (w.shape[1], w.shape[0]):
            raise ValueError(f"layer {i}: the start has {w.shape}, the PPO actor {m.weight.shape}")
        with torch.no_grad():
            m.weight.copy_(torch.from_numpy(w.T.astype(np.float32)))
            m.bias.copy_(torch.from_numpy(b.astype(np.float32)))
        c = nn.Linear(w.shape[0], w.shape[1])
        c.load_state_dict(m.state_dict())
        frozen += [c, nn.Tanh()] if i < len(lin) - 1 else [c]
    net = nn.Sequential(*frozen)
    for prm in net.parameters():
        prm.requires_grad_(False)
    return net


def export(policy: ActorCriticPolicy, start: MLPPolicy, params: GameParams) -> MLPPolicy:
    layers = layers_from_linear(actor_linears(policy))
    return MLPPolicy(params, start.role, layers, start.feat_mean, start.feat_std,
                     start.feature_set, start.radial_until_sensed)


class EvalCallback(BaseCallback):
    """Warm-up switch, KL logging and periodic evaluations of the deterministic actor."""

    def __init__(self, run: FineTune) -> None:
        super().__init__()
        self.run = run
        self.next_eval = 0

    def _on_step(self) -> bool:
        r = self.run
        if r.warm and self.num_timesteps >= r.args.warmup_steps:
            set_actor_trainable(self.model.policy, True)
            r.warm = False
            print(f"{self.num_timesteps}: critic warm-up done, the actor learns", flush=True)
        if self.num_timesteps >= self.next_eval:
            r.evaluate(self.num_timesteps)
            self.next_eval = self.num_timesteps + r.args.eval_freq
        return True

    def _on_rollout_end(self) -> None:
        self.logger.record("train/kl_start", self.model.policy.last_kl)


class FineTune:
    def __init__(self, args: argparse.Namespace, argv: Sequence[str]) -> None:
        self.args = args
        self.out = Path(args.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.command = "python scripts/finetune.py " + " ".join(argv)
        with (self.out / "command.txt").open("a") as f:
            f.write(self.command + "\n")
        self.params = GameParams()
        meta, _ = read_policy_file(args.init_from)
        self.start = load_policy_file(args.init_from, self.params, str(meta.get("role")))
        if not isinstance(self.start, MLPPolicy):
            raise ValueError(f"--init-from must be an MLP policy file, got {args.init_from}")
        self.role = self.start.role
        self.best: tuple[float, int] | None = None
        self.warm = args.warmup_steps > 0
        self.log = self.out / "evaluations.csv"
        with self.log.open("w", newline="") as f:
            csv.writer(f).writerow(["timesteps", "capture_pct", "ci_low", "ci_high", "captures",
                                    "breaches", "evasions", "timeouts", "wall_s", *PHASES])
        self.t0 = time.perf_counter()
        self.model: PPO | None = None

    def evaluate(self, steps: int) -> None:
        assert self.model is not None
        a = self.args
        pol = export(self.model.policy, self.start, self.params)
        d, att = (pol, a.opponent) if self.role == "defender" else (a.opponent, pol)
        res = evaluate(d, att, self.params, trials=a.eval_trials, attackers=a.eval_attackers,
                       seed=a.eval_seed)
        pct, (lo, hi) = res.summary()
        c = res.counts
        with self.log.open("a", newline="") as f:
            csv.writer(f).writerow([steps, pct, lo, hi, c["captures"], c["breaches"],
                                    c["evasions"], c["timeouts"], time.perf_counter() - self.t0,
                                    *phase_row(res)])
        print(f"{steps}: capture {pct:.2f}% [{lo:.2f}, {hi:.2f}] {c}", flush=True)
        sign = 1.0 if self.role == "defender" else -1.0
        if self.best is None or sign * pct > sign * self.best[0]:
            self.best = (pct, steps)
            meta = {"kind": "mlp", "role": self.role, "name": f"dagger-ppo-{self.role}",
                    "features": pol.feature_set, "radial_until_sensed": pol.radial_until_sensed,
                    "command": self.command, "timesteps": steps, "init_from": a.init_from,
                    "eval": {"capture_pct": pct, "ci": [lo, hi], "trials": a.eval_trials,
                             "attackers": a.eval_attackers, "seed": a.eval_seed}}
            save_policy_file(self.out / "model.npz", meta, pol.arrays())

    def train(self) -> dict[str, Any]:
        a = self.args
        torch.set_num_threads(a.threads)
        env = FeatureVecEnv(
            ConeVecEnv(a.n_envs, self.role, a.opponent, self.params.replace(
                num_attackers=a.train_attackers), radial_until_sensed=self.role == "attacker"),
            Featurizer(self.params, self.start.feature_set),
        )
        env.seed(a.seed)
        hidden = [w.shape[1] for w, _ in self.start.layers[:-1]]
        hp: dict[str, Any] = {"n_steps": 256, "batch_size": 4096, "n_epochs": 5,
                              "learning_rate": 3e-5, "gamma": 0.995, "gae_lambda": 0.95,
                              "clip_range": 0.1, "ent_coef": 1e-6, "vf_coef": 0.5}
        for k, v in a.hp:
            hp[k] = v
        policy_kwargs = {
            "net_arch": {"pi": hidden, "vf": [256, 256]}, "activation_fn": nn.Tanh,
            "features_extractor_class": Standardise,
            "features_extractor_kwargs": {"mean": self.start.feat_mean.tolist(),
                                          "std": self.start.feat_std.tolist()},
            "log_std_init": a.log_std,
        }
        model = PPO(AnchoredPolicy, env, policy_kwargs=policy_kwargs, seed=a.seed, device="cpu",
                    verbose=0, tensorboard_log=str(self.out / "tb"), **hp)
        self.model = model
        pol = model.policy
        pol.start_mean = load_start(pol, self.start)
        if a.kl_coef > 0 and hp["ent_coef"] <= 0:
            raise ValueError("--kl-coef needs ent_coef > 0 (the KL enters through it)")
        pol.kl_scale = a.kl_coef / hp["ent_coef"] if a.kl_coef > 0 else 0.0
        if self.warm:
            set_actor_trainable(pol, False)
        model.learn(a.timesteps, callback=EvalCallback(self), tb_log_name="ppo")
        self.evaluate(model.num_timesteps)
        assert self.best is not None
        run = {"best_capture_pct": self.best[0], "best_timesteps": self.best[1],
               "timesteps": model.num_timesteps, "wall_s": time.perf_counter() - self.t0,
               "hp": {k: (v if isinstance(v, (int, float, str)) else str(v))
                      for k, v in hp.items()}}
        (self.out / "run.json").write_text(json.dumps(run, indent=2) + "\n")
        return run


def _value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def make_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--init-from", required=True, help="MLP policy file (.npz)")
    ap.add_argument("--opponent", default="analytic")
    ap.add_argument("--timesteps", type=positive_int, default=2_000_000)
    ap.add_argument("--warmup-steps", type=int, default=200_000)
    ap.add_argument("--kl-coef", type=float, default=0.1)
    ap.add_argument("--log-std", type=float, default=-2.5)
    ap.add_argument("--n-envs", type=positive_int, default=64)
    ap.add_argument("--train-attackers", type=positive_int, default=10)
    ap.add_argument("--hp", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--eval-freq", type=positive_int, default=250_000)
    ap.add_argument("--eval-trials", type=positive_int, default=20)
    ap.add_argument("--eval-attackers", type=positive_int, default=200)
    ap.add_argument("--eval-seed", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=positive_int, default=1)
    ap.add_argument("--out", required=True)
    return ap


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = make_parser().parse_args(argv)
    pairs = []
    for item in args.hp:
        if "=" not in item:
            raise ValueError(f"--hp takes KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        pairs.append((k, _value(v)))
    args.hp = pairs
    if args.warmup_steps < 0 or args.kl_coef < 0:
        raise ValueError("--warmup-steps and --kl-coef must be >= 0")
    return FineTune(args, argv).train()


if __name__ == "__main__":
    main()
