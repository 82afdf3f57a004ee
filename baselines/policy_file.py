"""Policy files that run no code when loaded: arrays in a ``.npz`` plus a JSON description.

A policy file is a NumPy ``.npz`` archive read with ``allow_pickle=False`` (so
loading it can only ever produce numbers and strings). Its ``meta`` entry is a
JSON string::

    {"format": "cone-env-policy", "version": 1, "kind": "mlp" | "parametric",
     "role": "defender" | "attacker", "name": ..., "command": ..., ...}

and the other entries are the arrays the kind needs:

* ``mlp``: ``W0, b0, W1, b1, ...`` (a multilayer perceptron, ``tanh`` between
  layers, linear output), ``feat_mean``, ``feat_std`` (input standardisation,
  applied to the features named by ``meta["features"]``, see :func:`features`);
  ``meta["architecture"]`` repeats the layer sizes and activation, and
  ``meta["observation_space"]``/``meta["action_space"]`` the spaces it was made
  for; ``meta["action_clip"]`` (optional) clips each output to ``[-c, c]`` (SB3's
  ``predict`` does so for the converted models);
* ``parametric``: ``theta`` (the parameters of ``meta["family"]``, see
  :mod:`cone_env.baselines.parametric`).

``meta["radial_until_sensed"]`` (attackers) replays the paper's pre-sensing rule
on top, as the model was trained.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from cone_env.core import obs_bounds
from cone_env.geometry import dot2
from cone_env.params import GameParams
from cone_env.policy import ROLES, Policy, radial_until_sensed

__all__ = [
    "FEATURE_SETS",
    "FORMAT",
    "Featurizer",
    "MLPPolicy",
    "features",
    "layers_from_linear",
    "load_policy_file",
    "read_policy_file",
    "save_policy_file",
]

FORMAT = "cone-env-policy"
VERSION = 1

FEATURE_SETS = ("obs", "obs6", "geometric", "memory")
"""``obs``: the observation as it is, all 7 columns (the input of SB3 models, see
:func:`cone_env.baselines.sb3.policy_file_from_sb3`). ``obs6``: observation columns
0-5 (column 6, attackers remaining, is left out: its scale is the episode's length,
which differs between training and evaluation).
``geometric``: ``obs6`` plus the relative position of the other player, its distance,
and both players' radius and angle (angles divided by the cone half-angle), all from
the same observation. ``memory``: ``geometric`` plus what the policy saw earlier in
the engagement (see :class:`Featurizer`)."""

_MEMORY = 7  # own position at the engagement's start; a sensed flag, both positions then


class Featurizer:
    """Model inputs from a stream of observations, one row per game.

    For ``memory`` it remembers, per row, its own position at the engagement's start
    (time 0) and both positions at the first step the players were within the
    attacker's sensing radius: the analytic defender's plan depends on the first,
    its pursuit law on the second, and neither is in the current observation. Only
    the policy's own past observations are used. The other sets are stateless.
    """

    def __init__(self, params: GameParams, feature_set: str) -> None:
        if feature_set not in FEATURE_SETS:
            raise ValueError(f"feature_set must be one of {FEATURE_SETS}, got {feature_set!r}")
        self.params = params
        self.feature_set = feature_set
        self.mem = np.zeros((0, _MEMORY))

    @property
    def size(self) -> int:
        return self(np.zeros((1, 7)), update=False).shape[1]

    def reset(self, n: int) -> None:
        self.mem = np.zeros((n, _MEMORY))

    def __call__(self, obs: np.ndarray, update: bool = True) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float64)
        if self.feature_set != "memory":
            return features(o, self.params, self.feature_set)
        geo = features(o, self.params, "geometric")
        mem = self.mem if self.mem.shape[0] == len(o) else np.zeros((len(o), _MEMORY))
        if update:
            new = o[:, 5] == 0.0
            mem[new] = 0.0
            mem[new, 0:2] = o[new, 0:2]
            rel = o[:, 2:4] - o[:, 0:2]
            close = dot2(rel, rel) * self.params.r_out**2 <= self.params.rho_a**2
            first = close & (o[:, 4] > 0.5) & (mem[:, 2] == 0.0)
            mem[first, 2] = 1.0
            mem[first, 3:7] = o[first, 0:4]
            self.mem = mem
        return np.concatenate((geo, mem), axis=1)


def features(obs: np.ndarray, params: GameParams, feature_set: str) -> np.ndarray:
    """Stateless model inputs ``(n, k)`` from observations ``(n, 7)``: ``obs``, ``obs6``
    or ``geometric`` (see :data:`FEATURE_SETS`; ``memory`` needs a :class:`Featurizer`)."""
    o = np.asarray(obs, dtype=np.float64)
    if feature_set == "obs":
        return o
    base = o[:, 0:6]
    if feature_set == "obs6":
        return base
    if feature_set != "geometric":
        raise ValueError(f"feature_set must be one of {FEATURE_SETS}, got {feature_set!r}")
    own, other = o[:, 0:2], o[:, 2:4]
    rel = other - own
    dist = np.sqrt(dot2(rel, rel))[:, None]
    r_own = np.sqrt(dot2(own, own))[:, None]
    r_oth = np.sqrt(dot2(other, other))[:, None]
    ang_own = np.arctan2(own[:, 1:2], own[:, 0:1]) / params.phi
    ang_oth = np.arctan2(other[:, 1:2], other[:, 0:1]) / params.phi
    return np.concatenate((base, rel, dist, r_own, ang_own, r_oth, ang_oth), axis=1)


def layers_from_linear(modules: Any) -> list[tuple[np.ndarray, np.ndarray]]:
    """MLP layers ``(W, b)`` (``h @ W + b``) from torch ``Linear`` modules, in order."""
    return [
        (m.weight.detach().double().numpy().T.copy(), m.bias.detach().double().numpy().copy())
        for m in modules
    ]


def exported_actor_meta(
    path: str | Path,
    role: str,
    *,
    source: str,
    name: str = "",
    radial: bool = False,
    command: str = "",
    trained: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The description of a trained actor exported as an MLP on the raw observation that
    plays its Gaussian mean clipped to [-1, 1] (the SB3 and RLlib exports): ``radial``, it
    plays radially until sensed; ``trained``, how it was trained (values as strings)."""
    return {
        "kind": "mlp",
        "role": role,
        "name": name or Path(path).stem,
        "features": "obs",
        "action_clip": 1.0,
        "radial_until_sensed": bool(radial),
        "source": source,
        "command": command,
        "trained": {k: str(v) for k, v in (trained or {}).items()},
    }


def save_policy_file(path: str | Path, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> Path:
    """Write a policy file (``meta`` gains ``format`` and ``version``)."""
    if meta.get("role") not in ROLES:
        raise ValueError(f"meta['role'] must be one of {ROLES}, got {meta.get('role')!r}")
    if meta.get("kind") not in ("mlp", "parametric"):
        raise ValueError(f"meta['kind'] must be 'mlp' or 'parametric', got {meta.get('kind')!r}")
    if "meta" in arrays:
        raise ValueError("'meta' is reserved for the description")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    out = {k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()}
    full = {"format": FORMAT, "version": VERSION, **meta}
    if meta["kind"] == "mlp":  # what the arrays are, readable without loading them
        n = sum(1 for k in out if k.startswith("W"))
        sizes = [int(out["W0"].shape[0])] + [int(out[f"W{i}"].shape[1]) for i in range(n)]
        full.setdefault("architecture", {"layers": sizes, "activation": "tanh"})
        full.setdefault("observation_space", _space_json(*obs_bounds()))
        full.setdefault("action_space", _space_json(-np.ones(2), np.ones(2)))
    with path.open("wb") as f:
        np.savez(f, meta=np.array(json.dumps(full, sort_keys=True)), **out)
    return path


def _space_json(low: np.ndarray, high: np.ndarray) -> dict[str, Any]:
    return {"type": "Box", "shape": [len(low)], "dtype": "float32",
            "low": [float(v) for v in low], "high": [float(v) for v in high]}


def read_policy_file(path: str | Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The description and arrays of a policy file; ``ValueError`` for anything else."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"policy file not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrays = {k: np.asarray(z[k]) for k in z.files if k != "meta"}
    except (OSError, ValueError, KeyError, json.JSONDecodeError) as e:
        raise ValueError(f"not a readable cone-env policy file: {path} ({e})") from e
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ValueError(f"not a cone-env policy file (format {FORMAT!r} missing): {path}")
    if meta.get("version") != VERSION:
        raise ValueError(f"{path}: policy file version {meta.get('version')!r}, expected 1")
    for k, v in arrays.items():
        if v.dtype.kind != "f" or not np.isfinite(v).all():
            raise ValueError(f"{path}: array {k!r} is not finite floating point")
    return meta, arrays


class MLPPolicy(Policy):
    """A multilayer perceptron read from a policy file (``kind="mlp"``).

    Commands are the network's output as is; the game scales a command of norm > 1
    to norm 1, so the network may say "full speed" with any norm above 1.
    """

    name: ClassVar[str] = "mlp"

    def __init__(
        self,
        params: GameParams,
        role: str,
        layers: list[tuple[np.ndarray, np.ndarray]],
        feat_mean: np.ndarray,
        feat_std: np.ndarray,
        feature_set: str = "geometric",
        radial: bool = False,
        path: str = "",
        action_clip: float | None = None,
    ) -> None:
        super().__init__(params, role)
        self.featurizer = Featurizer(params, feature_set)
        k = self.featurizer.size
        if not layers or layers[0][0].shape[0] != k or layers[-1][0].shape[1] != 2:
            raise ValueError(f"MLP layers must map {k} features to 2 outputs")
        for (w, b), (w2, _) in zip(layers, [*layers[1:], (None, None)], strict=True):
            if b.shape != (w.shape[1],) or (w2 is not None and w2.shape[0] != w.shape[1]):
                raise ValueError("MLP layer shapes do not chain")
        if feat_mean.shape != (k,) or feat_std.shape != (k,) or not (feat_std > 0).all():
            raise ValueError(f"feat_mean and feat_std must have shape ({k},), std > 0")
        self.layers = layers
        self.feat_mean, self.feat_std = feat_mean, feat_std
        self.feature_set = feature_set
        self.radial_until_sensed = bool(radial)
        self.path = path
        if action_clip is not None and not (np.isfinite(action_clip) and action_clip > 0):
            raise ValueError(f"action_clip must be None or finite and > 0, got {action_clip!r}")
        self.action_clip = None if action_clip is None else float(action_clip)

    def reset(self, batch_size: int, seeds: Any = None) -> None:
        super().reset(batch_size, seeds)
        self.featurizer.reset(batch_size)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        h = self.forward(self.featurizer(obs))
        if self.radial_until_sensed:
            h = radial_until_sensed(obs, h)
        return h

    def forward(self, feats: np.ndarray) -> np.ndarray:
        """The network's commands for model inputs ``feats`` (before standardisation)."""
        h = (feats - self.feat_mean) / self.feat_std
        for i, (w, b) in enumerate(self.layers):
            h = h @ w + b
            if i < len(self.layers) - 1:
                h = np.tanh(h)
        if self.action_clip is not None:
            h = np.clip(h, -self.action_clip, self.action_clip)
        return h

    def arrays(self) -> dict[str, np.ndarray]:
        out = {"feat_mean": self.feat_mean, "feat_std": self.feat_std}
        for i, (w, b) in enumerate(self.layers):
            out[f"W{i}"], out[f"b{i}"] = w, b
        return out

    def describe(self) -> dict[str, Any]:
        return {"path": self.path, "features": self.feature_set, "layers": len(self.layers)}


def load_policy_file(path: str | Path, params: GameParams, role: str) -> Policy:
    """A :class:`Policy` from a policy file, checked against ``role``."""
    meta, arrays = read_policy_file(path)
    if meta.get("role") != role:
        raise ValueError(f"{path} holds a {meta.get('role')} policy, not a {role}")
    radial = bool(meta.get("radial_until_sensed", False))
    pol: Policy
    if meta.get("kind") == "mlp":
        n = sum(1 for k in arrays if k.startswith("W"))
        try:
            layers = [(arrays[f"W{i}"], arrays[f"b{i}"]) for i in range(n)]
            mean, std = arrays["feat_mean"], arrays["feat_std"]
        except KeyError as e:
            raise ValueError(f"{path}: MLP array {e} missing") from e
        clip = meta.get("action_clip")
        pol = MLPPolicy(
            params, role, layers, mean, std, str(meta.get("features", "geometric")), radial,
            str(path), None if clip is None else float(clip),
        )
    elif meta.get("kind") == "parametric":
        from cone_env.baselines.parametric import make_parametric

        if "theta" not in arrays:
            raise ValueError(f"{path}: array 'theta' missing")
        pol = make_parametric(str(meta.get("family")), params, role, arrays["theta"])
    else:
        raise ValueError(f"{path}: unknown policy kind {meta.get('kind')!r}")
    pol.name = str(meta.get("name", Path(path).stem))  # type: ignore[misc]
    return pol
