"""Single-agent Gymnasium views of the game: one role learns, a policy plays the other.

:class:`RoleGame` is the batched logic (learner's observations and rewards, the
scripted or trained opponent, episode ends); :class:`SingleAgentEnv` is its
Gymnasium glue with a batch of one and :class:`cone_env.vec_env.ConeVecEnv` its
SB3 ``VecEnv`` glue with a batch of many.

Registered on ``import cone_env`` as ``cone_env/Defender-v0`` and
``cone_env/Attacker-v0``, with ``max_episode_steps=5000`` (Gymnasium's
``TimeLimit``) and, unless ``params`` or ``num_attackers`` says otherwise, 10
attackers per episode (:data:`VIEW_ATTACKERS`); ``gym.make_vec`` builds the batched
:class:`cone_env.gym_vector.RoleVectorEnv`. Keyword arguments: ``opponent`` (a policy
name, a committed model's name or a model path, default ``"analytic"``), ``params``
and/or any :class:`GameParams` field (e.g. ``num_attackers=200``),
``max_episode_steps`` (the env's own limit; None: episodes end only when all
attackers have played), ``radial_until_sensed``,
``distance_shaping``, ``path_shaping`` and ``shaping_gamma`` (see
:class:`RoleGame`; off by default), ``trusted`` (load an SB3 ``.zip`` opponent, which
unpickles it and so can run code from the file; off by default), ``render_mode``.

Episodes *terminate* when the last attacker's engagement ends and are
*truncated* by ``max_episode_steps``. An engagement that times out is part of
the game (outcome "timeout", reward 0), not a truncation.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cone_env.core import BatchGame, Event, StepResult, as_real_actions, obs_bounds
from cone_env.geometry import dot2
from cone_env.params import GameParams
from cone_env.policy import ROLES, Policy, policy_seeds, radial_until_sensed
from cone_env.registry import make_policy

__all__ = [
    "MAX_EPISODE_STEPS",
    "ROLE_OPTIONS",
    "VIEW_ATTACKERS",
    "AttackerEnv",
    "DefenderEnv",
    "RoleGame",
    "SingleAgentEnv",
    "check_seed",
    "make_role_game",
    "radial_until_sensed",
    "register_envs",
    "role_spaces",
]


ROLE_OPTIONS = (
    "max_episode_steps",
    "radial_until_sensed",
    "distance_shaping",
    "shaping_gamma",
    "path_shaping",
    "trusted",
)
"""Keyword arguments of the Gymnasium views and the VecEnv that are :class:`RoleGame`
options; every other keyword is a :class:`GameParams` field."""


VIEW_ATTACKERS = 10
"""Attackers per episode of the single-agent views when neither ``params`` nor
``num_attackers`` is given: episodes of a few thousand steps, which RL libraries log
and learn from (the paper's 200 make a random-policy episode about 38,000 steps).
The game is otherwise the paper's; ``num_attackers=200`` or ``params=PAPER_PARAMS``
gives the paper's episodes."""

MAX_EPISODE_STEPS = 5000
"""``max_episode_steps`` the Gymnasium ids are registered with: about twice the
length of an analytic-opponent episode of :data:`VIEW_ATTACKERS` attackers (about
240 steps each), so the limit only ends episodes a policy stalls."""


def role_spaces(role: str = "defender", max_active: int = 1) -> tuple[spaces.Box, spaces.Box]:
    """The observation and action spaces of one role (in the paper's game, the same for
    both roles: 7 observations)."""
    low, high = obs_bounds(role, max_active)
    return spaces.Box(low, high, dtype=np.float32), spaces.Box(-1.0, 1.0, (2,), np.float32)


def check_seed(seed: Any) -> int | None:
    """``seed`` as an int (or None); anything numpy would reject or truncate is refused."""
    if seed is None:
        return None
    # (bool is an int, and 1.5 used to act as seed 1)
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be None or an integer >= 0, got {seed!r}")
    return int(seed)


def make_role_game(
    role: str,
    opponent: str | Policy,
    params: GameParams | None,
    batch_size: int,
    kwargs: dict[str, Any],
) -> RoleGame:
    """A :class:`RoleGame` from an env's keyword arguments (options by name, the rest
    game-parameter overrides; without ``params`` or ``num_attackers``, episodes of
    :data:`VIEW_ATTACKERS` attackers)."""
    options = {k: kwargs.pop(k) for k in ROLE_OPTIONS if k in kwargs}
    if params is None:
        kwargs.setdefault("num_attackers", VIEW_ATTACKERS)
    return RoleGame(role, opponent, GameParams.resolve(params, **kwargs), batch_size, **options)


class RoleGame:
    """A batch of games seen by one role, the other played by ``opponent``.

    Rewards are the zero-sum capture reward of the learner's role: +1 (defender)
    or -1 (attacker) per capture, 0 otherwise.

    ``radial_until_sensed`` (attacker learners only, off by default): while the
    attacker does not sense the defender, the learner's command is replaced by the
    paper's pre-sensing motion, radial toward the target centre (see
    :func:`radial_until_sensed`), so that only its behaviour after sensing is
    learned. Without it an attacker may also leave through the outer arc at once
    (an evasion), which the env allows and the paper's attacker never does.

    Shaping (both terms off by default) rewards progress in a potential within
    each engagement: ``F = shaping_gamma * Phi(s') - Phi(s)`` is added to the
    learner's reward on every step in which no engagement ends, with
    ``Phi = -sign * (k_dist * |x_D - x_A| + k_path * dist(x_D, path_A)) / R_out``.
    ``sign`` is +1 for a defender learner and -1 for an attacker learner;
    ``k_dist`` is ``distance_shaping`` (approach the attacker) and ``k_path`` is
    ``path_shaping``, where ``path_A`` is the segment from the attacker to the
    target arc along its radial line (``x_A`` to ``r0 * x_A / |x_A|``): the
    classic perimeter-defence cue "stand on the intruder's straight path to the
    perimeter". On the step an engagement ends ``F = 0``: a potential difference
    between two attackers says nothing about the learner, and counting it made
    the learner stall engagements to postpone the jump. So with
    ``shaping_gamma = 1`` an engagement's shaping sums to ``Phi(last) -
    Phi(first)`` (it is potential-based per engagement, Ng, Harada & Russell
    1999, with each engagement's end as its terminal state, not across them).
    ``infos``, episode counts and the evaluator never see shaping.
    """

    def __init__(
        self,
        role: str,
        opponent: str | Policy,
        params: GameParams,
        batch_size: int,
        max_episode_steps: int | None = None,
        radial_until_sensed: bool = False,
        distance_shaping: float = 0.0,
        shaping_gamma: float = 1.0,
        path_shaping: float = 0.0,
        trusted: bool = False,
    ) -> None:
        if role not in ROLES:
            raise ValueError(f"role must be one of {ROLES}, got {role!r}")
        if max_episode_steps is not None and (
            isinstance(max_episode_steps, bool)
            or not isinstance(max_episode_steps, (int, np.integer))
            or max_episode_steps < 1
        ):
            raise ValueError(
                f"max_episode_steps must be None or an integer >= 1, got {max_episode_steps!r}"
            )
        if radial_until_sensed and role != "attacker":
            raise ValueError("radial_until_sensed applies to an attacker learner only")
        self.radial_until_sensed = bool(radial_until_sensed)
        for name, v in (
            ("distance_shaping", distance_shaping),
            ("path_shaping", path_shaping),
            ("shaping_gamma", shaping_gamma),
        ):
            # a real number first: np.isfinite of a string raises a TypeError naming no field
            real = isinstance(v, (int, float, np.integer, np.floating))
            if isinstance(v, (bool, np.bool_)) or not real or not np.isfinite(v) or v < 0:
                raise ValueError(f"{name} must be a finite real number >= 0, got {v!r}")
        self.distance_shaping = float(distance_shaping)
        self.path_shaping = float(path_shaping)
        self.shaping_gamma = float(shaping_gamma)
        m = params.max_active
        if m > 1 and role != "defender":
            raise ValueError(
                f"role='attacker' with max_active={m}: a single-agent view has one learner, "
                "and several attacker slots are several agents; use the PettingZoo env "
                "(cone_env.parallel_env) or learn the defender"
            )
        if m > 1 and (distance_shaping or path_shaping):
            raise ValueError(
                f"distance_shaping and path_shaping follow one attacker: not with "
                f"max_active={m}"
            )
        self.role = role
        self.other = ROLES[1 - ROLES.index(role)]
        self.params = params
        self.game = BatchGame(params, batch_size)
        self.opponent = make_policy(opponent, self.other, params, trusted=trusted)
        # (the opponent of a defender learner plays every attacker slot: slot-major rows)
        self._opp_rows = batch_size * (m if role == "defender" else 1)
        self.opponent.reset(self._opp_rows)
        self.max_episode_steps = max_episode_steps
        self._np_randoms: list[np.random.Generator | None] = [None] * batch_size
        self._sign = 1.0 if role == "defender" else -1.0
        self._own = ROLES.index(role)

    @property
    def batch_size(self) -> int:
        return self.game.batch_size

    def episode_seeds(self, rows: Sequence[int], seeds: Sequence[int | None]) -> list[int]:
        """Game seeds of new episodes of ``rows``, as :meth:`SingleAgentEnv.reset` derives
        them: a seed (re)starts the row's generator, ``None`` continues it, and each
        episode's game seed is the generator's next draw. So row ``i`` of a vector env
        plays the episodes of a Gymnasium view reset with the same seeds."""
        out = []
        for i, s in zip(rows, seeds, strict=True):
            s = check_seed(s)
            if s is not None:
                self._np_randoms[i] = np.random.default_rng(s)
            elif self._np_randoms[i] is None:
                self._np_randoms[i] = np.random.default_rng()
            out.append(int(self._np_randoms[i].integers(2**63 - 1)))  # type: ignore[union-attr]
        return out

    def reset(self, seeds: Sequence[int | None], mask: np.ndarray | None = None) -> np.ndarray:
        """Reset the games in ``mask`` (all by default); returns all learner observations."""
        self.game.reset(list(seeds), mask)
        rows = np.arange(self.batch_size) if mask is None else np.flatnonzero(mask)
        m = self._opp_rows // self.batch_size
        opp_seeds = [
            None if s is None else policy_seeds([int(s)], self.other, m)[q]
            for q in range(m)
            for s in seeds
        ]
        self.opponent.reset_rows(
            np.concatenate([rows + q * self.batch_size for q in range(m)]), opp_seeds
        )
        return self.observe()

    def observe(self) -> np.ndarray:
        return self.game.observe()[self._own]

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, StepResult]:
        """One step of every game: (obs, reward, terminated, truncated, core result)."""
        obs = self.game.observe()
        opp = self.opponent.act(obs[1 - self._own])
        actions = as_real_actions(actions, (self.batch_size, 2), f"{self.role} action")
        if self.radial_until_sensed:
            actions = radial_until_sensed(obs[self._own], actions)
        u_d, u_a = (actions, opp) if self._own == 0 else (opp, actions)
        shaped = self.distance_shaping > 0 or self.path_shaping > 0
        phi0 = self._potential() if shaped else None
        res = self.game.step(u_d, u_a)
        reward = self._sign * res.reward + 0.0  # + 0.0: no -0.0 rewards
        if phi0 is not None:
            shaping = self.shaping_gamma * self._potential() - phi0
            reward = reward + np.where(res.event > 0, 0.0, shaping)
        terminated = res.terminated
        if self.max_episode_steps is None:
            truncated = np.zeros(self.batch_size, dtype=bool)
        else:  # as Gymnasium's TimeLimit: truncated at the limit, even if it also terminates
            truncated = self.game.steps >= self.max_episode_steps
        return self.observe(), reward, terminated, truncated, res

    def _potential(self) -> np.ndarray:
        """Shaping potential of every game (see the class docstring)."""
        xd, xa = self.game.xd, self.game.xa
        total = np.zeros(self.batch_size)
        if self.distance_shaping:
            d = xd - xa
            total += self.distance_shaping * np.sqrt(dot2(d, d))
        if self.path_shaping:
            ra = np.sqrt(dot2(xa, xa))
            u = xa / np.maximum(ra, 1e-12)[:, None]
            # nearest point of the segment [r0 u, x_A] (the attacker is never inside r0)
            s = np.clip(dot2(xd, u), np.minimum(self.params.r0, ra), ra)
            d = xd - s[:, None] * u
            total += self.path_shaping * np.sqrt(dot2(d, d))
        return -self._sign * total / self.params.r_out

    def info(self, i: int, event: int) -> dict[str, int]:
        """Game ``i``'s info: the :class:`Event` code of this step and the running counts."""
        return {"event": int(event), **self.game.running_counts(i)}


class SingleAgentEnv(gym.Env):
    """One role of the game as a Gymnasium env (see the module docstring)."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"], "render_fps": 30}
    role: ClassVar[str] = "defender"

    def __init__(
        self,
        opponent: str | Policy = "analytic",
        params: GameParams | None = None,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__()
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        self.core = make_role_game(self.role, opponent, params, 1, dict(kwargs))
        self.params = self.core.params
        self.opponent_spec = opponent if isinstance(opponent, str) else opponent.name
        self.observation_space, self.action_space = role_spaces(
            self.role, self.core.params.max_active
        )
        self.render_mode = render_mode
        self._renderer: Any = None
        if render_mode is not None:
            from cone_env.render import Renderer

            self._renderer = Renderer(self.params, render_mode, self.metadata["render_fps"])

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=check_seed(seed))
        # the game's own generator is seeded from Gymnasium's, so reset(seed) fixes
        # the episode and later unseeded resets continue reproducibly
        game_seed = int(self.np_random.integers(2**63 - 1))
        obs = self.core.reset([game_seed])
        if self._renderer is not None:
            self._renderer.reset(self.core.game)
        return obs[0], self.core.info(0, Event.NONE)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self.core.game.started:
            raise RuntimeError("step() called before reset()")
        if self.core.game.done[0]:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        a = as_real_actions(action, (2,), f"{self.role} action")
        obs, reward, term, trunc, res = self.core.step(a[None])
        if self._renderer is not None:
            self._renderer.record(self.core.game, res)
            if self.render_mode == "human":
                self.render()
        info = self.core.info(0, int(res.event[0]))
        return obs[0], float(reward[0]), bool(term[0]), bool(trunc[0]), info

    def render(self) -> np.ndarray | None:
        if self._renderer is None:
            gym.logger.warn("You are calling render() without specifying render_mode.")
            return None
        return self._renderer.render(self.core.game)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()


class DefenderEnv(SingleAgentEnv):
    """``cone_env/Defender-v0``: learn the defender; the attacker is ``opponent``."""

    role: ClassVar[str] = "defender"


class AttackerEnv(SingleAgentEnv):
    """``cone_env/Attacker-v0``: learn the attacker; the defender is ``opponent``."""

    role: ClassVar[str] = "attacker"


def register_envs() -> None:
    """Register the Gymnasium ids (on ``import cone_env``).

    Gymnasium 1.x loads no plugins, so a process that has not imported ``cone_env``
    (a fresh subprocess or Ray worker) does not know the ids: there, write
    ``"cone_env:cone_env/Defender-v0"``, which makes ``gym.make`` import it first.
    """
    for role in ("Defender", "Attacker"):
        env_id = f"cone_env/{role}-v0"
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point=f"cone_env.gym_env:{role}Env",
                vector_entry_point=f"cone_env.gym_vector:make_{role.lower()}_vec",
                max_episode_steps=MAX_EPISODE_STEPS,
            )
