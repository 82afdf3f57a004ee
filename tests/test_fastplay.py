"""The evaluator's compiled loop (:mod:`cone_env.fastplay`) against the Python loop of
``evaluate._play`` it stands for:

* the same outcomes, event points, steps, engagement logs and final policy state, to the
  bit, for the compiled pairs over several geometries (the paper's, a wide cone, a narrow
  one, a thin TSR, periodic arrivals) and seeds, also where the defender's entry angle is
  asked of Python and where the attacker's capture point is searched in numpy;
* the loop is taken for the compiled pairs in the paper's game only;
* worker processes, the progress bar and the defender's planning counters;
* the baselines' stand-ins have the analytic parts' types (one compiled loop), and the
  loop's cache key covers every module it reaches.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from typing import Any

import numba
import numpy as np
import pytest
from cone_env.baselines.parametric import make_parametric

from cone_env import fastplay
from cone_env._progress import NoBar
from cone_env.core import trial_seeds
from cone_env.evaluate import _play, evaluate
from cone_env.params import GameParams
from cone_env.policy import Policy
from cone_env.registry import make_policy

PAPER = GameParams()
GEOMETRIES = {
    "paper": PAPER,
    "phi120": PAPER.replace(phi=2 * math.pi / 3),
    "narrow": PAPER.replace(phi=math.pi / 12),
    "thin-tsr": PAPER.replace(rho_t=3.0),  # (the paper's assumptions fail: every arrival breaches)
    "periodic": PAPER.replace(arrival_times="periodic", period=20.0),  # (idle between arrivals)
}
PAIRS = [
    ("analytic", "analytic"),
    ("analytic", "analytic-aware"),
    ("pure-pursuit", "analytic"),  # (capture points searched in numpy)
    ("pure-pursuit", "pure-evader"),
    ("analytic", "pure-evader"),
    ("center", "radial"),
]
CASES = [(("analytic", "analytic"), g) for g in GEOMETRIES] + [
    (pair, g) for pair in PAIRS[1:] for g in ("paper", "phi120")
]
CASE_IDS = [f"{'-vs-'.join(pair)}-{g}" for pair, g in CASES]

pytestmark = pytest.mark.filterwarnings("ignore:.*Assumption")


def _policy(spec: Any, role: str, params: GameParams) -> Policy:
    if isinstance(spec, tuple):  # a parametric family and its parameters
        return make_parametric(spec[0], params, role, spec[1])
    if callable(spec):
        return spec(params)
    return make_policy(spec, role, params)


def _played(monkeypatch: pytest.MonkeyPatch, fast: bool, pair: tuple[Any, Any],
            params: GameParams, seeds: list[int], bar: Any = None) -> tuple[Any, Policy, Policy]:
    monkeypatch.setattr(fastplay, "ENABLED", fast)
    pol_d, pol_a = _policy(pair[0], "defender", params), _policy(pair[1], "attacker", params)
    taken: list[bool] = []
    play = fastplay.play

    def spy(*args: Any) -> None:
        taken.append(True)
        play(*args)

    monkeypatch.setattr(fastplay, "play", spy)
    out = _play(pol_d, pol_a, params, seeds, bar if bar is not None else NoBar())
    assert bool(taken) == fast, "the compiled loop was (not) taken"
    return out, pol_d, pol_a


def _assert_same(fast: tuple[Any, Policy, Policy], slow: tuple[Any, Policy, Policy]) -> None:
    (a, *pols_a), (b, *pols_b) = fast, slow
    np.testing.assert_array_equal(a.outcomes, b.outcomes)
    np.testing.assert_array_equal(a.points, b.points)
    assert a.env_steps == b.env_steps
    assert a.logs.keys() == b.logs.keys()
    for role, log in a.logs.items():
        for k, v in log.items():
            np.testing.assert_array_equal(v, b.logs[role][k], err_msg=f"{role} log {k}")
    # and every array of the policies' state ends the same
    for p, q in zip(pols_a, pols_b, strict=True):
        for k, v in vars(p).items():
            if isinstance(v, np.ndarray):
                np.testing.assert_array_equal(v, vars(q)[k], err_msg=f"{p.name} {k}")


@pytest.mark.parametrize(("pair", "geometry"), CASES, ids=CASE_IDS)
@pytest.mark.parametrize("seed", [0, 11])
def test_the_compiled_loop_plays_as_the_python_loop(
    monkeypatch: pytest.MonkeyPatch, pair: tuple[str, str], geometry: str, seed: int
) -> None:
    p = GEOMETRIES[geometry].replace(num_attackers=8)
    seeds = trial_seeds(seed, 5)
    fast = _played(monkeypatch, True, pair, p, seeds)
    slow = _played(monkeypatch, False, pair, p, seeds)
    _assert_same(fast, slow)
    assert (fast[0].outcomes > 0).all()
    if pair[0] == "analytic":
        assert fast[1].plans == slow[1].plans == 5 * 8  # every arrival planned


def test_a_subclass_with_its_own_capture_points_plays_in_the_loop(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The scored attacker (a subclass of the analytic one with its own capture points,
    searched in numpy at each decision) against the analytic defender."""
    pair = ("analytic", ("scored", (0.5, -0.3, 0.2, 0.1)))
    p = PAPER.replace(num_attackers=10)
    seeds = trial_seeds(3, 4)
    fast = _played(monkeypatch, True, pair, p, seeds)
    _assert_same(fast, _played(monkeypatch, False, pair, p, seeds))
    assert (fast[2].engagement_log()["mode"] == 3).any()  # some capture points were chosen


def test_the_closed_loop_defender_plays_in_the_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    """The DAgger labeller (re-aimed every step) with another pursuit slack."""
    pair = (lambda p: fastplay.AnalyticDefender(p, closed_loop=True, epsilon=0.02), "analytic")
    p = PAPER.replace(phi=2.2, num_attackers=8)
    seeds = trial_seeds(8, 4)
    _assert_same(_played(monkeypatch, True, pair, p, seeds),
                 _played(monkeypatch, False, pair, p, seeds))


def test_entry_angles_the_table_does_not_hold_are_asked_of_python(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """An arrival whose observation is not the table's gets numpy's angle from Python: with
    a table that never matches, every plan goes that way, with the same results."""
    def no_table(game: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, y, ta = entry_table(game)
        return np.full_like(x, np.nan), y, ta

    entry_table = fastplay.entry_table
    monkeypatch.setattr(fastplay, "entry_table", no_table)
    asked: list[int] = []
    run = fastplay._run

    def counting(loop: Any, budget: int) -> int:
        status = run(loop, budget)
        asked.append(status == fastplay.DEFENDER_ANGLES)
        return status

    monkeypatch.setattr(fastplay, "_run", counting)
    p = PAPER.replace(phi=2.2, num_attackers=6)
    seeds = trial_seeds(5, 4)
    fast = _played(monkeypatch, True, ("analytic", "analytic"), p, seeds)
    assert sum(asked) >= 6  # (arrivals of several games may share a step)
    _assert_same(fast, _played(monkeypatch, False, ("analytic", "analytic"), p, seeds))


def test_worker_processes_play_the_compiled_loop_too(monkeypatch: pytest.MonkeyPatch) -> None:
    """7 trials over 3 forked processes, each playing its share in the compiled loop: the
    Python loop's one-process result, logs included."""
    p = PAPER.replace(dt=0.1, capture_radius=0.1)
    monkeypatch.setattr(fastplay, "ENABLED", False)
    one = evaluate("analytic", "analytic", p, trials=7, attackers=5, seed=9)
    monkeypatch.setattr(fastplay, "ENABLED", True)
    three = evaluate("analytic", "analytic", p, trials=7, attackers=5, seed=9, workers=3)
    np.testing.assert_array_equal(one.outcomes, three.outcomes)
    np.testing.assert_array_equal(one.event_points, three.event_points)
    assert one.env_steps == three.env_steps and three.workers == 3
    for role, log in one.policy_logs.items():
        for k, v in log.items():
            np.testing.assert_array_equal(v, three.policy_logs[role][k], err_msg=f"{role} {k}")


class _OwnAct(fastplay.AnalyticDefender):
    """A subclass with its own step: not the compiled one."""

    def _act(self, obs: np.ndarray) -> np.ndarray:
        return super()._act(obs)


@pytest.mark.parametrize(
    ("defender", "attacker", "params", "taken"),
    [
        ("analytic", "analytic", PAPER, True),
        ("analytic", "analytic-aware", PAPER, True),
        ("pure-pursuit", "pure-evader", PAPER, True),
        ("center", "analytic", PAPER, True),
        ("random", "analytic", PAPER, False),
        ("analytic", "random", PAPER, False),
        ("analytic-full", "analytic", PAPER, False),
        ("analytic", "analytic", PAPER.replace(max_active=2), False),
        ("analytic", "analytic", PAPER.replace(rho_d=10.0), False),
        (_OwnAct, "analytic", PAPER, False),
        ("wrapped", "analytic", PAPER, False),
    ],
)
def test_the_compiled_loop_is_taken_for_compiled_pairs_in_the_paper_game_only(
    defender: Any, attacker: str, params: GameParams, taken: bool
) -> None:
    p = params.replace(num_attackers=2)
    if defender is _OwnAct:
        pol_d: Policy = _OwnAct(p)
    elif defender == "wrapped":  # an act timed from outside (as scripts/bench.py does)
        pol_d = make_policy("analytic", "defender", p)
        act = pol_d.act
        pol_d.act = lambda obs: act(obs)  # type: ignore[method-assign]
    else:
        pol_d = make_policy(defender, "defender", p)
    pol_a = make_policy(attacker, "attacker", p)
    assert fastplay.applies(pol_d, pol_a, p) is taken


def test_no_compiled_loop_without_the_jit(monkeypatch: pytest.MonkeyPatch) -> None:
    """Under ``NUMBA_DISABLE_JIT=1`` the Python loop runs (the compiled functions' source;
    tests/test_agents.py compares it with the compiled loop)."""
    p = PAPER.replace(num_attackers=2)
    pol_d, pol_a = make_policy("analytic", "defender", p), make_policy("analytic", "attacker", p)
    assert fastplay.applies(pol_d, pol_a, p)
    monkeypatch.setattr(numba.config, "DISABLE_JIT", True)
    assert not fastplay.applies(pol_d, pol_a, p)


class _Bar(NoBar):
    def __init__(self) -> None:
        self.updates: list[int] = []

    def update(self, n: int = 1) -> None:
        self.updates.append(n)


@pytest.mark.parametrize("pair", [("analytic", "analytic"), ("center", "radial")])
def test_the_progress_bar_counts_every_engagement(
    monkeypatch: pytest.MonkeyPatch, pair: tuple[str, str]
) -> None:
    """The bar moves as the loop returns (every few steps here) and counts each
    engagement once."""
    monkeypatch.setattr(fastplay, "_ROW_STEPS_PER_CALL", 40)
    p = PAPER.replace(dt=0.1, capture_radius=0.1, num_attackers=6)
    bar = _Bar()
    _played(monkeypatch, True, pair, p, trial_seeds(2, 4), bar)
    assert sum(bar.updates) == 4 * 6 and len(bar.updates) > 4 and min(bar.updates) > 0


def test_planning_is_counted_in_the_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    p = PAPER.replace(num_attackers=10)
    seeds = trial_seeds(4, 6)
    _, fast_d, _ = _played(monkeypatch, True, ("analytic", "analytic"), p, seeds)
    _, slow_d, _ = _played(monkeypatch, False, ("analytic", "analytic"), p, seeds)
    assert fast_d.plans == slow_d.plans == 60  # type: ignore[attr-defined]
    assert fast_d.planning_time_s > 0.0 and slow_d.planning_time_s > 0.0  # type: ignore[attr-defined]
    assert fast_d.planning_ms_per_arrival() < 50.0  # type: ignore[attr-defined]


def test_the_baselines_stand_ins_have_the_analytic_parts_types() -> None:
    """One compiled loop serves every pair: a baseline's place is held by parts of the
    analytic policy's numba types."""
    for p in (PAPER, GEOMETRIES["phi120"]):
        d, a = make_policy("analytic", "defender", p), make_policy("analytic", "attacker", p)
        d.reset(3)
        a.reset(3)
        assert numba.typeof(d.compiled_parts()) == numba.typeof(fastplay.no_defender_parts())
        assert numba.typeof(a.compiled_parts()) == numba.typeof(fastplay.no_attacker_parts())


def test_the_loops_cache_key_covers_the_modules_it_reaches() -> None:
    """numba checks a cached function against its own file only: the loop's key holds the
    digest of the agents', the kernel's, the geometry's and the planner's sources too."""
    reached = fastplay.reached_modules()
    assert {
        "cone_env.fastplay", "cone_env.kernel", "cone_env.geometry", "cone_env.agents.defender",
        "cone_env.agents.attacker", "cone_env.theory.stackelberg", "cone_env.theory.capture",
        "cone_env.baselines.simple",
    } <= reached.keys()
    assert len(fastplay.sources_digest()) == 64


_PREPARE_SCRIPT = """
import json
from cone_env import fastplay
from cone_env.params import GameParams
from cone_env.registry import make_policy
p = GameParams(num_attackers=7)
d, a = make_policy("analytic", "defender", p), make_policy("analytic", "attacker", p)
before = len(fastplay._run.signatures)
fastplay.prepare(d, a, p)
print(json.dumps([before, len(fastplay._run.signatures), d.plans, d.planning_time_s]))
"""


def test_prepare_compiles_the_loop_before_the_workers_fork_and_leaves_the_policies() -> None:
    """In a fresh process (nothing compiled yet) ``prepare`` leaves the loop compiled, so
    forked workers inherit it rather than each compiling it; the policies passed in are
    not touched (it plays copies)."""
    out = subprocess.run([sys.executable, "-c", _PREPARE_SCRIPT], capture_output=True,
                         text=True, check=True, timeout=600)
    before, after, plans, planning = json.loads(out.stdout.strip().splitlines()[-1])
    assert (before, after) == (0, 1)
    assert plans == 0 and planning == 0.0
