"""The paper's experiments (section Simulation Results), in theory and in full dynamics.

Pure functions: they return dicts (JSON-ready) and :class:`~cone_env.evaluate.EvalResult` /
:class:`~cone_env.theory.MonteCarloResult` objects and write nothing; ``cone-eval paper``
(:mod:`cone_env.cli`) draws the figures and writes ``summary.json`` and ``REPORT.md``.

Experiments of :func:`run_paper` (each ``trials`` x ``attackers``, one ``seed`` for all, so
every run sees the same arrival angles: common random numbers make comparisons sharper):

1. theory: p*, q*, the Markov bounds at N and stationary (Lemmas 4-5) and the abstract
   Monte-Carlo of Algorithm 1 (Fig. capture_distribution, engagementset, capture_percentage);
2. full dynamics, analytic vs analytic (Fig. capture_percentage, full-dynamics version) with
   :func:`cone_env.evaluate.diagnostics`;
3. capture percentage against Phi for the paper's three parameter sets (Fig. angle_variation);
4. the four defender/attacker pairings of subsection "Algorithm Comparison" (Fig. algo_compare);
5. step-size convergence: experiment 2 again with ``dt`` and ``capture_radius`` halved.

Every qualitative claim of the paper is decided from the numbers by a stated rule
(:func:`paper_claims`); nothing in the report is typed in but the paper's own numbers.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cone_env import __version__
from cone_env._progress import progress_bar
from cone_env.evaluate import (
    CI_METHOD,
    EvalResult,
    capture_ci95,
    check_size,
    diagnostics,
    evaluate,
    mean_ci95,
    t_quantile_975,
)
from cone_env.params import GameParams
from cone_env.theory import (
    MonteCarloResult,
    abstract_monte_carlo,
    markov_bound_curve,
    markov_stationary,
    p_star,
    q_star,
)

__all__ = [
    "ANGLE_SETS",
    "PAIRINGS",
    "PAPER_ANGLES_DEG",
    "PAPER_NUMBERS",
    "QUICK",
    "PaperRun",
    "ParamSet",
    "abstract_run",
    "abstract_to_dict",
    "claim_decreasing",
    "claim_greater",
    "compare_means",
    "paper_claims",
    "paper_numbers",
    "params_at_angle",
    "report_markdown",
    "run_paper",
    "theory_bounds",
]

PAPER_NUMBERS: dict[str, float] = {"lower_pct": 63.48, "upper_pct": 80.96, "mc_mean_pct": 72.11}
"""The numbers the paper states (section Simulation Results, Fig. capture_percentage):
lower / upper bound (eq. lowmarkovpercentage / highmarkovpercentage) and the Monte-Carlo
mean after 200 arrivals, 100 trials."""

PAPER_ANGLES_DEG: tuple[float, ...] = (15.0, 30.0, 45.0, 60.0, 75.0, 90.0)
"""Default half-angles of the Phi sweep (Fig. angle_variation)."""

QUICK: dict[str, Any] = {"trials": 10, "attackers": 40, "angles_deg": (30.0, 60.0, 90.0)}
"""Sizes of ``cone-eval paper --quick`` (a smoke test, not a result)."""

MUCH_WORSE_PP = 10.0
"""'Much worse' in the comparison claims: significantly lower by more than this many points."""

CONVERGENCE_TOL_PP = 1.0
"""Issue 4: halving dt and capture_radius must move the capture percentage by less than this."""


@dataclass(frozen=True)
class ParamSet:
    """One parameter set of the Phi sweep: overrides of the base (paper) parameters."""

    key: str
    label: str
    overrides: dict[str, float] = field(default_factory=dict)


ANGLE_SETS: tuple[ParamSet, ...] = (
    ParamSet("base", "r0=6, ρA=1, ρT=8, ν=0.85"),
    ParamSet("rho_a_0.9", "ρA=0.9", {"rho_a": 0.9}),
    ParamSet("nu_0.8", "ν=0.8", {"nu": 0.8}),
)
"""The paper's three sets of Fig. angle_variation (yellow, blue, red in the paper)."""

PAIRINGS: tuple[tuple[str, str, str, str], ...] = (
    ("ours_ours", "analytic", "analytic", "Our D – Our A"),
    ("pp_ours", "pure-pursuit", "analytic", "PP D – Our A"),
    ("pp_pe", "pure-pursuit", "pure-evader", "PP D – PE A"),
    ("ours_pe", "analytic", "pure-evader", "Our D – PE A"),
)
"""(key, defender, attacker, label) of subsection "Algorithm Comparison" (Fig. algo_compare)."""


# ----------------------------------------------------------------------------- theory
def theory_bounds(params: GameParams, attackers: int = 200, indexing: str = "start") -> dict:
    """p*, q* (Lemmas 4-5), the bounds at N = ``attackers`` (eq. lowmarkovpercentage /
    highmarkovpercentage, default reading ``indexing``) and stationary (100 / (2 - p))."""
    # the curves are N long (and go into the JSON): a ValueError, not a MemoryError
    check_size(params.replace(num_attackers=int(attackers)), steps=False)
    ps, qs = p_star(params), q_star(params)
    lo = markov_bound_curve(ps, attackers, indexing)
    hi = markov_bound_curve(qs, attackers, indexing)
    a = params.assumptions()
    return {
        "p_star": ps,
        "q_star": qs,
        "lower_pct": float(lo[-1]),
        "upper_pct": float(hi[-1]),
        "stationary_lower_pct": markov_stationary(ps),
        "stationary_upper_pct": markov_stationary(qs),
        "attackers": int(attackers),
        "indexing": indexing,
        "lower_curve": lo.tolist(),
        "upper_curve": hi.tolist(),
        "assumptions": {"assumption1": a.assumption1, "assumption2": a.assumption2},
        "params": params.to_dict(),
        "version": __version__,
    }


def abstract_run(
    params: GameParams,
    trials: int = 100,
    attackers: int = 200,
    seed: int = 0,
    *,
    progress: bool = False,
    chunk: int = 25,
) -> MonteCarloResult:
    """Abstract Monte-Carlo of Algorithm 1 (:func:`cone_env.theory.abstract_monte_carlo`) in
    chunks of trials, for a progress bar; trial t uses ``SeedSequence(seed).spawn(T)[t]``
    whatever the chunking, so the result equals one call with all trials."""
    if trials < 1 or attackers < 1:
        raise ValueError("trials and attackers must be >= 1")
    # (T, N) arrays, no dynamics (dt plays no part): the engagements' limit only
    check_size(params.replace(num_attackers=int(attackers)), int(trials), steps=False)
    seeds = np.random.SeedSequence(seed).spawn(trials)
    parts: list[MonteCarloResult] = []
    with progress_bar(trials, "abstract Monte-Carlo", "trial", progress, leave=False) as bar:
        for i in range(0, trials, chunk):
            part = seeds[i : i + chunk]
            parts.append(abstract_monte_carlo(params, len(part), attackers, part))
            bar.update(len(part))
    caps = np.concatenate([p.captures for p in parts])
    curve = np.concatenate([p.curve for p in parts])
    percent = curve[:, -1]
    mean = float(percent.mean())
    half = 1.96 * float(percent.std(ddof=1)) / math.sqrt(trials) if trials > 1 else 0.0
    return MonteCarloResult(
        caps,
        curve,
        percent,
        mean,
        (mean - half, mean + half),
        sum(p.forced for p in parts),
        np.concatenate([p.final_positions for p in parts]),
    )


def abstract_to_dict(
    mc: MonteCarloResult, params: GameParams, seed: int, wall_s: float
) -> dict[str, Any]:
    """The keys of ``cone-eval run`` that apply to Algorithm 1 (every non-capture is a breach;
    no steps are simulated, so no ``env_steps``). The CI is that of ``run``
    (:func:`~cone_env.evaluate.capture_ci95`; None with one trial)."""
    mean, (lo, hi) = capture_ci95(mc.percent, mc.captures.shape[1])
    caps = int(mc.captures.sum())
    return {
        "capture_pct_mean": mean,
        "capture_pct_ci95": None if math.isnan(lo) else [lo, hi],
        "capture_pct_ci95_method": CI_METHOD,
        "captures": caps,
        "breaches": int(mc.captures.size - caps),
        "evasions": 0,
        "timeouts": 0,
        "per_trial_capture_pct": mc.percent.tolist(),
        "curve_mean": mc.curve.mean(axis=0).tolist(),
        "forced": int(mc.forced),
        "params": params.to_dict(),
        "seed": seed,
        "trials": int(mc.captures.shape[0]),
        "attackers": int(mc.captures.shape[1]),
        "wall_s": wall_s,
        "version": __version__,
    }


def params_at_angle(base: GameParams, phi_deg: float, **overrides: float) -> GameParams:
    """``base`` with half-angle ``phi_deg`` degrees (exactly ``base.phi`` when they agree)."""
    phi = math.radians(phi_deg)
    if math.isclose(phi, base.phi, rel_tol=0.0, abs_tol=1e-12):
        phi = base.phi
    return base.replace(phi=phi, **overrides)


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


# ---------------------------------------------------------------------------- driver
@dataclass
class PaperRun:
    """Outcome of :func:`run_paper`: the JSON ``summary`` and the raw results for figures."""

    summary: dict[str, Any]
    full: dict[str, EvalResult]
    """Full-dynamics runs by name (``main``, ``sweep/<set>/<deg>``, ``pair/<key>``, ``half``)."""
    abstract: dict[str, MonteCarloResult]
    """Abstract Monte-Carlo runs by name (``main``, ``sweep/<set>/<deg>``)."""
    params: GameParams


Job = tuple[str, str, str, GameParams]


def _plan(
    base: GameParams, angles: Sequence[float], convergence: bool
) -> tuple[dict[str, Job], dict[str, Job]]:
    """Name -> job (kind, defender, attacker, params) for every run of :func:`run_paper`."""
    full: dict[str, Job] = {"main": ("full", "analytic", "analytic", base)}
    abstract: dict[str, Job] = {"main": ("abstract", "", "", base)}
    for s in ANGLE_SETS:
        for deg in angles:
            p = params_at_angle(base, deg, **s.overrides)
            full[f"sweep/{s.key}/{deg:g}"] = ("full", "analytic", "analytic", p)
            abstract[f"sweep/{s.key}/{deg:g}"] = ("abstract", "", "", p)
    for key, d, a, _ in PAIRINGS:
        full[f"pair/{key}"] = ("full", d, a, base)
    if convergence:
        half = base.replace(dt=base.dt / 2, capture_radius=base.capture_radius / 2)
        full["half"] = ("full", "analytic", "analytic", half)
    return full, abstract


def run_paper(
    *,
    trials: int = 100,
    attackers: int = 200,
    seed: int = 0,
    angles_deg: Sequence[float] = PAPER_ANGLES_DEG,
    convergence: bool = True,
    params: GameParams | None = None,
    progress: bool = False,
    command: str | None = None,
    on_run: Callable[[str, float], None] | None = None,
    workers: int | str = 1,
    ray: bool = False,
) -> PaperRun:
    """Run every experiment of section Simulation Results (see the module docstring).

    Identical jobs run once (e.g. Phi = 60° of the base set is experiment 2). ``progress``:
    one overall tqdm bar over the runs plus a bar per run. ``on_run(name, wall_s)`` is
    called after each run. ``workers``: processes per full-dynamics run (see
    :func:`~cone_env.evaluate.evaluate`). ``ray``: every run is a Ray task of one CPU
    (:func:`cone_env.sweep.map_unordered`, in a :func:`cone_env.sweep.ray_session` the caller
    opened), computed by the same calls with ``workers=1``: the same numbers, bit for bit;
    the summary then says so under ``ray``.
    """
    if trials < 1 or attackers < 1:
        raise ValueError("trials and attackers must be >= 1")
    angles = [float(a) for a in angles_deg]
    if not angles:
        raise ValueError("angles_deg must not be empty")
    for a in angles:
        if not 0.0 < a < 180.0:
            raise ValueError(f"angles must lie in (0, 180) degrees, got {a:g}")
    base = (params or GameParams()).replace(num_attackers=attackers)
    full_plan, abs_plan = _plan(base, angles, convergence)
    for job in {*full_plan.values(), *abs_plan.values()}:  # every run's size, before any runs
        check_size(job[3], trials, steps=job[0] == "full")
    cache: dict[Job, Any] = {}
    walls: dict[Job, float] = {}
    jobs = list(dict.fromkeys([*full_plan.values(), *abs_plan.values()]))
    t_start = time.perf_counter()
    if ray:
        _run_on_ray(jobs, trials, attackers, seed, cache, walls, progress, on_run)
    else:
        with progress_bar(len(jobs), "cone-eval paper", "run", progress) as bar:
            for job in jobs:
                kind, d, a, p = job
                bar.set_postfix_str(
                    f"{d} vs {a}, Φ={math.degrees(p.phi):g}°, ρA={p.rho_a:g}, ν={p.nu:g}, "
                    f"dt={p.dt:g}"
                    if kind == "full"
                    else f"abstract, Φ={math.degrees(p.phi):g}°, ρA={p.rho_a:g}, ν={p.nu:g}"
                )
                t0 = time.perf_counter()
                if kind == "full":
                    cache[job] = evaluate(
                        d, a, p, trials=trials, seed=seed, progress=progress, workers=workers
                    )
                else:
                    cache[job] = abstract_run(p, trials, attackers, seed, progress=progress)
                walls[job] = time.perf_counter() - t0
                if on_run is not None:
                    on_run(f"{kind}: {d} vs {a} [{p.short()}]", walls[job])
                bar.update(1)
    total_wall = time.perf_counter() - t_start

    full = {name: cache[job] for name, job in full_plan.items()}
    abstract = {name: cache[job] for name, job in abs_plan.items()}

    def adict(name: str) -> dict[str, Any]:
        job = abs_plan[name]
        return abstract_to_dict(abstract[name], job[3], seed, walls[job])

    main = full["main"]
    summary: dict[str, Any] = {
        "version": __version__,
        "command": command,
        "seed": seed,
        "trials": trials,
        "attackers": attackers,
        "angles_deg": angles,
        "params": base.to_dict(),
        "paper": dict(PAPER_NUMBERS),
        "theory": {**theory_bounds(base, attackers), "abstract": adict("main")},
        "full_dynamics": {**main.to_dict(), "diagnostics": diagnostics(main)},
    }
    sets = []
    for s in ANGLE_SETS:
        rows_f, rows_a = [], []
        for deg in angles:
            name = f"sweep/{s.key}/{deg:g}"
            rows_f.append({"phi_deg": deg, **full[name].to_dict()})
            rows_a.append({"phi_deg": deg, **adict(name)})
        sets.append(
            {
                "key": s.key,
                "label": s.label,
                "overrides": dict(s.overrides),
                "full": rows_f,
                "abstract": rows_a,
            }
        )
    summary["angle_sweep"] = {"angles_deg": angles, "sets": sets}
    pairings = []
    for key, _d, _a, label in PAIRINGS:
        r = full[f"pair/{key}"]
        entry = {"key": key, "label": label, **r.to_dict()}
        if "defender" in r.policy_logs:
            entry["diagnostics"] = diagnostics(r)
        pairings.append(entry)
    summary["algo_compare"] = {"pairings": pairings}
    if convergence:
        half = full["half"]
        dm, (dlo, dhi) = mean_ci95(half.per_trial_capture_pct - main.per_trial_capture_pct)
        summary["convergence"] = {
            "default": {"dt": main.params.dt, "capture_radius": main.params.capture_radius}
            | main.to_dict(),
            "half": {"dt": half.params.dt, "capture_radius": half.params.capture_radius}
            | half.to_dict(),
            "half_diagnostics": diagnostics(half),
            "difference": {"mean": dm, "ci95": [dlo, dhi], "paired": True},
            "tolerance_pp": CONVERGENCE_TOL_PP,
        }
    else:
        summary["convergence"] = None
    summary["runs"] = [
        {
            "kind": job[0],
            "defender": job[1] or None,
            "attacker": job[2] or None,
            "params": job[3].short()
            + (
                f", dt={job[3].dt:g}, capture_radius={job[3].capture_radius:g}"
                if job[0] == "full"
                else ""
            ),
            "wall_s": walls[job],
            "env_steps": cache[job].env_steps if job[0] == "full" else None,
        }
        for job in jobs
    ]
    summary["wall_s"] = total_wall
    if ray:
        from cone_env.sweep import ray_info

        summary["ray"] = ray_info()
    summary["numbers"] = paper_numbers(summary)
    summary["claims"] = paper_claims(summary)
    return PaperRun(summary=summary, full=full, abstract=abstract, params=base)


def _run_job(job: Job, trials: int, attackers: int, seed: int) -> tuple[Any, float]:
    """One run of :func:`run_paper` as a Ray task: the calls of its loop, one process."""
    kind, d, a, p = job
    t0 = time.perf_counter()
    if kind == "full":
        res: Any = evaluate(d, a, p, trials=trials, seed=seed, progress=False, workers=1)
    else:
        res = abstract_run(p, trials, attackers, seed, progress=False)
    return res, time.perf_counter() - t0


def _run_on_ray(
    jobs: list[Job],
    trials: int,
    attackers: int,
    seed: int,
    cache: dict[Job, Any],
    walls: dict[Job, float],
    progress: bool,
    on_run: Callable[[str, float], None] | None,
) -> None:
    """Every job of :func:`run_paper` as a Ray task, into ``cache`` and ``walls`` (each run's
    own wall time, measured in its task) as they finish."""
    from cone_env.sweep import map_unordered

    calls = [(job, trials, attackers, seed) for job in jobs]
    with progress_bar(len(jobs), "cone-eval paper (Ray)", "run", progress) as bar:
        for i, value, err in map_unordered(_run_job, calls, use_ray=True):
            kind, d, a, p = jobs[i]
            if err is not None:
                raise RuntimeError(f"run {kind}: {d} vs {a} [{p.short()}] failed: {err}")
            cache[jobs[i]], walls[jobs[i]] = value
            if on_run is not None:
                on_run(f"{kind}: {d} vs {a} [{p.short()}]", walls[jobs[i]])
            bar.update(1)


# ---------------------------------------------------------------------------- report
def _f(x: float | None, spec: str = ".2f") -> str:
    return "–" if x is None else format(x, spec)


def _ci(ci: Sequence[float] | None) -> str:
    return "" if ci is None else f" [{ci[0]:.2f}, {ci[1]:.2f}]"


def _row(*cells: str) -> str:
    return "| " + " | ".join(cells) + " |"


def _verdict(h: bool | None) -> str:
    return "not tested" if h is None else ("**holds**" if h else "**does not hold**")


def report_markdown(summary: dict[str, Any]) -> str:
    """``REPORT.md`` of ``cone-eval paper``: paper vs ours, the claims with verdicts, every
    experiment's table, the diagnostics, wall times and the command."""
    s = summary
    out: list[str] = []
    w = out.append
    w("# cone-eval paper: the paper's experiments, theory and full dynamics\n")
    w(f"Command: `{s['command'] or 'cone-eval paper'}`  ")
    w(
        f"cone-env {s['version']}; {s['trials']} trials × {s['attackers']} arrivals per run, "
        f"seed {s['seed']} (every run uses the same per-trial seeds, hence the same arrival "
        f"angles); total wall time {s['wall_s']:.1f} s, "
        + (
            f"every run a Ray task of one process ({s['ray']['cpus']} CPUs, "
            f"{s['ray']['nodes']} node(s)).  "
            if s.get("ray")
            else f"full-dynamics runs on {s['full_dynamics'].get('workers', 1)} process(es) "
            "each.  "
        )
    )
    p = GameParams.from_dict(s["params"])
    w(f"Base parameters: {p.short()}, dt={p.dt:g}, capture_radius={p.capture_radius:g}.")
    if s["trials"] != 100 or s["attackers"] != 200:
        w(
            "\n> The paper's numbers are for 100 trials × 200 arrivals; this run used other "
            "sizes, so its differences are not a reproduction check."
        )
    w("\n## Paper vs ours\n")
    w("| quantity | paper | ours (95% CI) | ours − paper |")
    w("| --- | ---: | ---: | ---: |")
    for r in s["numbers"]:
        fmt = ".4f" if r["quantity"].startswith(("p*", "q*")) else ".2f"
        w(
            _row(
                r["quantity"],
                _f(r["paper"], fmt),
                _f(r["ours"], fmt) + _ci(r["ours_ci95"]),
                _f(r["diff"], "+" + fmt),
            )
        )
    w("\n## The paper's qualitative claims, decided from the numbers\n")
    w("| where | claim | verdict | rule | evidence |")
    w("| --- | --- | --- | --- | --- |")
    for c in s["claims"]:
        w(_row(c["where"], c["claim"], _verdict(c["holds"]), c["rule"], c["evidence"]))

    fd = s["full_dynamics"]
    th = s["theory"]
    w("\n## Experiment 1: theory (Fig. capture_distribution, engagementset, capture_percentage)\n")
    w(
        _row(
            "p*",
            "q*",
            "lower at N",
            "upper at N",
            "stationary lower",
            "stationary upper",
            "abstract MC (95% CI)",
        )
    )
    w("| ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    ab = th["abstract"]
    w(
        _row(
            f"{th['p_star']:.4f}",
            f"{th['q_star']:.4f}",
            f"{th['lower_pct']:.2f}",
            f"{th['upper_pct']:.2f}",
            f"{th['stationary_lower_pct']:.2f}",
            f"{th['stationary_upper_pct']:.2f}",
            f"{ab['capture_pct_mean']:.2f}{_ci(ab['capture_pct_ci95'])}",
        )
    )
    w("\n## Experiment 2: full dynamics, analytic vs analytic (Fig. capture_percentage)\n")
    w(
        f"Mean capture percentage after {s['attackers']} arrivals: "
        f"**{fd['capture_pct_mean']:.2f}%**{_ci(fd['capture_pct_ci95'])}; paper (Monte-Carlo) "
        f"{s['paper']['mc_mean_pct']:.2f}, our abstract Monte-Carlo {ab['capture_pct_mean']:.2f}. "
        f"Outcomes: {fd['captures']} captures, {fd['breaches']} breaches, {fd['evasions']} "
        f"evasions, {fd['timeouts']} timeouts; {fd['env_steps']:,} steps in {fd['wall_s']:.1f} s.\n"
    )
    w("Diagnostics (`cone_env.evaluate.diagnostics`):\n")
    w("| diagnostic | value |")
    w("| --- | --- |")
    for k, v in _flatten(fd["diagnostics"]):
        w(f"| {k} | {_fmt_any(v)} |")

    sw = s.get("angle_sweep")
    if sw:
        w("\n## Experiment 3: capture percentage against Φ (Fig. angle_variation)\n")
        head = " | ".join(f"{st['label']}: full (95% CI) | abstract" for st in sw["sets"])
        w(f"| Φ [°] | {head} |")
        w("| ---: |" + " ---: | ---: |" * len(sw["sets"]))
        for i, deg in enumerate(sw["angles_deg"]):
            cells = []
            for st in sw["sets"]:
                f_, a_ = st["full"][i], st["abstract"][i]
                cells.append(
                    f"{f_['capture_pct_mean']:.2f}{_ci(f_['capture_pct_ci95'])} | "
                    f"{a_['capture_pct_mean']:.2f}"
                )
            w(f"| {deg:g} | " + " | ".join(cells) + " |")
    comp = s.get("algo_compare")
    if comp:
        w("\n## Experiment 4: algorithm comparison (Fig. algo_compare)\n")
        w(
            _row(
                "defender – attacker",
                "capture % (95% CI)",
                "captures",
                "breaches",
                "evasions",
                "timeouts",
                "wall [s]",
            )
        )
        w("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
        for r in comp["pairings"]:
            w(
                _row(
                    f"{r['label']} ({r['defender']} vs {r['attacker']})",
                    f"{r['capture_pct_mean']:.2f}{_ci(r['capture_pct_ci95'])}",
                    *(str(r[k]) for k in ("captures", "breaches", "evasions", "timeouts")),
                    f"{r['wall_s']:.1f}",
                )
            )
    conv = s.get("convergence")
    w("\n## Experiment 5: step-size convergence\n")
    if conv:
        w("| run | dt | capture_radius | capture % (95% CI) | env steps | wall [s] |")
        w("| --- | ---: | ---: | ---: | ---: | ---: |")
        for name in ("default", "half"):
            r = conv[name]
            w(
                f"| {name} | {r['dt']:g} | {r['capture_radius']:g} | {r['capture_pct_mean']:.2f}"
                f"{_ci(r['capture_pct_ci95'])} | {r['env_steps']:,} | {r['wall_s']:.1f} |"
            )
        d = conv["difference"]
        w(
            f"\nPaired difference (half − default, same seeds): **{d['mean']:+.3f}** pp "
            f"[{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}]; tolerance ±{conv['tolerance_pp']:g} pp."
        )
    else:
        w("Skipped (`--skip-convergence`).")
    w("\n## Wall times\n")
    w("| run | parameters | wall [s] | env steps |")
    w("| --- | --- | ---: | ---: |")
    for r in s["runs"]:
        who = (
            f"{r['defender']} vs {r['attacker']}"
            if r["kind"] == "full"
            else "abstract (Algorithm 1)"
        )
        steps = "–" if r["env_steps"] is None else f"{r['env_steps']:,}"
        w(f"| {who} | {r['params']} | {r['wall_s']:.2f} | {steps} |")
    figs = s.get("figures") or []
    if figs:
        w("\n## Figures\n")
        for f in figs:
            w(f"### {f}\n\n![{f}]({f})\n")
    return "\n".join(out) + "\n"


def _flatten(d: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    for k, v in d.items():
        if isinstance(v, dict):
            out.extend(_flatten(v, f"{prefix}{k}."))
        else:
            out.append((f"{prefix}{k}", v))
    return out


def _fmt_any(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)
