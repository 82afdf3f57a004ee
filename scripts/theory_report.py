# ruff: noqa: E501  (markdown table rows)
"""Regenerate the numbers of docs/theory.md (the block between the GENERATED markers).

python scripts/theory_report.py                 # print the markdown
python scripts/theory_report.py --update docs/theory.md
"""

from __future__ import annotations

import argparse
import math
import re
from pathlib import Path

import numpy as np

from cone_env.params import GameParams
from cone_env.theory import (
    abstract_monte_carlo,
    approach_unsensed,
    engagement_configuration,
    escape_condition,
    escape_margin_exact,
    guard_condition,
    guard_margin_exact,
    markov_bound_curve,
    markov_stationary,
    p_star,
    q_star,
    stackelberg_full,
    stackelberg_simplified,
    theta_max_r,
)

PAPER = {"lower": 63.48, "upper": 80.96, "mc": 72.11}
BEGIN, END = "<!-- BEGIN GENERATED (scripts/theory_report.py) -->", "<!-- END GENERATED -->"


def _mc(p: GameParams, **kw: str):
    return abstract_monte_carlo(p, 100, 200, seed=0, **kw)


def report() -> str:
    p = GameParams()
    out: list[str] = []
    w = out.append
    ps, qs = p_star(p), q_star(p)
    lo = markov_bound_curve(ps, 200)[-1]
    hi = markov_bound_curve(qs, 200)[-1]
    mc = _mc(p)
    w(
        "Paper parameters (r0=6, rho_a=1, rho_t=8, nu=0.85, Phi=pi/3), default readings "
        "(engagement=tangent, lemma3=exact, indexing=start); Monte-Carlo: 100 trials x 200 "
        "arrivals, seed 0.\n"
    )
    w("| quantity | ours | paper | ours - paper |")
    w("| --- | ---: | ---: | ---: |")
    w(
        f"| theta_max(r0 + 2 gamma rho_a) [rad] | {float(theta_max_r(p, p.capture_cone_radius)):.4f} | - | - |"
    )
    w(
        f"| p* | {ps:.4f} | {2 - 100 / PAPER['lower']:.4f} (implied by 100/(2-p) = 63.48) | {ps - (2 - 100 / PAPER['lower']):+.4f} |"
    )
    w(
        f"| q* | {qs:.4f} | {2 - 100 / PAPER['upper']:.4f} (implied by 100/(2-q) = 80.96) | {qs - (2 - 100 / PAPER['upper']):+.4f} |"
    )
    pq_paper = (2 - 100 / PAPER["lower"]) / (2 - 100 / PAPER["upper"])
    w(f"| p* / q* | {ps / qs:.4f} | {pq_paper:.4f} (implied) | {ps / qs - pq_paper:+.4f} |")
    w(
        f"| lower bound, N = 200 [%] | {lo:.2f} | {PAPER['lower']:.2f} | {lo - PAPER['lower']:+.2f} |"
    )
    w(f"| lower bound, stationary 100/(2-p*) [%] | {markov_stationary(ps):.2f} | - | - |")
    w(
        f"| upper bound, N = 200 [%] | {hi:.2f} | {PAPER['upper']:.2f} | {hi - PAPER['upper']:+.2f} |"
    )
    w(f"| upper bound, stationary 100/(2-q*) [%] | {markov_stationary(qs):.2f} | - | - |")
    w(
        f"| abstract Monte-Carlo mean [%] (95% CI) | {mc.mean:.2f} ({mc.ci95[0]:.2f}, {mc.ci95[1]:.2f}) "
        f"| {PAPER['mc']:.2f} | {mc.mean - PAPER['mc']:+.2f} |"
    )
    w(
        f"| Monte-Carlo captures forced (grid miss) | {mc.forced} of {int(mc.captures.sum())} | - | - |"
    )
    w("")
    w("Readings (each row changes one option from the defaults):\n")
    w("| reading | p* | q* | lower N=200 | upper N=200 | MC mean (95% CI) |")
    w("| --- | ---: | ---: | ---: | ---: | ---: |")
    for label, kw, ind in (
        ("defaults", {}, "start"),
        ("indexing=end (eta_i at the end of game i)", {}, "end"),
        ("engagement=full (Lemma 3's S_engage)", {"engagement": "full"}, "start"),
        ("lemma3=paper (one-edge formula)", {"lemma3": "paper"}, "start"),
    ):
        a, b = p_star(p, **kw), q_star(p, **kw)
        m = _mc(p, **kw) if kw else mc
        w(
            f"| {label} | {a:.4f} | {b:.4f} | {markov_bound_curve(a, 200, ind)[-1]:.2f} "
            f"| {markov_bound_curve(b, 200, ind)[-1]:.2f} | {m.mean:.2f} ({m.ci95[0]:.2f}, {m.ci95[1]:.2f}) |"
        )
    w("")
    r = np.linspace(0.0, p.r_out, 1000)
    dfull = float(np.max(np.abs(theta_max_r(p, r, "full") - theta_max_r(p, r, "tangent"))))
    w(
        f"max |theta_max_full(r) - theta_max_tangent(r)| over r in [0, r0 + rho_t]: {dfull:.1e} rad.\n"
    )

    # closed forms: printed vs corrected, on random engagement configurations
    rng = np.random.default_rng(0)
    n = 200_000
    tau = rng.uniform(0.0, p.rho_t / p.nu, n)
    th = rng.uniform(-math.pi, math.pi, n)
    ta = rng.uniform(-p.phi, p.phi, n)
    _, _, xc = engagement_configuration(p, tau, th, ta)
    beyond = np.abs(np.arctan2(xc[:, 1], xc[:, 0])) > p.phi
    gx = guard_margin_exact(p, xc, p.ac_radius) >= 0
    ex = escape_margin_exact(p, xc, p.ac_radius) >= 0
    w(
        f"Closed forms vs the exact geometry on {n} random engagements (tau, theta, theta_a0), "
        f"{beyond.mean():.1%} with the AC centre beyond a wall; disagreement among those:\n"
    )
    w("| form | guard (eq. critical_theta') | escape (eq. critical_theta_guard') |")
    w("| --- | ---: | ---: |")
    for form in ("corrected", "paper", "inside"):
        g = guard_condition(p, tau, th, ta, form)
        e = escape_condition(p, tau, th, ta, form)
        w(
            f"| {form} | {np.mean(g[beyond] != gx[beyond]):.2%} | {np.mean(e[beyond] != ex[beyond]):.2%} |"
        )
    w("")

    # full vs simplified Stackelberg and the Lemma 2 premise, on Monte-Carlo states
    pos = mc.final_positions
    ta = rng.uniform(-p.phi, p.phi, pos.shape[0])
    simp = stackelberg_simplified(p, pos, ta)
    k = 30
    full = stackelberg_full(p, pos[:k], ta[:k])
    both = simp.capturable[:k] & full.capturable[:k]
    gain = full.value[:k][both] - simp.value[:k][both]
    w(
        f"eq. stackelberg (full set, 48x48 grid + tangent candidates) vs eq. stackelberg2 on {k} "
        f"Monte-Carlo states: capturable {int(full.capturable.sum())} vs {int(simp.capturable[:k].sum())}; "
        f"value gain mean {gain.mean():.4f}, max {gain.max():.4f}.\n"
    )
    c = simp.capturable
    uns = approach_unsensed(p, pos[c], ta[c], simp.tau[c], simp.theta[c])
    w(
        f"Straight constant-speed approach to the chosen tangent engagement stays unsensed "
        f"until tau (premise of Lemma 2, checked directly): {uns.mean():.1%} of {int(c.sum())} "
        "capturable Monte-Carlo states."
    )
    safe = stackelberg_simplified(p, pos, ta, unsensed=True)
    both = safe.capturable & c
    w(
        f"With `unsensed=True` (candidates restricted to such approaches): capturable "
        f"{int(safe.capturable.sum())} of {int(c.sum())}; value change on those "
        f"{float(np.mean(safe.value[both] - simp.value[both])):+.4f} on average.\n"
    )
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--update", type=Path, default=None, help="markdown file to rewrite in place")
    args = ap.parse_args()
    text = report()
    if args.update is None:
        print(text)
        return
    doc = args.update.read_text()
    block = f"{BEGIN}\n{text}\n{END}"
    if BEGIN not in doc:
        raise SystemExit(f"{args.update}: no '{BEGIN}' marker")
    doc = re.sub(re.escape(BEGIN) + ".*?" + re.escape(END), lambda _: block, doc, flags=re.S)
    args.update.write_text(doc)
    print(f"updated {args.update}")


if __name__ == "__main__":
    main()
