"""The intervals of the project's figures: Student's t for means of trials
(:func:`mean_ci95`, :func:`t_quantile_975`) and the Wilson interval with a design
effect for capture percentages (:func:`capture_ci95`, :data:`CI_METHOD`)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["CI_METHOD", "capture_ci95", "mean_ci95", "t_quantile_975"]

# two-sided 95% Student-t quantiles for small samples; larger ones use a
# Cornish-Fisher expansion around the normal quantile (error < 1e-4 for df >= 10)
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262)


def t_quantile_975(df: int) -> float:
    """0.975 quantile of Student's t with ``df`` degrees of freedom."""
    if df < 1:
        raise ValueError(f"df must be >= 1, got {df}")
    if df <= len(_T975):
        return _T975[df - 1]
    z = 1.959963984540054
    return (
        z
        + (z**3 + z) / (4 * df)
        + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)
        + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * df**3)
    )


def mean_ci95(x: np.ndarray) -> tuple[float, tuple[float, float]]:
    """Mean and Student-t 95% confidence interval of the mean of ``x``."""
    x = np.asarray(x, dtype=np.float64)
    m = float(x.mean())
    if len(x) < 2:
        return m, (m, m)
    half = t_quantile_975(len(x) - 1) * float(x.std(ddof=1)) / math.sqrt(len(x))
    return m, (m - half, m + half)


CI_METHOD = "wilson-deff"
"""Name of the capture-percentage interval of :func:`capture_ci95` (``capture_pct_ci95_method``
in the JSON of ``cone-eval run`` and ``abstract``)."""


def capture_ci95(per_trial_pct: np.ndarray, attackers: int) -> tuple[float, tuple[float, float]]:
    """Mean of per-trial capture percentages and its 95% confidence interval, inside [0, 100].

    Method ``wilson-deff``: the Wilson score interval of the capture proportion p (the mean
    of the trials' capture fractions) with the effective sample size
    ``n_eff = p (1 - p) / v``, where ``v = s^2 / T`` is the between-trial variance of that
    mean (Kish's design effect), and the Student-t quantile with T - 1 degrees of freedom in
    place of z. Each trial is a cluster of ``attackers`` engagements that are not
    independent (the defender's position carries over), the trials are; this is the
    interval for a proportion from a clustered sample (Korn & Graubard 1998, Dean & Pagano
    2015). Unlike the Student-t interval of the mean, which it approaches for large
    ``n_eff`` (the same figures to about 0.01 point at 100 trials x 200 attackers), it
    stays within [0, 100] and has no zero width at a mean of 0 or 100.

    Where every trial has the same percentage the spread tells nothing, and the design effect
    is taken as 1 (``n_eff = T * attackers``: the binomial Wilson interval of all the
    engagements). With one trial the spread cannot be estimated: the interval is (nan, nan).
    """
    pct = np.asarray(per_trial_pct, dtype=np.float64)
    m = float(pct.mean())
    t_n = len(pct)
    if t_n < 2:
        return m, (math.nan, math.nan)
    p = min(max(m / 100.0, 0.0), 1.0)
    pq = p * (1.0 - p)
    var = float(np.var(pct / 100.0, ddof=1)) / t_n
    # equal values can leave a rounding-sized variance: test the spread itself
    n_eff = pq / var if np.ptp(pct) > 0.0 and pq > 0.0 and var > 0.0 else float(t_n * attackers)
    k = t_quantile_975(t_n - 1) ** 2 / n_eff  # z^2 / n of the Wilson formula
    centre = (p + k / 2.0) / (1.0 + k)
    half = math.sqrt(k * pq + k * k / 4.0) / (1.0 + k)
    # the Wilson interval holds p; exactly so at p = 0 or 1 (the sums above round)
    lo = 0.0 if p == 0.0 else min(max(centre - half, 0.0), p)
    hi = 1.0 if p == 1.0 else max(min(centre + half, 1.0), p)
    return m, (100.0 * lo, 100.0 * hi)
