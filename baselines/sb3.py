"""Loader for Stable-Baselines3 models trained on the single-agent views."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from cone_env.params import GameParams
from cone_env.policy import ROLES, Policy, radial_until_sensed

__all__ = ["SB3Policy", "load_model"]

ALGOS = ("PPO", "SAC", "TD3", "A2C", "DDPG")


def load_model(path: str | Path) -> Any:
    """Load an SB3 model file, whichever algorithm saved it.

    Raises ``ValueError`` with one readable line for a missing, truncated or
    corrupt file, or one that is not an SB3 model.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"model file not found: {path}")
    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data").decode())
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError, OSError) as e:
        raise ValueError(f"not a readable Stable-Baselines3 model file: {path} ({e})") from e
    try:
        import stable_baselines3 as sb3
    except ImportError as e:  # pragma: no cover - depends on the install
        raise ValueError('loading SB3 models needs: pip install "cone-env[train]"') from e
    # try the algorithm the saved policy class names first, then the others
    text = json.dumps(data.get("policy_class", "")).lower()
    order = sorted(ALGOS, key=lambda a: a.lower() not in text)
    errors = []
    for algo in order:
        try:
            return getattr(sb3, algo).load(path, device="cpu")
        except Exception as e:  # try the next algorithm; all failures are reported
            errors.append(f"{algo}: {type(e).__name__}: {e}")
    raise ValueError(f"could not load {path} as an SB3 model ({'; '.join(errors)[:300]})")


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
        space = getattr(model, "observation_space", None)
        if space is not None and tuple(space.shape) != (7,):
            raise ValueError(
                f"model {path or model!r} expects observations of shape {space.shape}, not (7,)"
            )
        meta = getattr(model, "cone_env_meta", None)
        meta = meta if isinstance(meta, dict) else {}
        trained_role = meta.get("role")
        if trained_role is not None and trained_role != role:
            raise ValueError(f"model {path or model!r} was trained as {trained_role}, not {role}")
        self.radial_until_sensed = bool(meta.get("radial_until_sensed", False))

    @classmethod
    def load(cls, path: str | Path, params: GameParams, role: str) -> SB3Policy:
        if role not in ROLES:
            raise ValueError(f"role must be one of {ROLES}, got {role!r}")
        return cls(load_model(path), params, role, str(path))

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
