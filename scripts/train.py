"""Train a challenger policy for one role with Stable-Baselines3 (PPO or SAC).

    python scripts/train.py --role defender --algo ppo --opponent analytic \\
        --timesteps 2000000 --n-envs 32 --seed 0 --out runs/defender_ppo

The other role is played by ``--opponent`` (any policy name or SB3 model path
that ``cone-eval`` accepts). Hyperparameters come from ``--config`` (YAML keyed
by role and algorithm, default ``scripts/train_config.yaml``), overridden by
``--hp key=value`` (dotted keys reach nested entries, e.g.
``--hp policy_kwargs.net_arch=[32,32]``). Game parameters: ``--param field=value``
(any :class:`cone_env.GameParams` field). Training episodes have
``--train-attackers`` engagements (default from the config, 10); the periodic
evaluation plays the paper's game (``--eval-attackers`` 200 arrivals,
``--eval-trials`` games) against the same opponent.

The run folder ``--out DIR`` receives: ``command.txt`` (every command line that
ran in it), ``config.yaml`` (the resolved configuration), ``checkpoints/``
(``model_<steps>_steps.zip``, plus the replay buffer for SAC), ``tb/``
(TensorBoard logs), ``evaluations.csv`` (capture percentage against training
steps, with 95% intervals), ``run.json`` (wall time, throughput, last
evaluation) and the final model ``model.zip``. ``--resume`` continues from the
newest checkpoint with its step count up to ``--timesteps`` in total.

Training uses the batched :class:`cone_env.vec_env.ConeVecEnv` (``--vec batched``)
or SB3's ``DummyVecEnv`` of the Gymnasium view (``--vec dummy``), wrapped in
``VecMonitor`` and, with ``--check-nan``, ``VecCheckNan(raise_exception=True)``.
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import re
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(ROOT))

import gymnasium as gym  # noqa: E402
import stable_baselines3 as sb3  # noqa: E402
import torch  # noqa: E402
from cone_env.baselines.sb3 import UNTRUSTED, SB3Policy, policy_file_from_sb3  # noqa: E402
from stable_baselines3.common.base_class import BaseAlgorithm  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback  # noqa: E402
from stable_baselines3.common.vec_env import (  # noqa: E402
    DummyVecEnv,
    VecCheckNan,
    VecEnv,
    VecMonitor,
)

import cone_env  # noqa: E402
from cone_env.diagnostics import PHASES, phase_row  # noqa: E402
from cone_env.evaluate import evaluate  # noqa: E402
from cone_env.params import GameParams  # noqa: E402
from cone_env.vec_env import ConeVecEnv  # noqa: E402

__all__ = [
    "ALGOS",
    "DEFAULT_CONFIG",
    "CaptureEvalCallback",
    "build_env",
    "build_model",
    "latest_checkpoint",
    "load_config",
    "main",
    "train",
]

ALGOS = {"ppo": sb3.PPO, "sac": sb3.SAC}
DEFAULT_CONFIG = Path(__file__).resolve().with_name("train_config.yaml")
ENV_IDS = {"defender": "cone_env/Defender-v0", "attacker": "cone_env/Attacker-v0"}
ACTIVATIONS = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU}
TRAIN_DEFAULTS: dict[str, Any] = {
    "train_attackers": 10,
    "max_episode_steps": None,
    "radial_until_sensed": False,
    "distance_shaping": 0.0,
    "path_shaping": 0.0,
    "shaping_gamma": 1.0,
    "eval_freq": 250_000,
    "eval_trials": 20,
    "eval_attackers": 200,
    "eval_seed": 12345,
    "checkpoint_freq": 500_000,
}


# ----------------------------------------------------------------- config
def _parse_value(text: str) -> Any:
    return yaml.safe_load(text)


def _set_dotted(d: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    for p in parts[:-1]:
        d = d.setdefault(p, {})
        if not isinstance(d, dict):
            raise ValueError(f"--hp {key}: {p!r} is not a mapping in the config")
    d[parts[-1]] = value


def _pairs(items: Sequence[str], flag: str) -> list[tuple[str, Any]]:
    out = []
    for item in items:
        if "=" not in item:
            raise ValueError(f"{flag} expects key=value, got {item!r}")
        k, v = item.split("=", 1)
        out.append((k.strip(), _parse_value(v)))
    return out


def load_config(path: Path, role: str, algo: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """(hyperparameters, training settings) of ``role``/``algo`` from the YAML file."""
    with open(path) as f:
        cfg = yaml.safe_load(f) or {}
    if role not in cfg or algo not in cfg[role]:
        raise ValueError(f"{path} has no entry {role}.{algo}")
    hp = dict(cfg[role][algo] or {})
    settings = dict(TRAIN_DEFAULTS)
    settings.update(cfg[role].get("train") or {})
    return hp, settings


def _resolve_hp(hp: dict[str, Any]) -> dict[str, Any]:
    """YAML hyperparameters to SB3 keyword arguments (activation names to classes)."""
    hp = json.loads(json.dumps(hp))  # deep copy
    pk = hp.get("policy_kwargs")
    if pk and isinstance(pk.get("activation_fn"), str):
        name = pk["activation_fn"].lower()
        if name not in ACTIVATIONS:
            raise ValueError(f"activation_fn must be one of {sorted(ACTIVATIONS)}, got {name!r}")
        pk["activation_fn"] = ACTIVATIONS[name]
    return hp


# -------------------------------------------------------------------- env
def build_env(
    role: str,
    opponent: str,
    params: GameParams,
    n_envs: int,
    *,
    vec: str = "batched",
    max_episode_steps: int | None = None,
    radial_until_sensed: bool = False,
    distance_shaping: float = 0.0,
    path_shaping: float = 0.0,
    shaping_gamma: float = 1.0,
    check_nan: bool = False,
) -> VecEnv:
    """The training VecEnv: batched core or ``DummyVecEnv`` of the Gymnasium view."""
    if vec == "batched":
        env: VecEnv = ConeVecEnv(
            n_envs,
            role,
            opponent,
            params=params,
            max_episode_steps=max_episode_steps,
            radial_until_sensed=radial_until_sensed,
            distance_shaping=distance_shaping,
            path_shaping=path_shaping,
            shaping_gamma=shaping_gamma,
        )
    elif vec == "dummy":
        kwargs = {
            "opponent": opponent,
            "params": params,
            "max_episode_steps": max_episode_steps,
            "radial_until_sensed": radial_until_sensed,
            "distance_shaping": distance_shaping,
            "path_shaping": path_shaping,
            "shaping_gamma": shaping_gamma,
        }
        env = DummyVecEnv([lambda: gym.make(ENV_IDS[role], **kwargs) for _ in range(n_envs)])
    else:
        raise ValueError(f"vec must be 'batched' or 'dummy', got {vec!r}")
    # episode records also carry the outcome counts (rollout/capture_pct in TensorBoard)
    env = VecMonitor(env, info_keywords=("captures", "engagement"))
    if check_nan:
        env = VecCheckNan(env, raise_exception=True)
    return env


def build_model(
    algo: str, env: VecEnv, hp: dict[str, Any], seed: int, tensorboard_log: str | None
) -> BaseAlgorithm:
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {sorted(ALGOS)}, got {algo!r}")
    return ALGOS[algo](
        "MlpPolicy",
        env,
        seed=seed,
        device="cpu",
        verbose=0,
        tensorboard_log=tensorboard_log,
        **_resolve_hp(hp),
    )


def latest_checkpoint(folder: Path) -> tuple[Path, int] | None:
    """Newest ``model_<steps>_steps.zip`` in ``folder`` and its step count."""
    best: tuple[Path, int] | None = None
    for p in folder.glob("model_*_steps.zip"):
        m = re.fullmatch(r"model_(\d+)_steps\.zip", p.name)
        if m and (best is None or int(m.group(1)) > best[1]):
            best = (p, int(m.group(1)))
    return best


# ------------------------------------------------------------- callbacks
class CaptureEvalCallback(BaseCallback):
    """Every ``eval_freq`` steps: capture percentage of the current (deterministic)
    policy against the opponent in the evaluation game, with its 95% interval.

    Rows go to ``csv_path`` (appended, so a resumed run continues the curve) and
    to TensorBoard as ``eval/capture_pct``.
    """

    FIELDS = (
        "timesteps",
        "capture_pct",
        "ci_low",
        "ci_high",
        "captures",
        "breaches",
        "evasions",
        "timeouts",
        "trials",
        "attackers",
        "train_wall_s",
        "eval_wall_s",
        *PHASES,
    )

    def __init__(
        self,
        role: str,
        opponent: str,
        params: GameParams,
        csv_path: Path,
        eval_freq: int,
        trials: int,
        seed: int,
        at_start: bool = True,
        verbose: int = 1,
    ) -> None:
        super().__init__(verbose)
        self.role = role
        self.opponent = opponent
        self.params = params
        self.csv_path = csv_path
        self.eval_freq = int(eval_freq)
        self.trials = int(trials)
        self.seed = int(seed)
        self.at_start = at_start
        self.rows: list[dict[str, Any]] = []
        self._next = 0
        self._t0 = time.perf_counter()
        self._eval_s = 0.0
        self._last_steps = -1

    def _on_training_start(self) -> None:
        self._t0 = time.perf_counter()
        n = self.num_timesteps
        self._next = (n // self.eval_freq + 1) * self.eval_freq if self.eval_freq > 0 else 0
        if self.at_start and n == 0:
            self.run_eval()

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.num_timesteps >= self._next:
            self.run_eval()
            self._next = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq
        return True

    def _on_rollout_end(self) -> None:
        eps = [e for e in self.model.ep_info_buffer if e.get("engagement")]
        if eps:
            pct = 100.0 * sum(e["captures"] for e in eps) / sum(e["engagement"] for e in eps)
            self.logger.record("rollout/capture_pct", pct)

    def _on_training_end(self) -> None:
        if self._last_steps != self.num_timesteps:
            self.run_eval()

    def run_eval(self) -> dict[str, Any]:
        t0 = time.perf_counter()
        learner = SB3Policy(self.model, self.params, self.role)
        d, a = (learner, self.opponent) if self.role == "defender" else (self.opponent, learner)
        res = evaluate(d, a, self.params, trials=self.trials, seed=self.seed)
        mean, (lo, hi) = res.summary()
        wall = time.perf_counter() - t0
        self._eval_s += wall
        row = {
            "timesteps": int(self.num_timesteps),
            "capture_pct": round(mean, 4),
            "ci_low": round(lo, 4),
            "ci_high": round(hi, 4),
            **res.counts,
            "trials": res.trials,
            "attackers": res.attackers,
            "train_wall_s": round(time.perf_counter() - self._t0 - self._eval_s, 2),
            "eval_wall_s": round(wall, 2),
            **dict(zip(PHASES, phase_row(res), strict=True)),
        }
        self.rows.append(row)
        new = not self.csv_path.exists()
        with open(self.csv_path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.FIELDS)
            if new:
                w.writeheader()
            w.writerow(row)
        self.logger.record("eval/capture_pct", mean)
        self.logger.record("eval/capture_ci_low", lo)
        self.logger.record("eval/capture_ci_high", hi)
        self._last_steps = self.num_timesteps
        if self.verbose:
            print(
                f"[eval] steps={row['timesteps']:>9d} capture={mean:6.2f}% "
                f"[{lo:.2f}, {hi:.2f}] ({wall:.1f} s)",
                flush=True,
            )
        return row


# ------------------------------------------------------------------ train
def _params_from(pairs: list[tuple[str, Any]]) -> GameParams:
    d = GameParams().to_dict()
    for k, v in pairs:
        if k not in d:
            raise ValueError(f"--param {k}: not a GameParams field ({', '.join(d)})")
        d[k] = v
    return GameParams.from_dict(d)


def train(args: argparse.Namespace, argv: Sequence[str]) -> dict[str, Any]:
    """Run (or resume) one training; returns the summary written to ``run.json``."""
    torch.set_num_threads(args.threads)
    out = Path(args.out)
    ckpt_dir = out / "checkpoints"
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "command.txt", "a") as f:
        f.write(shlex.join(["python", "scripts/train.py", *argv]) + "\n")

    hp, settings = load_config(Path(args.config), args.role, args.algo)
    for k, v in _pairs(args.hp, "--hp"):
        _set_dotted(hp, k, v)
    for key in TRAIN_DEFAULTS:
        v = getattr(args, key, None)
        if v is not None:
            settings[key] = v
    if settings["radial_until_sensed"] and args.role != "attacker":
        raise ValueError("--radial-until-sensed applies to --role attacker only")
    base = _params_from(_pairs(args.param, "--param"))
    train_params = base.replace(num_attackers=int(settings["train_attackers"]))
    eval_params = base.replace(num_attackers=int(settings["eval_attackers"]))

    resume = latest_checkpoint(ckpt_dir) if args.resume else None
    if args.resume and resume is None and (out / "model.zip").exists():
        raise ValueError(f"--resume: no checkpoint in {ckpt_dir}")
    config = {
        "role": args.role,
        "algo": args.algo,
        "opponent": args.opponent,
        "timesteps": args.timesteps,
        "n_envs": args.n_envs,
        "seed": args.seed,
        "vec": args.vec,
        "threads": args.threads,
        "check_nan": args.check_nan,
        "init_from": args.init_from,
        "settings": settings,
        "hyperparameters": hp,
        "train_params": train_params.to_dict(),
        "eval_params": eval_params.to_dict(),
        "versions": {
            "cone_env": cone_env.__version__,
            "stable_baselines3": sb3.__version__,
            "torch": str(torch.__version__),
            "gymnasium": gym.__version__,
            "numpy": np.__version__,
            "python": platform.python_version(),
        },
    }
    with open(out / ("config_resume.yaml" if resume else "config.yaml"), "w") as f:
        yaml.safe_dump(config, f, sort_keys=False)

    env = build_env(
        args.role,
        args.opponent,
        train_params,
        args.n_envs,
        vec=args.vec,
        max_episode_steps=settings["max_episode_steps"],
        radial_until_sensed=bool(settings["radial_until_sensed"]),
        distance_shaping=float(settings["distance_shaping"]),
        path_shaping=float(settings["path_shaping"]),
        shaping_gamma=float(
            hp.get("gamma", 0.99)
            if settings["shaping_gamma"] is None
            else settings["shaping_gamma"]
        ),
        check_nan=args.check_nan,
    )
    tb = str(out / "tb")
    algo_cls = ALGOS[args.algo]
    if resume is not None:
        path, _ = resume
        model = algo_cls.load(path, env=env, device="cpu", tensorboard_log=tb)
        buf = path.with_name(path.name.replace("model_", "model_replay_buffer_"))
        buf = buf.with_suffix(".pkl")
        if hasattr(model, "load_replay_buffer") and buf.exists():
            model.load_replay_buffer(buf)
        # new episodes after a resume are seeded from the seed and the step count
        env.seed(args.seed + int(model.num_timesteps))
        print(f"resuming from {path} at step {model.num_timesteps}", flush=True)
    elif args.init_from:
        if not args.trust_model:  # unpickling the start model runs code from the file
            raise ValueError(UNTRUSTED.format(path=args.init_from).replace(
                "trusted=True in Python, --trust-model on cone-eval", "--trust-model"))
        # a new run (its own step count) that starts from another run's weights and
        # hyperparameters, e.g. the next stage of a curriculum over game parameters;
        # the --hp given on this command line override the start's (SB3's load sets
        # them before it rebuilds the schedules and the rollout buffer)
        overrides: dict[str, Any] = {}
        for k, v in _pairs(args.hp, "--hp"):
            _set_dotted(overrides, k, v)
        overrides = _resolve_hp(overrides)
        arch = overrides.pop("policy_kwargs", {})
        model = algo_cls.load(
            args.init_from, env=env, device="cpu", tensorboard_log=tb, **overrides
        )
        changed = {k for k, v in arch.items() if model.policy_kwargs.get(k) != v}
        if changed:  # the network is the start model's
            raise ValueError(
                f"--init-from: --hp policy_kwargs.{sorted(changed)[0]} differs from the "
                "start model's, and its network cannot change"
            )
        prev = getattr(model, "cone_env_meta", None) or {}
        if prev.get("role", args.role) != args.role:
            raise ValueError(f"--init-from {args.init_from}: a {prev['role']} model")
        model.set_random_seed(args.seed)
        model.num_timesteps = 0
    else:
        model = build_model(args.algo, env, hp, args.seed, tb)
    model.cone_env_meta = {  # saved in the model file; read by baselines.sb3.SB3Policy
        "role": args.role,
        "algo": args.algo,
        "opponent": args.opponent,
        "radial_until_sensed": bool(settings["radial_until_sensed"]),
        "train_params": train_params.to_dict(),
    }

    evaluator = CaptureEvalCallback(
        args.role,
        args.opponent,
        eval_params,
        out / "evaluations.csv",
        int(settings["eval_freq"]),
        int(settings["eval_trials"]),
        int(settings["eval_seed"]),
        verbose=0 if args.quiet else 1,
    )
    ckpt = CheckpointCallback(
        save_freq=max(int(settings["checkpoint_freq"]) // args.n_envs, 1),
        save_path=str(ckpt_dir),
        name_prefix="model",
        save_replay_buffer=args.algo == "sac",
    )
    start = int(model.num_timesteps)
    remaining = max(args.timesteps - start, 0)
    t0 = time.perf_counter()
    model.learn(
        total_timesteps=remaining,
        callback=[ckpt, evaluator],
        tb_log_name=args.algo,
        reset_num_timesteps=resume is None,
    )
    wall = time.perf_counter() - t0
    steps = int(model.num_timesteps)
    model.save(ckpt_dir / f"model_{steps}_steps.zip")
    if args.algo == "sac":
        model.save_replay_buffer(ckpt_dir / f"model_replay_buffer_{steps}_steps.pkl")
    model.save(out / "model.zip")
    if args.algo in ("ppo", "a2c"):  # the same actor as a file that runs no code on load
        policy_file_from_sb3(model, out / "model.npz", args.role, command=shlex.join(
            ["python", "scripts/train.py", *argv]))
    env.close()
    train_s = wall - evaluator._eval_s
    summary = {
        "timesteps": steps,
        "resumed_from": start if resume is not None else None,
        "wall_s": round(wall, 2),
        "train_wall_s": round(train_s, 2),
        "eval_wall_s": round(evaluator._eval_s, 2),
        "train_steps_per_s": round((steps - start) / train_s, 1) if train_s > 0 else None,
        "last_eval": evaluator.rows[-1] if evaluator.rows else None,
        "model": str(out / "model.zip"),
    }
    with open(out / "run.json", "w") as f:
        json.dump(summary, f, indent=2)
    if not args.quiet:
        print(json.dumps(summary, indent=2), flush=True)
    return summary


def make_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--role", choices=("defender", "attacker"), required=True)
    ap.add_argument("--algo", choices=sorted(ALGOS), default="ppo")
    ap.add_argument("--opponent", default="analytic", help="policy name or SB3 model path")
    ap.add_argument("--timesteps", type=int, required=True, help="total env steps")
    ap.add_argument("--n-envs", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True, help="run folder")
    ap.add_argument("--config", default=str(DEFAULT_CONFIG), help="YAML hyperparameters")
    ap.add_argument("--hp", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--param", action="append", default=[], metavar="FIELD=VALUE")
    ap.add_argument("--train-attackers", dest="train_attackers", type=int, default=None)
    ap.add_argument("--max-episode-steps", dest="max_episode_steps", type=int, default=None)
    ap.add_argument(
        "--radial-until-sensed",
        dest="radial_until_sensed",
        action="store_true",
        default=None,
        help="attacker only: radial toward the centre while it does not sense the defender",
    )
    ap.add_argument(
        "--distance-shaping",
        dest="distance_shaping",
        type=float,
        default=None,
        help="potential-based shaping coefficient (0: off; see cone_env.gym_env.RoleGame)",
    )
    ap.add_argument(
        "--path-shaping",
        dest="path_shaping",
        type=float,
        default=None,
        help="potential-based shaping toward the attacker's radial path (0: off)",
    )
    ap.add_argument(
        "--shaping-gamma",
        dest="shaping_gamma",
        type=float,
        default=None,
        help="g of the shaping term F = g Phi(s') - Phi(s) (default 1: progress)",
    )
    ap.add_argument("--eval-freq", dest="eval_freq", type=int, default=None)
    ap.add_argument("--eval-trials", dest="eval_trials", type=int, default=None)
    ap.add_argument("--eval-attackers", dest="eval_attackers", type=int, default=None)
    ap.add_argument("--eval-seed", dest="eval_seed", type=int, default=None)
    ap.add_argument("--checkpoint-freq", dest="checkpoint_freq", type=int, default=None)
    ap.add_argument("--vec", choices=("batched", "dummy"), default="batched")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--check-nan", action="store_true", help="wrap in VecCheckNan(raise)")
    ap.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    ap.add_argument(
        "--init-from",
        default=None,
        metavar="MODEL",
        help="start a new run from this model's weights and hyperparameters (curricula); "
        "an SB3 .zip, so it needs --trust-model",
    )
    ap.add_argument(
        "--trust-model",
        action="store_true",
        help="allow --init-from to unpickle its .zip (which runs code from the file)",
    )
    ap.add_argument("--quiet", action="store_true")
    return ap


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = make_parser().parse_args(argv)
    return train(args, argv)


if __name__ == "__main__":
    main()
