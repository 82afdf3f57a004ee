"""The batched game core: state, one ``step`` for B games at once, observations.

Every consumer runs the game through :class:`BatchGame`: the PettingZoo envs and
the Gymnasium views (batch 1), the vector envs (batch = number of envs) and the
evaluator (batch = number of trials). The step itself is the compiled kernel
:func:`cone_env.kernel.step_games`, one game at a time: there is no other copy of the
dynamics. This class holds the state, validates the commands, resets episodes and
builds observations.

Rules (SPEC section 2): first-order kinematics (eq. dyn) integrated with step
``dt``; the side walls slide both players, the defender also slides along the
outer arc; capture, breach and evasion are tested on the motion segments of the
step and the earliest wins (a tie goes to capture, as in the paper's definition
where capture needs only zero distance and breach needs positive distance); an
engagement longer than ``max_engagement_time`` times out. The next attacker
appears on the outer arc at the end of the step in which the previous
engagement ended; the defender keeps its position.

Randomness: each game owns a ``numpy.random.Generator``. At ``reset`` it draws
all ``num_attackers`` entry angles of the episode at once (then, for Poisson
arrivals, their times), so a game's episode depends only on its own seed and the
actions, never on its batch neighbours.

Game options (docs/variants.md; the defaults are the paper's game): the entry-angle
distribution, the arrival times (sequential, periodic, Poisson; ``arrivals_at_once``
per wave), ``max_active`` attacker slots on the field at once, and the defender's
sensing radius ``rho_d``. With ``max_active = m > 1`` the attackers' arrays are
slot-major: attacker row ``q * B + i`` is slot ``q`` of game ``i``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from cone_env.arrivals import arrival_steps, entry_angles
from cone_env.geometry import APEX_RADIUS
from cone_env.kernel import admit, observe_games, step_games
from cone_env.params import GameParams

__all__ = [
    "ATTACKER_OBS_FIELDS",
    "DEFENDER_OBS_FIELDS",
    "EVENT_NAMES",
    "OBS_DIM",
    "BatchGame",
    "Event",
    "StepResult",
    "as_real_actions",
    "attacker_obs_dim",
    "defender_obs_dim",
    "obs_bounds",
    "trial_seeds",
]


class Event:
    """Integer codes of the event that ends an engagement (0: the engagement goes on)."""

    NONE = 0
    CAPTURE = 1
    BREACH = 2
    EVASION = 3
    TIMEOUT = 4


EVENT_NAMES: tuple[str, ...] = ("none", "capture", "breach", "evasion", "timeout")
"""``EVENT_NAMES[code]``, the name of an :class:`Event` code (``infos[...]["event"]``
holds the code, so that every info value is a number)."""

OBS_DIM = 7
DEFENDER_OBS_FIELDS = (
    "defender_x / R_out",
    "defender_y / R_out",
    "attacker_x / R_out (0 if no attacker is active)",
    "attacker_y / R_out (0 if no attacker is active)",
    "attacker active (1) or not (0)",
    "time in the engagement / max_engagement_time",
    "attackers remaining, the active one included / num_attackers",
)
ATTACKER_OBS_FIELDS = (
    "attacker_x / R_out",
    "attacker_y / R_out",
    "defender_x / R_out (0 unless sensed)",
    "defender_y / R_out (0 unless sensed)",
    "defender sensed: |x_D - x_A| <= rho_a (1) or not (0)",
    "time in the engagement / max_engagement_time",
    "attackers remaining, the active one included / num_attackers",
)


def defender_obs_dim(max_active: int = 1) -> int:
    """Length of the defender's observation: its position, four entries per attacker
    slot (position, seen, time in its engagement), attackers remaining."""
    return 3 + 4 * max_active


def attacker_obs_dim(max_active: int = 1) -> int:
    """Length of an attacker slot's observation: the table's 7, and with several slots
    an eighth, whether the slot holds an attacker."""
    return OBS_DIM if max_active == 1 else OBS_DIM + 1


def obs_bounds(role: str = "defender", max_active: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of a role's observation vector (float32); with the
    defaults, of both roles' 7-vectors (the paper's game)."""
    if role == "defender":
        low = np.array([-1, -1, *([-1, -1, 0, 0] * max_active), 0], dtype=np.float32)
    else:
        low = np.array([-1, -1, -1, -1, 0, 0, 0] + [0] * (max_active > 1), dtype=np.float32)
    return low, np.ones(low.size, dtype=np.float32)


def trial_seeds(seed: int, n: int) -> list[int]:
    """Independent per-game seeds for a batch of ``n`` games started from ``seed``.

    Game ``i`` of a batched run seeded with ``seed`` plays exactly the episode of a
    single game reset with ``trial_seeds(seed, n)[i]``.
    """
    children = np.random.SeedSequence(seed).spawn(n)
    return [int(c.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1)) for c in children]


def as_real_actions(
    actions: Any, shape: tuple[int, ...], who: str, shape_note: str = "", row: str = "row"
) -> np.ndarray:
    """``actions`` as a new float64 array of ``shape`` of finite real numbers, or a
    ``ValueError`` naming ``who`` (e.g. ``"defender action"``) and what was wrong: the
    one check of every env's and policy's commands. Complex values (numpy would drop
    the imaginary part with only a warning), strings, ragged lists and ``None`` are
    refused, as is any other shape (numpy would reshape ``2n`` numbers silently)."""
    if type(actions) is np.ndarray and actions.shape == shape and actions.dtype.kind == "f":
        # the common case, cheaply (the envs check one agent's (2,) command each step)
        a = actions.astype(np.float64)
        if (
            all(map(math.isfinite, a.ravel().tolist())) if a.size <= 8 else np.isfinite(a).all()
        ):
            return a
    try:
        raw = np.asarray(actions)
        a = np.array(raw, dtype=np.float64) if raw.dtype.kind in "biufO" else None
    except (TypeError, ValueError):  # ragged lists, objects that are not numbers
        a = None
    if actions is None or a is None:
        raise ValueError(
            f"{who} must be an array of real numbers of shape {shape}{shape_note}, "
            f"got {actions!r:.200}"
        )
    if a.shape != shape:
        raise ValueError(f"{who} must be an array of shape {shape}{shape_note}, got shape "
                         f"{a.shape}")
    finite = np.isfinite(a).reshape(-1, shape[-1]).all(axis=1) if a.size else np.ones(0, bool)
    if not finite.all():
        i = int(np.flatnonzero(~finite)[0])
        where = f" for {row} {i}" if a.ndim == 2 else ""
        raise ValueError(f"{who} must be finite, got {a.reshape(-1, shape[-1])[i].tolist()}"
                         f"{where}")
    return a


@dataclass
class StepResult:
    """What one batched step produced, per game (arrays of length B).

    A step in which no engagement ended returns one shared result whose arrays are
    read-only (all zeros); copy them before writing.
    """

    event: np.ndarray
    """``Event`` code of the engagement that ended in this step (0 if none)."""
    event_point: np.ndarray
    """``(B, 2)`` attacker position at the event (NaN-free; zeros where no event)."""
    reward: np.ndarray
    """Defender reward: +1 per capture, else 0 (the captured attacker's is its negative)."""
    terminated: np.ndarray
    """The episode ended in this step (all ``num_attackers`` engagements played)."""
    n_ended: int = 0
    """How many engagements ended in this step."""
    slot_event: np.ndarray | None = None
    """With ``max_active > 1``: ``(m B,)`` each attacker row's event (slot-major); then
    ``event`` is the first slot's that ended and ``reward`` counts the captures."""
    slot_point: np.ndarray | None = None
    """With ``max_active > 1``: ``(m B, 2)`` each attacker row's event point."""


class BatchGame:
    """State and dynamics of ``batch_size`` independent games.

    Attributes are plain numpy arrays with a leading batch axis; read them freely,
    change them only through :meth:`reset` and :meth:`step`. ``pos[0]`` (alias
    ``xd``) holds the defenders' positions, ``pos[1]`` (alias ``xa``) the active
    attackers'.
    """

    def __init__(self, params: GameParams, batch_size: int = 1) -> None:
        if (
            isinstance(batch_size, bool)
            or not isinstance(batch_size, (int, np.integer))
            or batch_size < 1
        ):
            raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
        if not isinstance(params, GameParams):
            raise ValueError(f"params must be a GameParams, got {type(params).__name__}")
        self.params = params
        self.batch_size = b = int(batch_size)
        self.max_active = m = params.max_active
        n = params.num_attackers
        self.pos = np.zeros((1 + m, b, 2))
        self.slot_theta = np.zeros((m, b))
        """Entry angle of the attacker in each slot."""
        self.slot_active = np.zeros((m, b), dtype=bool)
        """Whether each slot holds an attacker."""
        self.slot_steps = np.zeros((m, b), dtype=np.int64)
        """Steps played in each slot's engagement."""
        self.arrivals = np.zeros((b, n))
        """Entry angles of all the episode's attackers, drawn at reset."""
        self.arrival_steps = np.full((b, n), -1, dtype=np.int64)
        """The episode step at which each attacker is due (-1: sequential arrivals)."""
        self._entry_points = np.zeros((b, n, 2))  # R_out u(arrivals), computed at reset
        self.spawned = np.zeros(b, dtype=np.int64)
        """Attackers that have entered the field."""
        self.engagement = np.zeros(b, dtype=np.int64)
        """Engagements completed (with one slot: the index of the current engagement)."""
        self.steps = np.zeros(b, dtype=np.int64)
        """Steps played in the episode."""
        self.counts = np.zeros((b, 5), dtype=np.int64)
        """Outcome counts per game, indexed by ``Event`` code (column 0 unused)."""
        self.done = np.ones(b, dtype=bool)
        self.started = False
        self.rngs: list[np.random.Generator | None] = [None] * b
        self._remaining = np.zeros(b)  # attackers remaining / num_attackers (observations)
        self._rho_a2 = params.rho_a**2
        self._rho_d2 = params.rho_d**2
        self._obs_scale = 1.0 / params.r_out
        self._t_scale = params.dt / params.max_engagement_time
        self.defender_obs_dim = defender_obs_dim(m)
        self.attacker_obs_dim = attacker_obs_dim(m)
        self._timed = params.arrival_times != "sequential"  # (else: the next wave when empty)
        # the kernel's constants and buffers: the commands, and what a step reports
        # (the outer radius is inflated by 1e-12 so an attacker placed on the arc by
        # rounding is not counted as leaving it; numpy's cos and sin, as geometry's)
        self._const = (
            params.dt,
            params.nu * params.dt,
            float(np.cos(params.phi)),
            float(np.sin(params.phi)),
            APEX_RADIUS * params.r_out,
            int(params.max_engagement_steps),
            params.r_out,
            params.capture_radius**2,
            params.r0**2,
            (params.r_out * (1 + 1e-12)) ** 2,
            bool(params.phi <= math.pi / 2),
            int(params.arrivals_at_once),
            self._timed,
        )
        self._u = np.zeros((1 + m, b, 2))
        self._event = np.zeros((m, b), dtype=np.int64)
        self._event_point = np.zeros((m, b, 2))
        self._terminated = np.zeros(b, dtype=bool)
        self._bind()
        # the result of a step in which nothing happened, shared and read-only
        nothing = (np.zeros(b, np.int64), np.zeros((b, 2)), np.zeros(b), np.zeros(b, bool))
        for arr in nothing:
            arr.flags.writeable = False
        self._nothing = StepResult(*nothing)

    @property
    def xd(self) -> np.ndarray:
        """``(B, 2)`` defender positions (a view of ``pos[0]``)."""
        return self.pos[0]

    @property
    def xa(self) -> np.ndarray:
        """``(B, 2)`` positions of the attackers in the first slot (the only one unless
        ``max_active > 1``; a view of ``pos[1]``)."""
        return self.pos[1]

    @property
    def theta_a0(self) -> np.ndarray:
        """``(B,)`` entry angle of the first slot's attacker (a view)."""
        return self.slot_theta[0]

    @property
    def t_steps(self) -> np.ndarray:
        """``(B,)`` steps played in the first slot's engagement (a view)."""
        return self.slot_steps[0]

    def _bind(self) -> None:
        """What a step reuses: the defender's rows and the attacker rows (slot-major) of
        the commands as views of ``_u``, and the kernel's arguments for a step and for the
        observations (the state's arrays, changed in place only). A copy or a pickle
        would part them from the arrays: rebuilt then."""
        self._u_rows = (self._u[0], self._u[1:].reshape(self.max_active * self.batch_size, 2))
        self._kernel_args = (
            self.pos, self._u, self._entry_points, self.arrivals, self.arrival_steps,
            self.slot_theta, self.slot_active, self.slot_steps, self.spawned, self.engagement,
            self.steps, self.counts, self.done, self._remaining, self._event,
            self._event_point, self._terminated, self._const,
        )
        self._observe_args = (
            self.pos, self.slot_active, self.slot_steps, self._remaining, self._rho_a2,
            self._rho_d2, self._obs_scale, self._t_scale,
        )

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        del state["_u_rows"], state["_kernel_args"], state["_observe_args"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._bind()

    # ------------------------------------------------------------------ reset
    def reset(
        self,
        seeds: Sequence[int | None] | int | None = None,
        mask: np.ndarray | None = None,
    ) -> None:
        """Start new episodes for the games in ``mask`` (all by default).

        ``seeds``: one seed per reset game (or an int for a batch of one, or None).
        A ``None`` seed continues the game's generator (a fresh random one the first
        time), so unseeded resets after a seeded one are reproducible.
        """
        idx = np.arange(self.batch_size) if mask is None else np.flatnonzero(mask)
        if seeds is None or isinstance(seeds, (int, np.integer)):
            if isinstance(seeds, (int, np.integer)) and len(idx) != 1:
                raise ValueError("an integer seed needs a batch of one; pass one seed per game")
            seeds = [seeds] * len(idx) if seeds is None else [seeds]  # checked below
        if len(seeds) != len(idx):
            raise ValueError(
                f"seeds must have one entry per reset game ({len(idx)}), got {len(seeds)}"
            )
        for s in seeds:
            if s is not None and (
                isinstance(s, (bool, np.bool_)) or not isinstance(s, (int, np.integer)) or s < 0
            ):
                # (int() would truncate a float seed; numpy's message for a negative one
                # names no argument)
                raise ValueError(f"seeds must be integers >= 0 or None, got {s!r}")
        p = self.params
        for i, s in zip(idx, seeds, strict=True):
            if s is not None:
                self.rngs[i] = np.random.default_rng(int(s))
            elif self.rngs[i] is None:
                self.rngs[i] = np.random.default_rng()
            self.arrivals[i] = entry_angles(p, self.rngs[i])
            self.arrival_steps[i] = arrival_steps(p, self.rngs[i])
        # the entry points once per episode, so that an arrival is a gather
        th = self.arrivals[idx]
        xy = np.empty((*th.shape, 2))
        np.cos(th, out=xy[..., 0])
        np.sin(th, out=xy[..., 1])
        xy *= self.params.r_out
        self._entry_points[idx] = xy
        self.pos[:, idx] = 0.0
        self.engagement[idx] = 0
        self.steps[idx] = 0
        self.counts[idx] = 0
        self.done[idx] = False
        self.slot_active[:, idx] = False
        self.slot_steps[:, idx] = 0
        self.spawned[idx] = 0
        self._remaining[idx] = 1.0
        for i in idx:  # the first wave, at t = 0
            admit(
                int(i), self.pos, self._entry_points, self.arrivals, self.arrival_steps,
                self.slot_theta, self.slot_active, self.slot_steps, self.spawned, 0,
                p.arrivals_at_once, self._timed,
            )
        self.started = True

    # ------------------------------------------------------------------- step
    def step(self, u_d: np.ndarray, u_a: np.ndarray) -> StepResult:
        """Advance every unfinished game by one step of ``dt`` (the compiled
        :func:`cone_env.kernel.step_games`).

        ``u_d``: ``(B, 2)``, ``u_a``: ``(m B, 2)`` (slot-major) velocity commands as
        fractions of each player's maximum speed; rows of norm > 1 act as their unit
        direction; NaN, inf, another shape or anything but real numbers raise
        ``ValueError`` and nothing moves. Finished games do not move and report no
        event; an empty slot's command is ignored.
        """
        if not self.started:
            raise RuntimeError("BatchGame.step() called before reset()")
        b, m = self.batch_size, self.max_active
        d_rows, a_rows = self._u_rows
        # float arrays of the right shape as they are (the kernel checks finiteness before
        # any move); anything else through the full check
        if not (type(u_d) is np.ndarray and u_d.shape == d_rows.shape and u_d.dtype.kind == "f"):
            u_d = as_real_actions(u_d, d_rows.shape, "defender action")
        if not (type(u_a) is np.ndarray and u_a.shape == a_rows.shape and u_a.dtype.kind == "f"):
            u_a = as_real_actions(u_a, a_rows.shape, "attacker action")
        d_rows[...] = u_d
        a_rows[...] = u_a
        ended = step_games(*self._kernel_args)
        if ended < 0:  # a non-finite command: the check names the player and the row
            as_real_actions(u_d, (b, 2), "defender action")
            as_real_actions(u_a, (m * b, 2), "attacker action")
        if ended <= 0:
            return self._nothing
        if m == 1:
            return StepResult(
                event=self._event[0].copy(),
                event_point=self._event_point[0].copy(),
                reward=(self._event[0] == Event.CAPTURE).astype(np.float64),
                terminated=self._terminated.copy(),
                n_ended=ended,
            )
        # several slots: the first slot's event that ended stands for the game's
        first = np.argmax(self._event != 0, axis=0)
        cols = np.arange(b)
        return StepResult(
            event=self._event[first, cols],
            event_point=self._event_point[first, cols],
            reward=np.count_nonzero(self._event == Event.CAPTURE, axis=0).astype(np.float64),
            terminated=self._terminated.copy(),
            n_ended=ended,
            slot_event=self._event.reshape(-1).copy(),
            slot_point=self._event_point.reshape(-1, 2).copy(),
        )

    # ----------------------------------------------------------- observations
    def sensed(self) -> np.ndarray:
        """Whether each active attacker senses the defender (``|x_D - x_A| <= rho_a``),
        per attacker row (``(m B,)``, slot-major)."""
        d = self.pos[:1] - self.pos[1:]
        return ((d[..., 0] ** 2 + d[..., 1] ** 2 <= self._rho_a2) & self.slot_active).reshape(-1)

    def observe(self) -> tuple[np.ndarray, np.ndarray]:
        """``(B, 3 + 4 m)`` float32 observations of the defender and ``(m B, 7)`` (``8``
        when m > 1) of the attacker rows, slot-major (tables: ``DEFENDER_OBS_FIELDS``,
        ``ATTACKER_OBS_FIELDS``; with one slot both are the paper game's 7-vectors).

        What a player does not sense is exactly zero: the defender's position for an
        attacker beyond ``rho_a``, an attacker (position, flag, time) for the defender
        beyond ``rho_d``. Values lie in the spaces' bounds by construction (positions
        stay in ``R_E``).
        """
        b, m = self.batch_size, self.max_active
        out_d = np.empty((b, self.defender_obs_dim), dtype=np.float32)
        out_a = np.empty((m * b, self.attacker_obs_dim), dtype=np.float32)
        observe_games(*self._observe_args, out_d, out_a)
        return out_d, out_a

    def observe_defender(self) -> np.ndarray:
        """The defender's observations (see :meth:`observe`)."""
        return self.observe()[0]

    def observe_attacker(self) -> np.ndarray:
        """The attacker rows' observations (see :meth:`observe`)."""
        return self.observe()[1]

    def state(self) -> np.ndarray:
        """``(B, 3 + 5 m)`` float32 global state: the defender's position / R_out, per
        slot its attacker's position / R_out, active, sensed, time fraction, then the
        remaining fraction (with one slot: the paper game's 8-vector)."""
        b, m = self.batch_size, self.max_active
        out = np.empty((b, 3 + 5 * m))
        out[:, 0:2] = self.pos[0] * self._obs_scale
        sensed = self.sensed().reshape(m, b)
        for q in range(m):
            j = 2 + 5 * q
            on = self.slot_active[q]
            out[:, j : j + 2] = np.where(on[:, None], self.pos[1 + q] * self._obs_scale, 0.0)
            out[:, j + 2] = on
            out[:, j + 3] = sensed[q]
            out[:, j + 4] = self.slot_steps[q] * self._t_scale
        out[:, -1] = self._remaining
        return out.astype(np.float32)

    def count_columns(self) -> dict[str, np.ndarray]:
        """Outcome counts and engagement index of every game, by ``infos`` key (views)."""
        c = self.counts
        return {
            "captures": c[:, Event.CAPTURE],
            "breaches": c[:, Event.BREACH],
            "evasions": c[:, Event.EVASION],
            "timeouts": c[:, Event.TIMEOUT],
            "engagement": self.engagement,
        }

    def running_counts(self, i: int) -> dict[str, int]:
        """Outcome counts and engagement index of game ``i`` (for ``infos``)."""
        return {k: int(v[i]) for k, v in self.count_columns().items()}
