"""When and where attackers arrive: the game options' draws (docs/variants.md), from a
game's own generator. The paper's game draws its entry angles uniformly on
``[-phi, phi]`` and has sequential arrivals."""

from __future__ import annotations

import numpy as np

from cone_env.params import GameParams

__all__ = ["arrival_steps", "entry_angles"]


def entry_angles(params: GameParams, rng: np.random.Generator) -> np.ndarray:
    """One episode's ``num_attackers`` entry angles in ``[-phi, phi]``, drawn from ``rng``
    by ``params.entry_angle`` (the paper's uniform draw is one ``uniform`` call)."""
    p, n = params, params.num_attackers
    if p.entry_angle == "uniform":
        return rng.uniform(-p.phi, p.phi, n)
    if p.entry_angle == "vonmises":
        # truncated to the cone by rejection: draws continue until n fall inside
        out = np.empty(n)
        got = 0
        while got < n:
            x = rng.vonmises(p.entry_mean, p.entry_concentration, max(2 * (n - got), 16))
            x = x[np.abs(x) <= p.phi][: n - got]
            out[got : got + x.size] = x
            got += x.size
        return out
    w = np.asarray(p.entry_weights)
    k = w.size
    width = 2.0 * p.phi / k
    bins = rng.choice(k, n, p=w / w.sum())
    return np.minimum(-p.phi + (bins + rng.uniform(0.0, 1.0, n)) * width, p.phi)


def arrival_steps(params: GameParams, rng: np.random.Generator) -> np.ndarray:
    """The episode step at which each attacker is due (wave ``j // arrivals_at_once``),
    or all -1 for sequential arrivals (the next wave when the field is empty). A wave
    due at time T arrives at the end of the first step that reaches T; Poisson gaps
    are drawn from ``rng``, after the entry angles."""
    p, n, k = params, params.num_attackers, params.arrivals_at_once
    if p.arrival_times == "sequential":
        return np.full(n, -1, dtype=np.int64)
    waves = -(-n // k)
    if p.arrival_times == "periodic":
        times = np.arange(waves) * p.period
    else:
        times = np.concatenate(([0.0], np.cumsum(rng.exponential(1.0 / p.arrival_rate, waves - 1))))
    # (a step count past 2**62 is never reached: the episode would take centuries)
    steps = np.minimum(np.ceil(times / p.dt - 1e-9), 2.0**62).astype(np.int64)
    return np.repeat(steps, k)[:n]
