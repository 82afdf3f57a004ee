"""The paper's analytic defender and attacker (issue 4) in full dynamics.

* Assumption 2: from the target centre the defender captures every attacker, in
  the paper's cone and in narrow, right-angled and non-convex ones.
* The attacker's behaviour before it senses the defender does not depend on the
  defender at all.
* The defender's plans hold: never sensed early, a planned capture ends in a
  capture, and the attacker then accepts the capture (eq. capture_point).
* Restart (Algorithm 1): with nothing capturable the defender heads for the centre.
* Robustness: wide and narrow cones, parameters outside the Assumptions (one clear
  warning), degenerate positions; commands are always finite with norm <= 1.

Expectations come from the paper's statements and from geometry, never from a
previous run. Runs use the coarser ``dt = capture_radius = 0.1`` where the point
of a test allows it, for speed.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable

import cone_env.agents.defender as defender_module
import numpy as np
import pytest
from cone_env.agents import AnalyticAttacker, AnalyticDefender

import cone_env
from cone_env.core import BatchGame, Event
from cone_env.diagnostics import diagnostics
from cone_env.evaluate import evaluate
from cone_env.params import GameParams
from cone_env.policy import Policy, policy_seeds
from cone_env.registry import make_policy

PAPER = GameParams()
COARSE = {"dt": 0.1, "capture_radius": 0.1}
NORM_TOL = 1e-9


def _u(theta: float) -> np.ndarray:
    return np.array([math.cos(theta), math.sin(theta)])


def _rollout(
    params: GameParams,
    seeds: list[int],
    defender: Policy,
    attacker: Policy,
    setup: Callable[[BatchGame], None] | None = None,
) -> tuple[dict[str, np.ndarray], BatchGame]:
    """Play ``len(seeds)`` games to the end as the evaluator does and record, per step
    ``t`` (leading axis): positions at the start of the step, engagement index, step in
    the engagement, both commands and the step's event. ``xd_end``/``xa_end`` hold the
    positions after the last step."""
    b = len(seeds)
    game = BatchGame(params, b)
    game.reset(seeds)
    if setup is not None:
        setup(game)
    defender.reset(b, policy_seeds(seeds, "defender"))
    attacker.reset(b, policy_seeds(seeds, "attacker"))
    rec: dict[str, list[np.ndarray]] = {
        k: [] for k in ("xd", "xa", "eng", "k", "live", "ud", "ua", "event", "sensed")
    }
    while not game.done.all():
        obs_d, obs_a = game.observe()
        ud = np.array(defender.act(obs_d), dtype=np.float64)
        ua = np.array(attacker.act(obs_a), dtype=np.float64)
        rec["xd"].append(game.xd.copy())
        rec["xa"].append(game.xa.copy())
        rec["eng"].append(game.engagement.copy())
        rec["k"].append(game.t_steps.copy())
        rec["live"].append(~game.done)
        rec["sensed"].append(obs_a[:, 4] > 0.5)
        rec["ud"].append(ud)
        rec["ua"].append(ua)
        rec["event"].append(game.step(ud, ua).event.copy())
    out = {k: np.array(v) for k, v in rec.items()}
    out["xd_end"] = game.xd.copy()
    out["xa_end"] = game.xa.copy()
    return out, game


def _analytic_pair(params: GameParams) -> tuple[AnalyticDefender, AnalyticAttacker]:
    return AnalyticDefender(params), AnalyticAttacker(params)


def _place(xd: np.ndarray | list[float], theta_a: list[float]) -> Callable[[BatchGame], None]:
    """Setup: defender at ``xd`` in every game, game i's first attacker at angle
    ``theta_a[i]`` on the outer arc (as if drawn so at reset)."""

    def setup(game: BatchGame) -> None:
        th = np.asarray(theta_a, dtype=np.float64)
        game.arrivals[:, 0] = th
        game.theta_a0[:] = th
        game.pos[1] = game.params.r_out * np.stack((np.cos(th), np.sin(th)), axis=-1)
        game.pos[0] = np.asarray(xd, dtype=np.float64)

    return setup


# ------------------------------------------------ (a) Assumption 2: capture from the centre
CENTRE_CASES = {
    "paper": PAPER,
    "paper-coarse": PAPER.replace(**COARSE),
    "narrow-0.1": PAPER.replace(phi=0.1),
    "right-angle": PAPER.replace(phi=math.pi / 2, **COARSE),
    "nonconvex-2.0": PAPER.replace(phi=2.0, **COARSE),
    "nonconvex-3.0": PAPER.replace(phi=3.0, **COARSE),
    "nonconvex-3.1": PAPER.replace(phi=3.1, **COARSE),
    "nu-0.8": PAPER.replace(nu=0.8, **COARSE),
    "rho_a-0.9": PAPER.replace(rho_a=0.9, **COARSE),
    "small-target": PAPER.replace(r0=2.0, rho_t=6.0, rho_a=0.5, phi=1.3, **COARSE),
    # nu r0 = 7.905 <= rho_t = 8: Assumption 2 holds with a margin of 0.095, more than
    # the attacker moves in two steps (2 nu dt = 0.085). With a margin below about one
    # step the capture window from the centre can fall between two step times, and the
    # discrete-time defender misses it (README, "Known limits").
    "assumption2-margin-0.095": PAPER.replace(r0=9.3),
}


@pytest.mark.parametrize("params", list(CENTRE_CASES.values()), ids=list(CENTRE_CASES))
def test_from_the_centre_every_attacker_is_captured(params: GameParams) -> None:
    """Assumption 2 (paper, Section Capture Probability): a defender at the target
    centre captures any attacker, whatever its arrival angle."""
    assert params.assumptions().assumption2
    for seed in range(3):
        res = evaluate("analytic", "analytic", params, trials=200, attackers=1, seed=seed)
        plan = res.policy_logs["defender"]["capturable"][:, 0]
        lost = np.flatnonzero(res.outcomes[:, 0] != Event.CAPTURE)
        assert lost.size == 0, (
            f"seed {seed}: {lost.size} of 200 first attackers not captured from the centre "
            f"(outcomes {res.outcomes[lost, 0].tolist()[:5]}, planned capture "
            f"{plan[lost].tolist()[:5]})"
        )
        assert plan.all()


@pytest.mark.parametrize("phi", [math.pi / 3, math.pi / 2, 2.0, 3.0, 3.1])
def test_from_the_centre_arrivals_at_the_walls_are_captured(phi: float) -> None:
    """The extreme arrivals of Assumption 2: on and next to both walls."""
    p = PAPER.replace(phi=phi, num_attackers=1, **COARSE)
    angles = [s * (phi - d) for s in (1.0, -1.0) for d in (0.0, 0.005, 0.02, 0.05)]
    _rec, game = _rollout(p, list(range(len(angles))), *_analytic_pair(p), _place([0, 0], angles))
    caught = game.counts[:, Event.CAPTURE] == 1
    assert caught.all(), f"not captured from the centre: arrivals {np.array(angles)[~caught]}"


@pytest.mark.parametrize("phi", [2.0, 3.0])
@pytest.mark.parametrize(
    "xd0", [(0.0, 0.0), (-0.0, -0.0), (-1e-300, -1e-300)], ids=["+0", "-0", "-tiny"]
)
def test_from_the_centre_whatever_the_sign_of_zero(phi: float, xd0: tuple) -> None:
    """At the centre every arrival is capturable (Assumption 2); the defender's restart
    leaves it there with coordinates like ``-0.0`` or tiny negative numbers, and the
    centre must still count as the centre."""
    p = PAPER.replace(phi=phi, num_attackers=1, **COARSE)
    angles = [0.3, 1.0, phi - 0.2, -0.3, -1.0, -(phi - 0.2)]
    _rec, game = _rollout(p, list(range(len(angles))), *_analytic_pair(p), _place(xd0, angles))
    caught = game.counts[:, Event.CAPTURE] == 1
    assert caught.all(), f"defender at {xd0}: arrivals {np.array(angles)[~caught]} not captured"


def test_an_approach_through_the_centre_in_a_nonconvex_cone_captures() -> None:
    """Paper, "Non-Convex Conic Problem": when |theta_D0 - theta_A0| > pi the defender
    goes to the centre first and plays from there; from near the centre capture is
    certain (Assumption 2), so a planned capture must end in one."""
    p = PAPER.replace(phi=3.0, num_attackers=1, **COARSE)
    cases = [(2.0, -2.6, 2.0), (1.5, -2.8, 1.2), (1.0, 2.5, -1.5), (2.5, -1.5, 2.0)]
    xd = np.array([r * _u(a) for r, a, _ in cases])
    angles = [t for _, _, t in cases]
    assert all(abs(a - t) > math.pi for _, a, t in cases)

    def setup(game: BatchGame) -> None:
        _place([0, 0], angles)(game)
        game.pos[0] = xd

    d, a = _analytic_pair(p)
    rec, game = _rollout(p, list(range(len(cases))), d, a, setup)
    assert d.engagement_log()["capturable"][:, 0].all()
    r_min = np.sqrt((rec["xd"] ** 2).sum(-1)).min(0)
    assert (r_min <= p.dt).all(), "the approach did not pass through the centre"
    caught = game.counts[:, Event.CAPTURE] == 1
    assert caught.all(), f"planned captures via the centre lost: cases {np.flatnonzero(~caught)}"


# ------------------------------------------ (b) the attacker ignores an unsensed defender
def _attacker_run(
    params: GameParams,
    seeds: list[int],
    command: Callable[[BatchGame, np.ndarray, int], np.ndarray],
) -> dict[str, np.ndarray]:
    """The analytic attacker against a scripted defender ``command(game, u_a, step)``."""
    b = len(seeds)
    game = BatchGame(params, b)
    game.reset(seeds)
    att = AnalyticAttacker(params)
    att.reset(b, policy_seeds(seeds, "attacker"))
    ua_log, xa_log, sensed_log, live_log, dist_log = [], [], [], [], []
    step = 0
    while not game.done.all():
        obs_a = game.observe_attacker()
        ua = np.array(att.act(obs_a))
        ua_log.append(ua)
        xa_log.append(game.xa.copy())
        sensed_log.append(obs_a[:, 4] > 0.5)
        live_log.append(~game.done)
        dist_log.append(np.sqrt(((game.xa - game.xd) ** 2).sum(1)))
        game.step(command(game, ua, step), ua)
        step += 1
    return {
        "ua": np.array(ua_log),
        "xa": np.array(xa_log),
        "sensed": np.array(sensed_log),
        "live": np.array(live_log),
        "dist": np.array(dist_log),
    }


def _still(game: BatchGame, ua: np.ndarray, step: int) -> np.ndarray:
    return np.zeros((game.batch_size, 2))


def _wanderer(seed: int, radius: float) -> Callable[[BatchGame, np.ndarray, int], np.ndarray]:
    """Random commands, turned back toward the centre near ``radius``."""
    rng = np.random.default_rng(seed)

    def command(game: BatchGame, ua: np.ndarray, step: int) -> np.ndarray:
        u = rng.uniform(-1.0, 1.0, (game.batch_size, 2))
        nxt = game.xd + u * game.params.dt
        out = np.sqrt((nxt**2).sum(1)) > radius
        u[out] = -game.xd[out] / np.maximum(np.sqrt((game.xd[out] ** 2).sum(1)), 1e-12)[:, None]
        return u

    return command


def _shadow(offset: float, close_in_at: int | None = None):
    """Track a point ``offset`` beside the attacker's next position (on the side of the
    cone's axis), using the true state; from step ``close_in_at`` on, head straight at
    the attacker instead (so that it senses the defender)."""

    def command(game: BatchGame, ua: np.ndarray, step: int) -> np.ndarray:
        p = game.params
        xa_next = game.xa + ua * p.nu * p.dt
        ang = np.arctan2(game.xa[:, 1], game.xa[:, 0])
        side = np.where(ang >= 0.0, -1.0, 1.0)[:, None]
        n = side * np.stack((-np.sin(ang), np.cos(ang)), axis=-1)
        goal = xa_next + offset * n
        if close_in_at is not None and step >= close_in_at:
            goal = game.xa
        v = (goal - game.xd) / p.dt
        norm = np.sqrt((v**2).sum(1, keepdims=True))
        v = np.where(norm > 1.0, v / np.maximum(norm, 1e-300), v)
        if close_in_at is None or step < close_in_at:
            # on the way to a new attacker, keep clear of its sensing disc
            away = game.xd + v * p.dt - xa_next
            dist = np.sqrt((away**2).sum(1, keepdims=True))
            v = np.where(dist < 1.1 * p.rho_a, away / np.maximum(dist, 1e-300), v)
        return v

    return command


def test_the_attacker_ignores_an_unsensed_defender() -> None:
    """Paper Section II-A: without sensing, the attacker moves radially toward the
    centre whatever the defender does. Three defenders that all stay outside the
    sensing radius (still at the centre, wandering near it, shadowing the attacker at
    1.2 rho_a) give bit-identical attacker commands and positions, episode-long."""
    p = PAPER.replace(num_attackers=3, **COARSE)
    seeds = [3, 17, 29, 101, 7]
    runs = [
        _attacker_run(p, seeds, _still),
        _attacker_run(p, seeds, _wanderer(5, radius=3.0)),
        _attacker_run(p, seeds, _shadow(1.2 * p.rho_a)),
    ]
    for run in runs:
        assert not run["sensed"].any(), "precondition: the defender must stay unsensed"
    # the shadow is close: within 1.5 rho_a of every game's attacker for a while
    assert (runs[2]["dist"].min(0) < 1.5 * p.rho_a).all()
    base = runs[0]
    for run in runs[1:]:
        assert run["ua"].shape == base["ua"].shape
        np.testing.assert_array_equal(run["ua"], base["ua"])
        np.testing.assert_array_equal(run["xa"], base["xa"])
    # and unsensed it goes radially inward at full speed
    live = base["live"]
    xa = base["xa"][live]
    radial = -xa / np.sqrt((xa**2).sum(1, keepdims=True))
    np.testing.assert_allclose(base["ua"][live], radial, atol=1e-6)


def test_the_attacker_ignores_the_defender_until_it_senses_it() -> None:
    """A defender that shadows the attacker and then closes in: until the first step at
    which the attacker senses it, the attacker acts exactly as against a defender that
    stays at the centre; after that it reacts (breach, evasion or capture point)."""
    p = PAPER.replace(num_attackers=1, **COARSE)
    seeds = [3, 17, 29, 101, 7]
    base = _attacker_run(p, seeds, _still)
    run = _attacker_run(p, seeds, _shadow(1.5 * p.rho_a, close_in_at=40))
    assert not base["sensed"].any()
    for i in range(len(seeds)):
        sensed_at = np.flatnonzero(run["sensed"][:, i])
        assert sensed_at.size, f"precondition: game {i}'s defender must be sensed"
        k = int(sensed_at[0])
        assert k >= 40
        np.testing.assert_array_equal(run["ua"][:k, i], base["ua"][:k, i])
        np.testing.assert_array_equal(run["xa"][: k + 1, i], base["xa"][: k + 1, i])


# ------------------------------------------------------ (c) plans hold in full dynamics
@pytest.fixture(scope="module")
def paper_run():
    return evaluate("analytic", "analytic", PAPER, trials=60, attackers=15, seed=0)


def test_planned_captures_end_in_capture_and_the_attacker_accepts(paper_run) -> None:
    """A planned engagement is one whose AC is tangent to the target and inside the
    outer arc, so capture is guaranteed (Lemma 1) and the attacker's best reply is the
    capture point of eq. capture_point, never a breach or an evasion."""
    d = diagnostics(paper_run)
    assert d["planned_captures"] > 300  # a decent sample
    assert d["planned_capture_not_captured"] == 0.0, d["planned_capture_outcomes"]
    choice = d["attacker_choice_when_capture_planned"]
    assert choice == {
        "breach": 0,
        "evade": 0,
        "capture": d["planned_captures"],
        "never_sensed": 0,
    }
    # every planned capture is a capture in the outcomes, and vice versa here
    planned = paper_run.policy_logs["defender"]["capturable"]
    captured = paper_run.outcomes == Event.CAPTURE
    assert (captured[planned]).all()


def test_captures_lie_near_the_planned_ac_and_in_the_capture_cone(paper_run) -> None:
    """Lemma 1: capture within epsilon of the AC the pursuit was built on (plus what a
    step and the capture radius add); Remark capturecone: all captures inside the
    capture cone of radius r0 + 2 gamma rho_a."""
    p = paper_run.params
    slack = p.capture_radius / 5 + p.capture_radius + (1 + p.nu) * p.dt
    off = diagnostics(paper_run)["capture_offset_from_planned_ac"]
    assert off["max"] <= slack
    pts = paper_run.event_points[paper_run.outcomes == Event.CAPTURE]
    r = np.sqrt((pts**2).sum(-1))
    assert r.max() <= p.capture_cone_radius + slack
    assert (np.abs(np.arctan2(pts[:, 1], pts[:, 0])) <= p.phi + 1e-9).all()


def test_plans_are_never_sensed_early(paper_run) -> None:
    """Lemma 2 (lemma:sufficiency): the planned straight approach reaches the
    engagement point before the attacker senses the defender."""
    d = diagnostics(paper_run)
    log = paper_run.policy_logs["defender"]
    early = np.argwhere(log["sensed_early"] & log["capturable"])
    detail = [
        (int(i), int(e), float(log["tau"][i, e]), float(log["t_pursuit"][i, e]))
        for i, e in early[:5]
    ]
    assert d["sensed_before_plan"] == 0.0, (
        f"{len(early)} of {d['planned_captures']} plans sensed early "
        f"(trial, engagement, planned tau, pursuit start): {detail}"
    )


def test_plans_from_the_capture_cone_rim_are_never_sensed_early() -> None:
    """The states the game keeps producing: the defender where captures leave it (near
    the capture cone's rim, r <= r0 + rho_t - rho_a as Lemma 2 requires) and the next
    attacker entering close to its bearing. Every plan must hold unsensed until its
    engagement time."""
    p = PAPER.replace(num_attackers=1)
    rng = np.random.default_rng(7)
    n = 400
    r = rng.uniform(11.5, p.capture_cone_radius, n)
    assert r.max() <= p.r0 + p.rho_t - p.rho_a  # Lemma 2's condition
    th_d = rng.uniform(-p.phi, p.phi, n)
    th_a = np.clip(th_d + rng.uniform(-0.1, 0.1, n), -p.phi, p.phi)
    xd = np.stack((r * np.cos(th_d), r * np.sin(th_d)), axis=-1)

    def setup(game: BatchGame) -> None:
        _place([0, 0], list(th_a))(game)
        game.pos[0] = xd

    d, a = _analytic_pair(p)
    _, game = _rollout(p, list(range(n)), d, a, setup)
    log = d.engagement_log()
    planned = log["capturable"][:, 0]
    early = np.flatnonzero(log["sensed_early"][:, 0] & planned)
    assert planned.sum() > n // 2
    assert early.size == 0, (
        f"{early.size} of {planned.sum()} plans sensed early; e.g. defender at "
        f"{xd[early[0]].round(4).tolist()}, attacker entering at {th_a[early[0]]:.4f}: planned "
        f"tau {log['tau'][early[0], 0]:.2f}, pursuit from {log['t_pursuit'][early[0], 0]:.2f}"
    )
    assert (game.counts[planned, Event.CAPTURE] == 1).all()


# -------------------------------------------------------------- (d) restart to the centre
def _check_restart(xd_seq: np.ndarray, dt: float) -> str | None:
    """Positions of one restart engagement (start of each step, then the end): full
    speed straight toward the centre while farther than one step, then on it."""
    r = np.sqrt((xd_seq**2).sum(1))
    tol = 1e-5
    for j in range(len(r) - 1):
        if r[j] > dt + tol:
            if abs((r[j] - r[j + 1]) - dt) > tol:
                return f"step {j}: moved {r[j] - r[j + 1]:.6f} toward the centre, not dt"
            cross = xd_seq[j, 0] * xd_seq[j + 1, 1] - xd_seq[j, 1] * xd_seq[j + 1, 0]
            if abs(cross) > tol * r[j]:
                return f"step {j}: left the ray to the centre"
        elif r[j + 1] > tol:
            return f"step {j}: within one step of the centre ({r[j]:.2e}) but not on it next"
    return None


def test_restart_heads_for_the_centre_and_stays() -> None:
    """Algorithm 1 / Remark on the capturable set: when the plan finds nothing
    capturable, the defender goes to the target centre (distance decreasing
    monotonically, straight, at full speed) and then stays on it."""
    p = PAPER.replace(num_attackers=12, **COARSE)
    d, a = _analytic_pair(p)
    seeds = list(range(100, 116))
    rec, _ = _rollout(p, seeds, d, a)
    plan = d.engagement_log()["capturable"]
    xd_all = np.concatenate((rec["xd"], rec["xd_end"][None]), axis=0)
    checked = reached = 0
    for i in range(len(seeds)):
        for e in np.flatnonzero(~plan[i]):
            steps = np.flatnonzero((rec["eng"][:, i] == e) & rec["live"][:, i])
            seq = xd_all[steps[0] : steps[-1] + 2, i]
            problem = _check_restart(seq, p.dt)
            assert problem is None, f"trial {i}, engagement {e}: {problem}"
            checked += 1
            reached += np.sqrt((seq[-1] ** 2).sum()) <= 1e-5
    assert checked >= 10  # enough restarts in the sample


def test_restart_from_the_far_wall_reaches_the_centre() -> None:
    """Defender 9 from the centre on one wall, attacker entering on the other wall:
    the separation 2 Phi is beyond reach, the defender restarts, and 9 < rho_t / nu
    (the radial attacker's time to breach) lets it reach the centre and wait there."""
    p = PAPER.replace(num_attackers=1, **COARSE)
    d, a = _analytic_pair(p)
    xd0 = 9.0 * _u(-p.phi)
    rec, game = _rollout(p, [0, 1], d, a, _place(xd0, [p.phi, p.phi - 0.01]))
    assert not d.engagement_log()["capturable"][:, 0].any(), "precondition: not capturable"
    xd_all = np.concatenate((rec["xd"], rec["xd_end"][None]), axis=0)
    assert p.rho_t / p.nu > 9.0
    for i in range(2):
        seq = xd_all[:, i]
        assert _check_restart(seq, p.dt) is None
        r = np.sqrt((seq**2).sum(1))
        arrive = int(np.argmax(r <= 1e-5))
        assert arrive == math.ceil(9.0 / p.dt - 1e-9)
        assert (r[arrive:] <= 1e-5).all()
    assert (game.counts[:, Event.BREACH] == 1).all()


# ------------------------------------------------------------------- (5) reliability
@pytest.mark.parametrize("phi", [0.05, 3.1], ids=["narrow-0.05", "wide-3.1"])
def test_extreme_cones_run_cleanly(phi: float) -> None:
    """Warnings are errors in this suite, so a clean run is also a warning-free one."""
    p = PAPER.replace(phi=phi, **COARSE)
    res = evaluate("analytic", "analytic", p, trials=16, attackers=8, seed=4)
    assert set(np.unique(res.outcomes).tolist()) <= {Event.CAPTURE, Event.BREACH, Event.EVASION}
    assert res.counts["timeouts"] == 0
    assert np.isfinite(res.event_points).all()
    assert (np.sqrt((res.event_points**2).sum(-1)) <= p.r_out * (1 + 1e-9)).all()


A1_FAILS = PAPER.replace(rho_t=6.5, r0=6.0)  # 6.5 < 1 + 2 nu/(1-nu^2) = 7.13; nu r0 = 5.1
A2_FAILS = PAPER.replace(r0=10.0)  # nu r0 = 8.5 > 8; Assumption 1 as in the paper
BOTH_FAIL = PAPER.replace(rho_t=5.0)  # 5 < 7.13 and 5.1 > 5


def test_the_outside_cases_are_what_they_claim() -> None:
    def a1(p):
        return p.rho_t / p.rho_a >= 1 + 2 * p.nu / (1 - p.nu**2)

    def a2(p):
        return p.nu * p.r0 <= p.rho_t

    assert (not a1(A1_FAILS)) and a2(A1_FAILS)
    assert a1(A2_FAILS) and not a2(A2_FAILS)
    assert not a1(BOTH_FAIL) and not a2(BOTH_FAIL)
    for p in (A1_FAILS, A2_FAILS, BOTH_FAIL):
        a = p.assumptions()
        assert (a.assumption1, a.assumption2) == (a1(p), a2(p))


@pytest.mark.parametrize("params", [A1_FAILS, A2_FAILS, BOTH_FAIL], ids=["A1", "A2", "both"])
def test_env_runs_outside_the_assumptions(params: GameParams) -> None:
    """The environment itself runs (and does not warn) without the Assumptions."""
    env = cone_env.parallel_env(params=params.replace(num_attackers=3), max_cycles=400)
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    steps = 0
    while env.agents:
        env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
        steps += 1
    assert steps >= 1
    aec = cone_env.env(params=params.replace(num_attackers=2), max_cycles=200)
    aec.reset(seed=2)
    for agent in aec.agent_iter(400):
        _, _, term, trunc, _ = aec.last()
        aec.step(None if term or trunc else aec.action_space(agent).sample())


@pytest.mark.parametrize(
    ("params", "broken", "holding"),
    [
        (A1_FAILS, ["Assumption 1"], ["Assumption 2"]),
        (A2_FAILS, ["Assumption 2"], ["Assumption 1"]),
        (BOTH_FAIL, ["Assumption 1", "Assumption 2"], []),
    ],
    ids=["A1", "A2", "both"],
)
def test_analytic_agents_warn_once_outside_the_assumptions(
    params: GameParams, broken: list[str], holding: list[str], monkeypatch
) -> None:
    monkeypatch.setattr(defender_module, "_WARNED", set())
    for build in (
        lambda: AnalyticDefender(params),
        lambda: AnalyticAttacker(params),
        lambda: AnalyticDefender(params, mode="full"),
    ):
        with pytest.warns(UserWarning) as rec:
            build()
        assert len(rec) == 1
        msg = str(rec[0].message)
        for name in broken:
            assert name in msg
        for name in holding:
            assert name not in msg
        # a second agent with the same geometry stays quiet
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            build()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        make_policy("analytic", "defender", params)
        make_policy("analytic", "attacker", params)
        # the agents still play the game
        res = evaluate("analytic", "analytic", params.replace(**COARSE), trials=4, attackers=3)
    assert res.outcomes.shape == (4, 3) and (res.outcomes > 0).all()


def test_no_warning_when_the_assumptions_hold(monkeypatch) -> None:
    monkeypatch.setattr(defender_module, "_WARNED", set())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        AnalyticDefender(PAPER)
        AnalyticAttacker(PAPER.replace(phi=3.1))


def test_a_step_grid_without_tangent_engagements_still_plans(monkeypatch) -> None:
    """Both Assumptions hold (rho_t / rho_a = 80), but the tangent engagement times
    [tau1*, tau2*] (width 2 gamma rho_a = 0.031) contain no multiple of dt = 0.05, so
    no engagement of the simplified set is possible in the simulation: planning must
    not crash, report every arrival as not capturable and restart (a documented limit
    of the discrete-time defender; with dt = 0.01 the window holds step times), and
    the defender warns of it when built."""
    p = PAPER.replace(nu=0.15, rho_a=0.1, max_engagement_time=100.0)
    assert p.assumptions().all_hold
    assert math.floor(p.tau2 / p.dt) < math.ceil(p.tau1 / p.dt)  # the premise
    monkeypatch.setattr(defender_module, "_WARNED", set())
    with pytest.warns(UserWarning, match="no capture on the step grid"):
        res = evaluate("analytic", "analytic", p, trials=4, attackers=2, seed=0)
    assert not res.policy_logs["defender"]["capturable"].any()
    assert (res.outcomes != Event.TIMEOUT).all()
    fine = p.replace(dt=0.01, capture_radius=0.01)
    assert math.floor(fine.tau2 / fine.dt) >= math.ceil(fine.tau1 / fine.dt)
    res = evaluate("analytic", "analytic", fine, trials=4, attackers=1, seed=0)
    assert (res.outcomes[:, 0] == Event.CAPTURE).all()


def _random_params(rng: np.random.Generator) -> GameParams:
    r0, rho_a = float(rng.uniform(0.5, 10.0)), float(rng.uniform(0.1, 3.0))
    return GameParams(
        r0=r0,
        rho_a=rho_a,
        rho_t=float(rng.uniform(0.5, 12.0)),
        nu=float(rng.uniform(0.05, 0.95)),
        phi=float(rng.choice([rng.uniform(0.02, math.pi - 0.02), 0.02, math.pi - 0.02])),
        dt=float(rng.uniform(0.05, 0.2)),
        # (at most rho_a: a capture disc beyond the sensing disc is invalid)
        capture_radius=min(float(rng.uniform(0.01, 0.3)), rho_a),
        num_attackers=2,
        max_engagement_time=float(rng.uniform(3.0, 12.0)),
    )


def _degenerate_starts(game: BatchGame) -> None:
    """Defenders on degenerate points: apex (both signs of zero), on each wall, at an
    outer corner, on the target arc at the wall, next to the attacker."""
    p = game.params
    pts = [
        np.array([0.0, 0.0]),
        np.array([-0.0, -0.0]),
        0.5 * p.r0 * _u(p.phi),
        p.r0 * _u(-p.phi),
        p.r_out * _u(p.phi),
        p.r_out * _u(0.0),
    ]
    for i in range(min(game.batch_size, len(pts))):
        game.pos[0, i] = pts[i]
    if game.batch_size > len(pts):
        i = len(pts)
        xa = game.xa[i]
        game.pos[0, i] = xa * (1 - 0.5 * min(p.rho_a, p.r_out) / p.r_out)


class _Checked(Policy):
    """Wraps a policy and records every command's finiteness and largest norm."""

    def __init__(self, inner: Policy) -> None:
        super().__init__(inner.params, inner.role)
        self.inner = inner
        self.bad: list[str] = []
        self.max_norm = 0.0

    def reset(self, batch_size, seeds=None) -> None:
        super().reset(batch_size, seeds)
        self.inner.reset(batch_size, seeds)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        u = np.asarray(self.inner.act(obs), dtype=np.float64)
        if u.shape != (len(obs), 2):
            self.bad.append(f"shape {u.shape}")
        elif not np.isfinite(u).all():
            self.bad.append("non-finite command")
        else:
            self.max_norm = max(self.max_norm, float(np.sqrt((u**2).sum(1)).max()))
        return u


def test_commands_are_finite_and_bounded_over_random_games() -> None:
    """Random parameter sets (inside and outside the Assumptions, cones from 0.02 to
    pi - 0.02) and degenerate start positions: every analytic command is finite with
    norm <= 1 (the defender's speed limit 1, the attacker's nu, as fractions)."""
    rng = np.random.default_rng(20240601)
    failures = []
    for n in range(16):
        p = _random_params(rng)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # outside the Assumptions
            d, a = _Checked(AnalyticDefender(p)), _Checked(AnalyticAttacker(p))
        seeds = [int(s) for s in rng.integers(0, 2**31, 7)]
        try:
            _rollout(p, seeds, d, a, _degenerate_starts)
        except Exception as exc:  # report every failing parameter set at once
            failures.append(f"#{n} {p}: {type(exc).__name__}: {exc}")
            continue
        for pol in (d, a):
            if pol.bad or pol.max_norm > 1 + NORM_TOL:
                failures.append(f"#{n} {p}: {pol.role} {pol.bad[:2]} max norm {pol.max_norm}")
    assert not failures, "\n".join(failures)


@pytest.mark.parametrize("phi", [0.05, math.pi / 3, 2.5, 3.1])
def test_commands_are_finite_and_bounded_on_degenerate_observations(phi: float) -> None:
    """Observations built from degenerate point pairs (apex, walls, corners, both players
    on the same point), at the start of an engagement and later."""
    p = PAPER.replace(phi=phi, num_attackers=4)
    r = p.r_out
    pts = [
        np.zeros(2),
        np.array([-0.0, -0.0]),
        p.r0 * _u(phi),
        0.5 * p.r0 * _u(-phi),
        r * _u(-phi),
        r * _u(phi),
        np.array([p.r0, 0.0]),
        p.capture_cone_radius * _u(phi),
    ]
    rows = []
    for own in pts:
        for other in pts:
            seen = float(np.linalg.norm(own - other) <= p.rho_a)
            for t in (0.0, 0.01, 0.2):
                rows.append(np.r_[own / r, other / r, seen, t, 0.75])
    obs_a = np.array(rows, dtype=np.float32)
    obs_d = obs_a.copy()
    obs_d[:, 4] = 1.0
    for pol, obs in ((AnalyticAttacker(p), obs_a), (AnalyticDefender(p), obs_d)):
        pol.reset(len(obs))
        for t in (0.0, 0.01, 0.2):  # the engagement starts, then goes on
            obs[:, 5] = t
            u = pol.act(obs)
            assert u.shape == (len(obs), 2)
            assert np.isfinite(u).all()
            assert np.sqrt((u**2).sum(1)).max() <= 1 + NORM_TOL


@pytest.mark.parametrize("phi", [math.pi / 3, 0.3, 2.5])
def test_attacker_decision_bounds_agree_with_the_exact_tests(phi: float) -> None:
    # The attacker skips the exact breach / evasion tests where cheap bounds settle
    # them; its choices must be those of the exact tests, near their boundaries too.
    from cone_env.agents.attacker import BREACH, CAPTURE, EVADE

    from cone_env.geometry import apollonius_circle
    from cone_env.theory import distance_to_target, max_radius_in_sector

    p = GameParams(phi=phi, num_attackers=5)
    att = AnalyticAttacker(p)
    rng = np.random.default_rng(11)
    n = 4000
    r = rng.uniform(p.r0 * 0.9, p.r_out, n)
    ang = rng.uniform(-phi, phi, n)
    xa = np.stack([r * np.cos(ang), r * np.sin(ang)], 1)
    # defenders on or inside the sensing circle, many at the distances that make the AC
    # touch the target or the outer arc (the tests' boundaries)
    d = p.rho_a * rng.uniform(0.05, 1.0, n)
    b = rng.uniform(-np.pi, np.pi, n)
    xd = xa + np.stack([d * np.cos(b), d * np.sin(b)], 1)
    att.reset(n)
    att._decide(np.arange(n), xa, xd, np.zeros(n, dtype=np.int64), np.zeros(n))
    c, rr = apollonius_circle(xa, xd, p.nu)
    breach = distance_to_target(p, c) < rr - att.tol
    evade = ~breach & (max_radius_in_sector(c, rr, phi) > p.r_out + att.tol)
    expect = np.where(breach, BREACH, np.where(evade, EVADE, CAPTURE))
    np.testing.assert_array_equal(att.mode, expect)
    assert min((expect == m).sum() for m in (BREACH, EVADE, CAPTURE)) > 50
    # one row at a time takes the bounds' shortcut most often
    for i in range(0, n, 20):
        att.reset(1)
        one = np.arange(1)
        att._decide(one, xa[i : i + 1], xd[i : i + 1], np.zeros(1, dtype=np.int64), np.zeros(1))
        assert att.mode[0] == expect[i]


class _HoldChecked(Policy):
    """Wraps the analytic attacker; after each command, recomputes its slow-down at
    the goal on every row (the law without the k_near guard) and records mismatches."""

    roles = ("attacker",)

    def __init__(self, inner: AnalyticAttacker) -> None:
        super().__init__(inner.params, "attacker")
        self.inner = inner
        self.mismatches = 0
        self.slowed = 0

    def reset(self, batch_size, seeds=None) -> None:
        super().reset(batch_size, seeds)
        self.inner.reset(batch_size, seeds)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        u = self.inner.act(obs)
        p, a = self.params, self.inner
        xa = obs[:, 0:2].astype(np.float64) * p.r_out
        dist = np.sqrt(((a.goal - xa) ** 2).sum(1))
        hold = a.mode == 3  # CAPTURE
        slow = np.where(hold, np.minimum(dist / (p.nu * p.dt), 1.0), 1.0)
        self.mismatches += int((u != a.cmd * slow[:, None]).any(axis=1).sum())
        self.slowed += int((slow < 1.0).sum())
        return u


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_attacker_slows_down_at_its_goal_exactly_as_the_unguarded_law(seed: int) -> None:
    """The attacker skips its slow-down arithmetic until a row may be within a step of
    its capture point (k_near); its commands are those of the law applied to every
    row on every step, bit for bit, over random games that slow down often."""
    rng = np.random.default_rng(seed)
    total = 0
    for p in (PAPER.replace(num_attackers=10), *(_random_params(rng) for _ in range(4))):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # outside the Assumptions
            d, a = AnalyticDefender(p), _HoldChecked(AnalyticAttacker(p))
        _rollout(p, [int(s) for s in rng.integers(0, 2**31, 8)], d, a)
        assert a.mismatches == 0, p
        total += a.slowed
    assert total >= 5  # the slow-down happened


def test_the_compiled_agents_play_as_their_python_source() -> None:
    """The analytic agents' compiled per-step laws (and the geometry they call) give,
    under ``NUMBA_DISABLE_JIT=1``, the same outcomes and event points bit for bit."""
    import hashlib
    import os
    import subprocess
    import sys

    code = (
        "import hashlib\n"
        "from cone_env.evaluate import evaluate\n"
        "from cone_env.params import GameParams\n"
        "r = evaluate('analytic', 'analytic', GameParams(phi=2.2), trials=3, attackers=6,"
        " seed=4)\n"
        "print(hashlib.sha256(r.outcomes.tobytes() + r.event_points.tobytes()).hexdigest())\n"
    )
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    r = evaluate("analytic", "analytic", GameParams(phi=2.2), trials=3, attackers=6, seed=4)
    assert (r.outcomes > 0).all()
    compiled = hashlib.sha256(r.outcomes.tobytes() + r.event_points.tobytes()).hexdigest()
    assert out.stdout.strip() == compiled
