"""The full search defender ``analytic-full`` (eq. stackelberg, issue 17).

Its candidates are the simplified (tangent) set of eq. stackelberg2 plus a (tau, theta)
grid of the full capturable set, all under the same premise as the simplified
defender: the straight approach stays outside the attacker's sensing disc until the
engagement (Lemma 2, lemma:sufficiency), with the same discrete-time slack. Then:

* every planned engagement is reachable unsensed;
* on the same inputs its value is never below the simplified one (which it includes);
* in full dynamics a planned capture is a capture: no evasion, never sensed early,
  and it captures at least as much as ``analytic`` up to the sampling error.

Before issue 17's fix the full search ignored the premise, and 43% of its planned
engagements were sensed early; the attacker then saw another Apollonius circle,
crossing the outer arc, and evaded (723 of 4000 engagements, 54.9% captures against
the simplified defender's 76.5%).
"""

from __future__ import annotations

import cone_env.agents.defender as defender_module
import numpy as np
import pytest
from cone_env.agents import AnalyticAttacker, AnalyticDefender

from cone_env.diagnostics import diagnostics
from cone_env.evaluate import EvalResult, evaluate
from cone_env.params import GameParams
from cone_env.theory import stackelberg_full, stackelberg_simplified
from cone_env.theory.conditions import in_engagement_set
from cone_env.theory.reach import approach_unsensed

PAPER = GameParams()


def _defender_premise(p: GameParams) -> dict:
    """The keyword arguments the analytic defender plans with (agents/defender.py)."""
    return {
        "tau_step": p.dt,
        "unsensed": True,
        "via_centre_slack": p.dt,
        "sense_margin": 2.0 * defender_module._AIM_INSIDE * p.rho_a**2 / p.dt,
        "nonconvex": "geodesic",
    }


def _arrivals(p: GameParams, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` defender positions uniform in R_E (by area) and arrival angles."""
    rng = np.random.default_rng(seed)
    r = p.r_out * np.sqrt(rng.uniform(0.0, 1.0, n))
    ang = rng.uniform(-p.phi, p.phi, n)
    xd = np.stack((r * np.cos(ang), r * np.sin(ang)), axis=-1)
    return xd, rng.uniform(-p.phi, p.phi, n)


# ------------------------------------------------------------------ the search itself
def test_full_plans_are_reachable_unsensed_and_in_the_engagement_set() -> None:
    p = PAPER
    xd, ta = _arrivals(p, 16, 170)
    res = stackelberg_full(p, xd, ta, **_defender_premise(p))
    ok = res.capturable
    assert ok.sum() >= 8  # (the draw has enough capturable arrivals to mean something)
    assert approach_unsensed(p, xd[ok], ta[ok], res.tau[ok], res.theta[ok]).all()
    assert in_engagement_set(p, res.tau[ok], res.theta[ok], ta[ok], "exact").all()
    # reachable in time by a straight line (the paper's cone is convex)
    dist = np.hypot(*(res.x_eng[ok] - xd[ok]).T)
    assert (dist <= res.tau[ok] + 1e-9).all()
    # on the simulation's step grid
    np.testing.assert_allclose(res.tau[ok] / p.dt, np.rint(res.tau[ok] / p.dt), atol=1e-9)


def test_full_value_is_never_below_the_simplified_value() -> None:
    p = PAPER
    kw = _defender_premise(p)
    xd, ta = _arrivals(p, 16, 171)
    full = stackelberg_full(p, xd, ta, **kw)
    simp = stackelberg_simplified(p, xd, ta, **kw)  # values by the capture-point routine
    assert (full.capturable >= simp.capturable).all()
    c = simp.capturable
    assert (full.value[c] >= simp.value[c]).all()
    # where the grid does not beat it, the tangent choice is kept as it is
    same = c & (full.value == simp.value)
    np.testing.assert_array_equal(full.tau[same], simp.tau[same])
    np.testing.assert_array_equal(full.theta[same], simp.theta[same])
    # ... and some arrivals gain from the full set (the grid is not dead weight)
    assert (full.value[c] > simp.value[c]).any()
    # against the defender's own (table-valued) simplified plan: equal up to the
    # table's interpolation error (~1e-6)
    fast = stackelberg_simplified(p, xd, ta, refine=False, capture_points=False, **kw)
    np.testing.assert_array_equal(fast.capturable, simp.capturable)
    assert (full.value[c] >= fast.value[c] - 1e-5).all()


# ------------------------------------------------------------------ in full dynamics
TRIALS, ATTACKERS = 4, 50
SMALL = PAPER.replace(num_attackers=ATTACKERS)


@pytest.fixture(scope="module")
def full_run() -> tuple[EvalResult, list[tuple[np.ndarray, np.ndarray, object]]]:
    """A small evaluation of analytic-full against the analytic attacker, recording
    every plan (inputs and result) the defender makes."""
    plans: list[tuple[np.ndarray, np.ndarray, object]] = []
    inner = defender_module.stackelberg_full

    def recording(params, xd0, ta0, **kw):
        res = inner(params, xd0, ta0, **kw)
        plans.append((xd0.copy(), ta0.copy(), res))
        return res

    mp = pytest.MonkeyPatch()
    mp.setattr(defender_module, "stackelberg_full", recording)
    try:
        res = evaluate(
            AnalyticDefender(SMALL, mode="full"),
            AnalyticAttacker(SMALL),
            SMALL,
            trials=TRIALS,
            seed=0,
        )
    finally:
        mp.undo()
    return res, plans


def test_full_defender_plans_only_unsensed_approaches(full_run) -> None:
    _, plans = full_run
    assert sum(len(ta) for _, ta, _ in plans) == TRIALS * ATTACKERS
    for xd0, ta0, res in plans:
        ok = res.capturable
        uns = approach_unsensed(PAPER, xd0[ok], ta0[ok], res.tau[ok], res.theta[ok])
        assert uns.all(), f"{int((~uns).sum())} planned approaches are sensed before tau"


def test_full_defender_planned_captures_hold_and_match_the_simplified(full_run) -> None:
    full, _ = full_run
    assert full.counts["evasions"] == 0
    diag = diagnostics(full)
    assert diag["sensed_before_plan"] == 0.0
    assert diag["planned_capture_not_captured"] == 0.0
    simp = evaluate("analytic", "analytic", SMALL, trials=TRIALS, seed=0)
    m_full, _ = full.summary()
    m_simp, (lo, hi) = simp.summary()
    # Same seeds, same arrival angles, but the defender's positions part at the first
    # plan that differs, so the runs are correlated, not paired: allow the simplified
    # run's own 95% half-width (about 3 points here). Before the fix the full search
    # lost about 22 points on this run.
    assert m_full >= m_simp - (hi - lo) / 2
