"""The limit: a hand-written loop of the core's step, compiled with numba.

    python scripts/bench_numba.py [--quick]  # check it against the core, then time it

``--quick``: a short check and timing run (seconds; its figures are a smoke test).

Issue 7 asks how far the numpy core is from a compiled loop of the same game. This
module is that reference and nothing else: no part of the package uses it (one numpy
core serves everything). It follows ``BatchGame.step`` rule by rule, one game at a
time: commands of norm > 1 act as their unit direction; both players slide along the
walls (``slide_in_sector``: in a convex cone the nearest point of the sector; else the
first wall crossed, projection onto its ray, the rounded apex, a final projection into
the sector), the defender also along the outer arc; capture, breach and evasion are
swept over the step's segments, the earliest wins and a tie goes to capture; timeouts;
the next attacker appears on the outer arc. The arithmetic is written in the core's
order, so :func:`check` asks for the same bits.

Simplification for timing only: a finished game starts again from engagement 0 with
its entry angles (the core's benchmark draws new ones), which is rare and cheap.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from numba import njit

from cone_env.core import _UNIT2, EVENT_NAMES, BatchGame, trial_seeds
from cone_env.geometry import _EPS, _ON_WALL, APEX_RADIUS
from cone_env.params import GameParams

INF = math.inf


@njit(cache=True)
def _slide(
    px: float, py: float, qx: float, qy: float, c: float, s: float, apex: float, convex: bool
) -> tuple[float, float]:
    """slide_in_sector for one move (walls w0 = (c, s), w1 = (c, -s))."""
    if convex:  # the nearest point of the sector: the ray on q's side of the axis
        if s * qx - abs(c * qy) >= 0.0:
            return qx, qy
        wy = -s if qy < 0.0 else s
        sv = max(qx * c + qy * wy, 0.0)
        return sv * c, sv * wy
    sp0 = s * px - c * py
    sp1 = s * px + c * py
    sq0 = s * qx - c * qy
    sq1 = s * qx + c * qy
    if not ((sp0 >= -_ON_WALL and sq0 < 0.0) or (sp1 >= -_ON_WALL and sq1 < 0.0)):
        return qx, qy
    lam0 = INF
    lam1 = INF
    if sp0 >= -_ON_WALL and sq0 < min(sp0, 0.0):
        lam0 = max(sp0, 0.0) / (sp0 - sq0)
    if sp1 >= -_ON_WALL and sq1 < min(sp1, 0.0):
        lam1 = max(sp1, 0.0) / (sp1 - sq1)
    dx = qx - px
    dy = qy - py
    l0 = min(lam0, 1.0)
    l1 = min(lam1, 1.0)
    if not ((px + l0 * dx) * c + (py + l0 * dy) * s > apex):
        lam0 = INF
    if not ((px + l1 * dx) * c + (py + l1 * dy) * -s > apex):
        lam1 = INF
    if min(lam0, lam1) < INF:
        wy = -s if lam1 < lam0 else s
        sv = max(qx * c + qy * wy, 0.0)
        qx = sv * c
        qy = sv * wy
    # (a non-convex sector: the union of the two walls' inner half-planes)
    if max(s * qx - c * qy, s * qx + c * qy) < 0.0:  # the nearest point of the two wall rays
        s0 = max(qx * c + qy * s, 0.0)
        s1 = max(qx * c + qy * -s, 0.0)
        x0, y0, x1, y1 = s0 * c, s0 * s, s1 * c, s1 * -s
        d0 = (x0 - qx) * (x0 - qx) + (y0 - qy) * (y0 - qy)
        d1 = (x1 - qx) * (x1 - qx) + (y1 - qy) * (y1 - qy)
        if d1 < d0:
            return x1, y1
        return x0, y0
    return qx, qy


@njit(cache=True)
def _crossing(x0: float, y0: float, x1: float, y1: float, r2: float, sign: float) -> float:
    """geometry._crossing for one segment."""
    ex = x1 - x0
    ey = y1 - y0
    a = ex * ex + ey * ey
    b = x0 * ex + y0 * ey
    f0 = (x0 * x0 + y0 * y0) - r2
    disc = b * b - a * f0
    lam = (-b - sign * math.sqrt(max(disc, 0.0))) / max(a, _EPS)
    if sign * f0 <= 0.0:
        return 0.0
    if a > _EPS and disc >= 0.0 and lam >= 0.0 and lam <= 1.0:
        return lam
    return INF


@njit(cache=True)
def step_games(
    pos: np.ndarray,
    u: np.ndarray,
    spawn: np.ndarray,
    eng: np.ndarray,
    t_steps: np.ndarray,
    counts: np.ndarray,
    const: tuple,
) -> None:
    """One step of every game: ``pos`` (2, B, 2) and the per-game counters in place;
    ``u`` (2, B, 2) commands; ``spawn`` (B, n, 2) the arrival points."""
    dt, nu_dt, phi, c, s, apex, r_out, max_steps, rc2, r02, re2 = const
    convex = phi <= math.pi / 2
    n = spawn.shape[1]
    for i in range(pos.shape[1]):
        q = np.empty(4)
        for k in range(2):
            ux, uy = u[k, i, 0], u[k, i, 1]
            n2 = ux * ux + uy * uy
            if n2 > _UNIT2:
                r = math.sqrt(n2)
                ux, uy = ux / r, uy / r
            sp = dt if k == 0 else nu_dt
            qx, qy = _slide(
                pos[k, i, 0],
                pos[k, i, 1],
                pos[k, i, 0] + ux * sp,
                pos[k, i, 1] + uy * sp,
                c,
                s,
                apex,
                convex,
            )
            q[2 * k], q[2 * k + 1] = qx, qy
        r2 = q[0] * q[0] + q[1] * q[1]
        if r2 > r_out * r_out:
            f = r_out / math.sqrt(r2)
            q[0] *= f
            q[1] *= f
        xd0, yd0, xa0, ya0 = pos[0, i, 0], pos[0, i, 1], pos[1, i, 0], pos[1, i, 1]
        lam_c = _crossing(xa0 - xd0, ya0 - yd0, q[2] - q[0], q[3] - q[1], rc2, 1.0)
        lam_b = _crossing(xa0, ya0, q[2], q[3], r02, 1.0)
        lam_e = _crossing(xa0, ya0, q[2], q[3], re2, -1.0)
        lam = min(lam_b, lam_e)
        lam1 = min(lam, 1.0)
        cap = lam_c <= lam1
        t_steps[i] += 1
        ev = 0
        if cap:
            ev = 1
        elif lam <= 1.0:
            ev = 2 if lam_b <= lam_e else 3
        elif t_steps[i] >= max_steps:
            ev = 4
        pos[0, i, 0], pos[0, i, 1], pos[1, i, 0], pos[1, i, 1] = q[0], q[1], q[2], q[3]
        if ev:
            counts[i, ev] += 1
            eng[i] += 1
            if eng[i] >= n:  # (timing only: start the episode again)
                eng[i] = 0
                pos[0, i, 0], pos[0, i, 1] = 0.0, 0.0
            pos[1, i, 0], pos[1, i, 1] = spawn[i, eng[i], 0], spawn[i, eng[i], 1]
            t_steps[i] = 0


class NumbaGames:
    """The state of ``batch`` games for :func:`step_games`, started like a BatchGame."""

    def __init__(self, params: GameParams, batch: int, seed: int = 0) -> None:
        ref = BatchGame(params, batch)
        ref.reset(trial_seeds(seed, batch))
        self.pos = ref.pos.copy()
        # the entry points exactly as BatchGame.reset computes them
        th = ref.arrivals
        self.spawn = np.stack((params.r_out * np.cos(th), params.r_out * np.sin(th)), axis=-1)
        self.eng = np.zeros(batch, dtype=np.int64)
        self.t_steps = np.zeros(batch, dtype=np.int64)
        self.counts = np.zeros((batch, 5), dtype=np.int64)
        radii = (params.capture_radius, params.r0, params.r_out * (1 + 1e-12))
        self.const = (
            params.dt,
            params.nu * params.dt,
            params.phi,
            # numpy's cos and sin, as the core's (libm's may differ in the last bit)
            float(np.cos(params.phi)),
            float(np.sin(params.phi)),
            APEX_RADIUS * params.r_out,
            params.r_out,
            params.max_engagement_steps,
            *(r * r for r in radii),
        )

    def step(self, u_d: np.ndarray, u_a: np.ndarray) -> None:
        u = np.stack((u_d, u_a))
        step_games(self.pos, u, self.spawn, self.eng, self.t_steps, self.counts, self.const)


def check(
    params: GameParams, batch: int = 512, steps: int = 400, seed: int = 0
) -> tuple[float, np.ndarray]:
    """(max |difference| of positions between the numba loop and the core, outcome counts
    by ``Event`` code) over a run in which no game finishes; raises if the counts differ.
    A third of the games play random commands, a third a noisy chase (defender at the
    attacker, attacker at the target), a third a rush at the target against a random
    defender, so that every kind of outcome comes up."""
    params = params.replace(num_attackers=10_000)
    ref = BatchGame(params, batch)
    ref.reset(trial_seeds(seed, batch))
    nb = NumbaGames(params, batch, seed)
    rng = np.random.default_rng(seed + 1)
    chase = np.arange(batch) % 3 == 1
    rush = np.arange(batch) % 3 > 0
    worst = 0.0
    for _ in range(steps):
        u = rng.uniform(-1, 1, (2, batch, 2))
        d = ref.xa - ref.xd
        u[0, chase] = 0.5 * u[0, chase] + d[chase] / np.maximum(
            np.linalg.norm(d[chase], axis=1, keepdims=True), 1e-9
        )
        u[1, rush] = 0.5 * u[1, rush] - ref.xa[rush] / np.maximum(
            np.linalg.norm(ref.xa[rush], axis=1, keepdims=True), 1e-9
        )
        ref.step(u[0], u[1])
        nb.step(u[0], u[1])
        worst = max(worst, float(np.abs(ref.pos - nb.pos).max()))
    if not np.array_equal(ref.counts, nb.counts):
        raise AssertionError("numba loop and core disagree on the outcomes")
    return worst, ref.counts.sum(axis=0)


def rate(params: GameParams, batch: int, budget: float = 3e6) -> float:
    """Env-steps/s of the numba loop under the core benchmark's pre-sampled actions."""
    nb = NumbaGames(params, batch)
    acts = np.random.default_rng(1).uniform(-1, 1, (64, 2, batch, 2))
    nb.step(acts[0, 0], acts[0, 1])  # compile
    n = max(int(budget // batch), 50)
    t0 = time.perf_counter()
    for i in range(n):
        step_games(nb.pos, acts[i % 64], nb.spawn, nb.eng, nb.t_steps, nb.counts, nb.const)
    return n * batch / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--quick", action="store_true", help="a short run (a smoke test)")
    args = ap.parse_args(argv)
    # the quick run goes through the same check and timing with small batches
    batch, steps = (64, 250) if args.quick else (512, 400)
    batches, budget = ((1024,), 1e5) if args.quick else ((1024, 16384), 3e6)
    p = GameParams()
    for phi in (p.phi, 2.5):
        diff, counts = check(p.replace(phi=phi), batch, steps)
        ends = ", ".join(f"{EVENT_NAMES[e]} {int(counts[e])}" for e in range(1, len(counts)))
        print(f"phi={phi:.3f}: max |numba - core| position difference {diff:.3g} ({ends})")
    for b in batches:
        print(f"numba loop, batch {b}: {rate(p, b, budget):.3e} env-steps/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
