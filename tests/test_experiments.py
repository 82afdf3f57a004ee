"""The paper's experiments (cone_env.experiments): statistics, claim decisions, the driver."""

from __future__ import annotations

import copy
import json
import math
from typing import Any

import numpy as np
import pytest

from cone_env.evaluate import evaluate
from cone_env.experiments import (
    ANGLE_SETS,
    PAIRINGS,
    PAPER_NUMBERS,
    abstract_run,
    claim_decreasing,
    claim_greater,
    compare_means,
    paper_claims,
    paper_numbers,
    params_at_angle,
    report_markdown,
    run_paper,
    theory_bounds,
)
from cone_env.params import GameParams
from cone_env.theory import abstract_monte_carlo, markov_bound_curve, p_star, q_star


def sample(mean: float, n: int = 30, sd: float = 2.0, seed: int = 0) -> np.ndarray:
    return mean + sd * np.random.default_rng(seed).standard_normal(n)


# -------------------------------------------------------------------- statistics
def test_compare_means_verdicts() -> None:
    a, b = sample(80.0, seed=1), sample(70.0, seed=2)
    c = compare_means(a, b)
    assert c["verdict"] == "greater" and c["ci95"][0] <= c["diff"] <= c["ci95"][1]
    assert math.isclose(c["diff"], a.mean() - b.mean())
    assert compare_means(b, a)["verdict"] == "less"
    assert compare_means(sample(70.0, seed=3), sample(70.1, seed=4))["verdict"] == (
        "indistinguishable"
    )
    # zero variance: the sign decides; equal constants are indistinguishable
    assert compare_means([100.0, 100.0], [90.0, 90.0])["verdict"] == "greater"
    assert compare_means([100.0, 100.0], [100.0, 100.0])["verdict"] == "indistinguishable"


def test_claim_decreasing() -> None:
    angles = [15.0, 30.0, 45.0]
    down = [sample(95.0, seed=1), sample(85.0, seed=2), sample(75.0, seed=3)]
    ok, text = claim_decreasing(angles, down)
    assert ok is True and "no significant increase" in text
    bump = [sample(95.0, seed=1), sample(70.0, seed=2), sample(85.0, seed=3)]
    ok, text = claim_decreasing(angles, bump)
    assert ok is False and "30°→45°" in text
    flat = [sample(80.0, seed=1), sample(80.0, seed=2), sample(80.0, seed=3)]
    assert claim_decreasing(angles, flat)[0] is False
    # the angles' order, not the list's, is what counts
    assert claim_decreasing(angles[::-1], down[::-1])[0] is True
    assert claim_decreasing([60.0], [down[0]])[0] is None


def test_claim_greater() -> None:
    angles = [15.0, 60.0]
    base = [sample(100.0, sd=0.0), sample(70.0, seed=1)]
    better = [sample(100.0, sd=0.0), sample(80.0, seed=2)]
    ok, text = claim_greater(angles, better, base)
    assert ok and "greater at 60°" in text and "indistinguishable at 15°" in text
    assert not claim_greater(angles, base, better)[0]
    assert not claim_greater(angles, base, base)[0]


# ------------------------------------------------------------------------ theory
def test_theory_bounds_match_theory() -> None:
    p = GameParams(rho_a=0.9)
    b = theory_bounds(p, 37)
    assert b["p_star"] == p_star(p) and b["q_star"] == q_star(p)
    assert b["lower_pct"] == markov_bound_curve(p_star(p), 37)[-1]
    assert b["upper_pct"] == markov_bound_curve(q_star(p), 37)[-1]
    assert math.isclose(b["stationary_lower_pct"], 100.0 / (2.0 - p_star(p)))
    assert len(b["upper_curve"]) == 37 and b["assumptions"]["assumption1"]


def test_abstract_run_chunks_equal_one_call() -> None:
    p = GameParams(phi=math.radians(75))
    ref = abstract_monte_carlo(p, 5, 7, 3)
    got = abstract_run(p, 5, 7, 3, chunk=2)
    np.testing.assert_array_equal(got.captures, ref.captures)
    np.testing.assert_array_equal(got.final_positions, ref.final_positions)
    assert got.mean == ref.mean and got.ci95 == pytest.approx(ref.ci95)


def test_params_at_angle() -> None:
    base = GameParams()
    assert params_at_angle(base, 60.0) == base  # experiment 2 is the sweep's 60° point
    p = params_at_angle(base, 45.0, nu=0.8)
    assert p.phi == math.radians(45.0) and p.nu == 0.8 and p.rho_a == base.rho_a


# ------------------------------------------------------------------------ claims
def _synthetic_summary() -> dict[str, Any]:
    """A summary with the structure of run_paper's, numbers chosen by hand."""

    def run(mean: float, seed: int) -> dict[str, Any]:
        x = np.clip(sample(mean, seed=seed), 0.0, 100.0)
        return {"per_trial_capture_pct": x.tolist(), "capture_pct_mean": float(x.mean())}

    angles = [30.0, 60.0, 90.0]
    levels = {
        "base": [98.0, 75.0, 65.0],
        "rho_a_0.9": [99.0, 80.0, 68.0],
        "nu_0.8": [99.0, 88.0, 75.0],
    }
    sets = [
        {
            "key": s.key,
            "label": s.label,
            "full": [run(m, i) for i, m in enumerate(levels[s.key])],
            "abstract": [run(m, 10 + i) for i, m in enumerate(levels[s.key])],
        }
        for s in ANGLE_SETS
    ]
    pair_means = {"ours_ours": 75.0, "pp_ours": 15.0, "pp_pe": 8.0, "ours_pe": 80.0}
    pairings = [
        {"key": k, "label": label, **run(pair_means[k], 20 + i)}
        for i, (k, _, _, label) in enumerate(PAIRINGS)
    ]
    return {
        "attackers": 200,
        "paper": dict(PAPER_NUMBERS),
        "theory": {
            "lower_pct": 62.0,
            "upper_pct": 81.0,
            "p_star": 0.38,
            "q_star": 0.76,
            "stationary_lower_pct": 61.7,
            "stationary_upper_pct": 80.6,
            "abstract": {"capture_pct_mean": 76.0, "capture_pct_ci95": [75.5, 76.5]},
        },
        "full_dynamics": {"capture_pct_mean": 75.0, "capture_pct_ci95": [74.0, 76.0]},
        "angle_sweep": {"angles_deg": angles, "sets": sets},
        "algo_compare": {"pairings": pairings},
        "convergence": {"difference": {"mean": 0.3, "ci95": [-0.2, 0.8]}},
    }


def _holds(s: dict[str, Any]) -> dict[str, bool | None]:
    return {c["id"]: c["holds"] for c in paper_claims(s)}


def test_paper_claims_follow_the_numbers() -> None:
    s = _synthetic_summary()
    h = _holds(s)
    assert all(h.values()), h
    # each claim flips when its numbers do
    t = copy.deepcopy(s)
    t["full_dynamics"]["capture_pct_mean"] = 85.0
    assert _holds(t)["within_bounds_full_dynamics"] is False
    t = copy.deepcopy(s)
    pp_pe = next(p for p in t["algo_compare"]["pairings"] if p["key"] == "pp_pe")
    pp_pe["per_trial_capture_pct"] = (np.array(pp_pe["per_trial_capture_pct"]) + 20).tolist()
    h = _holds(t)
    assert h["pp_pe_lowest"] is False and h["pp_much_worse"] is True
    t = copy.deepcopy(s)
    nu = next(x for x in t["angle_sweep"]["sets"] if x["key"] == "nu_0.8")
    nu["full"][2]["per_trial_capture_pct"] = sample(60.0, seed=5).tolist()
    h = _holds(t)
    assert h["nu_0.8_increases_full"] is False and h["nu_beats_rho_a_full"] is False
    assert h["nu_0.8_increases_abstract"] is True
    t["convergence"]["difference"]["mean"] = -1.2
    assert _holds(t)["step_size_converged"] is False


def test_paper_numbers_rows() -> None:
    rows = paper_numbers(_synthetic_summary())
    by = {r["quantity"].split(" [")[0]: r for r in rows}
    lo = by["lower bound at N = 200"]
    assert lo["paper"] == 63.48 and math.isclose(lo["diff"], 62.0 - 63.48)
    assert any(r["paper"] == 72.11 and r["ours"] == 75.0 for r in rows)
    assert any(r["paper"] is None and r["diff"] is None for r in rows)


# ------------------------------------------------------------------------ driver
def test_run_paper_tiny() -> None:
    calls: list[str] = []
    run = run_paper(
        trials=2,
        attackers=3,
        seed=1,
        angles_deg=(60.0,),
        command="cone-eval paper --out x",
        on_run=lambda name, wall: calls.append(name),
    )
    s = run.summary
    # 60° of the base set is experiment 2 and the convergence default: run once
    assert len(s["runs"]) == len(calls) == 7 + 3
    ref = evaluate("analytic", "analytic", GameParams(num_attackers=3), trials=2, seed=1)
    assert s["full_dynamics"]["per_trial_capture_pct"] == ref.per_trial_capture_pct.tolist()
    sweep = s["angle_sweep"]["sets"]
    assert sweep[0]["full"][0]["per_trial_capture_pct"] == ref.per_trial_capture_pct.tolist()
    assert (
        sweep[0]["abstract"][0]["per_trial_capture_pct"]
        == (s["theory"]["abstract"]["per_trial_capture_pct"])
    )
    d = s["convergence"]["difference"]["mean"]
    half = np.array(s["convergence"]["half"]["per_trial_capture_pct"])
    assert math.isclose(d, float((half - ref.per_trial_capture_pct).mean()), abs_tol=1e-12)
    for (key, dname, aname, _), entry in zip(PAIRINGS, s["algo_compare"]["pairings"], strict=True):
        assert (entry["key"], entry["defender"], entry["attacker"]) == (key, dname, aname)
    assert run.full["pair/pp_pe"].curve.shape == (2, 3)
    json.dumps(s, allow_nan=False)  # JSON-ready, no NaN
    text = report_markdown(s)
    assert "cone-eval paper --out x" in text and "## Paper vs ours" in text
    assert text.count("**holds**") + text.count("**does not hold**") == sum(
        c["holds"] is not None for c in s["claims"]
    )


def test_run_paper_rejects_bad_sizes() -> None:
    with pytest.raises(ValueError, match="trials"):
        run_paper(trials=0)
    with pytest.raises(ValueError, match="angles"):
        run_paper(trials=1, attackers=1, angles_deg=(190.0,))
