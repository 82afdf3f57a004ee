"""PettingZoo environments (AEC and parallel) of the conical target-defense game.

Both classes are thin glue over :class:`cone_env.core.BatchGame` with a batch of
one; all rules live there.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils import AgentSelector, wrappers

from cone_env.core import BatchGame, Event, StepResult, as_real_actions, obs_bounds
from cone_env.params import GameParams

__all__ = ["AGENTS", "ConeDefenseParallelEnv", "agent_names", "env", "parallel_env", "raw_env"]

AGENTS = ("defender", "attacker")
"""The agents of the paper's game (one attacker slot)."""


def agent_names(max_active: int = 1) -> tuple[str, ...]:
    """``"defender"`` and the attacker slots: ``"attacker"`` with one slot, else
    ``"attacker_0"`` ... ``"attacker_{m-1}"``."""
    if max_active == 1:
        return AGENTS
    return ("defender", *(f"attacker_{q}" for q in range(max_active)))

_DOC_TABLE = """
    Agents: ``"defender"`` and ``"attacker"`` (the attacker team; one member is on
    the field at a time, the next appears when an engagement ends).

    Observation of each agent: ``Box(low, high, (7,), float32)``; positions are in
    units of the outer radius ``R_out = r0 + rho_t``.

    ===  ==========================================  ==========================================
    idx  defender                                    attacker
    ===  ==========================================  ==========================================
    0-1  own position / R_out, in [-1, 1]            own position / R_out, in [-1, 1]
    2-3  attacker position / R_out (0 if none)       defender position / R_out if sensed, else 0
    4    1 if an attacker is active                  1 if the defender is sensed (|x_D-x_A|<=rho_a)
    5    time in the engagement / max_engagement_time (both), in [0, 1)
    6    attackers remaining, the active one included / num_attackers (both), in [0, 1]
    ===  ==========================================  ==========================================

    Action of each agent: ``Box(-1, 1, (2,), float32)``, a velocity command as a
    fraction of the agent's maximum speed (1 for the defender, ``nu`` for the
    attacker). A command of norm > 1 acts as its unit direction; NaN, inf, a complex or
    non-numeric value or a wrong shape raises ``ValueError`` naming the agent.
    ``step()`` or ``render()`` before ``reset()`` raises ``RuntimeError`` (as Gymnasium's
    order enforcing does); ``reset(seed)`` takes an integer >= 0 or None.

    Reward (zero-sum, the paper's J): +1 to the defender and -1 to the attacker on
    each capture, 0 otherwise. ``infos[agent]`` holds only integers: ``event``, the
    :class:`~cone_env.core.Event` code of this step (0 none, 1 capture, 2 breach,
    3 evasion, 4 timeout; names in ``cone_env.EVENT_NAMES``), and the running counts
    ``captures``, ``breaches``, ``evasions``, ``timeouts`` and ``engagement``
    (engagements completed). The episode terminates after
    ``num_attackers`` engagements; ``max_cycles`` (if given) truncates it.

    Arguments: ``params`` (a :class:`GameParams`) and/or any of its fields as
    keywords (e.g. ``phi=0.5, num_attackers=20``), ``max_cycles`` (None: no
    truncation), ``render_mode`` (``"human"`` or ``"rgb_array"``).

    Game options (docs/variants.md): with ``max_active = m > 1`` the agents are
    ``"defender"`` and the slots ``"attacker_0"`` ... ``"attacker_{m-1}"``, each
    sensing the defender on its own (its observation: the table's 7 entries and an
    eighth, 1 while the slot holds an attacker; an empty slot's action is ignored).
    The defender's observation is its position, then per slot the attacker's position,
    seen (1/0) and time in its engagement, then attackers remaining: ``3 + 4 m``
    entries (with one slot, the table's 7). With ``rho_d`` it sees an attacker only
    within ``rho_d``; an unseen one's entries are 0. A capture gives +1 to the
    defender and -1 to the captured slot; each slot's ``infos`` ``event`` is its own
    engagement's, the defender's that of the first slot whose engagement ended.
"""


class _ConeGame:
    """State, spaces, infos and rendering shared by the AEC and parallel classes."""

    metadata: ClassVar[dict[str, Any]] = {
        "name": "cone_defense_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 30,
        "is_parallelizable": True,
    }

    def _setup(
        self,
        params: GameParams | None,
        max_cycles: int | None,
        render_mode: str | None,
        overrides: dict[str, Any],
    ) -> None:
        self.params = GameParams.resolve(params, **overrides)
        if max_cycles is not None and (
            isinstance(max_cycles, bool)
            or not isinstance(max_cycles, (int, np.integer))
            or max_cycles < 1
        ):
            raise ValueError(f"max_cycles must be None or an integer >= 1, got {max_cycles!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            modes = self.metadata["render_modes"]
            raise ValueError(f"render_mode must be one of {modes} or None, got {render_mode!r}")
        self.max_cycles = max_cycles
        self.render_mode = render_mode
        m = self.params.max_active
        self.possible_agents = list(agent_names(m))
        self._attackers = self.possible_agents[1:]
        self.observation_spaces = {
            a: spaces.Box(*obs_bounds("defender" if a == "defender" else "attacker", m),
                          dtype=np.float32)
            for a in self.possible_agents
        }
        self.action_spaces = {
            a: spaces.Box(-1.0, 1.0, (2,), np.float32) for a in self.possible_agents
        }
        self.state_space = spaces.Box(-1.0, 1.0, (3 + 5 * m,), np.float32)
        self.game = BatchGame(self.params, 1)
        # the commands of a world step: the defender's row, then one per attacker slot
        self._pending = np.zeros((len(self.possible_agents), 2))
        self._obs: dict[str, np.ndarray] = {}
        self._renderer: Any = None
        if render_mode is not None:
            from cone_env.render import Renderer

            self._renderer = Renderer(self.params, render_mode, self.metadata["render_fps"])

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    def state(self) -> np.ndarray:
        """Global state (8,): both positions / R_out, attacker active, sensed,
        time fraction, remaining fraction. For centralised critics; it reveals
        the defender to whoever reads it."""
        return self.game.state()[0]

    def _reset_game(self, seed: int | None) -> None:
        if seed is not None and (
            isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0
        ):
            # (numpy's own message for a negative seed names no argument)
            raise ValueError(f"seed must be an integer >= 0 or None, got {seed!r}")
        self.game.reset(None if seed is None else int(seed))
        self.cycles = 0
        self._refresh_obs()
        if self._renderer is not None:
            self._renderer.reset(self.game)

    def _refresh_obs(self) -> None:
        obs_d, obs_a = self.game.observe()
        obs = {"defender": obs_d[0]}
        for q, name in enumerate(self._attackers):  # (indexing rows: iterating is slower)
            obs[name] = obs_a[q]
        self._obs = obs

    def _infos(self, result: StepResult | None) -> dict[str, dict[str, Any]]:
        event = Event.NONE if result is None else int(result.event[0])
        if event or result is None:  # counts change only with an event
            self._counts = self.game.running_counts(0)
        info = {"event": event, **self._counts}
        if result is None or result.slot_event is None:
            infos = {"defender": info}
            for a in self._attackers:  # (a loop: cheaper than a comprehension per step)
                infos[a] = dict(info)
            return infos
        return {
            "defender": info,
            **{
                a: {**info, "event": int(result.slot_event[q])}
                for q, a in enumerate(self._attackers)
            },
        }

    def _rewards(self, result: StepResult) -> dict[str, float]:
        r = float(result.reward[0])
        if len(self._attackers) == 1:
            return {"defender": r, "attacker": 0.0 - r}
        if result.slot_event is None:  # (no engagement ended)
            return dict.fromkeys(self.possible_agents, 0.0)
        caught = result.slot_event == Event.CAPTURE
        return {"defender": r, **{a: -float(caught[q]) for q, a in enumerate(self._attackers)}}

    def _world_step(self) -> tuple[StepResult, bool, bool]:
        """Advance the game by the commands in ``_pending``; returns (result, terminated,
        truncated)."""
        u = self._pending
        result = self.game.step(u[:1], u[1:])
        self.cycles += 1
        self._refresh_obs()
        if self._renderer is not None:
            self._renderer.record(self.game, result)
        terminated = bool(result.terminated[0])
        truncated = (
            (not terminated) and self.max_cycles is not None and self.cycles >= self.max_cycles
        )
        if self.render_mode == "human":
            self.render()
        return result, terminated, truncated

    @staticmethod
    def _action(action: Any, agent: str, aec: bool = False) -> np.ndarray:
        if aec and isinstance(action, dict):
            # a parallel-env habit; numpy's message would be a bare TypeError
            raise ValueError(
                f"{agent} action must be an array of shape (2,), got a dict: the AEC env's "
                "step() takes the action of the current agent (env.agent_selection) only"
            )
        return as_real_actions(action, (2,), f"{agent} action")  # the core scales the norm

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            from gymnasium import logger

            logger.warn("You are calling render() without specifying render_mode.")
            return None
        if not self.game.started:
            # as Gymnasium's order enforcing (ResetNeeded) and PettingZoo's AEC wrapper
            # do: before reset() there is no game to draw, only the zero state
            raise RuntimeError("render() called before reset(); call reset() first")
        if self._renderer is None:  # closed earlier
            from cone_env.render import Renderer

            self._renderer = Renderer(self.params, self.render_mode, self.metadata["render_fps"])
            self._renderer.reset(self.game)
        return self._renderer.render(self.game)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class raw_env(_ConeGame, AECEnv):
    __doc__ = (
        "AEC environment of the conical target-defense game (paper Section II).\n"
        + _DOC_TABLE
        + """
    AEC order: the defender acts, then the attacker; the world steps once both
    have acted (simultaneous moves, as in PettingZoo's MPE). Rewards of a world
    step are visible to both agents at their next turn.
    """
    )

    def __init__(
        self,
        params: GameParams | None = None,
        max_cycles: int | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        AECEnv.__init__(self)
        self._setup(params, max_cycles, render_mode, overrides)
        self.agents: list[str] = []
        self._selector = AgentSelector(self.possible_agents)
        self._rows = {a: k for k, a in enumerate(self.possible_agents)}  # (rows of _pending)

    def observe(self, agent: str) -> np.ndarray:
        return self._obs[agent].copy()

    def reset(self, seed: int | None = None, options: dict | None = None) -> None:
        self._reset_game(seed)
        self.agents = self.possible_agents[:]
        self.rewards = dict.fromkeys(self.agents, 0.0)
        self._cumulative_rewards = dict.fromkeys(self.agents, 0.0)
        self.terminations = dict.fromkeys(self.agents, False)
        self.truncations = dict.fromkeys(self.agents, False)
        self.infos = self._infos(None)
        self._selector.reinit(self.agents)
        self.agent_selection = self._selector.next()

    def step(self, action: Any) -> None:
        if not self.game.started:
            raise RuntimeError("step() called before reset(); call reset() first")
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            self._was_dead_step(action)
            return
        self._pending[self._rows[agent]] = self._action(action, agent, aec=True)
        if self._selector.is_last():
            result, term, trunc = self._world_step()
            self.rewards = self._rewards(result)
            self.terminations = dict.fromkeys(self.agents, term)
            self.truncations = dict.fromkeys(self.agents, trunc)
            self.infos = self._infos(result)
        else:
            self._clear_rewards()
        self._cumulative_rewards[agent] = 0.0
        self.agent_selection = self._selector.next()
        self._accumulate_rewards()


class ConeDefenseParallelEnv(_ConeGame, ParallelEnv):
    __doc__ = "Parallel environment of the conical target-defense game.\n" + _DOC_TABLE

    def __init__(
        self,
        params: GameParams | None = None,
        max_cycles: int | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        self._setup(params, max_cycles, render_mode, overrides)
        self.agents = []

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        self._reset_game(seed)
        self.agents = self.possible_agents[:]
        return {a: self._obs[a].copy() for a in self.agents}, self._infos(None)

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.game.started:
            raise RuntimeError("step() called before reset(); call reset() first")
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        if not isinstance(actions, Mapping):
            raise ValueError(
                f"actions must be a dict of each agent's action, {{agent: array of shape "
                f"(2,)}} for {self.agents}, got {type(actions).__name__}"
            )
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions missing for agents {missing}")
        u = self._pending  # (np.stack would cost a few us a step)
        u[0] = self._action(actions["defender"], "defender")
        for q, a in enumerate(self._attackers):
            u[1 + q] = self._action(actions[a], a)
        result, term, trunc = self._world_step()
        obs = {a: self._obs[a].copy() for a in self.agents}
        rewards = self._rewards(result)
        terms = dict.fromkeys(self.agents, term)
        truncs = dict.fromkeys(self.agents, trunc)
        infos = self._infos(result)
        if term or trunc:
            self.agents = []
        return obs, rewards, terms, truncs, infos


def _forwarded(name: str) -> property:
    """An attribute of the wrapped env, read directly instead of through two levels of
    ``__getattr__``, with the order-enforcing check kept."""

    def get(self: _OrderEnforcingWrapper) -> Any:
        if not self._has_reset:
            raise AttributeError(f"{name} cannot be accessed before reset")
        return getattr(self.env, name)

    return property(get)


class _OrderEnforcingWrapper(wrappers.OrderEnforcingWrapper):
    """PettingZoo's order-enforcing wrapper with direct ``last`` and attribute reads:
    the inherited ones go through two levels of ``__getattr__`` per attribute, which
    cost more than the whole world step. Same checks, same results."""

    agents = _forwarded("agents")
    agent_selection = _forwarded("agent_selection")
    rewards = _forwarded("rewards")
    terminations = _forwarded("terminations")
    truncations = _forwarded("truncations")
    infos = _forwarded("infos")

    def last(self, observe: bool = True) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if not self._has_reset:
            raise AttributeError("agent_selection cannot be accessed before reset")
        return self.env.last(observe)


def env(**kwargs: Any) -> AECEnv:
    """The AEC env with PettingZoo's order-enforcing wrapper.

    PettingZoo's ``ClipOutOfBoundsWrapper`` is left out on purpose: clipping each
    component would turn a too-long command ``[3, 0.5]`` into ``[1, 0.5]`` and
    change its direction, while the game defines such a command to act as its
    unit direction.
    """
    return _OrderEnforcingWrapper(raw_env(**kwargs))


def parallel_env(**kwargs: Any) -> ConeDefenseParallelEnv:
    """The parallel env (the same game; see :class:`raw_env` for the tables)."""
    return ConeDefenseParallelEnv(**kwargs)
