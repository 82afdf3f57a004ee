"""Self-play of both roles on RLlib: multi-agent PPO, one policy per role, in a league.

    python scripts/selfplay_rllib.py --out results/selfplay/run --iterations 100 \\
        --num-env-runners 2

Both roles learn at once (RLlib's new API stack, one RLModule per role: ``defender``
and ``attacker``) on the parallel env through :class:`cone_env.baselines.rllib.LeagueEnv`:
each episode (``--attackers`` engagements, 10 by default, as the Gymnasium views) is
self-play, a learner against a frozen past copy of the other role (one joins the league
every ``--snapshot-every`` iterations), or a learner against a scripted opponent
(``--scripted-defenders``/``--scripted-attackers``: any policy spec ``cone-eval``
accepts). Every ``--eval-every`` iterations both learners' deterministic actors play the
analytic opponents (``--eval-trials`` x ``--eval-attackers``).

``--out DIR`` receives ``command.txt``, ``curves.csv`` (one row per iteration: mean
episode return per role, training capture percentage per matchup, evaluations with 95%
intervals), ``curves.png``, ``run.json`` (wall time, machine, versions, final
evaluation), the policy files ``defender_selfplay.npz`` and ``attacker_selfplay.npz``
(``cone-eval run --defender DIR/defender_selfplay.npz``) and the RLlib checkpoint
``checkpoint/``.

``--tune``: a Ray Tune grid over ``--lrs`` x ``--seeds`` (one trial each, ``DIR/trials/
lr<lr>_seed<seed>/`` holds each trial's curves and policy files; Tune's own records
go to ``DIR/tune``). Scaling: ``--num-env-runners`` sampling processes (one CPU each),
``--address`` to join a running Ray cluster (``ray start --head`` / ``auto``); without it
a local Ray of ``--num-cpus`` CPUs starts. On a cluster, ``--out`` must be on storage
every node sees (the trials write their files where they run).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

__all__ = ["build_config", "main", "parse_args", "plot_curves", "train"]

SCRIPTED_DEFENDERS = "analytic,pure-pursuit"
SCRIPTED_ATTACKERS = "analytic,radial,pure-evader"


def _specs(text: str) -> list[str]:
    return [s.strip() for s in text.split(",") if s.strip()]


def _floats(text: str) -> list[float]:
    return [float(s) for s in _specs(text)]


def _ints(text: str) -> list[int]:
    return [int(s) for s in _specs(text)]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("results/selfplay/run"))
    p.add_argument("--iterations", type=int, default=100, help="PPO iterations (at most)")
    p.add_argument("--time-budget-min", type=float, default=None,
                   help="stop after the iteration past which another would exceed this "
                        "wall time (minutes from the start of training)")
    p.add_argument("--attackers", type=int, default=10, help="engagements per training episode")
    p.add_argument("--param", action="append", default=[], metavar="FIELD=VALUE",
                   help="a GameParams field of the training game (repeatable)")
    p.add_argument("--no-radial", action="store_true",
                   help="the learned attacker also chooses its motion before it senses the "
                        "defender (default: radial until sensed, the paper's rule)")
    p.add_argument("--distance-shaping", type=float, default=0.0,
                   help="the defender's shaping toward the attacker (RoleGame's; 0: off)")
    p.add_argument("--path-shaping", type=float, default=0.0,
                   help="the defender's shaping toward the attacker's radial path (0: off)")
    # the league
    p.add_argument("--scripted-defenders", type=_specs, default=_specs(SCRIPTED_DEFENDERS),
                   help="comma-separated policy specs the learned attacker meets")
    p.add_argument("--scripted-attackers", type=_specs, default=_specs(SCRIPTED_ATTACKERS),
                   help="comma-separated policy specs the learned defender meets")
    p.add_argument("--p-scripted", type=float, default=0.5,
                   help="share of episodes against a scripted opponent")
    p.add_argument("--p-past", type=float, default=0.25,
                   help="share of episodes against a frozen past copy (the rest: self-play)")
    p.add_argument("--snapshot-every", type=int, default=5,
                   help="iterations between frozen copies joining the league")
    p.add_argument("--max-past", type=int, default=8, help="frozen copies kept per role")
    # PPO
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--train-batch", type=int, default=16000, help="env steps per iteration")
    p.add_argument("--minibatch", type=int, default=1000)
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--gamma", type=float, default=0.995)
    p.add_argument("--lambda", dest="lambda_", type=float, default=0.95)
    p.add_argument("--entropy", type=float, default=0.0, help="entropy coefficient")
    p.add_argument("--hidden", type=_ints, default=[64, 64], help="e.g. 64,64 (tanh)")
    # evaluation
    p.add_argument("--eval-every", type=int, default=5)
    p.add_argument("--eval-trials", type=int, default=20)
    p.add_argument("--eval-attackers", type=int, default=100)
    p.add_argument("--eval-seed", type=int, default=12345)
    # scale
    p.add_argument("--num-env-runners", type=int, default=1,
                   help="sampling processes (0: sample in the driver)")
    p.add_argument("--num-envs-per-env-runner", type=int, default=8)
    p.add_argument("--address", default=None,
                   help="Ray cluster to join ('auto' or host:port; default: $RAY_ADDRESS, "
                        "else a new local Ray)")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray")
    p.add_argument("--tune", action="store_true", help="a Tune grid over --lrs x --seeds")
    p.add_argument("--lrs", type=_floats, default=[1e-4, 3e-4])
    p.add_argument("--seeds", type=_ints, default=[0, 1])
    p.add_argument("--max-concurrent", type=int, default=0,
                   help="Tune trials at once (0: as many as the CPUs allow)")
    p.add_argument("--checkpoint-every", type=int, default=50,
                   help="iterations between RLlib checkpoints (DIR/checkpoint; 0: at the end only)")
    p.add_argument("--no-plot", action="store_true")
    args = p.parse_args(argv)
    if args.iterations < 1:
        p.error("--iterations must be >= 1")
    return args


def _game(args: argparse.Namespace) -> dict[str, Any]:
    import yaml

    game: dict[str, Any] = {"num_attackers": int(args.attackers)}
    for item in args.param:
        if "=" not in item:
            raise ValueError(f"--param expects FIELD=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        game[k.strip()] = yaml.safe_load(v)
    return game


def build_config(
    args: argparse.Namespace, out_dir: Path, command: str, per_trial: bool = False
) -> Any:
    """The PPO config of one run; the callback writes into ``out_dir`` (``per_trial``:
    into ``out_dir/lr<lr>_seed<seed>``, for Tune's trials)."""
    from cone_env.baselines.rllib import LeagueCallback, LeagueEnv, league_mapping_fn
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    env_config = {
        "game": _game(args),
        "scripted_defenders": list(args.scripted_defenders),
        "scripted_attackers": list(args.scripted_attackers),
        "p_scripted": args.p_scripted,
        "p_past": args.p_past,
        "radial_until_sensed": not args.no_radial,
        "distance_shaping": args.distance_shaping,
        "path_shaping": args.path_shaping,
    }
    LeagueEnv(env_config).close()  # bad specs or game parameters fail here, not in a worker

    def callback() -> LeagueCallback:
        return LeagueCallback(
            snapshot_every=args.snapshot_every, max_past=args.max_past,
            eval_every=args.eval_every, eval_trials=args.eval_trials,
            eval_attackers=args.eval_attackers, eval_seed=args.eval_seed,
            out_dir=str(out_dir), final_iteration=args.iterations, command=command,
            per_trial=per_trial,
            time_budget_s=None if args.time_budget_min is None else 60 * args.time_budget_min,
        )

    return (
        PPOConfig()
        .environment(LeagueEnv, env_config=env_config)
        .env_runners(
            num_env_runners=args.num_env_runners,
            num_envs_per_env_runner=args.num_envs_per_env_runner,
            # one torch thread per sampler: these networks are tiny and the CPUs few
            num_cpus_per_env_runner=1,
        )
        .learners(num_learners=0)
        .multi_agent(
            policies={"defender", "attacker"},
            policy_mapping_fn=league_mapping_fn((), ()),
            policies_to_train=["defender", "attacker"],  # past copies stay frozen
        )
        .rl_module(model_config=DefaultModelConfig(
            fcnet_hiddens=list(args.hidden), fcnet_activation="tanh", vf_share_layers=False,
        ))
        .training(
            lr=args.lr, gamma=args.gamma, lambda_=args.lambda_,
            train_batch_size_per_learner=args.train_batch, minibatch_size=args.minibatch,
            num_epochs=args.epochs, entropy_coeff=args.entropy, clip_param=0.2,
            grad_clip=0.5, vf_clip_param=10.0,
            # the clipped objective alone, as SB3's PPO (the challengers' trainer): a
            # role with no samples in a minibatch gave a NaN KL, which the adaptive KL
            # coefficient would carry into every later update
            use_kl_loss=False,
        )
        .callbacks(callback)
        .debugging(seed=args.seed)
        .reporting(metrics_num_episodes_for_smoothing=20)
    )


def _init_ray(args: argparse.Namespace) -> None:
    import ray

    if ray.is_initialized():
        return
    address = args.address or os.environ.get("RAY_ADDRESS")  # (Ray's own variable)
    if address:
        ray.init(address=address)
    else:  # a new local Ray, never some other session's
        ray.init(address="local", num_cpus=args.num_cpus, include_dashboard=False)


def train(args: argparse.Namespace, command: str = "") -> dict[str, Any]:
    """One run (or a Tune grid with ``args.tune``); returns what ``run.json`` holds."""
    import ray

    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    with (out / "command.txt").open("a") as f:
        f.write(command + "\n")
    _init_ray(args)
    t0 = time.time()
    if args.tune:
        summary = _tune(args, out, command)
    else:
        algo = build_config(args, out, command).build_algo()
        try:
            for _ in range(args.iterations):
                result = algo.train()
                lg = result.get("league", {})
                print(f"iter {result['training_iteration']:4d}  steps "
                      f"{result.get('num_env_steps_sampled_lifetime', 0):>9}  "
                      f"{result['time_total_s']:7.0f}s  "
                      + "  ".join(f"{k[5:]}={v}" for k, v in lg.items()
                                  if k.startswith("eval_") and not k.endswith(("lo", "hi"))),
                      flush=True)
                if lg.get("final"):
                    break
                every = args.checkpoint_every
                if every and result["training_iteration"] % every == 0:
                    algo.save(str(out / "checkpoint"))  # a crash or a kill keeps this much
            algo.save(str(out / "checkpoint"))
        finally:
            algo.stop()
        summary = {"final": _final_eval(out / "curves.csv")}
    summary.update({
        "command": command,
        "wall_s": round(time.time() - t0, 1),
        "machine": {"platform": platform.platform(), "python": platform.python_version(),
                    "cpus": ray.cluster_resources().get("CPU")},
        "versions": _versions(),
    })
    (out / "run.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    if not args.no_plot:
        for csv_path in [out / "curves.csv", *sorted(out.glob("trials/*/curves.csv"))]:
            if csv_path.exists():
                plot_curves(csv_path, csv_path.with_suffix(".png"))
    return summary


def _tune(args: argparse.Namespace, out: Path, command: str) -> dict[str, Any]:
    from ray import tune
    from ray.rllib.algorithms.ppo import PPO

    trials = out / "trials"
    config = build_config(args, trials, command, per_trial=True)
    config.training(lr=tune.grid_search(list(args.lrs)))
    config.debugging(seed=tune.grid_search(list(args.seeds)))
    tuner = tune.Tuner(
        PPO,
        param_space=config,
        tune_config=tune.TuneConfig(max_concurrent_trials=args.max_concurrent or None),
        run_config=tune.RunConfig(
            name="tune", storage_path=str(out),
            # the callback marks the last iteration (count or time budget)
            stop=lambda trial_id, result: bool(result.get("league", {}).get("final")),
            checkpoint_config=tune.CheckpointConfig(
                checkpoint_at_end=True, checkpoint_frequency=args.checkpoint_every),
            verbose=1,
        ),
    )
    rows = []
    for r in tuner.fit():
        lr, seed = r.config.get("lr"), r.config.get("seed")
        row: dict[str, Any] = {"lr": lr, "seed": seed}
        if r.error:
            row["error"] = str(r.error)[:300]
        else:
            folder = trials / f"lr{lr:g}_seed{seed}"
            row.update({"dir": str(folder), "final": _final_eval(folder / "curves.csv")})
        rows.append(row)
    return {"trials": rows}


def _final_eval(path: Path) -> dict[str, Any]:
    import csv

    if not path.exists():
        return {}
    with path.open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("eval_defender_vs_analytic")]
    return {k: v for k, v in rows[-1].items() if k.startswith("eval_") or k in
            ("iteration", "env_steps", "wall_s")} if rows else {}


def _versions() -> dict[str, str]:
    import gymnasium
    import ray
    import torch

    import cone_env

    return {"ray": ray.__version__, "torch": torch.__version__,
            "gymnasium": gymnasium.__version__, "numpy": np.__version__,
            "cone_env": cone_env.__version__}


def plot_curves(
    csv_path: Path, png: Path, smooth: int = 10, train_panel: bool = True
) -> Path:
    """Training curves against environment steps: mean episode return per role; both
    learners' deterministic actors against the analytic opponents (95% intervals); with
    ``train_panel``, the training episodes' capture percentage per matchup (means over
    ``smooth`` iterations: an iteration ends a few long episodes)."""
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with csv_path.open(newline="") as f:
        rows = list(csv.DictReader(f))

    def col(name: str) -> np.ndarray:
        return np.array([float(r.get(name) or "nan") for r in rows])

    def rolling(x: np.ndarray) -> np.ndarray:
        out = np.full_like(x, np.nan)
        for i in range(len(x)):
            w = x[max(0, i - smooth + 1): i + 1]
            w = w[np.isfinite(w)]
            out[i] = w.mean() if len(w) else np.nan
        return out

    steps = col("env_steps") / 1e6
    fig, axes = plt.subplots(1, 3 if train_panel else 2, figsize=(16 if train_panel else 11,
                                                                 4.4))
    ax1, ax2 = axes[0], axes[1]
    for role, c in (("defender", "C0"), ("attacker", "C3")):
        y = col(f"{role}_return_mean")
        ax1.plot(steps, y, c, lw=0.5, alpha=0.35)
        ax1.plot(steps, rolling(y), c, label=role + (" (+ shaping, if on)" if role ==
                                                      "defender" else ""))
    ax1.axhline(0, color="k", lw=0.5)
    ax1.set(xlabel="environment steps [M]", ylabel="mean episode return",
            title=f"return per role, all matchups ({smooth}-iteration mean)")
    # (each point: RLlib's mean over the role's last 20 episodes)
    ax1.legend(fontsize=8)
    for name, c, label in (("eval_defender_vs_analytic", "C0",
                            "learned defender vs analytic attacker"),
                           ("eval_analytic_vs_attacker", "C3",
                            "analytic defender vs learned attacker")):
        m = col(name)
        ok = np.isfinite(m)
        if ok.any():
            ax2.plot(steps[ok], m[ok], c + "o-", ms=3, label=label)
            ax2.fill_between(steps[ok], col(name + "_lo")[ok], col(name + "_hi")[ok],
                             color=c, alpha=0.25)
    ax2.axhline(76.15, color="k", ls="--", lw=0.8, label="analytic vs analytic (76.15%)")
    ax2.set(xlabel="environment steps [M]", ylabel="capture %", ylim=(-2, 102),
            title="deterministic actors vs the analytic policies (95% CI)")
    ax2.legend(fontsize=8, loc="center right")
    if train_panel:
        ax3 = axes[2]
        keys = sorted({k for r in rows for k in r if k.startswith("train_capture_pct/")})
        for i, k in enumerate(keys):
            y = rolling(col(k))
            ok = np.isfinite(y)
            ax3.plot(steps[ok], y[ok], lw=1.2, color=f"C{i % 10}", label=k.split("/", 1)[1])
        ax3.set(xlabel="environment steps [M]", ylabel="capture %", ylim=(-2, 102),
                title=f"training episodes per matchup ({smooth}-iteration mean)")
        if ax3.get_legend_handles_labels()[0]:  # (no matchup finished an episode yet)
            ax3.legend(fontsize=7, ncol=2, loc="center right")
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=100)
    plt.close(fig)
    return png


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    command = shlex.join(["python", "scripts/selfplay_rllib.py", *argv])
    summary = train(args, command)
    print(json.dumps({k: v for k, v in summary.items() if k != "versions"}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
