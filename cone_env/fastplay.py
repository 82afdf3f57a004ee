"""The evaluator's compiled loop: policies and game stepped together, a batch at a time.

:func:`cone_env.evaluate.evaluate` plays its trials with :func:`play` when both policies
are compiled ones (:func:`applies`): the analytic defender (``mode="simplified"``) or the
pure-pursuit or centre baseline, against the analytic attacker (``analytic-aware`` and
subclasses that only change ``_capture_points`` included) or the radial or pure-evader
baseline, in the paper's game (``max_active == 1``, ``rho_d == inf``; the game options of
docs/variants.md focus the defender in Python and take the Python loop). Every other pair
takes the Python loop of ``evaluate._play``.

One call of the compiled loop plays many lock-step steps of the whole batch (its arrays
are held in a numba structure between calls), each in the order of the Python loop and
with the same compiled functions: the observations
(:func:`cone_env.kernel.observe_games`), the defender's step (``agents.defender.step_rows``,
and ``plan_rows`` for its arrivals), the attacker's (``agents.attacker.step_rows``, and at
sensing ``decide_rows`` and ``commit_decisions``), the game's step
(:func:`cone_env.kernel.step_games`), each engagement's outcome and event point. The
numpy glue of the policies' ``_act`` is written out per row. So outcomes, event points,
steps and both policies' engagement logs are the Python loop's, to the bit (tested).

The loop returns to Python only

* every few thousand steps, to move the progress bar (``bar.update`` with the
  engagements ended since) — so a progress bar moves in steps;
* at a step where attackers decide, for numpy's own ``arctan2`` of the direction of
  their Apollonius circles' centres: on this kind of CPU it differs from the C
  library's by an ulp now and then, and the goal points keep numpy's bits. The
  defender's entry angle is numpy's too: computed for the whole episode before the
  loop (the attacker's observed entry point is known at reset), checked against the
  observation at each arrival;
* where an attacker's capture point is not in the tangent-AC table (or a subclass
  chooses its own), for the numpy search of ``_capture_points``.

``AnalyticDefender.planning_time_s`` and ``plans`` keep counting: the plans are counted
in the loop, and the time of the ``plan_rows`` calls is read from the CPU's cycle counter
as a share of each call's wall time (on a CPU without one the loop's planning time is not
counted). Unlike the Python loop's, it leaves out the cost of calling compiled code from
Python. Under ``NUMBA_DISABLE_JIT=1`` every pair takes the Python loop (which then runs
the compiled functions' Python source).

Caching: numba's on-disk cache of a function is checked against that function's own
file only, so an edit of the agents' or the kernel's compiled code would not reach a
cached copy of this loop. The loop is therefore built with a digest of the source files
of every module whose compiled functions it reaches (:func:`sources_digest`) in its
cache key, and its helpers are not cached on their own (they are compiled into it).
"""

from __future__ import annotations

import copy
import hashlib
import math
import sys
import time
from types import ModuleType
from typing import Any

import numpy as np
from llvmlite import ir
from numba import config, njit, types
from numba.core.registry import CPUDispatcher
from numba.experimental import structref
from numba.extending import intrinsic

from cone_env.agents.attacker import RADIAL, AnalyticAttacker, commit_decisions, decide_rows
from cone_env.agents.attacker import step_rows as attacker_step_rows
from cone_env.agents.defender import AnalyticDefender, plan_rows
from cone_env.agents.defender import step_rows as defender_step_rows
from cone_env.baselines.simple import (
    CenterDefender,
    PureEvaderAttacker,
    PurePursuitDefender,
    RadialAttacker,
    center_rows,
    evader_rows,
    pursuit_rows,
    radial_rows,
)
from cone_env.core import BatchGame
from cone_env.geometry import _apollonius_rows, dot2
from cone_env.kernel import observe_games, step_games
from cone_env.params import GameParams
from cone_env.policy import Policy, engagement_of, policy_seeds
from cone_env.theory.stackelberg import PlanInputs

__all__ = [
    "ENABLED",
    "applies",
    "entry_table",
    "kinds",
    "no_attacker_parts",
    "no_defender_parts",
    "play",
    "prepare",
    "reached_modules",
    "sources_digest",
]

ENABLED = True
"""Set to False to play every pair through the Python loop (for comparisons)."""

# the policies the loop plays (kinds), and the methods of theirs it stands for
D_ANALYTIC, D_PURSUIT, D_CENTER = 0, 1, 2
A_ANALYTIC, A_RADIAL, A_EVADER = 0, 1, 2
_ACT = ("act", "_act", "view")
_DEFENDERS: tuple[tuple[type[Policy], int, tuple[str, ...]], ...] = (
    (AnalyticDefender, D_ANALYTIC, (*_ACT, "reset", "_plan", "_engagement_index")),
    (PurePursuitDefender, D_PURSUIT, _ACT),
    (CenterDefender, D_CENTER, _ACT),
)
_ATTACKERS: tuple[tuple[type[Policy], int, tuple[str, ...]], ...] = (
    # (its _capture_points, a subclass's own or not, is called from Python)
    (AnalyticAttacker, A_ANALYTIC, (*_ACT, "reset", "_decide")),
    (RadialAttacker, A_RADIAL, _ACT),
    (PureEvaderAttacker, A_EVADER, _ACT),
)

# what the loop yields (DONE: it has ended)
DONE, PROGRESS, DEFENDER_ANGLES, ATTACKER_ANGLES, CAPTURE_POINTS, BAD_COMMAND = range(6)
# where it resumes: a new step, the defender's plans, the attackers' decisions, their
# capture points taken, the game's step
_S_TOP, _S_PLAN, _S_DECIDE, _S_COMMIT, _S_STEP = range(5)
# the registers (regs): the stage, the defender's step_rows result, the counts of its
# plans and of its angle requests, of the deciding attackers, the engagements ended, the
# cycles of planning and of the last stretch of play, the plans made
_STAGE, _TODO, _N_PLAN, _N_REQ, _N_DEC, _ENDED, _CYC_PLAN, _CYC_CALL, _PLANS = range(9)
_N_REGS = 9
_ROW_STEPS_PER_CALL = 200_000  # the progress bar's grain: about 10-20 ms of play


def _kind(pol: Policy, table: tuple[tuple[type[Policy], int, tuple[str, ...]], ...]) -> int | None:
    """The kind of ``pol`` in ``table``: the first of its classes there whose methods that
    the loop stands for it does not override (on its class or on itself)."""
    for cls, kind, methods in table:
        if isinstance(pol, cls):
            own = vars(pol)
            same = all(getattr(type(pol), m) is getattr(cls, m) and m not in own for m in methods)
            return kind if same else None
    return None


def kinds(pol_d: Policy, pol_a: Policy) -> tuple[int, int] | None:
    """The kinds of the defender and the attacker for the compiled loop, or None when one
    of them is not compiled (e.g. random, a learned model, ``analytic-full``)."""
    kd = _kind(pol_d, _DEFENDERS)
    ka = _kind(pol_a, _ATTACKERS)
    if kd is None or ka is None or pol_d.role != "defender" or pol_a.role != "attacker":
        return None
    if kd == D_ANALYTIC and getattr(pol_d, "mode", None) != "simplified":
        return None  # the full search plans in numpy
    return kd, ka


def applies(pol_d: Policy, pol_a: Policy, params: GameParams) -> bool:
    """Whether :func:`play` plays this pair: both policies compiled (:func:`kinds`), the
    paper's game (one attacker on the field, a defender that senses everywhere, so no
    policy focuses its observations) and :data:`ENABLED`."""
    return (
        ENABLED
        and not config.DISABLE_JIT  # (then the Python loop runs the compiled functions' source)
        and params.max_active == 1
        and params.rho_d == math.inf
        and pol_d._focus is None
        and pol_a._focus is None
        and kinds(pol_d, pol_a) is not None
    )


# ------------------------------------------------------------------- cycle counter
@intrinsic
def _cycles(typingctx: Any) -> Any:
    """The CPU's cycle counter (LLVM's ``readcyclecounter``; 0 where there is none)."""

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        fn = builder.module.declare_intrinsic(
            "llvm.readcyclecounter", fnty=ir.FunctionType(ir.IntType(64), [])
        )
        return builder.call(fn, [])

    return types.int64(), codegen


# ------------------------------------------------------------------ the baselines
@njit
def _defender_law(kind: int, o: np.ndarray, r: float, dt: float, out: np.ndarray) -> None:
    """A baseline defender's law (``baselines.simple``, the same compiled functions)."""
    if kind == D_PURSUIT:
        pursuit_rows(o, r, out)
    else:
        center_rows(o, r, dt, out)


@njit
def _attacker_law(kind: int, o: np.ndarray, r: float, out: np.ndarray) -> None:
    """A baseline attacker's law (``baselines.simple``, the same compiled functions)."""
    if kind == A_EVADER:
        evader_rows(o, r, out)
    else:
        radial_rows(o, r, out)


@njit
def _widen(src: np.ndarray, dst: np.ndarray) -> None:
    """float32 observations into float64 (``np.asarray(obs, np.float64)``)."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


@njit
def _defender_begin(dparts: Any, dw: Any, spawned: np.ndarray, n: int) -> tuple[int, int, int]:
    """The first half of ``AnalyticDefender._act``: read the observations; with new
    arrivals, their rows and entry angles (numpy's, from the episode's table; an
    observation that is not the table's asks Python for it). Returns the step's
    ``step_rows`` result, the rows to plan and the angles to ask for."""
    consts, state, plogs = dparts[0], dparts[1], dparts[2]
    _, o, x, k, out, eng, rows, ta0, req_m, req, _, tab_x, tab_y, tab_ta = dw
    todo = defender_step_rows(o, eng, True, x, k, consts, state, plogs, out)
    n_plan = n_req = 0
    if todo:
        for i in range(o.shape[0]):
            eng[i] = engagement_of(o[i, 6], n)
    if todo > 0:
        for i in range(o.shape[0]):
            if o[i, 4] > 0.5 and k[i] == 0:
                rows[n_plan] = i
                j = spawned[i] - 1
                if 0 <= j < n and x[i, 2] == tab_x[i, j] and x[i, 3] == tab_y[i, j]:
                    ta0[n_plan] = tab_ta[i, j]
                else:
                    req[0, n_req], req[1, n_req] = x[i, 3], x[i, 2]
                    req_m[n_req] = n_plan
                    n_req += 1
                n_plan += 1
    return todo, n_plan, n_req


@njit
def _defender_finish(dparts: Any, dw: Any, todo: int, n_plan: int, n_req: int,
                     regs: np.ndarray) -> None:
    """The second half: plan the arrivals (timed in cycles), then the step's commands."""
    consts, state, plogs, inputs, aim, plan_logs = dparts
    _, o, x, k, out, eng, rows, ta0, req_m, _, req_out, _, _, _ = dw
    if todo > 0:
        for q in range(n_req):
            ta0[req_m[q]] = req_out[q]
        c0 = _cycles()
        plan_rows(rows[:n_plan], x, ta0[:n_plan], eng, inputs, aim, state, plan_logs)
        regs[_CYC_PLAN] += _cycles() - c0
        regs[_PLANS] += n_plan
    defender_step_rows(o, eng, False, x, k, consts, state, plogs, out)


@njit
def _attacker_begin(aparts: Any, aw: Any, n: int, r_out: float, nu: float) -> int:
    """The first half of ``AnalyticAttacker._act``: the engagements' starts and, for the
    rows that decide now (radial and sensing), their positions, engagement, step and
    Apollonius circle (``_decide``'s ``apollonius_circle``). Returns their number."""
    step_const, state = aparts[0], aparts[1]
    _, o, k, out, rows, xa, xd, c, r, _, eng, kk, _, _, _, dist = aw
    if not attacker_step_rows(o, False, k, step_const, state, out):
        return 0
    mode = state[0]
    m = 0
    for i in range(o.shape[0]):
        if mode[i] == RADIAL and o[i, 4] > 0.5:
            rows[m] = i
            xa[m, 0], xa[m, 1] = o[i, 0] * r_out, o[i, 1] * r_out
            xd[m, 0], xd[m, 1] = o[i, 2] * r_out, o[i, 3] * r_out
            eng[m] = engagement_of(o[i, 6], n)
            kk[m] = k[i]
            m += 1
    _apollonius_rows(xa[:m], xd[:m], nu, dist, False, c[:m], r[:m])
    return m


@njit
def _attacker_decide(aparts: Any, aw: Any, m: int) -> int:
    """``decide_rows`` of the deciding rows (their angles given); returns how many
    capture points Python must search for."""
    table, const, aware, own = aparts[2], aparts[3], aparts[4], aparts[5]
    _, _, _, _, _, xa, xd, c, r, ang, _, _, mode, goal, search, _ = aw
    return decide_rows(xa[:m], xd[:m], c[:m], r[:m], ang[:m], table, const, aware, own,
                       mode[:m], goal[:m], search[:m])


@njit
def _attacker_finish(aparts: Any, aw: Any, m: int) -> None:
    """The decisions taken (``commit_decisions``), then the step's commands."""
    step_const, state, step, margin, logs = aparts[0], aparts[1], aparts[6], aparts[7], aparts[8]
    _, o, k, out, rows, xa, _, _, _, _, eng, kk, mode, goal, _, _ = aw
    if m:
        commit_decisions(rows[:m], xa[:m], goal[:m], mode[:m], eng[:m], kk[:m], step, margin,
                         state, logs)
        attacker_step_rows(o, True, k, step_const, state, out)


@njit
def _game_step(g: Any, d_out: np.ndarray, a_out: np.ndarray, outcomes: np.ndarray,
               points: np.ndarray) -> int:
    """``BatchGame.step`` with the policies' commands, and each ended engagement's outcome
    and event point recorded (``evaluate._play``). Returns the engagements ended (< 0: a
    non-finite command, nothing moved)."""
    (pos, u, entry, arrivals, due, s_theta, s_active, s_t, spawned, engagement, steps, counts,
     done, remaining, event, event_point, terminated, const) = g
    for i in range(pos.shape[1]):
        u[0, i, 0], u[0, i, 1] = d_out[i, 0], d_out[i, 1]
        u[1, i, 0], u[1, i, 1] = a_out[i, 0], a_out[i, 1]
    ended = step_games(pos, u, entry, arrivals, due, s_theta, s_active, s_t, spawned,
                       engagement, steps, counts, done, remaining, event, event_point,
                       terminated, const)
    if ended > 0:
        for i in range(pos.shape[1]):
            ev = event[0, i]
            if ev > 0:
                k = engagement[i] - 1
                outcomes[i, k] = ev
                points[i, k, 0], points[i, k, 1] = event_point[0, i, 0], event_point[0, i, 1]
    return ended


@structref.register
class _LoopType(types.StructRef):
    """The loop's arguments, kept in compiled land between its calls (a call with a
    structure costs a microsecond; one with its fifty arrays, fifteen)."""

    def preprocess_fields(self, fields: Any) -> Any:
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class _Loop(structref.StructRefProxy):
    pass


_FIELDS = ("g", "sense", "dw", "aw", "outcomes", "points", "regs", "kd", "dparts", "ka", "aparts")
structref.define_proxy(_Loop, _LoopType, list(_FIELDS))


@njit(cache=True)
def _new_loop(g: Any, sense: Any, dw: Any, aw: Any, outcomes: np.ndarray, points: np.ndarray,
              regs: np.ndarray, kd: int, dparts: Any, ka: int, aparts: Any) -> Any:
    return _Loop(g, sense, dw, aw, outcomes, points, regs, kd, dparts, ka, aparts)


def _make_loop(digest: str) -> Any:
    """The compiled loop, with ``digest`` (:func:`sources_digest`) in its cache key."""

    @njit(cache=True)
    def run(loop: Any, budget: int) -> int:
        """Play from stage ``regs[_STAGE]`` until the games are done (DONE), ``budget``
        steps are played (PROGRESS) or Python must help (the other statuses; see the module
        docstring); the stage to resume from is left in ``regs``, with the cycles of the
        call."""
        if len(digest) == 0:  # (the digest is only a key of the cache)
            return BAD_COMMAND
        c_call = _cycles()
        g, sense, dw, aw, regs = loop.g, loop.sense, loop.dw, loop.aw, loop.regs
        outcomes, points, kd, dparts, ka, aparts = (loop.outcomes, loop.points, loop.kd,
                                                    loop.dparts, loop.ka, loop.aparts)
        pos, s_active, s_t, spawned, done, remaining = g[0], g[6], g[7], g[8], g[12], g[13]
        rho_a2, rho_d2, obs_scale, t_scale, r_out, dt, nu, n = sense
        d_obs, d_o, d_out = dw[0], dw[1], dw[4]
        a_obs, a_o, a_out = aw[0], aw[1], aw[3]
        stage = regs[_STAGE]
        played = 0
        status = DONE
        while True:
            if stage == _S_TOP:
                if np.all(done):
                    status = DONE
                    break
                if played >= budget:
                    status = PROGRESS
                    break
                observe_games(pos, s_active, s_t, remaining, rho_a2, rho_d2, obs_scale, t_scale,
                              d_obs, a_obs)
                _widen(d_obs, d_o)
                _widen(a_obs, a_o)
                stage = _S_PLAN
                # the defender (AnalyticDefender._act, or a baseline's law)
                if kd == D_ANALYTIC:
                    todo, n_plan, n_req = _defender_begin(dparts, dw, spawned, n)
                    regs[_TODO], regs[_N_PLAN], regs[_N_REQ] = todo, n_plan, n_req
                    if n_req:
                        status = DEFENDER_ANGLES
                        break
                else:
                    _defender_law(kd, d_o, r_out, dt, d_out)
            if stage == _S_PLAN:
                if kd == D_ANALYTIC and regs[_TODO] != 0:
                    _defender_finish(dparts, dw, regs[_TODO], regs[_N_PLAN], regs[_N_REQ], regs)
                # the attacker (AnalyticAttacker._act, or a baseline's law)
                stage = _S_STEP
                if ka == A_ANALYTIC:
                    m = _attacker_begin(aparts, aw, n, r_out, nu)
                    regs[_N_DEC] = m
                    if m:
                        stage = _S_DECIDE
                        status = ATTACKER_ANGLES
                        break
                else:
                    _attacker_law(ka, a_o, r_out, a_out)
            if stage == _S_DECIDE:
                stage = _S_COMMIT
                if ka == A_ANALYTIC and _attacker_decide(aparts, aw, regs[_N_DEC]):
                    status = CAPTURE_POINTS
                    break
            if stage == _S_COMMIT:
                if ka == A_ANALYTIC:
                    _attacker_finish(aparts, aw, regs[_N_DEC])
                stage = _S_STEP
            if stage == _S_STEP:  # the game
                ended = _game_step(g, d_out, a_out, outcomes, points)
                if ended < 0:
                    status = BAD_COMMAND
                    break
                regs[_ENDED] += ended
                played += 1
                stage = _S_TOP
        regs[_STAGE] = stage
        regs[_CYC_CALL] = _cycles() - c_call
        return status

    return run


def _empty(shape: tuple[int, ...], dtype: Any = np.float64, writeable: bool = True) -> np.ndarray:
    a = np.zeros(shape, dtype)
    a.flags.writeable = writeable
    return a


def no_defender_parts() -> tuple[Any, ...]:
    """Stand-ins of the types of ``AnalyticDefender.compiled_parts()`` (a test holds them
    equal), for a loop whose defender is a baseline."""
    f, b, i1, i2 = 0.0, False, (0,), (0, 0)
    state = (_empty(i1, np.int8), _empty(i1, np.int64), _empty(i1), _empty(i1), _empty(i1, bool),
             _empty(i2), _empty(i2), _empty(i2), _empty(i1))
    pursuit_logs = (_empty(i2, bool), _empty(i2), _empty((0, 0, 2)), _empty(i2))
    inputs = PlanInputs(_empty(i2, writeable=False), _empty(i2, writeable=False), (f,) * 9,
                        (0, b, b, b, b, b))
    aim = (f, f, f, b)
    consts = ((f, f), (f, f, f, f, b, b), aim, (f,) * 5, f)
    plan_logs = (_empty(i2, bool), _empty(i2), _empty(i2), _empty((0, 0, 2)))
    return consts, state, pursuit_logs, inputs, aim, plan_logs


def no_attacker_parts() -> tuple[Any, ...]:
    """Stand-ins of the types of ``AnalyticAttacker.compiled_parts()`` (a test holds them
    equal), for a loop whose attacker is a baseline."""
    f, b = 0.0, False
    state = (_empty((0,), np.int8), _empty((0, 2)), _empty((0, 2)), _empty((0,)))
    logs = (_empty((0, 0), np.int8), _empty((0, 0, 2)))
    return (f, f, f), state, _empty((0, 0), writeable=False), (f,) * 10, b, b, f, f, logs


def reached_modules() -> dict[str, str]:
    """The sha256 of the source file of this module and of every module whose compiled
    functions it reaches (the modules of the numba functions and the package's modules
    among a module's globals, transitively), by module name."""
    seen: dict[str, str] = {}
    todo = [__name__]
    while todo:
        name = todo.pop()
        mod = sys.modules.get(name)
        path = getattr(mod, "__file__", None)
        if name in seen or mod is None or path is None:
            continue
        with open(path, "rb") as f:
            seen[name] = hashlib.sha256(f.read()).hexdigest()
        for v in vars(mod).values():
            if isinstance(v, CPUDispatcher):
                todo.append(v.py_func.__module__)
            elif isinstance(v, ModuleType) and v.__name__.startswith("cone_env"):
                todo.append(v.__name__)  # (its functions called as module.function)
    return seen


def sources_digest() -> str:
    """One digest of :func:`reached_modules`: the compiled loop's cache key."""
    return hashlib.sha256(repr(sorted(reached_modules().items())).encode()).hexdigest()


_run = _make_loop(sources_digest())


def entry_table(game: BatchGame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each game and attacker of the episode (``game`` just reset), the defender's view
    of the attacker's entry point in world units (float32 observations read back, as
    ``AnalyticDefender._act`` reads them) and numpy's entry angle of it, clamped to the
    cone (as ``AnalyticDefender._plan`` computes it): ``x, y, angle``, each (B, N)."""
    p = game.params
    seen = (game._entry_points * game._obs_scale).astype(np.float32).astype(np.float64) * p.r_out
    x, y = np.ascontiguousarray(seen[..., 0]), np.ascontiguousarray(seen[..., 1])
    return x, y, np.minimum(np.maximum(np.arctan2(y, x), -p.phi), p.phi)


def prepare(pol_d: Policy, pol_a: Policy, params: GameParams) -> None:
    """Compile (or load from the cache) the loop in this process without playing, on
    copies of the policies: :func:`cone_env.evaluate.evaluate` calls it before forking
    its workers, so that they inherit the compiled code instead of each compiling it.
    Only for a pair that :func:`applies`."""
    d, a = copy.deepcopy(pol_d), copy.deepcopy(pol_a)
    d.reset(1, policy_seeds([0], "defender"))
    a.reset(1, policy_seeds([0], "attacker"))
    game = BatchGame(params.replace(num_attackers=1), 1)
    game.reset([0])
    play(d, a, game, None, np.zeros((1, 1), np.int8), np.zeros((1, 1, 2)), compile_only=True)


def play(pol_d: Policy, pol_a: Policy, game: BatchGame, bar: Any, outcomes: np.ndarray,
         points: np.ndarray, *, compile_only: bool = False) -> None:
    """Play the batch of ``game`` (just reset, as the policies) to the end with the
    compiled loop, writing each engagement's outcome and event point into ``outcomes``
    (B, N) and ``points`` (B, N, 2), as ``evaluate._play`` does; ``bar`` gets the
    engagements as they end (every few thousand steps). Only for a pair that
    :func:`applies`. ``compile_only``: build the loop and call it for no step (see
    :func:`prepare`)."""
    found = kinds(pol_d, pol_a)
    if found is None:
        raise ValueError(f"no compiled loop for {pol_d.name} vs {pol_a.name}")
    kd, ka = found
    p = game.params
    b, n, r_out = game.batch_size, p.num_attackers, p.r_out
    # (a baseline's place is held by parts of the analytic policy's types, never read: one
    # compiled loop for every pair)
    dparts, aparts = no_defender_parts(), no_attacker_parts()
    if kd == D_ANALYTIC:
        t0 = time.perf_counter()  # (the first plan's set-up counts as planning, as in _act)
        dparts = pol_d.compiled_parts()  # type: ignore[attr-defined]
        pol_d.planning_time_s += time.perf_counter() - t0  # type: ignore[attr-defined]
    if ka == A_ANALYTIC:
        aparts = pol_a.compiled_parts()  # type: ignore[attr-defined]
    g = (game.pos, game._u, game._entry_points, game.arrivals, game.arrival_steps,
         game.slot_theta, game.slot_active, game.slot_steps, game.spawned, game.engagement,
         game.steps, game.counts, game.done, game._remaining, game._event, game._event_point,
         game._terminated, game._const)
    sense = (game._rho_a2, game._rho_d2, game._obs_scale, game._t_scale, r_out, p.dt, p.nu, n)
    tab_x, tab_y, tab_ta = entry_table(game)
    i64 = np.int64
    dw = (np.empty((b, 7), np.float32), np.empty((b, 7)), np.empty((b, 4)), np.empty(b, i64),
          np.empty((b, 2)), np.zeros(b, i64), np.empty(b, i64), np.empty(b), np.empty(b, i64),
          np.empty((2, b)), np.empty(b), tab_x, tab_y, tab_ta)
    aw = (np.empty((b, 7), np.float32), np.empty((b, 7)), np.empty(b), np.empty((b, 2)),
          np.empty(b, i64), np.empty((b, 2)), np.empty((b, 2)), np.empty((b, 2)), np.empty(b),
          np.empty(b), np.empty(b, i64), np.empty(b), np.empty(b, np.int8), np.empty((b, 2)),
          np.empty(b, bool), np.zeros(1))
    regs = np.zeros(_N_REGS, i64)
    budget = max(1, _ROW_STEPS_PER_CALL // b)
    loop = _new_loop(g, sense, dw, aw, outcomes, points, regs, kd, dparts, ka, aparts)
    req, req_out = dw[9], dw[10]
    c, r, ang, goal, search = aw[7], aw[8], aw[9], aw[13], aw[14]
    cx, cy = c[:, 0], c[:, 1]
    if compile_only:
        _run(loop, 0)  # (stops before its first step: budget 0)
        return
    while True:
        t0 = time.perf_counter()
        status = _run(loop, budget)
        wall = time.perf_counter() - t0
        if status == ATTACKER_ANGLES:  # (the most frequent: as AnalyticAttacker._decide)
            m = regs[_N_DEC]
            np.arctan2(cy[:m], cx[:m], out=ang[:m])
        elif status == DEFENDER_ANGLES:  # (as AnalyticDefender._plan reads them)
            q = regs[_N_REQ]
            req_out[:q] = np.minimum(np.maximum(np.arctan2(req[0, :q], req[1, :q]), -p.phi),
                                     p.phi)
        elif status == CAPTURE_POINTS:  # (as AnalyticAttacker._decide searches them)
            s = np.flatnonzero(search[: regs[_N_DEC]])
            cs = c[s]
            goal[s] = pol_a._capture_points(cs, r[s], np.sqrt(dot2(cs, cs)))  # type: ignore[attr-defined]
        if regs[_ENDED]:
            bar.update(int(regs[_ENDED]))
            regs[_ENDED] = 0
        if regs[_PLANS]:
            pol_d.plans += int(regs[_PLANS])  # type: ignore[attr-defined]
            if regs[_CYC_CALL] > 0:
                pol_d.planning_time_s += wall * regs[_CYC_PLAN] / regs[_CYC_CALL]  # type: ignore[attr-defined]
            regs[_PLANS] = regs[_CYC_PLAN] = 0
        if status == DONE:
            return
        if status == BAD_COMMAND:  # the game's own check names the player and the row
            game.step(dw[4].copy(), aw[3].copy())
            raise RuntimeError("the compiled loop met a non-finite command")

