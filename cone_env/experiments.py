"""The paper's experiments (section Simulation Results), in theory and in full dynamics.

Pure functions: they return dicts (JSON-ready) and :class:`~cone_env.evaluate.EvalResult` /
:class:`~cone_env.theory.MonteCarloResult` objects and write nothing; ``cone-eval paper``
(:mod:`cone_env.cli`) draws the figures and writes ``summary.json`` and ``REPORT.md``.

Experiments of :func:`run_paper` (each ``trials`` x ``attackers``, one ``seed`` for all, so
every run sees the same arrival angles: common random numbers make comparisons sharper):

1. theory: p*, q*, the Markov bounds at N and stationary (Lemmas 4-5) and the abstract
   Monte-Carlo of Algorithm 1 (Fig. capture_distribution, engagementset, capture_percentage);
2. full dynamics, analytic vs analytic (Fig. capture_percentage, full-dynamics version) with
   :func:`cone_env.diagnostics.diagnostics`;
3. capture percentage against Phi for the paper's three parameter sets (Fig. angle_variation);
4. the four defender/attacker pairings of subsection "Algorithm Comparison" (Fig. algo_compare);
5. step-size convergence: experiment 2 again with ``dt`` and ``capture_radius`` halved.

Every qualitative claim of the paper is decided from the numbers by a stated rule
(:func:`cone_env.claims.paper_claims`); nothing in the report
(:func:`cone_env.report.report_markdown`) is typed in but the paper's own numbers. Both
are re-exported here.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cone_env import __version__
from cone_env._progress import progress_bar
from cone_env.claims import (
    CONVERGENCE_TOL_PP,
    PAPER_NUMBERS,
    claim_decreasing,
    claim_greater,
    compare_means,
    paper_claims,
    paper_numbers,
)
from cone_env.diagnostics import diagnostics
from cone_env.evaluate import EvalResult, check_size, evaluate
from cone_env.params import GameParams
from cone_env.report import report_markdown
from cone_env.stats import CI_METHOD, capture_ci95, mean_ci95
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

PAPER_ANGLES_DEG: tuple[float, ...] = (15.0, 30.0, 45.0, 60.0, 75.0, 90.0)
"""Default half-angles of the Phi sweep (Fig. angle_variation)."""

QUICK: dict[str, Any] = {"trials": 10, "attackers": 40, "angles_deg": (30.0, 60.0, 90.0)}
"""Sizes of ``cone-eval paper --quick`` (a smoke test, not a result)."""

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
    (:func:`~cone_env.stats.capture_ci95`; None with one trial)."""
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
    (:func:`cone_env.ray_tasks.map_unordered`, in a
    :func:`cone_env.ray_tasks.ray_session` the caller opened), computed by the same calls
    with ``workers=1``: the same numbers, bit for bit; the summary then says so under
    ``ray``.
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
        from cone_env.ray_tasks import ray_info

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
    from cone_env.ray_tasks import map_unordered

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
