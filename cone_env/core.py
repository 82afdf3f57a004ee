"""The batched game core: state, one ``step`` for B games at once, observations.

Every consumer runs the game through :class:`BatchGame`: the PettingZoo envs and
the Gymnasium views (batch 1), the SB3 ``VecEnv`` (batch = number of envs) and the
evaluator (batch = number of trials). There is no other copy of the dynamics.

Rules (SPEC section 2): first-order kinematics (eq. dyn) integrated with step
``dt``; the side walls slide both players, the defender also slides along the
outer arc; capture, breach and evasion are tested on the motion segments of the
step and the earliest wins (a tie goes to capture, as in the paper's definition
where capture needs only zero distance and breach needs positive distance); an
engagement longer than ``max_engagement_time`` times out. The next attacker
appears on the outer arc at the end of the step in which the previous
engagement ended; the defender keeps its position.

Randomness: each game owns a ``numpy.random.Generator``. At ``reset`` it draws
all ``num_attackers`` entry angles of the episode at once, so a game's episode
depends only on its own seed and the actions, never on its batch neighbours.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from cone_env.geometry import (
    APEX_RADIUS,
    _crossing,
    clamp_to_disc,
    dot2,
    put_rows,
    slide_in_sector,
    wall_sides,
)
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
    "obs_bounds",
    "trial_seeds",
    "validate_actions",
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


def obs_bounds() -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of both observation vectors (float32)."""
    low = np.array([-1, -1, -1, -1, 0, 0, 0], dtype=np.float32)
    high = np.ones(OBS_DIM, dtype=np.float32)
    return low, high


def trial_seeds(seed: int, n: int) -> list[int]:
    """Independent per-game seeds for a batch of ``n`` games started from ``seed``.

    Game ``i`` of a batched run seeded with ``seed`` plays exactly the episode of a
    single game reset with ``trial_seeds(seed, n)[i]``.
    """
    children = np.random.SeedSequence(seed).spawn(n)
    return [int(c.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1)) for c in children]


_UNIT2 = 1.0 + 1e-12
"""Squared norm up to which a command counts as unit: policies that return unit
vectors get norms of 1 +- a few ulps, which need no rescaling."""


def as_real_actions(
    actions: Any, shape: tuple[int, ...], who: str, shape_note: str = "", row: str = "row"
) -> np.ndarray:
    """``actions`` as a new float64 array of ``shape`` of finite real numbers, or a
    ``ValueError`` naming ``who`` (e.g. ``"defender action"``) and what was wrong: the
    one check of every env's and policy's commands. Complex values (numpy would drop
    the imaginary part with only a warning), strings, ragged lists and ``None`` are
    refused, as is any other shape (numpy would reshape ``2n`` numbers silently)."""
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


def validate_actions(u: np.ndarray, batch: int, who: str) -> np.ndarray:
    """Check a ``(batch, 2)`` velocity command and scale rows of norm > 1 to norm 1."""
    return _scale_to_unit(as_real_actions(u, (batch, 2), f"{who} action"))


def _scale_to_unit(u: np.ndarray) -> np.ndarray:
    """Rows of the finite ``u`` (n, 2) with norm > 1 divided by their norm.

    One formula whatever the batch, so a game's trajectory does not depend on its
    batch neighbours; commands too large to square are first divided by their
    largest component.
    """
    with np.errstate(over="ignore"):  # too large to square: handled below
        n2 = dot2(u, u)
    big = n2 > _UNIT2
    if not big.any():
        return u
    u = u.copy()
    rows = np.flatnonzero(big)
    nb = n2[rows]
    ok = np.isfinite(nb)
    u[rows[ok]] /= np.sqrt(nb[ok])[:, None]
    if not ok.all():
        r = rows[~ok]
        v = u[r] / np.abs(u[r]).max(1, keepdims=True)
        u[r] = v / np.sqrt(dot2(v, v))[:, None]
    return u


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
    """Defender reward: +1 on capture, else 0 (the attacker's is its negative)."""
    terminated: np.ndarray
    """The episode ended in this step (all ``num_attackers`` engagements played)."""
    n_ended: int = 0
    """How many games' engagements ended in this step (``count_nonzero(event)``)."""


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
        n = params.num_attackers
        self.pos = np.zeros((2, b, 2))
        self.theta_a0 = np.zeros(b)
        """Entry angle of each game's active attacker."""
        self.arrivals = np.zeros((b, n))
        """Entry angles of all the episode's attackers, drawn at reset."""
        self._entry_points = np.zeros((b, n, 2))  # R_out u(arrivals), computed at reset
        self.engagement = np.zeros(b, dtype=np.int64)
        """Index of the current engagement (= engagements completed)."""
        self.t_steps = np.zeros(b, dtype=np.int64)
        """Steps played in the current engagement."""
        self.steps = np.zeros(b, dtype=np.int64)
        """Steps played in the episode."""
        self.counts = np.zeros((b, 5), dtype=np.int64)
        """Outcome counts per game, indexed by ``Event`` code (column 0 unused)."""
        self.done = np.ones(b, dtype=bool)
        self.started = False
        self.fast_path = True
        """Skip the exact event tests on steps proven quiet. Results are
        bit-identical either way; ``False`` exists so tests can check that."""
        self.rngs: list[np.random.Generator | None] = [None] * b
        # constants of the step, cached because at small batch sizes the per-call
        # overhead of numpy, not arithmetic, is the cost
        self._speed = np.array([params.dt, params.nu * params.dt])[:, None, None]
        self._max_steps = params.max_engagement_steps
        self._r_out = params.r_out
        self._r_out2 = params.r_out**2
        self._apex = APEX_RADIUS * params.r_out
        self._rho_a2 = params.rho_a**2
        self._obs_scale = 1.0 / params.r_out
        self._t_scale = params.dt / params.max_engagement_time
        # no breach (capture) is possible within a step that ends farther than these
        self._breach_guard2 = (params.r0 + params.nu * params.dt) ** 2
        self._capture_guard2 = (params.capture_radius + (1.0 + params.nu) * params.dt) ** 2
        self._capture_reach = params.capture_radius + 1e-9 * params.r_out
        # radii and directions of the three swept tests: capture, breach, evasion
        # (the outer radius is inflated by 1e-12 so an attacker placed on the arc
        # by rounding is not counted as leaving it)
        radii = np.array([params.capture_radius, params.r0, params.r_out * (1 + 1e-12)])
        self._event_r2 = np.square(radii)[:, None]
        self._event_sign = np.array([1.0, 1.0, -1.0])[:, None]
        self._all_live = False
        self._all_rows = np.arange(b)
        self._t_max = 0
        self._remaining = np.zeros(b)
        # the same constants as geometry.wall_sides, so both tests agree to the bit
        self._sin_phi, self._cos_phi = float(np.sin(params.phi)), float(np.cos(params.phi))
        # the result of a step in which nothing happened, shared and read-only
        nothing = (np.zeros(b, np.int64), np.zeros((b, 2)), np.zeros(b), np.zeros(b, bool))
        for a in nothing:
            a.flags.writeable = False
        self._nothing = StepResult(*nothing)

    @property
    def xd(self) -> np.ndarray:
        """``(B, 2)`` defender positions (a view of ``pos[0]``)."""
        return self.pos[0]

    @property
    def xa(self) -> np.ndarray:
        """``(B, 2)`` attacker positions (a view of ``pos[1]``)."""
        return self.pos[1]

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
            self.arrivals[i] = self.rngs[i].uniform(-p.phi, p.phi, p.num_attackers)
        # the entry points once per episode, so that an arrival is a gather
        th = self.arrivals[idx]
        xy = np.empty((*th.shape, 2))
        np.cos(th, out=xy[..., 0])
        np.sin(th, out=xy[..., 1])
        xy *= self._r_out
        self._entry_points[idx] = xy
        self.pos[0, idx] = 0.0
        self.engagement[idx] = 0
        self.steps[idx] = 0
        self.counts[idx] = 0
        self.done[idx] = False
        self._spawn(idx, self.engagement[idx])
        self._all_live = not self.done.any()
        self._t_max = int(self.t_steps.max())
        self.started = True

    def _spawn(self, idx: np.ndarray, eng: np.ndarray) -> None:
        """Place attacker ``eng[i]`` of each game ``idx[i]`` on the outer arc."""
        n = self.params.num_attackers
        # (flat indices and put_rows: the fast kinds of fancy indexing)
        flat = idx * n + eng
        self.theta_a0[idx] = self.arrivals.reshape(-1).take(flat)
        put_rows(self.pos[1], idx, self._entry_points.reshape(-1, 2).take(flat, 0))
        self.t_steps[idx] = 0
        self._remaining[idx] = (n - eng) / n

    # ------------------------------------------------------------------- step
    def step(self, u_d: np.ndarray, u_a: np.ndarray) -> StepResult:
        """Advance every unfinished game by one step of ``dt``.

        ``u_d``, ``u_a``: ``(B, 2)`` velocity commands as fractions of each player's
        maximum speed; rows of norm > 1 act as their unit direction. Finished games
        do not move and report no event.
        """
        if not self.started:
            raise RuntimeError("BatchGame.step() called before reset()")
        p0 = self.pos
        q = p0 + self._commands(u_d, u_a) * self._speed
        if self.batch_size == 1 and self._all_live and self._quiet_one(p0, q):
            return self._quiet_step(q)
        # the games whose engagement times out in this step (None: surely none)
        due = self.t_steps + 1 >= self._max_steps if self._t_max + 1 >= self._max_steps else None
        quiet, inside = self._quiet(p0, q, due)
        # np.count_nonzero is a much cheaper any()/all() than the ndarray methods on the
        # small masks of the hot loop (here and in the agents)
        if self._all_live:
            if np.count_nonzero(quiet) == quiet.size:
                return self._quiet_step(q)
        elif np.count_nonzero(quiet | self.done) == quiet.size:
            # the same with some games finished (the tail of a batched evaluation):
            # those stay where they are and count no steps, as in the exact step
            q[:, self.done] = p0[:, self.done]
            return self._quiet_step(q, ~self.done)
        return self._step_exact(p0, q, quiet, inside, due)

    def _quiet_step(self, q: np.ndarray, live: np.ndarray | int = 1) -> StepResult:
        """The step when no game touches a boundary or can end: the exact step would
        return ``q``. ``live``: the unfinished games (1: all), the only ones that count
        the step."""
        self.pos = q
        self.steps += live
        self.t_steps += live
        if isinstance(live, int) or np.count_nonzero(live):
            self._t_max += 1
        return self._nothing

    def _quiet_one(self, p0: np.ndarray, q: np.ndarray) -> bool:
        """:meth:`_quiet` for a batch of one, on Python floats: at batch 1 numpy's
        per-call cost is most of that test (the Gymnasium and PettingZoo envs). The
        same comparisons on the same float64 values, so the same answer (tested)."""
        if not self.fast_path or self._t_max + 1 >= self._max_steps:
            return False
        xd, yd, xa, ya = q.ravel().tolist()
        s, c = self._sin_phi, self._cos_phi
        if self.params.phi <= np.pi / 2:
            if not (s * xd >= abs(c * yd) and s * xa >= abs(c * ya)):
                return False
        else:
            xd0, yd0, xa0, ya0 = p0.ravel().tolist()
            for x, y, x0, y0 in ((xd, yd, xd0, yd0), (xa, ya, xa0, ya0)):
                for side, side0 in (
                    (s * x - c * y, s * x0 - c * y0),
                    (s * x + c * y, s * x0 + c * y0),
                ):
                    if not (side >= 0.0 or side0 < -1e-9):
                        return False
        r_out2 = self._r_out2
        r2a = xa * xa + ya * ya
        if xd * xd + yd * yd > r_out2 or r2a > r_out2 or not r2a > self._breach_guard2:
            return False
        rx, ry = xa - xd, ya - yd
        rel2 = rx * rx + ry * ry
        if rel2 <= self._capture_guard2:
            xd0, yd0, xa0, ya0 = p0.ravel().tolist()
            ex, ey = rx - (xa0 - xd0), ry - (ya0 - yd0)
            reach = self._capture_reach + math.sqrt(ex * ex + ey * ey)
            if rel2 <= reach * reach:
                return False
        return True

    def _quiet(
        self, p0: np.ndarray, q: np.ndarray, due: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Games whose move ``p0 -> q`` surely touches no wall, outer arc, target or
        other player, and does not time out (``due``): for them the exact step returns
        ``q``.
        Also ``(2, B)``: which players' moves surely cross no wall (``None`` when not
        computed), so the exact step slides only the others.

        Conservative guards: a segment can enter the target only if it ends within
        one step's length of it, and the capture disc only if the relative position
        ends within its own move's length of it.
        """
        if not self.fast_path:
            return np.zeros(self.batch_size, dtype=bool), None
        phi = self.params.phi
        # (elementwise over the two players rather than axis reductions: cheaper at
        # small batch sizes)
        if phi <= np.pi / 2:
            # both wall sides s x -+ c y >= 0, i.e. s x >= |c y| (exactly, in floats)
            inside = self._sin_phi * q[..., 0] >= np.abs(self._cos_phi * q[..., 1])
        else:
            sq = wall_sides(q, phi)
            sp = wall_sides(p0, phi)
            inside = ((sq[0] >= 0.0) | (sp[0] < -1e-9)) & ((sq[1] >= 0.0) | (sp[1] < -1e-9))
        r2 = dot2(q, q)
        rel = q[1] - q[0]
        rel2 = dot2(rel, rel)
        ok = inside & (r2 <= self._r_out2)
        quiet = ok[0] & ok[1]
        quiet &= r2[1] > self._breach_guard2
        near = rel2 <= self._capture_guard2
        if np.count_nonzero(near):
            # a chase closes slowly: the relative position moved by |e| in this step, so
            # it stayed out of the capture disc if it ends beyond capture_radius + |e|
            # (with a margin far above rounding)
            e = rel - (p0[1] - p0[0])
            reach = self._capture_reach + np.sqrt(dot2(e, e))
            near &= rel2 <= reach * reach
        quiet &= ~near
        if due is not None:
            # only the games whose engagement times out in this step need the exact
            # step (under random actions some game of a large batch often does)
            quiet &= ~due
        return quiet, inside

    def _commands(self, u_d: np.ndarray, u_a: np.ndarray) -> np.ndarray:
        """Validated ``(2, B, 2)`` commands; rows of norm > 1 scaled to norm 1."""
        b = self.batch_size
        u_d = np.asarray(u_d)
        u_a = np.asarray(u_a)
        if u_d.shape != (b, 2):
            raise ValueError(f"defender action must have shape {(b, 2)}, got {u_d.shape}")
        if u_a.shape != (b, 2):
            raise ValueError(f"attacker action must have shape {(b, 2)}, got {u_a.shape}")
        u = np.empty((2, b, 2))
        u[0] = u_d
        u[1] = u_a
        # one test covers NaN, inf and norms > 1 of both commands (NaN fails "<=")
        if b == 1:
            x0, y0, x1, y1 = u.ravel().tolist()
            n0, n1 = x0 * x0 + y0 * y0, x1 * x1 + y1 * y1
            if n0 <= _UNIT2 and n1 <= _UNIT2:
                return u
            if n0 < math.inf and n1 < math.inf:
                # the arithmetic of _scale_to_unit, on Python floats (same bits)
                if n0 > _UNIT2:
                    s0 = math.sqrt(n0)
                    u[0, 0] = x0 / s0, y0 / s0
                if n1 > _UNIT2:
                    s1 = math.sqrt(n1)
                    u[1, 0] = x1 / s1, y1 / s1
                return u
        elif np.abs(u).max() < 1e150:  # finite (NaN fails "<"), and squares cannot overflow
            n2 = dot2(u, u)
            if n2.max() <= _UNIT2:
                return u
            # the arithmetic of _scale_to_unit: rows of norm > 1 divided by their norm
            # (column by column: a broadcast along the trailing axis of 2 is slow)
            n2f = n2.reshape(-1)
            big = (n2f > _UNIT2).nonzero()[0]
            norm = np.sqrt(n2f.take(big))
            uf = u.reshape(-1, 2)  # (u is a fresh contiguous array: a view)
            for col in (uf[:, 0], uf[:, 1]):
                col[big] = col.take(big) / norm
            return u
        u[0] = validate_actions(u[0], b, "defender")
        u[1] = validate_actions(u[1], b, "attacker")
        return u

    def _step_exact(
        self,
        p0: np.ndarray,
        q: np.ndarray,
        quiet: np.ndarray,
        inside: np.ndarray | None,
        due: np.ndarray | None,
    ) -> StepResult:
        """The general step for the games not proven quiet: wall sliding, swept event
        tests, timeouts, arrivals. Quiet games just take their move."""
        p = self.params
        b = self.batch_size
        if self._all_live:
            live: np.ndarray | int = 1
            rows = (~quiet).nonzero()[0]
        else:
            live = ~self.done
            q[:, ~live] = p0[:, ~live]
            rows = (~quiet & live).nonzero()[0]
        m = len(rows)
        hit_rows = rows[:0]
        # when most games are not quiet, step them all rather than gather and scatter
        # rows: the exact step returns a quiet game's move bit for bit
        full = self._all_live and 2 * m > b
        if full:
            rows, m = self._all_rows, b
        if m:
            # (take and put_rows: numpy's fancy indexing of 2-D rows is several times
            # slower)
            a0 = p0 if full else p0.take(rows, 1)
            a1 = q if full else q.take(rows, 1)
            # both players slide along the walls; the defender also along the outer arc
            if inside is None:
                a1 = slide_in_sector(
                    a0.reshape(2 * m, 2), a1.reshape(2 * m, 2), p.phi, self._apex
                ).reshape(2, m, 2)
            else:
                # only a move that ends outside a wall's half-plane can cross that wall
                # (the slide is row by row, so the others are left out)
                ins = inside if full else inside.take(rows, 1)
                if np.count_nonzero(ins) < 2 * m:
                    out = (~ins).ravel().nonzero()[0]
                    # (were a1 not contiguous, its reshape would be a copy)
                    a0f, a1f = a0.reshape(2 * m, 2), a1.reshape(2 * m, 2)
                    slid = slide_in_sector(a0f.take(out, 0), a1f.take(out, 0), p.phi, self._apex)
                    put_rows(a1f, out, slid)
                    a1 = a1f.reshape(2, m, 2)
            a1[0] = clamp_to_disc(a1[0], self._r_out)
            if full:
                q = a1
            else:
                put_rows(q[0], rows, a1[0])
                put_rows(q[1], rows, a1[1])
            xd0, xa0, xd1, xa1 = a0[0], a0[1], a1[0], a1[1]
            # Swept events on the motion segments, solved together: capture (relative
            # position enters the capture disc), breach (attacker enters the target
            # disc; it is already inside the sector), evasion (attacker leaves the
            # outer disc). The earliest wins; a tie goes to capture.
            seg0 = np.empty((3, m, 2))
            seg1 = np.empty((3, m, 2))
            np.subtract(xa0, xd0, out=seg0[0])
            np.subtract(xa1, xd1, out=seg1[0])
            seg0[1:] = xa0
            seg1[1:] = xa1
            lam_c, lam_b, lam_e = _crossing(seg0, seg1, self._event_r2, self._event_sign)
            lam = np.minimum(lam_b, lam_e)
            lam1 = np.minimum(lam, 1.0)
            cap = lam_c <= lam1
            hit = cap | (lam <= 1.0)
            if due is not None:
                # a timeout ends an engagement only if nothing else did
                hit |= due.take(rows)
            if np.count_nonzero(hit):
                h = hit.nonzero()[0]
                hit_rows = rows.take(h)
                # (the codes on all rows, then one gather: fewer calls than gathering
                # each operand)
                ev = np.where(
                    cap,
                    Event.CAPTURE,
                    np.where(
                        lam > 1.0,
                        Event.TIMEOUT,
                        np.where(lam_b <= lam_e, Event.BREACH, Event.EVASION),
                    ),
                ).take(h)
                lam_ev = np.where(cap, lam_c, lam1).take(h)[:, None]
                xa0h = xa0.take(h, 0)
                point = xa0h + lam_ev * (xa1.take(h, 0) - xa0h)
        self.pos = q
        self.steps += live
        self.t_steps += live
        if not hit_rows.size:
            if self._all_live or np.count_nonzero(live):
                self._t_max += 1
            return self._nothing
        # engagements ended in the games hit_rows (sorted, no repeats)
        event = np.zeros(b, dtype=np.int64)
        event_point = np.zeros((b, 2))
        terminated = np.zeros(b, dtype=bool)
        event[hit_rows] = ev
        put_rows(event_point, hit_rows, point)
        idx = hit_rows
        # (flat indices: 1-D fancy indexing is the fast kind; the rows do not repeat)
        self.counts.reshape(-1)[idx * 5 + ev] += 1
        eng = self.engagement.take(idx) + 1
        self.engagement[idx] = eng
        fin = eng >= p.num_attackers
        if np.count_nonzero(fin) < len(idx):
            go = ~fin
            self._spawn(idx[go], eng[go])
        if np.count_nonzero(fin):
            last = idx[fin]
            terminated[last] = True
            self.done[last] = True
            # the last attacker stays where its engagement ended (inside the bounds)
            self.pos[1, last] = event_point[last]
            self.t_steps[last] = 0
            self._remaining[last] = 0.0
            self._all_live = False
        self._t_max = int(self.t_steps.max())
        reward = (event == Event.CAPTURE).astype(np.float64)
        return StepResult(
            event=event,
            event_point=event_point,
            reward=reward,
            terminated=terminated,
            n_ended=len(hit_rows),
        )

    # ----------------------------------------------------------- observations
    def sensed(self) -> np.ndarray:
        """Whether each active attacker senses the defender (``|x_D - x_A| <= rho_a``)."""
        d = self.pos[0] - self.pos[1]
        return (dot2(d, d) <= self._rho_a2) & ~self.done

    def observe(self) -> tuple[np.ndarray, np.ndarray]:
        """``(B, 7)`` float32 observations of the defender and of the attacker
        (tables: ``DEFENDER_OBS_FIELDS``, ``ATTACKER_OBS_FIELDS``).

        The attacker's defender entries are exactly zero unless the defender is
        sensed, so nothing about an unsensed defender reaches the attacker. Values
        lie in the spaces' bounds by construction (positions stay in ``R_E``).
        """
        # float32 from the start: each entry is computed in float64 and rounded once
        # on assignment, as astype would
        out = np.empty((2, self.batch_size, OBS_DIM), dtype=np.float32)
        scaled = self.pos * self._obs_scale
        d = self.pos[0] - self.pos[1]
        seen = dot2(d, d) <= self._rho_a2
        out[:, :, 0:2] = scaled  # own positions
        out[0, :, 2:4] = scaled[1]
        out[0, :, 4] = 1.0
        if not self._all_live:
            active = ~self.done
            seen &= active
            out[0, :, 2:4] = np.where(active[:, None], scaled[1], 0.0)
            out[0, :, 4] = active
        # np.where, not a product: -0.0 would reveal the sign of a hidden coordinate
        out[1, :, 2:4] = np.where(seen[:, None], scaled[0], 0.0)
        out[1, :, 4] = seen
        out[:, :, 5] = self.t_steps * self._t_scale
        out[:, :, 6] = self._remaining
        return out[0], out[1]

    def observe_defender(self) -> np.ndarray:
        """``(B, 7)`` float32 defender observations (see :meth:`observe`)."""
        return self.observe()[0]

    def observe_attacker(self) -> np.ndarray:
        """``(B, 7)`` float32 attacker observations (see :meth:`observe`)."""
        return self.observe()[1]

    def state(self) -> np.ndarray:
        """``(B, 8)`` float32 global state: both positions / R_out, attacker active,
        sensed, time fraction, remaining fraction."""
        out = np.empty((self.batch_size, 8))
        out[:, 0:2] = self.pos[0] * self._obs_scale
        out[:, 2:4] = np.where(self.done[:, None], 0.0, self.pos[1] * self._obs_scale)
        out[:, 4] = ~self.done
        out[:, 5] = self.sensed()
        out[:, 6] = self.t_steps * self._t_scale
        out[:, 7] = self._remaining
        return out.astype(np.float32)

    def running_counts(self, i: int) -> dict[str, int]:
        """Outcome counts and engagement index of game ``i`` (for ``infos``)."""
        c = self.counts[i]
        return {
            "captures": int(c[Event.CAPTURE]),
            "breaches": int(c[Event.BREACH]),
            "evasions": int(c[Event.EVASION]),
            "timeouts": int(c[Event.TIMEOUT]),
            "engagement": int(self.engagement[i]),
        }
