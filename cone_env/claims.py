"""The paper's claims decided from the numbers (section Simulation Results): the
statistics (Welch's t interval of a difference of means, monotone and ordered
comparisons), every qualitative claim of the paper with its stated rule
(:func:`paper_claims`) and the paper's numbers beside ours (:func:`paper_numbers`).
Nothing is typed in but the paper's own numbers (:data:`PAPER_NUMBERS`)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from cone_env.stats import t_quantile_975

__all__ = [
    "CONVERGENCE_TOL_PP",
    "MUCH_WORSE_PP",
    "PAPER_NUMBERS",
    "claim_decreasing",
    "claim_greater",
    "compare_means",
    "paper_claims",
    "paper_numbers",
]

PAPER_NUMBERS: dict[str, float] = {"lower_pct": 63.48, "upper_pct": 80.96, "mc_mean_pct": 72.11}
"""The numbers the paper states (section Simulation Results, Fig. capture_percentage):
lower / upper bound (eq. lowmarkovpercentage / highmarkovpercentage) and the Monte-Carlo
mean after 200 arrivals, 100 trials."""

MUCH_WORSE_PP = 10.0
"""'Much worse' in the comparison claims: significantly lower by more than this many points."""

CONVERGENCE_TOL_PP = 1.0
"""Issue 4: halving dt and capture_radius must move the capture percentage by less than this."""


# ------------------------------------------------------------------------ statistics
def compare_means(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray) -> dict:
    """Difference of means ``mean(a) - mean(b)`` of independent samples with a Welch 95% CI;
    ``verdict`` is ``greater`` / ``less`` when the CI excludes 0, else ``indistinguishable``."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    diff = float(a.mean() - b.mean())
    va = a.var(ddof=1) / len(a) if len(a) > 1 else 0.0
    vb = b.var(ddof=1) / len(b) if len(b) > 1 else 0.0
    se = math.sqrt(va + vb)
    if se > 0:
        den = (va**2 / (len(a) - 1) if len(a) > 1 else 0.0) + (
            vb**2 / (len(b) - 1) if len(b) > 1 else 0.0
        )
        df = max(1, math.floor((va + vb) ** 2 / den)) if den > 0 else max(1, len(a) + len(b) - 2)
        half = t_quantile_975(df) * se
    else:
        half = 0.0
    lo, hi = diff - half, diff + half
    if lo > 0:
        verdict = "greater"
    elif hi < 0:
        verdict = "less"
    else:
        verdict = "indistinguishable"
    return {"diff": diff, "ci95": [lo, hi], "verdict": verdict}


def claim_decreasing(
    angles_deg: Sequence[float], per_trial: Sequence[Sequence[float]]
) -> tuple[bool | None, str]:
    """'Capture decreases as Phi increases' for one series (per-trial percentages per angle):
    holds iff no step to a larger angle is a significant increase and the largest angle is
    significantly below the smallest (Welch 95%). ``None`` with fewer than two angles."""
    if len(angles_deg) < 2:
        return None, "needs at least two angles"
    order = np.argsort(angles_deg)
    ups = []
    for i, j in itertools.pairwise(order):
        if compare_means(per_trial[j], per_trial[i])["verdict"] == "greater":
            ups.append(f"{angles_deg[i]:g}°→{angles_deg[j]:g}°")
    end = compare_means(per_trial[order[-1]], per_trial[order[0]])
    ok = not ups and end["verdict"] == "less"
    lo_a, hi_a = angles_deg[order[0]], angles_deg[order[-1]]
    text = f"{hi_a:g}° − {lo_a:g}°: {_cmp_text(end)}"
    text += f"; significant increases: {', '.join(ups)}" if ups else "; no significant increase"
    return ok, text


def claim_greater(
    angles_deg: Sequence[float],
    a: Sequence[Sequence[float]],
    b: Sequence[Sequence[float]],
) -> tuple[bool, str]:
    """'Series a captures more than series b' over the angles: holds iff a is significantly
    greater at one angle at least and significantly less at none (Welch 95% per angle)."""
    verdicts = [compare_means(x, y) for x, y in zip(a, b, strict=True)]
    groups: dict[str, list[str]] = {"greater": [], "indistinguishable": [], "less": []}
    for ang, v in zip(angles_deg, verdicts, strict=True):
        groups[v["verdict"]].append(f"{ang:g}° ({v['diff']:+.2f})")
    ok = bool(groups["greater"]) and not groups["less"]
    text = "; ".join(f"{k} at {', '.join(v)}" for k, v in groups.items() if v)
    return ok, text


def _cmp_text(c: dict) -> str:
    return f"{c['diff']:+.2f} pp [{c['ci95'][0]:+.2f}, {c['ci95'][1]:+.2f}]"


# ----------------------------------------------------------------------------- claims
def paper_claims(summary: dict[str, Any]) -> list[dict[str, Any]]:
    """Decide each qualitative claim of section Simulation Results from ``summary``'s numbers
    (see each claim's ``rule``); ``holds`` is True / False, or None when not tested."""
    claims: list[dict[str, Any]] = []

    def add(cid: str, where: str, claim: str, rule: str, holds: bool | None, ev: str) -> None:
        claims.append(
            {
                "id": cid,
                "where": where,
                "claim": claim,
                "rule": rule,
                "holds": holds,
                "evidence": ev,
            }
        )

    th = summary["theory"]
    lo, hi = th["lower_pct"], th["upper_pct"]
    for key, name in (("full_dynamics", "full dynamics"), ("abstract", "abstract Monte-Carlo")):
        run = summary["full_dynamics"] if key == "full_dynamics" else th["abstract"]
        m = run["capture_pct_mean"]
        add(
            f"within_bounds_{key}",
            "Fig. capture_percentage",
            f"The empirical mean ({name}) remains within the theoretical bounds.",
            "lower bound <= mean capture percentage after N arrivals <= upper bound",
            bool(lo <= m <= hi),
            f"{lo:.2f} <= {m:.2f} <= {hi:.2f}",
        )

    sweep = summary.get("angle_sweep")
    if sweep:
        angles = sweep["angles_deg"]
        sets = {s["key"]: s for s in sweep["sets"]}

        def trials_of(s: dict, kind: str) -> list[list[float]]:
            return [r["per_trial_capture_pct"] for r in s[kind]]

        for kind, kname in (("full", "full dynamics"), ("abstract", "abstract Monte-Carlo")):
            parts, oks = [], []
            for s in sweep["sets"]:
                ok, ev = claim_decreasing(angles, trials_of(s, kind))
                oks.append(ok)
                parts.append(f"{s['label']}: {ev}")
            holds = None if any(o is None for o in oks) else all(oks)
            add(
                f"decreases_with_phi_{kind}",
                "Fig. angle_variation",
                f"The capture percentage decreases as Φ increases ({kname}, every set).",
                "per set: no significant increase between consecutive angles and the largest "
                "angle significantly below the smallest (Welch 95%)",
                holds,
                " | ".join(parts),
            )
            base = trials_of(sets["base"], kind)
            for key, text in (("rho_a_0.9", "ρA = 0.9"), ("nu_0.8", "ν = 0.8")):
                ok, ev = claim_greater(angles, trials_of(sets[key], kind), base)
                add(
                    f"{key}_increases_{kind}",
                    "Fig. angle_variation",
                    f"Decreasing to {text} increases the capture percentage ({kname}).",
                    "vs the base set: significantly greater at one angle at least and "
                    "significantly less at none (Welch 95% per angle)",
                    ok,
                    ev,
                )
            ok, ev = claim_greater(
                angles, trials_of(sets["nu_0.8"], kind), trials_of(sets["rho_a_0.9"], kind)
            )
            add(
                f"nu_beats_rho_a_{kind}",
                "Fig. angle_variation",
                f"ν = 0.8 increases capture more than ρA = 0.9, for any Φ ({kname}).",
                "ν=0.8 vs ρA=0.9: significantly greater at one angle at least and "
                "significantly less at none (Welch 95% per angle)",
                ok,
                ev,
            )

    comp = summary.get("algo_compare")
    if comp:
        pr = {p["key"]: p["per_trial_capture_pct"] for p in comp["pairings"]}
        labels = {p["key"]: p["label"] for p in comp["pairings"]}
        c1 = compare_means(pr["pp_ours"], pr["ours_ours"])
        c2 = compare_means(pr["pp_pe"], pr["ours_pe"])

        def much_worse(c: dict) -> bool:
            return c["verdict"] == "less" and c["diff"] < -MUCH_WORSE_PP

        add(
            "pp_much_worse",
            "Fig. algo_compare",
            "The PP defender does much worse than ours against both attackers.",
            f"PP − ours significantly below 0 and by more than {MUCH_WORSE_PP:g} points, "
            "against our attacker and against PE (Welch 95%)",
            much_worse(c1) and much_worse(c2),
            f"vs our attacker: {_cmp_text(c1)}; vs PE: {_cmp_text(c2)}",
        )
        others = [k for k in pr if k != "pp_pe"]
        cs = {k: compare_means(pr["pp_pe"], pr[k]) for k in others}
        add(
            "pp_pe_lowest",
            "Fig. algo_compare",
            "PP defender vs PE attacker converges to the lowest capture rate of the four.",
            "PP–PE significantly below each of the other three pairings (Welch 95%)",
            all(c["verdict"] == "less" for c in cs.values()),
            "; ".join(f"PP–PE − {labels[k]}: {_cmp_text(c)}" for k, c in cs.items()),
        )
        c3 = compare_means(pr["ours_pe"], pr["ours_ours"])
        add(
            "ours_robust_to_pe",
            "Fig. algo_compare",
            "Our defender performs robustly against the PE attacker.",
            "Our D–PE A not significantly below Our D–Our A (Welch 95%)",
            c3["verdict"] != "less",
            f"Our D–PE A − Our D–Our A: {_cmp_text(c3)}",
        )
        add(
            "equilibrium_like",
            "Fig. algo_compare",
            "Any unilateral deviation from the analytic pair lowers the deviator's performance.",
            "PP D–Our A significantly below Our D–Our A (the defender deviates) and Our D–PE A "
            "significantly above it (the attacker deviates) (Welch 95%)",
            c1["verdict"] == "less" and c3["verdict"] == "greater",
            f"defender deviates: {_cmp_text(c1)}; attacker deviates: {_cmp_text(c3)}",
        )

    conv = summary.get("convergence")
    if conv:
        d = conv["difference"]
        add(
            "step_size_converged",
            "issue 4 (ours)",
            "Halving dt and capture_radius moves the capture percentage by less than 1 point.",
            f"|mean paired difference| < {CONVERGENCE_TOL_PP:g} percentage point",
            abs(d["mean"]) < CONVERGENCE_TOL_PP,
            f"half − default: {d['mean']:+.3f} pp [{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}]",
        )
    return claims


def paper_numbers(summary: dict[str, Any]) -> list[dict[str, Any]]:
    """Rows 'paper vs ours' for every number the paper states (plus derived ones)."""
    th = summary["theory"]
    ab = th["abstract"]
    fd = summary["full_dynamics"]
    pn = summary["paper"]
    n = summary["attackers"]

    def row(q: str, paper: float | None, ours: float, ci: Sequence[float] | None = None) -> dict:
        return {
            "quantity": q,
            "paper": paper,
            "ours": ours,
            "ours_ci95": list(ci) if ci is not None else None,
            "diff": None if paper is None else ours - paper,
        }

    implied_p = 2.0 - 100.0 / pn["lower_pct"]
    implied_q = 2.0 - 100.0 / pn["upper_pct"]
    return [
        row(
            f"lower bound at N = {n} [%] (eq. lowmarkovpercentage)",
            pn["lower_pct"],
            th["lower_pct"],
        ),
        row(
            f"upper bound at N = {n} [%] (eq. highmarkovpercentage)",
            pn["upper_pct"],
            th["upper_pct"],
        ),
        row("p* (paper: implied by 100/(2−p) = 63.48)", implied_p, th["p_star"]),
        row("q* (paper: implied by 100/(2−q) = 80.96)", implied_q, th["q_star"]),
        row("lower bound, stationary 100/(2−p*) [%]", None, th["stationary_lower_pct"]),
        row("upper bound, stationary 100/(2−q*) [%]", None, th["stationary_upper_pct"]),
        row(
            "Monte-Carlo mean [%], abstract (Algorithm 1)",
            pn["mc_mean_pct"],
            ab["capture_pct_mean"],
            ab["capture_pct_ci95"],
        ),
        row(
            "Monte-Carlo mean [%], full dynamics (analytic vs analytic)",
            pn["mc_mean_pct"],
            fd["capture_pct_mean"],
            fd["capture_pct_ci95"],
        ),
    ]
