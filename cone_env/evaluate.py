"""Batched evaluation: a defender policy against an attacker policy, all trials at once.

Every trial is one episode of ``attackers`` engagements; the T trials are the T
games of one :class:`BatchGame`, stepped together. Trial ``i`` of a run seeded
with ``seed`` plays exactly the episode of a single game reset with
``trial_seeds(seed, T)[i]`` and policies reset with the matching row seeds.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import math
import multiprocessing as mp
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cone_env import __version__
from cone_env._progress import NoBar, progress_bar
from cone_env.core import BatchGame, Event, trial_seeds
from cone_env.params import MAX_ENGAGEMENT_STEPS, GameParams
from cone_env.policy import Policy, policy_seeds
from cone_env.registry import make_policy
from cone_env.stats import CI_METHOD, capture_ci95, mean_ci95, t_quantile_975

__all__ = [
    "CI_METHOD",
    "MAX_ENGAGEMENTS",
    "MAX_ENGAGEMENT_STEPS",
    "EvalResult",
    "capture_ci95",
    "check_size",
    "evaluate",
    "mean_ci95",
    "resolve_workers",
    "t_quantile_975",
]

MAX_ENGAGEMENTS = 10**7
"""Most engagements (trials x attackers) of one evaluation or Monte-Carlo run: the arrays kept
per engagement (outcome, end point, the policies' logs) take about 0.2 kB each, so this is
about 2 GB, and hours of simulation (500 times the paper's 100 x 200)."""



def check_size(params: GameParams, trials: int = 1, *, steps: bool = True) -> None:
    """``ValueError`` (naming the values and what they would cost) when ``trials`` x
    ``params.num_attackers`` engagements exceed :data:`MAX_ENGAGEMENTS` or, with ``steps``,
    the attacker needs more than :data:`~cone_env.params.MAX_ENGAGEMENT_STEPS` steps of
    ``params.dt`` to cross the TSR (the analytic defender plans over each of them; the
    steps an engagement may take are limited by :class:`GameParams` itself):
    checked before anything is allocated, instead of a MemoryError or a run of days."""
    n = params.num_attackers
    if trials * n > MAX_ENGAGEMENTS:
        what = f"attackers={n}: " if trials == 1 else f"trials x attackers = {trials} x {n} = "
        raise ValueError(
            f"{what}{trials * n:.3g} engagements, more than {MAX_ENGAGEMENTS:.0e}: their arrays "
            f"alone would take about {trials * n * 200 / 2**30:.3g} GiB"
        )
    if not steps:
        return
    cross = params.rho_t / params.nu / params.dt
    if cross > MAX_ENGAGEMENT_STEPS:
        raise ValueError(
            f"dt={params.dt!r}: the attacker crosses the TSR (rho_t / nu = "
            f"{params.rho_t / params.nu:.3g}) in {cross:.3g} steps, more than "
            f"{MAX_ENGAGEMENT_STEPS:.0e} (the analytic defender plans over each of them); use a "
            "larger dt"
        )


@dataclass
class EvalResult:
    """Outcome of :func:`evaluate`. ``to_dict`` gives the JSON of ``cone-eval run``."""

    defender: str
    attacker: str
    params: GameParams
    seed: int | None
    seeds: list[int]
    outcomes: np.ndarray
    """(T, N) ``Event`` code of each engagement."""
    event_points: np.ndarray
    """(T, N, 2) attacker position at each engagement's end."""
    env_steps: int
    """Steps simulated, summed over trials."""
    wall_s: float
    policy_logs: dict[str, Any] = field(default_factory=dict)
    """Per-role logs of policies that keep one (e.g. the analytic defender's plans)."""
    workers: int = 1
    """Processes that played the trials (``wall_s`` depends on it, nothing else does)."""

    @property
    def trials(self) -> int:
        return self.outcomes.shape[0]

    @property
    def attackers(self) -> int:
        return self.outcomes.shape[1]

    @property
    def curve(self) -> np.ndarray:
        """(T, N) capture percentage after each arrival."""
        caught = np.cumsum(self.outcomes == Event.CAPTURE, axis=1)
        return 100.0 * caught / np.arange(1, self.attackers + 1)

    @property
    def per_trial_capture_pct(self) -> np.ndarray:
        return 100.0 * (self.outcomes == Event.CAPTURE).mean(axis=1)

    @property
    def counts(self) -> dict[str, int]:
        o = self.outcomes
        return {
            "captures": int((o == Event.CAPTURE).sum()),
            "breaches": int((o == Event.BREACH).sum()),
            "evasions": int((o == Event.EVASION).sum()),
            "timeouts": int((o == Event.TIMEOUT).sum()),
        }

    def summary(self) -> tuple[float, tuple[float, float]]:
        """Mean capture percentage and its 95% CI (:func:`capture_ci95`; nan with one trial)."""
        return capture_ci95(self.per_trial_capture_pct, self.attackers)

    def to_dict(self) -> dict[str, Any]:
        mean, ci = self.summary()
        c = self.counts
        return {
            "defender": self.defender,
            "attacker": self.attacker,
            "capture_pct_mean": mean,
            "capture_pct_ci95": None if math.isnan(ci[0]) else [ci[0], ci[1]],
            "capture_pct_ci95_method": CI_METHOD,
            "captures": c["captures"],
            "breaches": c["breaches"],
            "evasions": c["evasions"],
            "timeouts": c["timeouts"],
            "per_trial_capture_pct": self.per_trial_capture_pct.tolist(),
            "curve_mean": self.curve.mean(axis=0).tolist(),
            "params": self.params.to_dict(),
            "seed": self.seed,
            "trials": self.trials,
            "attackers": self.attackers,
            "env_steps": self.env_steps,
            "wall_s": self.wall_s,
            "workers": self.workers,
            "env_steps_per_s": self.env_steps / self.wall_s if self.wall_s > 0 else None,
            "version": __version__,
        }


def resolve_workers(workers: int | str, trials: int, policies: Sequence[Policy] = ()) -> int:
    """The number of processes :func:`evaluate` uses: ``workers`` (at most one per
    trial), or for ``"auto"`` one per CPU core this process may use, but one when a
    policy is not ``fork_safe`` (an SB3 model: torch and forked processes are best
    kept apart), the platform cannot fork or this process is a daemon (which may not
    have children, e.g. a ``multiprocessing.Pool`` worker)."""
    can_fork = "fork" in mp.get_all_start_methods() and not mp.current_process().daemon
    if workers == "auto":
        if not can_fork or not all(p.fork_safe for p in policies):
            return 1
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
        return max(1, min(cores or 1, trials))
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1 or 'auto', got {workers!r}")
    if workers > 1 and not can_fork:
        raise ValueError(
            f"workers={workers} needs forked processes: not on this platform or in a daemon"
        )
    return min(int(workers), trials)


@dataclass
class _Played:
    outcomes: np.ndarray
    points: np.ndarray
    env_steps: int
    logs: dict[str, dict[str, np.ndarray]]


def _play(pol_d: Policy, pol_a: Policy, params: GameParams, seeds: list[int], bar: Any) -> _Played:
    """Reset the policies for ``seeds`` and play those trials to the end, all together.
    With several attacker slots the attacker policy plays every slot's row (slot-major)
    and each trial's outcomes are recorded in the order its engagements end. A pair of
    compiled policies in the paper's game is played by :mod:`cone_env.fastplay`'s compiled
    loop instead (:func:`cone_env.fastplay.applies`), with the same results to the bit."""
    t_n, m = len(seeds), params.max_active
    pol_d.reset(t_n, policy_seeds(seeds, "defender"))
    pol_a.reset(m * t_n, policy_seeds(seeds, "attacker", m))
    game = BatchGame(params, t_n)
    game.reset(seeds)
    n = params.num_attackers
    outcomes = np.zeros((t_n, n), dtype=np.int8)
    points = np.zeros((t_n, n, 2))
    rows = np.arange(t_n)
    from cone_env import fastplay  # (imports the compiled agents)

    if fastplay.applies(pol_d, pol_a, params):  # policies and game in one compiled loop,
        fastplay.play(pol_d, pol_a, game, bar, outcomes, points)  # to the end of every game
    while np.count_nonzero(game.done) < game.done.size:
        obs_d, obs_a = game.observe()
        res = game.step(pol_d.act(obs_d), pol_a.act(obs_a))
        if not res.n_ended:
            continue
        if m == 1:
            r = rows[res.event > 0]
            k = game.engagement[r] - 1
            outcomes[r, k] = res.event[r]
            points[r, k] = res.event_point[r]
        else:  # the engagements that ended, slot by slot, after those already recorded
            ev = res.slot_event.reshape(m, t_n)
            pt = res.slot_point.reshape(m, t_n, 2)
            k = game.engagement - np.count_nonzero(ev, axis=0)
            for q in range(m):
                r = rows[ev[q] > 0]
                outcomes[r, k[r]] = ev[q, r]
                points[r, k[r]] = pt[q, r]
                k[r] += 1
        bar.update(res.n_ended)
    logs = {
        role: pol.engagement_log()
        for role, pol in (("defender", pol_d), ("attacker", pol_a))
        if hasattr(pol, "engagement_log")
    }
    return _Played(outcomes, points, int(game.steps.sum()), logs)


def _play_forked(
    pol_d: Policy,
    pol_a: Policy,
    params: GameParams,
    chunks: list[list[int]],
    open_bar: Callable[[], Any],
) -> _Played:
    """:func:`_play` each chunk of seeds in its own forked process (the first in this
    one) and join the results in chunk order: each trial's episode depends on its own
    seeds only, so the result is the one-process result, bit for bit. The progress
    bar (``open_bar()``) is opened after the forks: its monitor thread must not be
    forked."""
    ctx = mp.get_context("fork")
    procs = []
    parent = os.getpid()
    for chunk in chunks[1:]:
        recv, send = ctx.Pipe(duplex=False)
        # the read ends the child inherits (its own, its elder siblings'): it closes them
        inherited = [r for _, r in procs] + [recv]
        proc = ctx.Process(
            target=_child, args=(pol_d, pol_a, params, chunk, send, inherited, parent), daemon=True
        )
        proc.start()
        send.close()
        procs.append((proc, recv))
    errors: list[str] = []
    finished = False
    try:
        with open_bar() as bar:
            parts = [_play(pol_d, pol_a, params, chunks[0], bar)]
            for proc, recv in procs:
                try:
                    status, payload = recv.recv()
                except EOFError:
                    status, payload = "error", f"worker exited with code {proc.exitcode}"
                if status == "error":
                    errors.append(payload)
                else:
                    parts.append(payload)
                    bar.update(payload.outcomes.size)
        finished = True
    finally:
        for proc, recv in procs:
            if not finished:  # this process failed: do not leave the others playing
                proc.terminate()
            proc.join()
            recv.close()
    if errors:
        raise RuntimeError("an evaluation worker failed:\n" + errors[0])
    return _Played(
        np.concatenate([q.outcomes for q in parts]),
        np.concatenate([q.points for q in parts]),
        sum(q.env_steps for q in parts),
        {
            role: {k: np.concatenate([q.logs[role][k] for q in parts]) for k in log}
            for role, log in parts[0].logs.items()
        },
    )


_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _end_with_parent(parent: int) -> None:
    """Make this forked worker end when its parent does, whatever ends the parent.

    A parent killed by a signal (SIGTERM, SIGKILL, ...) runs no cleanup, so nothing
    terminates its daemon workers. On Linux the kernel sends this process SIGKILL when the
    parent dies (``prctl(PR_SET_PDEATHSIG)``; it has nothing to clean up; strictly, when the
    thread that forked it ends, and :func:`_play_forked`'s waits for its workers); elsewhere
    the progress updates poll the parent (:class:`_ParentWatch`)."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):  # no prctl in this libc: the polling still works
            pass
    if os.getppid() != parent:  # the parent died before the prctl above took effect
        os._exit(1)


class _ParentWatch(NoBar):
    """A worker's (hidden) progress bar that ends the worker once its parent is gone (the
    portable fallback of :func:`_end_with_parent`; ``update`` runs at each engagement end)."""

    def __init__(self, parent: int) -> None:
        self.parent = parent

    def update(self, n: int = 1) -> None:
        if os.getppid() != self.parent:
            os._exit(1)


def _child(
    pol_d: Policy,
    pol_a: Policy,
    params: GameParams,
    seeds: list[int],
    conn: Any,
    inherited: list[Any],
    parent: int,
) -> None:
    _end_with_parent(parent)
    # Without the read ends only the parent can read this pipe: should it die, the send
    # below fails (EPIPE) instead of blocking forever on a full pipe.
    for r in inherited:
        r.close()
    try:
        conn.send(("ok", _play(pol_d, pol_a, params, seeds, _ParentWatch(parent))))
    except BrokenPipeError:  # the parent is gone: nobody to tell
        pass
    except BaseException:  # the parent raises it
        with contextlib.suppress(OSError):
            conn.send(("error", traceback.format_exc()))
    finally:
        conn.close()


def evaluate(
    defender: str | Policy,
    attacker: str | Policy,
    params: GameParams | None = None,
    *,
    trials: int = 100,
    attackers: int | None = None,
    seed: int | None = 0,
    seeds: Sequence[int] | None = None,
    progress: bool | None = False,
    workers: int | str = 1,
) -> EvalResult:
    """Play ``trials`` episodes of ``attackers`` engagements, all stepped together.

    ``defender``/``attacker``: policy names, SB3 model paths or :class:`Policy`
    objects. ``seeds`` (one per trial) overrides ``seed``. ``progress``: a tqdm
    bar (None: only on a terminal). ``workers``: processes that share the trials
    (``"auto"``: see :func:`resolve_workers`); the result is the same bit for bit
    whatever their number. With more than one, the trials are split into
    contiguous shares, each played in a forked process (this one plays the first),
    so a Policy object passed in is left with the state of the first share only.
    """
    params = params if params is not None else GameParams()
    if attackers is not None:
        params = params.replace(num_attackers=attackers)
    if seeds is None:
        if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 1:
            raise ValueError(f"trials must be an integer >= 1, got {trials!r}")
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1)[0])
        seeds = trial_seeds(seed, int(trials))
    else:
        seeds = [int(s) for s in seeds]
        if not seeds:
            raise ValueError("seeds must not be empty")
        seed = None
    t_n = len(seeds)
    check_size(params, t_n)  # before the policies and the game allocate per engagement
    pol_d = make_policy(defender, "defender", params)
    pol_a = make_policy(attacker, "attacker", params)
    n_workers = resolve_workers(workers, t_n, (pol_d, pol_a))
    n = params.num_attackers
    open_bar = functools.partial(
        progress_bar, t_n * n, f"{pol_d.name} vs {pol_a.name}", "engagement", progress, leave=False
    )
    t0 = time.perf_counter()
    if n_workers == 1:
        with open_bar() as bar:
            played = _play(pol_d, pol_a, params, list(seeds), bar)
    else:
        chunks = [c.tolist() for c in np.array_split(np.asarray(seeds), n_workers)]
        from cone_env import fastplay

        if fastplay.applies(pol_d, pol_a, params):  # compiled once, here, not per worker
            fastplay.prepare(pol_d, pol_a, params)
        played = _play_forked(pol_d, pol_a, params, chunks, open_bar)
    wall = time.perf_counter() - t0
    return EvalResult(
        defender=defender if isinstance(defender, str) else pol_d.name,
        attacker=attacker if isinstance(attacker, str) else pol_a.name,
        params=params,
        seed=seed,
        seeds=list(seeds),
        outcomes=played.outcomes,
        event_points=played.points,
        env_steps=played.env_steps,
        wall_s=wall,
        policy_logs=played.logs,
        workers=n_workers,
    )
