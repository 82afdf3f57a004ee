"""Stable-Baselines3 models: loaded only when trusted, and converted to policy files.

An SB3 ``.zip`` is unpickled on load, and unpickling runs whatever code the file
holds. So :func:`load_model` refuses a zip unless the caller says it trusts the
file (``trusted=True``; ``cone-eval ... --trust-model``), and then loads it once,
with the algorithm the zip's own JSON names (nothing is unpickled to find it).
:func:`policy_file_from_sb3` writes the network of a trusted PPO/A2C model as a
policy file (:mod:`cone_env.baselines.policy_file`: arrays and JSON, nothing
executed on load); ``cone-eval convert`` does it from the command line, and the
committed models are such files.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from cone_env.baselines.policy_file import (
    exported_actor_meta,
    layers_from_linear,
    save_policy_file,
)

from cone_env.params import GameParams
from cone_env.policy import ROLES, Policy, radial_until_sensed

__all__ = ["ALGOS", "SB3Policy", "algorithm_of", "load_model", "policy_file_from_sb3"]

ALGOS = ("PPO", "A2C", "SAC", "TD3", "DDPG")

UNTRUSTED = (
    "refusing to load {path}: an SB3 .zip is unpickled on load, which can run any code "
    "the file holds. Load it only if you trust where it came from: trusted=True in "
    "Python, --trust-model on cone-eval (or convert it once to a policy file that runs "
    "no code: cone-eval convert {path} OUT.npz --role ROLE --trust-model)"
)


def _read_data(path: Path) -> dict[str, Any]:
    """The JSON ``data`` entry of an SB3 zip (read as text, nothing unpickled)."""
    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data").decode())
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError, OSError) as e:
        raise ValueError(f"not a readable Stable-Baselines3 model file: {path} ({e})") from e
    if not isinstance(data, dict):
        raise ValueError(f"not a Stable-Baselines3 model file: {path} (data is not a JSON object)")
    return data


def algorithm_of(data: dict[str, Any]) -> str:
    """The SB3 algorithm that saved ``data`` (a zip's JSON), from fields only it saves."""
    meta = data.get("cone_env_meta")
    if isinstance(meta, dict) and str(meta.get("algo", "")).upper() in ALGOS:
        return str(meta["algo"]).upper()  # written by scripts/train.py
    if "clip_range" in data:
        return "PPO"
    if "target_entropy" in data:
        return "SAC"
    if "policy_delay" in data:
        return "DDPG" if data.get("policy_delay") == 1 else "TD3"
    if "n_steps" in data:
        return "A2C"
    raise ValueError("cannot tell which SB3 algorithm saved this model")


def load_model(path: str | Path, *, trusted: bool = False) -> Any:
    """Load an SB3 model file, only with ``trusted=True`` (unpickling runs code).

    Raises ``ValueError`` with one readable line for an untrusted, missing,
    truncated or corrupt file, or one that is not an SB3 model.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"model file not found: {path}")
    if not trusted:
        raise ValueError(UNTRUSTED.format(path=path))
    data = _read_data(path)
    try:
        algo = algorithm_of(data)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    try:
        import stable_baselines3 as sb3
    except ImportError as e:  # pragma: no cover - depends on the install
        raise ValueError('loading SB3 models needs: pip install "cone-env[train]"') from e
    try:
        return getattr(sb3, algo).load(path, device="cpu")
    except Exception as e:  # one readable line, whatever SB3 or torch raised
        raise ValueError(f"could not load {path} as an SB3 {algo} model ({type(e).__name__}: "
                         f"{str(e)[:200]})") from e


def _role_meta(model: Any) -> dict[str, Any]:
    meta = getattr(model, "cone_env_meta", None)
    return meta if isinstance(meta, dict) else {}


class SB3Policy(Policy):
    """A trained SB3 model used through the policy protocol (deterministic actions).

    Models saved by ``scripts/train.py`` carry a ``cone_env_meta`` dict (the role
    they were trained for and the env options that shape their actions). A model
    trained with ``radial_until_sensed`` plays the same way here: radial toward the
    target centre while it does not sense the defender.
    """

    name: ClassVar[str] = "sb3"
    fork_safe: ClassVar[bool] = False  # torch's thread pools and forked processes

    def __init__(self, model: Any, params: GameParams, role: str, path: str = "") -> None:
        super().__init__(params, role)
        self.model = model
        self.path = path
        label = path or repr(model)
        obs_space = getattr(model, "observation_space", None)
        if obs_space is not None and tuple(obs_space.shape) != (7,):
            raise ValueError(
                f"model {label} expects observations of shape {obs_space.shape}, not (7,)"
            )
        act_space = getattr(model, "action_space", None)
        if act_space is not None and tuple(getattr(act_space, "shape", ()) or ()) != (2,):
            raise ValueError(
                f"model {label} has action space {act_space}; the game's commands are "
                "Box(-1, 1, (2,))"
            )
        meta = _role_meta(model)
        trained_role = meta.get("role")
        if trained_role is not None and trained_role != role:
            raise ValueError(f"model {label} was trained as {trained_role}, not {role}")
        self.radial_until_sensed = bool(meta.get("radial_until_sensed", False))

    @classmethod
    def load(
        cls, path: str | Path, params: GameParams, role: str, *, trusted: bool = False
    ) -> SB3Policy:
        """Load ``path`` (only with ``trusted=True``, see :func:`load_model`)."""
        if role not in ROLES:
            raise ValueError(f"role must be one of {ROLES}, got {role!r}")
        return cls(load_model(path, trusted=trusted), params, role, str(path))

    def _act(self, obs: np.ndarray) -> np.ndarray:
        # one torch thread for these small networks: on a busy machine torch's default
        # (one thread per core) made evaluations 20x slower; restored afterwards
        import torch

        threads = torch.get_num_threads()
        if threads != 1:
            torch.set_num_threads(1)
        try:
            actions, _ = self.model.predict(np.asarray(obs, dtype=np.float32), deterministic=True)
        finally:
            if threads != 1:
                torch.set_num_threads(threads)
        actions = np.asarray(actions, dtype=np.float64).reshape(len(obs), 2)
        if self.radial_until_sensed:
            actions = radial_until_sensed(obs, actions)
        return actions


def policy_file_from_sb3(
    model: Any, path: str | Path, role: str, *, name: str = "", command: str = ""
) -> Path:
    """Write the actor of an SB3 PPO/A2C model as a policy file (``kind="mlp"``).

    The file plays exactly the model's deterministic action: its Gaussian mean
    (``mlp_extractor.policy_net`` then ``action_net``, ``tanh`` between layers) on
    the raw observation, clipped to the action space as ``model.predict`` clips it.
    Other actors (SAC's and TD3's squashed ones, non-tanh or non-MLP networks) are
    refused, so a conversion never changes what a model does.
    """
    import torch.nn as nn
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.torch_layers import FlattenExtractor

    pol = model.policy
    if not isinstance(pol, ActorCriticPolicy):
        raise ValueError(f"only PPO/A2C actor-critic models convert, not {type(pol).__name__}")
    if not isinstance(pol.features_extractor, FlattenExtractor) or pol.squash_output:
        raise ValueError("only models with a flat observation and unsquashed actions convert")
    if not pol.share_features_extractor and not isinstance(
        pol.pi_features_extractor, FlattenExtractor
    ):
        raise ValueError("only models with a flat observation convert")
    mods = list(pol.mlp_extractor.policy_net)
    linears = [m for m in mods if isinstance(m, nn.Linear)]
    if any(not isinstance(m, (nn.Linear, nn.Tanh)) for m in mods) or len(mods) != 2 * len(
        linears
    ):
        raise ValueError("only Linear-Tanh actor networks convert (net_arch with tanh)")
    if tuple(model.observation_space.shape) != (7,) or tuple(model.action_space.shape) != (2,):
        raise ValueError("the model's spaces are not the game's (7,) observations, (2,) actions")
    if getattr(getattr(model, "env", None), "obs_rms", None) is not None:
        raise ValueError("models trained under VecNormalize do not convert")
    meta = _role_meta(model)
    if meta.get("role") not in (None, role):
        raise ValueError(f"the model was trained as {meta['role']}, not {role}")
    layers = layers_from_linear([*linears, pol.action_net])
    arrays: dict[str, np.ndarray] = {"feat_mean": np.zeros(7), "feat_std": np.ones(7)}
    for i, (w, b) in enumerate(layers):
        arrays[f"W{i}"], arrays[f"b{i}"] = w, b
    out = exported_actor_meta(
        path, role, name=name, radial=bool(meta.get("radial_until_sensed", False)),
        command=command, source=f"SB3 {type(model).__name__} actor (deterministic)",
        trained={k: v for k, v in meta.items() if k != "role"},
    )
    return save_policy_file(path, out, arrays)
