"""Policy names and model files as policies: ``make_policy(spec, role, params)``.

The layer above the policies (``cone_env.policy``'s protocol, ``agents``,
``baselines``), so none of them imports it; the envs, the evaluator and the CLI
build their policies here.

``spec`` is a name of :data:`POLICY_NAMES`, the path of a policy file (``.npz``,
:mod:`cone_env.baselines.policy_file`: arrays and a JSON description, nothing executed on
load) or of a Stable-Baselines3 model (``.zip``, loaded only with ``trusted=True``: it
is unpickled, which runs code), or a :class:`Policy`.
``learned`` is the best committed model of the role, listed in
``baselines/models/learned.json``; every committed model is a spec by its name too
(``defender_cma``, ``attacker_ppo_8m``, ... see :func:`committed_models`). Both are
resolved inside the installed package, so they work from any working directory.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from cone_env.params import GameParams
from cone_env.policy import ROLES, Policy

__all__ = ["POLICY_NAMES", "committed_models", "learned_model_path", "make_policy"]

POLICY_NAMES = (
    "analytic",
    "analytic-full",
    "analytic-aware",
    "learned",
    "pure-pursuit",
    "pure-evader",
    "radial",
    "random",
    "center",
)


def _models_dir() -> Path:
    import cone_env.baselines

    return Path(cone_env.baselines.__file__).resolve().parent / "models"


def committed_models() -> dict[str, Path]:
    """The policy files shipped with the package, by name (their file stem)."""
    return {p.stem: p for p in sorted(_models_dir().glob("*.npz"))}


def learned_model_path(role: str) -> Path:
    """The committed model that ``learned`` names for ``role`` (``learned.json``)."""
    models = _models_dir()
    index = models / "learned.json"
    try:
        entry = json.loads(index.read_text())[role]
    except (OSError, KeyError, json.JSONDecodeError) as e:
        raise ValueError(f"no learned {role} model is listed in {index} ({e})") from e
    return models / str(entry["file"])


def _registry() -> dict[str, Callable[[GameParams, str], Policy]]:
    # imported when first asked for: only what is used gets loaded
    from cone_env.agents import AnalyticAttacker, AnalyticDefender
    from cone_env.baselines import (
        CenterDefender,
        PureEvaderAttacker,
        PurePursuitDefender,
        RadialAttacker,
        RandomPolicy,
    )

    def analytic(params: GameParams, role: str) -> Policy:
        cls = AnalyticDefender if role == "defender" else AnalyticAttacker
        return cls(params, role)

    def analytic_full(params: GameParams, role: str) -> Policy:
        if role != "defender":
            raise ValueError("policy 'analytic-full' plays defender, not attacker")
        return AnalyticDefender(params, role, mode="full")

    def analytic_aware(params: GameParams, role: str) -> Policy:
        if role != "attacker":
            raise ValueError("policy 'analytic-aware' plays attacker, not defender")
        return AnalyticAttacker(params, role, capture_aware=True)

    def learned(params: GameParams, role: str) -> Policy:
        return _from_file(learned_model_path(role), params, role)

    return {
        "analytic": analytic,
        "analytic-full": analytic_full,
        "analytic-aware": analytic_aware,
        "learned": learned,
        "pure-pursuit": PurePursuitDefender,
        "pure-evader": PureEvaderAttacker,
        "radial": RadialAttacker,
        "random": RandomPolicy,
        "center": CenterDefender,
    }


def _from_file(path: Path, params: GameParams, role: str, trusted: bool = False) -> Policy:
    if path.suffix == ".npz":
        from cone_env.baselines.policy_file import load_policy_file

        return load_policy_file(path, params, role)
    from cone_env.baselines.sb3 import SB3Policy

    return SB3Policy.load(path, params, role, trusted=trusted)


def make_policy(
    spec: str | Path | Policy, role: str, params: GameParams, *, trusted: bool = False
) -> Policy:
    """A policy from a name in ``POLICY_NAMES``, a model path, or a Policy.

    ``trusted``: load an SB3 ``.zip`` (unpickled, so it can run code); without it a
    zip is refused with a message saying why.
    """
    if isinstance(spec, Policy):
        if spec.role != role:
            raise ValueError(f"policy {spec.name!r} plays {spec.role}, not {role}")
        return spec
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    if not isinstance(spec, (str, Path)):
        raise ValueError(
            f"policy must be a name ({', '.join(POLICY_NAMES)}), the path of a model file "
            f"or a Policy, got {spec!r}"
        )
    spec = str(spec)
    reg = _registry()
    if spec in reg:
        return reg[spec](params, role)
    models = committed_models()
    if spec in models:
        return _from_file(models[spec], params, role)
    if spec.endswith((".zip", ".npz")) or Path(spec).exists():
        return _from_file(Path(spec), params, role, trusted)
    raise ValueError(
        f"unknown policy {spec!r}: expected one of {', '.join(POLICY_NAMES)}, a committed "
        f"model ({', '.join(models)}) or the path of a model file (.npz policy file or "
        "SB3 .zip)"
    )
