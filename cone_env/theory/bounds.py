"""p*, q*, the Markov-chain bounds on the capture percentage (Lemmas 4-5) and the abstract
Monte-Carlo of Algorithm 1 (label algo / euclid)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cone_env.arrivals import entry_angles
from cone_env.geometry import unit
from cone_env.params import GameParams
from cone_env.theory._util import as_array, check_choice
from cone_env.theory.capture import capture_point, capture_probability, p_model
from cone_env.theory.stackelberg import stackelberg_simplified

__all__ = [
    "INDEXINGS",
    "MonteCarloResult",
    "abstract_monte_carlo",
    "markov_bound_curve",
    "markov_stationary",
    "p_star",
    "q_star",
    "q_star_point",
    "simulate_two_state_chain",
]

INDEXINGS = ("start", "end")
"""Readings of eta_i in eq. lowmarkovpercentage: ``start`` (eta_i = state distribution when
game i starts, eta_1 = [1, 0]: the sum counts games 1..N, consistent with the proof's
E[w_{n+1}] = E[w_n] + p^T eta_n) and ``end`` (the printed "at the end of the i-th game",
eta_1 = [0, 1]: the sum then counts games 2..N+1)."""


def p_star(params: GameParams, **readings: str) -> float:
    """Lower bound p* = P((r0 + 2 gamma rho_a) u(±Phi)) at the capture cone's corner (Lemma 4)."""
    rad = min(params.capture_cone_radius, params.r_out)
    return float(capture_probability(params, rad * unit(params.phi), **readings))


def q_star_point(params: GameParams, **readings: str) -> tuple[np.ndarray, float]:
    """x* and q* = P(x*): capture point (eq. capture_point) of the AC centred at
    (r0 + gamma rho_a) u(0) with radius gamma rho_a (Lemma 5)."""
    centre = np.array([params.r0 + params.ac_radius, 0.0])
    pt, val = capture_point(params, centre, params.ac_radius, **readings)
    return pt, float(val)


def q_star(params: GameParams, **readings: str) -> float:
    """Upper bound q* = P(x*) (Lemma 5, the AC in the middle of the TSR)."""
    return q_star_point(params, **readings)[1]


def markov_bound_curve(p: float, n_max: int, indexing: str = "start") -> np.ndarray:
    """Percentage(N) bound for N = 1..n_max of the two-state chain with capture probability
    ``p`` in S2 (eq. lowmarkovpercentage with p = p*, eq. highmarkovpercentage with p = q*)."""
    check_choice("indexing", indexing, INDEXINGS)
    p = float(as_array("p", p))
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"p must lie in [0, 1], got {p}")
    if int(n_max) < 1:
        raise ValueError(f"n_max must be >= 1, got {n_max}")
    i = np.arange(int(n_max), dtype=np.float64)
    # eta_i(1) = x* + (x_1 - x*) (-(1 - p))^(i-1), x* = (1 - p) / (2 - p)
    x_star = (1.0 - p) / (2.0 - p)
    x1 = 1.0 if indexing == "start" else 0.0
    x = x_star + (x1 - x_star) * (-(1.0 - p)) ** i
    per_game = x + p * (1.0 - x)  # p^T eta_i with p = [1, p]
    return 100.0 * np.cumsum(per_game) / (i + 1.0)


def markov_stationary(p: float) -> float:
    """Stationary capture percentage 100 / (2 - p) of the two-state chain (Lemmas 4-5, N -> inf)."""
    return 100.0 / (2.0 - float(p))


def simulate_two_state_chain(
    p: float, n_max: int, n_runs: int, seed: int = 0, indexing: str = "start"
) -> np.ndarray:
    """Monte-Carlo of the two-state chain (S1 centre: capture w.p. 1 -> S2; S2: capture w.p.
    ``p`` and stay, else restart to S1): mean capture percentage after each arrival (n_max,)."""
    check_choice("indexing", indexing, INDEXINGS)
    rng = np.random.default_rng(seed)
    state2 = np.full(n_runs, indexing == "end")
    caps = np.zeros(n_runs)
    out = np.empty(n_max)
    for n in range(n_max):
        u = rng.random(n_runs)
        cap = ~state2 | (u < p)
        caps += cap
        state2 = cap
        out[n] = 100.0 * caps.mean() / (n + 1)
    return out


# --------------------------------------------------------------------------- Algorithm 1
@dataclass(frozen=True)
class MonteCarloResult:
    """Abstract Monte-Carlo of Algorithm 1."""

    captures: np.ndarray
    """(T, N) bool: arrival n of trial t was captured."""
    curve: np.ndarray
    """(T, N) capture percentage after each arrival."""
    percent: np.ndarray
    """(T,) final capture percentage of each trial."""
    mean: float
    ci95: tuple[float, float]
    """Normal-approximation 95% confidence interval of the mean over trials."""
    forced: int
    """Captures where the theta_max(r) test said capturable but no tangent candidate on the
    grid was reachable; the least-infeasible candidate was used (grid resolution)."""
    final_positions: np.ndarray
    """(T, 2) defender positions after the last arrival."""


def _trial_seeds(seed: int | np.random.SeedSequence | Sequence[np.random.SeedSequence], n: int):
    if isinstance(seed, Sequence) and not isinstance(seed, (str, bytes)):
        seeds = list(seed)
        if len(seeds) != n:
            raise ValueError(f"seed: {len(seeds)} seed sequences for {n} trials")
        return seeds
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return ss.spawn(n)


def abstract_monte_carlo(
    params: GameParams,
    n_trials: int = 100,
    n_arrivals: int = 200,
    seed: int | np.random.SeedSequence | Sequence[np.random.SeedSequence] = 0,
    *,
    engagement: str = "tangent",
    lemma3: str = "exact",
    nonconvex: str = "paper",
    n_candidates: int = 256,
) -> MonteCarloResult:
    """Algorithm 1 (label algo/euclid) without dynamics: capture iff |theta_d0 - theta_a0| <=
    theta_max(r) (Lemma 3 half-width, so always at the centre under Assumption 2), the defender
    then sits at the capture point of its Stackelberg engagement (eq. stackelberg2 +
    eq. capture_point); a breach restarts it at the centre. Trial t draws its N arrival angles
    from ``default_rng(SeedSequence(seed).spawn(T)[t])`` (or from ``seed[t]`` when a sequence
    of SeedSequences is given), so a batch equals the single runs; by ``params.entry_angle``
    (uniform on [-phi, phi] by default). The arrival-time options have no abstract
    counterpart: Algorithm 1 carries only the defender's position between arrivals, and the
    time it has between them depends on how long each engagement took."""
    if int(n_trials) < 1 or int(n_arrivals) < 1:
        raise ValueError("n_trials and n_arrivals must be >= 1")
    T, N = int(n_trials), int(n_arrivals)
    seeds = _trial_seeds(seed, T)
    # (the game's entry-angle draw: uniform, as the paper's, unless params say otherwise)
    one = params.replace(num_attackers=N)
    arrivals = np.stack([entry_angles(one, np.random.default_rng(s)) for s in seeds])
    model = p_model(params, engagement, lemma3, nonconvex)
    readings = {"engagement": engagement, "lemma3": lemma3, "nonconvex": nonconvex}
    xd = np.zeros((T, 2))
    captures = np.zeros((T, N), dtype=bool)
    forced = 0
    for n in range(N):
        ta = arrivals[:, n]
        r = np.sqrt(xd[:, 0] ** 2 + xd[:, 1] ** 2)
        th = np.arctan2(xd[:, 1], xd[:, 0])
        cap = np.abs(th - ta) <= model.half_width(r)
        if cap.any():
            res = stackelberg_simplified(
                params,
                xd[cap],
                ta[cap],
                n_candidates=n_candidates,
                refine=False,
                force=True,
                **readings,
            )
            ok = res.capturable | res.forced
            forced += int(res.forced.sum())
            idx = np.flatnonzero(cap)
            lost = idx[~ok]
            cap[lost] = False
            xd[idx[ok]] = res.capture_point[ok]
        xd[~cap] = 0.0
        captures[:, n] = cap
    curve = 100.0 * np.cumsum(captures, axis=1) / np.arange(1, N + 1)
    percent = curve[:, -1]
    mean = float(percent.mean())
    half = 1.96 * float(percent.std(ddof=1)) / math.sqrt(T) if T > 1 else 0.0
    return MonteCarloResult(
        captures, curve, percent, mean, (mean - half, mean + half), forced, xd.copy()
    )
