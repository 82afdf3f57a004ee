"""The batched evaluator: reproducibility, batch = single runs (also split over
worker processes), the summaries against the raw outcomes, the 95% interval against
Student-t tables and by simulated coverage, the JSON dict, bad input."""

from __future__ import annotations

import itertools
import json
import math
import multiprocessing as mp
import os
import statistics
import subprocess
import sys

import numpy as np
import pytest
from conftest import RUN_KEYS

import cone_env
from cone_env.core import BatchGame, Event, trial_seeds
from cone_env.evaluate import (
    CI_METHOD,
    EvalResult,
    capture_ci95,
    evaluate,
    mean_ci95,
    resolve_workers,
    t_quantile_975,
)
from cone_env.params import GameParams
from cone_env.policy import Policy, policy_seeds
from cone_env.registry import make_policy

PAPER = GameParams()
FAST = PAPER.replace(dt=0.1, capture_radius=0.1)

PAIRS = [
    ("analytic", "analytic"),
    ("pure-pursuit", "pure-evader"),
    ("analytic", "pure-evader"),
    ("random", "random"),
    ("random", "analytic"),
    ("center", "radial"),
]


def _same(a: EvalResult, b: EvalResult) -> None:
    np.testing.assert_array_equal(a.outcomes, b.outcomes)
    np.testing.assert_array_equal(a.event_points, b.event_points)
    assert a.env_steps == b.env_steps


# ------------------------------------------------------------------ reproducibility
@pytest.mark.parametrize("pair", [PAIRS[0], PAIRS[3]], ids=["analytic", "random"])
def test_same_seed_same_result(pair: tuple[str, str]) -> None:
    a = evaluate(*pair, FAST, trials=6, attackers=5, seed=123)
    b = evaluate(*pair, FAST, trials=6, attackers=5, seed=123)
    _same(a, b)
    c = evaluate(*pair, FAST, trials=6, attackers=5, seed=124)
    assert not np.array_equal(a.event_points, c.event_points)
    assert a.seed == 123 and a.seeds == trial_seeds(123, 6)


def test_an_unseeded_run_records_a_seed_that_replays_it() -> None:
    a = evaluate("random", "analytic", FAST, trials=3, attackers=3, seed=None)
    assert isinstance(a.seed, int)
    _same(a, evaluate("random", "analytic", FAST, trials=3, attackers=3, seed=a.seed))


@pytest.mark.parametrize("pair", PAIRS, ids=["-vs-".join(p) for p in PAIRS])
def test_batched_trials_equal_single_runs(pair: tuple[str, str]) -> None:
    """Trial i of a batched run seeded s is the single run with seeds=[trial_seeds(s, T)[i]]:
    outcomes, event points and steps, for deterministic and random policies."""
    t = 6
    p = FAST.replace(phi=1.3)
    batch = evaluate(*pair, p, trials=t, attackers=4, seed=77)
    steps = 0
    for i, s in enumerate(trial_seeds(77, t)):
        one = evaluate(*pair, p, attackers=4, seeds=[s])
        np.testing.assert_array_equal(one.outcomes[0], batch.outcomes[i])
        np.testing.assert_array_equal(one.event_points[0], batch.event_points[i])
        steps += one.env_steps
    assert steps == batch.env_steps


def test_outcomes_and_steps_match_an_independent_rollout() -> None:
    """The evaluator's records against a plain loop over BatchGame with the same seeds
    (each engagement's event and event point, and the total number of steps)."""
    p = FAST.replace(num_attackers=4)
    seeds = trial_seeds(5, 4)
    res = evaluate("analytic", "pure-evader", p, seeds=seeds)
    g = BatchGame(p, 4)
    g.reset(seeds)
    d, a = make_policy("analytic", "defender", p), make_policy("pure-evader", "attacker", p)
    d.reset(4, policy_seeds(seeds, "defender"))
    a.reset(4, policy_seeds(seeds, "attacker"))
    events: list[list[int]] = [[] for _ in range(4)]
    points: list[list[np.ndarray]] = [[] for _ in range(4)]
    steps = 0
    while not g.done.all():
        od, oa = g.observe()
        steps += int((~g.done).sum())
        r = g.step(d.act(od), a.act(oa))
        for i in np.flatnonzero(r.event):
            events[i].append(int(r.event[i]))
            points[i].append(r.event_point[i].copy())
    assert res.outcomes.tolist() == events
    np.testing.assert_array_equal(res.event_points, np.array(points))
    assert res.env_steps == steps
    assert res.seed is None and res.seeds == seeds


@pytest.mark.parametrize("pair", [PAIRS[0], PAIRS[4]], ids=["analytic", "random-vs-analytic"])
def test_worker_processes_give_the_one_process_result(pair: tuple[str, str]) -> None:
    """7 trials over 3 forked processes (shares of 3, 2, 2): outcomes, event points,
    steps and every engagement log are the one-process ones, bit for bit."""
    one = evaluate(*pair, FAST, trials=7, attackers=4, seed=9)
    three = evaluate(*pair, FAST, trials=7, attackers=4, seed=9, workers=3)
    _same(one, three)
    assert (one.workers, three.workers) == (1, 3)
    assert one.policy_logs.keys() == three.policy_logs.keys()
    for role, log in one.policy_logs.items():
        assert log.keys() == three.policy_logs[role].keys()
        for k, v in log.items():
            np.testing.assert_array_equal(v, three.policy_logs[role][k], err_msg=f"{role} {k}")
    assert three.to_dict()["workers"] == 3
    assert not mp.active_children()  # every worker was joined


def test_workers_resolution() -> None:
    p = [make_policy("analytic", r, FAST) for r in ("defender", "attacker")]
    assert resolve_workers(4, 2, p) == 2  # at most one per trial
    assert resolve_workers(1, 50, p) == 1
    cores = len(os.sched_getaffinity(0))
    assert resolve_workers("auto", 1000, p) == cores
    assert resolve_workers("auto", 1, p) == 1

    class Unforkable(type(p[0])):  # type: ignore[misc]
        fork_safe = False

    assert resolve_workers("auto", 1000, [Unforkable(FAST), p[1]]) == 1
    assert evaluate("random", "random", FAST, trials=1, attackers=1, workers=8).workers == 1


def test_no_thread_is_left_to_be_forked() -> None:
    """A hidden progress bar is no tqdm bar (whose monitor thread would outlive it), so
    a process that evaluated once still forks its next workers with no other thread."""
    code = (
        "import threading\n"
        "from cone_env.evaluate import evaluate\n"
        "from cone_env.experiments import abstract_run\n"
        "from cone_env.params import GameParams\n"
        "p = GameParams(dt=0.1, capture_radius=0.1)\n"
        "evaluate('analytic', 'analytic', p, trials=4, attackers=2, workers=2)\n"
        "abstract_run(p, 3, 3, 0)\n"
        "print(threading.active_count())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "1", out.stdout + out.stderr


def _resolve_in_a_daemon(conn) -> None:
    p = [make_policy("random", r, FAST) for r in ("defender", "attacker")]
    try:
        auto = resolve_workers("auto", 10, p)
        resolve_workers(2, 10, p)
        conn.send((auto, "no error"))
    except ValueError as e:
        conn.send((auto, str(e)))


def test_a_daemon_process_plays_alone() -> None:
    """A daemon (a Pool worker, say) may not fork: 'auto' gives 1, an explicit number of
    workers a clear error instead of multiprocessing's assertion."""
    recv, send = mp.get_context("fork").Pipe(duplex=False)
    proc = mp.get_context("fork").Process(target=_resolve_in_a_daemon, args=(send,), daemon=True)
    proc.start()
    auto, err = recv.recv()
    proc.join()
    assert auto == 1 and "daemon" in err


@pytest.mark.parametrize("workers", [0, -2, 1.5, True, "two", None])
def test_bad_workers(workers) -> None:
    with pytest.raises(ValueError, match="workers"):
        evaluate("analytic", "analytic", FAST, trials=2, attackers=1, workers=workers)


class _FailsOnSeed(Policy):
    """Radial attacker that raises in the process whose share holds seed ``bad``."""

    roles = ("attacker",)
    name = "fails-on-seed"

    def __init__(self, params: GameParams, bad: int) -> None:
        super().__init__(params, "attacker")
        self.bad = bad
        self.armed = False

    def reset(self, batch_size: int, seeds=None) -> None:
        super().reset(batch_size, seeds)
        self.armed = seeds is not None and self.bad in seeds

    def _act(self, obs: np.ndarray) -> np.ndarray:
        if self.armed:
            raise ArithmeticError("deliberate failure in a worker")
        return -obs[:, 0:2].astype(np.float64)


def test_a_failing_worker_raises_in_the_caller_and_stops_the_others() -> None:
    seeds = trial_seeds(0, 4)
    bad = policy_seeds(seeds, "attacker")[3]  # in the last share
    with pytest.raises(RuntimeError, match="deliberate failure in a worker"):
        evaluate("analytic", _FailsOnSeed(FAST, bad), FAST, seeds=seeds, attackers=2, workers=2)
    assert not mp.active_children()
    # and where the caller's own share fails, the workers are stopped too
    bad = policy_seeds(seeds, "attacker")[0]
    with pytest.raises(ArithmeticError):
        evaluate("analytic", _FailsOnSeed(FAST, bad), FAST, seeds=seeds, attackers=2, workers=2)
    assert not mp.active_children()


# ----------------------------------------------------------------------- summaries
@pytest.fixture(scope="module")
def mixed() -> EvalResult:
    """A run with captures, breaches and evasions."""
    return evaluate("pure-pursuit", "pure-evader", FAST, trials=12, attackers=9, seed=3)


def test_summaries_agree_with_the_outcomes(mixed: EvalResult) -> None:
    o = mixed.outcomes
    t, n = o.shape
    assert (t, n) == (12, 9) and mixed.trials == 12 and mixed.attackers == 9
    assert set(np.unique(o).tolist()) <= {1, 2, 3, 4}  # every engagement ended
    names = {"captures": 1, "breaches": 2, "evasions": 3, "timeouts": 4}
    for name, code in names.items():
        assert mixed.counts[name] == sum(int(x == code) for row in o for x in row)
    assert sum(mixed.counts.values()) == t * n
    assert len({k for k, v in mixed.counts.items() if v}) >= 2  # a mixed sample
    for i in range(t):
        caps = [int(x == Event.CAPTURE) for x in o[i]]
        assert mixed.per_trial_capture_pct[i] == pytest.approx(100.0 * sum(caps) / n)
        running = [100.0 * sum(caps[: k + 1]) / (k + 1) for k in range(n)]
        np.testing.assert_allclose(mixed.curve[i], running, rtol=0, atol=1e-12)
    np.testing.assert_allclose(mixed.curve[:, -1], mixed.per_trial_capture_pct, atol=1e-12)


def test_to_dict_has_the_documented_keys_and_consistent_values(mixed: EvalResult) -> None:
    d = mixed.to_dict()
    assert set(d) >= RUN_KEYS
    json.loads(json.dumps(d))  # plain JSON types
    per = d["per_trial_capture_pct"]
    assert d["capture_pct_mean"] == pytest.approx(statistics.fmean(per))
    lo, hi = d["capture_pct_ci95"]
    assert len(d["capture_pct_ci95"]) == 2 and 0.0 <= lo <= d["capture_pct_mean"] <= hi <= 100.0
    # the capture interval (checked against its definition in tests/test_faults_cli.py)
    assert (lo, hi) == capture_ci95(np.array(per), 9)[1]
    assert d["capture_pct_ci95_method"] == CI_METHOD
    for key in ("captures", "breaches", "evasions", "timeouts"):
        assert d[key] == mixed.counts[key]
    assert d["captures"] + d["breaches"] + d["evasions"] + d["timeouts"] == 12 * 9
    assert per == mixed.per_trial_capture_pct.tolist()
    assert len(d["curve_mean"]) == 9
    assert d["curve_mean"][-1] == pytest.approx(d["capture_pct_mean"])
    np.testing.assert_allclose(d["curve_mean"], mixed.curve.mean(axis=0))
    assert d["params"] == FAST.replace(num_attackers=9).to_dict()
    assert GameParams.from_dict(d["params"]) == mixed.params
    assert (d["seed"], d["trials"], d["attackers"]) == (3, 12, 9)
    assert d["env_steps"] == mixed.env_steps > 0
    assert d["wall_s"] >= 0.0
    assert d["version"] == cone_env.__version__
    assert d["defender"] == "pure-pursuit" and d["attacker"] == "pure-evader"


def test_policy_objects_are_named_in_the_result() -> None:
    d = make_policy("center", "defender", FAST)
    a = make_policy("radial", "attacker", FAST)
    res = evaluate(d, a, FAST, trials=2, attackers=2, seed=1)
    assert (res.defender, res.attacker) == ("center", "radial")
    # a passive centre defender against radial attackers: every attacker breaches
    assert res.counts["breaches"] == 4


# ------------------------------------------------------------- Student t, intervals
# two-sided 95% quantiles t_{0.975, df} (standard tables; mathematical constants)
T_TABLE = {1: 12.706, 2: 4.303, 5: 2.571, 10: 2.228, 30: 2.042, 100: 1.984, 1000: 1.962}


@pytest.mark.parametrize(("df", "value"), sorted(T_TABLE.items()))
def test_t_quantile_against_the_table(df: int, value: float) -> None:
    assert round(t_quantile_975(df), 3) == value


def test_t_quantile_shape() -> None:
    qs = [t_quantile_975(df) for df in range(1, 400)]
    assert all(a > b for a, b in itertools.pairwise(qs))  # decreasing in df
    assert t_quantile_975(10**7) == pytest.approx(1.959964, abs=1e-6)  # the normal quantile
    with pytest.raises(ValueError):
        t_quantile_975(0)


def test_mean_ci95_against_an_independent_computation() -> None:
    rng = np.random.default_rng(0)
    for n in (2, 3, 7, 31, 250):
        x = rng.normal(3.0, 2.0, n)
        m, (lo, hi) = mean_ci95(x)
        mean = statistics.fmean(x.tolist())
        half = t_quantile_975(n - 1) * statistics.stdev(x.tolist()) / math.sqrt(n)
        assert m == pytest.approx(mean, rel=1e-12)
        assert (lo, hi) == pytest.approx((mean - half, mean + half), rel=1e-12)
    m, ci = mean_ci95(np.array([42.0]))
    assert (m, ci) == (42.0, (42.0, 42.0))
    m, ci = mean_ci95(np.full(5, 7.0))
    assert (m, ci) == (7.0, (7.0, 7.0))


@pytest.mark.parametrize("n", [3, 10, 40])
def test_mean_ci95_covers_the_true_mean_95_percent_of_the_time(n: int) -> None:
    """Normal samples with a known mean: the interval covers it with probability 0.95,
    up to the simulation's binomial error (4 standard errors)."""
    rng = np.random.default_rng(n)
    reps = 4000
    hits = 0
    for x in rng.normal(-1.5, 3.0, (reps, n)):
        _, (lo, hi) = mean_ci95(x)
        hits += lo <= -1.5 <= hi
    se = math.sqrt(0.95 * 0.05 / reps)
    assert abs(hits / reps - 0.95) < 4 * se


# ----------------------------------------------------------------------- bad input
@pytest.mark.parametrize("trials", [0, -3, 2.5, True, "5", None])
def test_bad_trials(trials) -> None:
    with pytest.raises(ValueError, match="trials"):
        evaluate("analytic", "analytic", FAST, trials=trials, attackers=1)


def test_bad_seeds_and_attackers() -> None:
    with pytest.raises(ValueError, match="seeds"):
        evaluate("analytic", "analytic", FAST, seeds=[], attackers=1)
    with pytest.raises(ValueError, match="num_attackers"):
        evaluate("analytic", "analytic", FAST, trials=1, attackers=0)


@pytest.mark.parametrize(
    ("defender", "attacker"),
    [
        ("no-such-policy", "analytic"),
        ("analytic", "no-such-policy"),
        ("pure-evader", "analytic"),  # an attacker policy as the defender
        ("analytic", "center"),  # a defender policy as the attacker
        ("analytic-full", "analytic-full"),
    ],
)
def test_unknown_or_miscast_policies(defender: str, attacker: str) -> None:
    with pytest.raises(ValueError):
        evaluate(defender, attacker, FAST, trials=1, attackers=1)


def test_a_non_string_policy_is_a_value_error() -> None:
    with pytest.raises(ValueError):
        evaluate(42, "analytic", FAST, trials=1, attackers=1)
