"""RLlib self-play of both roles: the league env, the league callback, and the export
of a trained RLModule's actor to a policy file.

Used by ``scripts/selfplay_rllib.py`` (see ``docs/selfplay.md``); it lives in the
installed package so that Ray workers on other machines import it by name instead of
unpickling classes defined in a script.

* :class:`LeagueEnv`: the parallel env (through RLlib's ``ParallelPettingZooEnv``) in
  which each episode is one matchup of the league: both learners against each other
  (self-play), one learner against a frozen past copy of the other role, or one learner
  against a scripted policy of :func:`cone_env.registry.make_policy` (``analytic``,
  ``pure-pursuit``, a committed model, an ``.npz`` file, ...). Scripted opponents are
  played inside the env, one :class:`~cone_env.policy.Policy` with a batch of one per
  env copy, because they keep state per engagement (the analytic defender's plan), which
  an RLModule shared by a vector of envs could not keep per row.
* :class:`LeagueCallback`: adds frozen copies of both learners to the league every few
  iterations (RLlib's self-play examples do the same with ``Algorithm.add_module``),
  logs capture percentages per matchup, evaluates the exported actors against the
  analytic opponents, writes the curves and exports the policy files.
* :func:`policy_file_from_rllib`: writes the deterministic action of an RLlib PPO
  RLModule (its Gaussian mean, clipped to the action space as RLlib's env runners clip
  it) as a policy file of :mod:`cone_env.baselines.policy_file`, and refuses (after a
  numerical check) any network it does not reproduce.
"""

from __future__ import annotations

import csv
import json
import math
import random
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from cone_env.baselines.policy_file import (
    MLPPolicy,
    exported_actor_meta,
    layers_from_linear,
    save_policy_file,
)
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.env.multi_agent_env import MultiAgentEnv
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

from cone_env.core import obs_bounds
from cone_env.params import GameParams
from cone_env.policy import ROLES, Policy, radial_until_sensed
from cone_env.pz_env import parallel_env
from cone_env.registry import make_policy

__all__ = [
    "FROZEN",
    "LeagueCallback",
    "LeagueEnv",
    "league_mapping_fn",
    "matchup_names",
    "mlp_layers_from_rllib",
    "mlp_policy_from_rllib",
    "policy_file_from_rllib",
    "rllib_deterministic_actions",
]

FROZEN = {"defender": "frozen_defender", "attacker": "frozen_attacker"}
"""Agent ids of the frozen side of a matchup against a past copy; the mapping function
sends them to one of the frozen modules (``defender_v3``, ...)."""

SELF_PLAY = "self_play"


def _other(role: str) -> str:
    return "attacker" if role == "defender" else "defender"


def _label(spec: str) -> str:
    """A metric-friendly name of a policy spec (a file path becomes its stem)."""
    return Path(spec).stem if spec.endswith(".npz") else spec


def matchup_names(env_config: dict[str, Any]) -> list[str]:
    """The matchups of a league env config, in the order of the ``matchup`` info code:
    ``self_play``, ``defender_vs_past``, ``attacker_vs_past``, then
    ``<learner>_vs_<scripted opponent>`` for each scripted opponent."""
    names = [SELF_PLAY, "defender_vs_past", "attacker_vs_past"]
    for role in ROLES:
        for spec in env_config.get(f"scripted_{_other(role)}s", ()):
            name = f"{role}_vs_{_label(str(spec))}"
            if name not in names:
                names.append(name)
    return names


class LeagueEnv(MultiAgentEnv):
    """The game as an RLlib multi-agent env whose episodes are matchups of a league.

    ``config`` (RLlib's ``env_config``):

    * ``game``: keyword arguments of :func:`cone_env.parallel_env` (``num_attackers``
      and any :class:`GameParams` field, ``max_cycles``);
    * ``scripted_defenders`` / ``scripted_attackers``: policy specs the other role's
      learner meets (a spec listed twice is met twice as often);
    * ``p_scripted``, ``p_past``: the share of episodes against a scripted opponent and
      against a frozen past copy; the rest is self-play;
    * ``radial_until_sensed`` (default True): the learned attacker (trained or frozen)
      moves radially toward the target centre while it does not sense the defender, the
      paper's rule, so that it learns what to do once it senses it. Without it the
      attacker's trivial best reply is to leave through the outer arc at once (an
      evasion, reward 0, as good as a breach under the capture-only reward);
    * ``distance_shaping``, ``path_shaping`` (default 0, off): the defender's reward
      gains the potential-based shaping of :class:`cone_env.gym_env.RoleGame` (approach
      the attacker; stand on its radial path to the target), within each engagement and
      0 on the step it ends; the attacker's reward stays the game's, so with shaping on
      the rewards are no longer zero-sum (captures are still counted from the game);
    * ``seed``: the matchup draws (the game's seed is RLlib's, passed to ``reset``).

    Agent ids: ``"defender"`` and ``"attacker"`` are the learners, ``"frozen_defender"``
    and ``"frozen_attacker"`` a past copy of that role (see :data:`FROZEN`); an episode
    against a scripted opponent has the learner only. Rewards are the game's (zero-sum,
    +-1 per capture), plus the defender's shaping if on. Infos are the game's integers
    plus ``matchup``, the index into :func:`matchup_names`.
    """

    def __init__(self, config: dict[str, Any] | None = None) -> None:
        super().__init__()
        cfg = dict(config or {})
        self.env = ParallelPettingZooEnv(parallel_env(**dict(cfg.get("game", {}))))
        self.params: GameParams = self.env.par_env.params
        self.scripted = {r: [str(s) for s in cfg.get(f"scripted_{r}s", ())] for r in ROLES}
        self.p_scripted = float(cfg.get("p_scripted", 0.5))
        self.p_past = float(cfg.get("p_past", 0.25))
        if min(self.p_scripted, self.p_past) < 0 or self.p_scripted + self.p_past > 1:
            raise ValueError("p_scripted and p_past must be >= 0 with a sum <= 1, got "
                             f"{self.p_scripted} and {self.p_past}")
        self.radial = bool(cfg.get("radial_until_sensed", True))
        self.k_dist = float(cfg.get("distance_shaping", 0.0))
        self.k_path = float(cfg.get("path_shaping", 0.0))
        self.names = matchup_names(cfg)
        self.rng = np.random.default_rng(cfg.get("seed"))
        obs_space = self.env.par_env.observation_space("defender")
        act_space = self.env.par_env.action_space("defender")
        self.possible_agents = ["defender", "attacker", *FROZEN.values()]
        self.agents = []
        self.observation_spaces = dict.fromkeys(self.possible_agents, obs_space)
        self.action_spaces = dict.fromkeys(self.possible_agents, act_space)
        self.observation_space = gym.spaces.Dict(self.observation_spaces)
        self.action_space = gym.spaces.Dict(self.action_spaces)
        self._policies: dict[tuple[str, str], Policy] = {}
        self._ids: dict[str, str | None] = {}
        self._scripted: Policy | None = None
        self._obs: dict[str, np.ndarray] = {}
        self._code = 0

    def _policy(self, role: str, spec: str) -> Policy:
        # one instance per spec, reused: loading a model file once per env copy
        key = (role, spec)
        if key not in self._policies:
            self._policies[key] = make_policy(spec, role, self.params)
        return self._policies[key]

    def _draw(self) -> None:
        """This episode's matchup: the agent id of each role (None: scripted)."""
        u = self.rng.random()
        learners = [r for r in ROLES if self.scripted[_other(r)]]
        self._scripted = None
        if u < self.p_scripted and learners:
            role = learners[int(self.rng.integers(len(learners)))]
            opts = self.scripted[_other(role)]
            spec = opts[int(self.rng.integers(len(opts)))]
            self._ids = {role: role, _other(role): None}
            self._scripted = self._policy(_other(role), spec)
            self._scripted.reset(1, [int(self.rng.integers(2**31))])
            self._code = self.names.index(f"{role}_vs_{_label(spec)}")
        elif u < self.p_scripted + self.p_past:
            role = ROLES[int(self.rng.integers(2))]
            self._ids = {role: role, _other(role): FROZEN[_other(role)]}
            self._code = self.names.index(f"{role}_vs_past")
        else:
            self._ids = {"defender": "defender", "attacker": "attacker"}
            self._code = 0

    def _potential(self) -> float:
        """The defender's shaping potential (RoleGame's, shaping_gamma = 1)."""
        game = self.env.par_env.game
        xd, xa = game.xd[0], game.xa[0]
        total = self.k_dist * float(np.hypot(*(xd - xa)))
        if self.k_path:
            ra = float(np.hypot(*xa))
            u = xa / max(ra, 1e-12)
            s = min(max(float(xd @ u), min(self.params.r0, ra)), ra)
            total += self.k_path * float(np.hypot(*(xd - s * u)))
        return -total / self.params.r_out

    def _out(self, d: dict[str, Any]) -> dict[str, Any]:
        return {aid: d[r] for r, aid in self._ids.items() if aid is not None}

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        if seed is not None:  # RLlib seeds the first reset of each env copy
            self.rng = np.random.default_rng([int(seed), 7])
        self._draw()
        obs, infos = self.env.reset(seed=seed, options=options)
        self._obs = obs
        self.agents = [a for a in self._ids.values() if a is not None]
        infos = {r: {**infos.get(r, {}), "matchup": self._code} for r in ROLES}
        return self._out(obs), self._out(infos)

    def step(self, action_dict: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        actions: dict[str, np.ndarray] = {}
        for role, aid in self._ids.items():
            if aid is None:
                assert self._scripted is not None
                actions[role] = self._scripted.act(self._obs[role][None].astype(np.float64))[0]
                continue
            a = np.asarray(action_dict[aid], dtype=np.float64)
            if role == "attacker" and self.radial:
                a = radial_until_sensed(self._obs[role][None], a[None])[0]
            actions[role] = a
        shaped = self.k_dist > 0 or self.k_path > 0
        phi0 = self._potential() if shaped else 0.0
        obs, rew, term, trunc, infos = self.env.step(actions)
        self._obs = obs
        if shaped and not infos["defender"]["event"]:  # (0 on the step an engagement ends)
            rew = {**rew, "defender": rew["defender"] + self._potential() - phi0}
        infos = {r: {**infos[r], "matchup": self._code} for r in ROLES}
        terms = {**self._out(term), "__all__": bool(term["__all__"])}
        truncs = {**self._out(trunc), "__all__": bool(trunc["__all__"])}
        if terms["__all__"] or truncs["__all__"]:
            self.agents = []
        return self._out(obs), self._out(rew), terms, truncs, self._out(infos)

    def close(self) -> None:
        self.env.close()


def league_mapping_fn(
    past_defenders: Sequence[str], past_attackers: Sequence[str]
) -> Callable[..., str]:
    """The agent-to-module mapping: learners to their own module, a frozen agent to a
    past copy of its role drawn uniformly (a plain function of two tuples, so it pickles
    to the env runners without the callback)."""
    past = {"frozen_defender": tuple(past_defenders), "frozen_attacker": tuple(past_attackers)}

    def mapping(agent_id: str, episode: Any = None, **kwargs: Any) -> str:
        if agent_id in past:
            return random.choice(past[agent_id])
        return str(agent_id)

    return mapping


# ----------------------------------------------------------------- export
def _actor_modules(module: Any) -> list[Any]:
    """The torch layers of the actor's mean, in order: the actor encoder's, then the
    policy head's (RLlib's default PPO module)."""
    enc = getattr(module, "encoder", None)
    pi = getattr(module, "pi", None)
    if enc is None or pi is None:
        raise ValueError(f"only RLlib's default PPO RLModules export, not {type(module).__name__}")
    actor = getattr(enc, "actor_encoder", None) or getattr(enc, "encoder", None)
    seqs = []
    for part in (actor, pi):
        mlp = getattr(getattr(part, "net", None), "mlp", None)
        if mlp is None:
            raise ValueError(f"only MLP actors export (no MLP in {type(part).__name__})")
        seqs.extend(list(mlp))
    return seqs


def mlp_layers_from_rllib(module: Any) -> list[tuple[np.ndarray, np.ndarray]]:
    """The layers ``(W, b)`` of the deterministic actor of an RLlib PPO RLModule:
    ``Linear`` layers with ``tanh`` between them, the last one cut to the Gaussian's
    mean. Anything else (ReLU, layer norm, CNN, LSTM, a non-Gaussian action) is refused."""
    import torch.nn as nn

    mods = _actor_modules(module)
    ok = len(mods) % 2 == 1 and all(
        isinstance(m, nn.Linear if i % 2 == 0 else nn.Tanh) for i, m in enumerate(mods)
    )
    if not ok:
        kinds = ", ".join(type(m).__name__ for m in mods)
        raise ValueError(f"only Linear-Tanh-...-Linear actors export (fcnet_activation='tanh', "
                         f"no head_fcnet_hiddens, no layer norm), got: {kinds}")
    dist = getattr(module.get_inference_action_dist_cls(), "__name__", "?")
    if dist != "TorchDiagGaussian":
        raise ValueError(f"only diagonal-Gaussian actors export, not {dist}")
    obs_shape = tuple(module.observation_space.shape or ())
    act_shape = tuple(module.action_space.shape or ())
    if obs_shape != (7,) or act_shape != (2,):
        raise ValueError(f"the module's spaces are {obs_shape} -> {act_shape}, not the game's "
                         "(7,) observations and (2,) actions")
    layers = layers_from_linear([m for m in mods if isinstance(m, nn.Linear)])
    w, b = layers[-1]
    if w.shape[1] not in (2, 4):  # mean, or mean and log std (free_log_std: mean only)
        raise ValueError(f"the policy head has {w.shape[1]} outputs, expected 2 or 4")
    layers[-1] = (w[:, :2].copy(), b[:2].copy())
    return layers


def rllib_deterministic_actions(
    module: Any, obs: np.ndarray, clip: float | None = 1.0
) -> np.ndarray:
    """What RLlib's env runner sends to the env with ``explore=False``: the action
    distribution's deterministic sample, then clipped to the action space (the
    ``normalize_actions`` connector's clip; the Box is [-1, 1], so no rescaling)."""
    import torch

    with torch.no_grad():
        out = module.forward_inference({"obs": torch.as_tensor(np.asarray(obs, np.float32))})
        dist = module.get_inference_action_dist_cls().from_logits(out["action_dist_inputs"])
        a = dist.to_deterministic().sample().double().numpy()
    return a if clip is None else np.clip(a, -clip, clip)


def mlp_policy_from_rllib(
    module: Any,
    params: GameParams,
    role: str,
    *,
    radial: bool = False,
    check: int = 256,
    seed: int = 0,
) -> MLPPolicy:
    """The deterministic actor of ``module`` as an :class:`MLPPolicy` (numpy, float64).

    ``check`` observations (uniform in the observation box) are played by both; a
    difference above 1e-4 raises ``ValueError`` (an export that would change what the
    model does is refused rather than written)."""
    layers = mlp_layers_from_rllib(module)
    pol = MLPPolicy(params, role, layers, np.zeros(7), np.ones(7), "obs", radial,
                    action_clip=1.0)
    if check:
        low, high = obs_bounds()
        obs = np.random.default_rng(seed).uniform(low, high, (check, 7)).astype(np.float32)
        want = rllib_deterministic_actions(module, obs)
        got = pol.forward(obs.astype(np.float64))
        err = float(np.abs(got - want).max())
        if not err <= 1e-4:
            raise ValueError(f"the exported actor differs from the RLModule by {err:.3g}; "
                             "refusing to write a policy that plays differently")
    return pol


def policy_file_from_rllib(
    module: Any,
    path: str | Path,
    role: str,
    params: GameParams,
    *,
    radial: bool = False,
    name: str = "",
    command: str = "",
    trained: dict[str, Any] | None = None,
) -> Path:
    """Write the deterministic actor of an RLlib PPO RLModule as a policy file
    (``kind="mlp"``, ``features="obs"``, ``action_clip=1``), checked against the module
    (see :func:`mlp_policy_from_rllib`). ``radial``: the attacker was trained with
    ``radial_until_sensed`` and plays so (``meta["radial_until_sensed"]``)."""
    pol = mlp_policy_from_rllib(module, params, role, radial=radial)
    meta = exported_actor_meta(
        path, role, name=name, radial=radial, command=command, trained=trained,
        source="RLlib PPO RLModule actor (deterministic: the Gaussian mean, clipped)",
    )
    return save_policy_file(path, meta, pol.arrays())


# ----------------------------------------------------------------- callback
def _role_module(algorithm: Any, role: str) -> Any:
    return algorithm.get_module(role)


class LeagueCallback(RLlibCallback):
    """League bookkeeping, evaluation, curves and export for :class:`LeagueEnv` runs.

    On the driver: at start and every ``snapshot_every`` iterations, a frozen copy of
    each learner joins the league (``defender_v0``, ``attacker_v0``, ... at most
    ``max_past`` per role, the oldest dropped); every ``eval_every`` iterations (and at
    the last iteration) both learners' exported actors play ``eval_trials`` x
    ``eval_attackers`` against the analytic opponents (seed ``eval_seed``); each
    iteration appends a row to ``out_dir/curves.csv``. The last iteration is
    ``final_iteration``, or the one after which another would exceed ``time_budget_s``
    from the start (``result["league"]["final"]`` says so, for the stopper); then the
    policy files ``out_dir/{defender,attacker}_selfplay.npz`` are written
    (``per_trial``: in ``out_dir/lr<lr>_seed<seed>/``, one folder per Tune trial). On
    the env runners: each episode logs its learners' capture percentage under its matchup.
    """

    def __init__(
        self,
        *,
        snapshot_every: int = 5,
        max_past: int = 8,
        eval_every: int = 5,
        eval_trials: int = 20,
        eval_attackers: int = 100,
        eval_seed: int = 12345,
        out_dir: str | None = None,
        final_iteration: int | None = None,
        command: str = "",
        tag: str = "selfplay",
        per_trial: bool = False,
        time_budget_s: float | None = None,
    ) -> None:
        super().__init__()
        self.snapshot_every = int(snapshot_every)
        self.max_past = int(max_past)
        self.eval_every = int(eval_every)
        self.eval_trials = int(eval_trials)
        self.eval_attackers = int(eval_attackers)
        self.eval_seed = int(eval_seed)
        self.out_dir = out_dir
        self.final_iteration = final_iteration
        self.command = command
        self.tag = tag
        self.per_trial = per_trial
        self.time_budget_s = time_budget_s
        self.past: dict[str, list[str]] = {r: [] for r in ROLES}
        self.made = 0
        self.t0 = time.time()

    # -- env runners
    def on_episode_end(self, *, episode: Any, env_runner: Any = None,
                       metrics_logger: Any = None, **kwargs: Any) -> None:
        if metrics_logger is None or env_runner is None:
            return
        infos = episode.get_infos(-1)
        info = next(iter(infos.values()), None) if infos else None
        if not info or "matchup" not in info:
            return
        names = matchup_names(env_runner.config.env_config)
        name = names[int(info["matchup"])]
        # sums, reduced over the iteration's episodes and added across env runners; the
        # driver divides (RLlib's "mean" of several env runners is a mean of their means)
        metrics_logger.log_value(f"captures/{name}", int(info["captures"]), reduce="sum")
        metrics_logger.log_value(f"engagements/{name}", int(info["engagement"]), reduce="sum")
        metrics_logger.log_value(f"episodes/{name}", 1, reduce="sum")

    # -- driver
    def on_algorithm_init(self, *, algorithm: Any, metrics_logger: Any = None,
                          **kwargs: Any) -> None:
        self.t0 = time.time()
        if self.per_trial and self.out_dir:  # one folder per Tune trial
            cfg = algorithm.config
            self.out_dir = str(Path(self.out_dir) / f"lr{cfg.lr:g}_seed{cfg.seed}")
        self._snapshot(algorithm)

    def _snapshot(self, algorithm: Any) -> None:
        from ray.rllib.utils.numpy import convert_to_numpy

        k = self.made
        states: dict[str, Any] = {}
        for role in ROLES:
            mid = f"{role}_v{k}"
            module = _role_module(algorithm, role)
            algorithm.add_module(module_id=mid, module_spec=RLModuleSpec.from_module(module))
            states[mid] = convert_to_numpy(module.get_state())
            self.past[role].append(mid)
            while len(self.past[role]) > self.max_past:
                algorithm.remove_module(self.past[role].pop(0))
        self.made += 1
        # a new module starts random: give it the learner's current weights on the
        # learners, and push them to every env runner directly (a weight sync within the
        # same iteration is skipped by the env runners: same weights sequence number)
        algorithm.learner_group.set_weights(states)
        fn = league_mapping_fn(self.past["defender"], self.past["attacker"])

        def install(er: Any) -> None:
            for mid, st in states.items():
                er.module[mid].set_state(st)
            er.config.multi_agent(policy_mapping_fn=fn)

        algorithm.env_runner_group.foreach_env_runner(install, local_env_runner=True)
        algorithm.config._is_frozen = False
        algorithm.config.multi_agent(policy_mapping_fn=fn)
        algorithm.config.freeze()

    def on_train_result(self, *, algorithm: Any, metrics_logger: Any = None,
                        result: dict[str, Any], **kwargs: Any) -> None:
        it = int(result["training_iteration"])
        elapsed = time.time() - self.t0
        # the last iteration: the count is reached, or another one would exceed the budget
        final = (self.final_iteration is not None and it >= self.final_iteration) or (
            self.time_budget_s is not None and elapsed * (it + 1) / it > self.time_budget_s)
        try:
            row = self._row(result)
            if (self.eval_every and it % self.eval_every == 0) or final or it == 1:
                row.update(self.evaluate(algorithm))
        except Exception as e:  # a curve row is not worth a run; the final export is
            if final:
                raise
            print(f"LeagueCallback: iteration {it}: no curve row ({type(e).__name__}: {e})")
            row = {"iteration": it}
        result["league"] = {"past_per_role": len(self.past["defender"]), "snapshots": self.made,
                            "final": bool(final),
                            **{k: v for k, v in row.items() if k.startswith("eval_")}}
        if self.out_dir:
            self._append(Path(self.out_dir) / "curves.csv", row)
        if final and self.out_dir:
            self.export(algorithm, Path(self.out_dir), iteration=it,
                        env_steps=row["env_steps"])
        if self.snapshot_every and it % self.snapshot_every == 0 and not final:
            self._snapshot(algorithm)

    def _row(self, result: dict[str, Any]) -> dict[str, Any]:
        er = result.get("env_runners", {})
        rets = er.get("module_episode_returns_mean", {}) or {}
        # an iteration may end no episode: RLlib then reports NaN for their metrics
        row: dict[str, Any] = {
            "iteration": int(result["training_iteration"]),
            "env_steps": _int(result.get("num_env_steps_sampled_lifetime")),
            "wall_s": round(time.time() - self.t0, 1),
            "episodes": _int(er.get("num_episodes")),
            "defender_return_mean": _num(rets.get("defender")),
            "attacker_return_mean": _num(rets.get("attacker")),
            "league_past_per_role": len(self.past["defender"]),
        }
        sums: dict[str, dict[str, float]] = {}
        for prefix in ("captures", "engagements", "episodes"):  # flat "a/b" keys or nested
            found = {k.split("/", 1)[1]: v for k, v in er.items()
                     if isinstance(k, str) and k.startswith(prefix + "/")}
            found.update(er.get(prefix) or {})
            sums[prefix] = {k: _num(v) for k, v in found.items()}
        for key in sorted(sums["engagements"]):
            n, c = sums["engagements"][key], sums["captures"].get(key, math.nan)
            ok = math.isfinite(n) and n > 0
            row[f"train_capture_pct/{key}"] = round(100.0 * c / n, 3) if ok else math.nan
            row[f"train_episodes/{key}"] = sums["episodes"].get(key, math.nan) if ok else 0
        return row

    def evaluate(self, algorithm: Any) -> dict[str, float]:
        """Both learners' deterministic actors against the analytic opponents: capture
        percentage (mean over trials) with its 95% interval."""
        from cone_env.evaluate import evaluate

        params = self._params(algorithm)
        radial = bool(algorithm.config.env_config.get("radial_until_sensed", True))
        out: dict[str, float] = {}
        for role in ROLES:
            pol = mlp_policy_from_rllib(_role_module(algorithm, role), params, role,
                                        radial=radial and role == "attacker")
            d, a = (pol, "analytic") if role == "defender" else ("analytic", pol)
            res = evaluate(d, a, params, trials=self.eval_trials,
                           attackers=self.eval_attackers, seed=self.eval_seed)
            mean, (lo, hi) = res.summary()
            key = "eval_defender_vs_analytic" if role == "defender" else \
                "eval_analytic_vs_attacker"
            out[key] = round(float(mean), 3)
            out[key + "_lo"], out[key + "_hi"] = round(float(lo), 3), round(float(hi), 3)
        return out

    @staticmethod
    def _params(algorithm: Any) -> GameParams:
        game = dict(algorithm.config.env_config.get("game", {}))
        game.pop("max_cycles", None)
        return GameParams.resolve(None, **game)

    def export(self, algorithm: Any, out: Path, *, iteration: int, env_steps: int) -> list[Path]:
        """Write both learners' policy files into ``out`` (``<role>_<tag>.npz``) and a
        JSON of what was trained."""
        params = self._params(algorithm)
        cfg = algorithm.config
        radial = bool(cfg.env_config.get("radial_until_sensed", True))
        trained = {"algo": "RLlib PPO (new API stack), self-play league",
                   "ray": _ray_version(), "iterations": iteration, "env_steps": env_steps,
                   "lr": cfg.lr, "seed": cfg.seed, "env_config": json.dumps(cfg.env_config,
                                                                          sort_keys=True)}
        paths = []
        for role in ROLES:
            paths.append(policy_file_from_rllib(
                _role_module(algorithm, role), out / f"{role}_{self.tag}.npz", role, params,
                radial=radial and role == "attacker", name=f"{role}_{self.tag}",
                command=self.command, trained=trained))
        return paths

    @staticmethod
    def _append(path: Path, row: dict[str, Any]) -> None:
        # the columns can grow (a matchup seen for the first time): rewrite the file then
        path.parent.mkdir(parents=True, exist_ok=True)
        rows: list[dict[str, Any]] = []
        fields: list[str] = []
        if path.exists():
            with path.open(newline="") as f:
                reader = csv.DictReader(f)
                fields = list(reader.fieldnames or [])
                rows = list(reader)
        new = [k for k in row if k not in fields]
        if new or not path.exists():
            fields += new
            with path.open("w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=fields)
                w.writeheader()
                w.writerows([*rows, row])
        else:
            with path.open("a", newline="") as f:
                csv.DictWriter(f, fieldnames=fields).writerow(row)


def _num(v: Any) -> float:
    try:
        return round(float(v), 5)
    except (TypeError, ValueError):
        return math.nan


def _int(v: Any) -> int:
    x = _num(v)
    return int(x) if math.isfinite(x) else 0


def _ray_version() -> str:
    import ray

    return str(ray.__version__)
