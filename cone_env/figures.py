"""Figures of the paper's theory (matplotlib, imported lazily, Agg backend, headless).

Each ``fig_xxx(params, ..., path=None)`` returns a matplotlib ``Figure`` and writes a PNG
when ``path`` is given.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from cone_env.params import GameParams

__all__ = ["fig_capture_distribution", "fig_capture_percentage", "fig_engagement_set"]


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: str | Path | None) -> None:
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=150, bbox_inches="tight")


def _arc(ax: Any, radius: float, phi: float, centre: np.ndarray | None = None, **kw: Any) -> None:
    s = np.linspace(-phi, phi, 300)
    c = np.zeros(2) if centre is None else centre
    ax.plot(c[0] + radius * np.cos(s), c[1] + radius * np.sin(s), **kw)


def _walls(ax: Any, params: GameParams, **kw: Any) -> None:
    for sg in (1.0, -1.0):
        ax.plot(
            [0, params.r_out * math.cos(sg * params.phi)],
            [0, params.r_out * math.sin(sg * params.phi)],
            **kw,
        )


def fig_capture_distribution(
    params: GameParams,
    *,
    resolution: int = 500,
    engagement: str = "tangent",
    lemma3: str = "exact",
    path: str | Path | None = None,
) -> Any:
    """Heat map of P(x) over R_E (Fig. capture_distribution) with the target, the TSR
    boundary and the capture cone drawn, plus the p* corners and the x* point."""
    from cone_env.theory import capture_probability, q_star_point

    plt = _plt()
    R, phi = params.r_out, params.phi
    xs = np.linspace(min(0.0, R * math.cos(phi)) - 0.3, R + 0.3, resolution)
    ys = np.linspace(
        -R * (math.sin(phi) if phi < math.pi / 2 else 1.0) - 0.3,
        R * (math.sin(phi) if phi < math.pi / 2 else 1.0) + 0.3,
        resolution,
    )
    X, Y = np.meshgrid(xs, ys)
    pts = np.stack((X, Y), axis=-1)
    r = np.hypot(X, Y)
    inside = (r <= R) & (np.abs(np.arctan2(Y, X)) <= phi)
    P = np.full(X.shape, np.nan)
    P[inside] = capture_probability(params, pts[inside], engagement=engagement, lemma3=lemma3)
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    im = ax.pcolormesh(
        X,
        Y,
        np.ma.masked_invalid(P),
        cmap="copper",
        vmin=0.0,
        vmax=max(1.0, float(np.nanmax(P))),
        shading="auto",
    )
    fig.colorbar(im, ax=ax, label="capture probability P(x)", shrink=0.85)
    _walls(ax, params, color="k", lw=2.0)
    _arc(ax, R, phi, color="tab:orange", lw=2.0, label="TSR boundary")
    _arc(ax, params.r0, phi, color="limegreen", lw=2.0, label="target boundary")
    _arc(
        ax,
        params.capture_cone_radius,
        phi,
        color="deepskyblue",
        lw=1.6,
        ls="--",
        label=f"capture cone (r0 + 2γρA = {params.capture_cone_radius:.2f})",
    )
    corner = params.capture_cone_radius * np.array([math.cos(phi), math.sin(phi)])
    ax.plot(
        [corner[0], corner[0]],
        [corner[1], -corner[1]],
        "*",
        color="lime",
        ms=14,
        mec="k",
        label="p* corners",
    )
    xq, q = q_star_point(params, engagement=engagement, lemma3=lemma3)
    ax.plot(*xq, "*", color="cyan", ms=14, mec="k", label=f"x* (q* = {q:.3f})")
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(f"Capture distribution P(x)   [{params.short()}]", fontsize=10)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=3, fontsize=8)
    _save(fig, path)
    return fig


def fig_engagement_set(
    params: GameParams,
    *,
    tau: float | None = None,
    theta_a0: float = 0.0,
    path: str | Path | None = None,
) -> Any:
    """Engagement arcs on the attacker's sensing circle at time ``tau`` (Fig. engagementset):
    S_g (guaranteed guarding, eq. critical_theta/critical_theta') and S_c (guaranteed escape
    prevention, eq. critical_theta_guard/critical_theta_guard'), their intersection and the
    tangent engagement points; right panel: S_engage in the (tau, theta) plane."""
    from cone_env.theory import (
        engagement_configuration,
        escape_condition_exact,
        guard_condition_exact,
        tangent_theta,
    )

    plt = _plt()
    if tau is None:  # between tau1* and tau4*: both arcs are proper arcs
        lo, hi = max(params.tau1, params.tau3, 0.0), min(params.tau4, params.tau2)
        tau = 0.5 * (lo + hi)
    th = np.linspace(-math.pi, math.pi, 1441)
    tt = np.full_like(th, tau)
    g = guard_condition_exact(params, tt, th, theta_a0)
    e = escape_condition_exact(params, tt, th, theta_a0)
    xa, xd, _ = engagement_configuration(params, tt, th, theta_a0)
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13, 5.8), gridspec_kw={"width_ratios": [1.1, 1]})
    _walls(ax, params, color="k", lw=1.5)
    _arc(ax, params.r_out, params.phi, color="tab:orange", lw=1.5)
    _arc(ax, params.r0, params.phi, color="limegreen", lw=1.5)
    ax.plot(xd[:, 0], xd[:, 1], color="0.8", lw=1, label="attacker's sensing circle")
    for mask, col, lab, w in (
        (g, "tab:blue", "S_g (guarding)", 7),
        (e, "tab:red", "S_c (no escape)", 4),
        (g & e, "k", "S_g ∩ S_c", 1.5),
    ):
        seg = np.where(mask, 1.0, np.nan)
        ax.plot(xd[:, 0] * seg, xd[:, 1] * seg, color=col, lw=w, label=lab, solid_capstyle="butt")
    tht, ok = tangent_theta(params, tau)
    if ok:
        for sg in (1.0, -1.0):
            _, x_t, xc = engagement_configuration(params, tau, sg * tht, theta_a0)
            ax.plot(
                *x_t,
                "o",
                color="gold",
                mec="k",
                ms=8,
                zorder=5,
                label="tangent points" if sg > 0 else None,
            )
            _arc(ax, params.ac_radius, math.pi, centre=xc, color="tab:purple", lw=0.9, ls=":")
    ax.plot(*xa[0], "o", color="red", ms=8, zorder=6, label="attacker x_A(τ)")
    ax.set_aspect("equal")
    c = xa[0]
    span = params.rho_a + params.ac_radius * 2.2
    ax.set_xlim(c[0] - span, c[0] + span)
    ax.set_ylim(c[1] - span, c[1] + span)
    ax.set_title(
        f"Engagement arcs at τ = {tau:.2f} (θ_A0 = {theta_a0:.2f}); dotted: tangent ACs",
        fontsize=10,
    )
    ax.legend(fontsize=8, loc="upper left")
    # right: S_engage in (tau, theta)
    taus = np.linspace(0.0, params.rho_t / params.nu * 0.999, 400)
    T, TH = np.meshgrid(taus, th[::4], indexing="ij")
    G = guard_condition_exact(params, T, TH, theta_a0)
    E = escape_condition_exact(params, T, TH, theta_a0)
    img = np.where(G & E, 2, np.where(G, 1, np.where(E, 0.5, 0)))
    ax2.pcolormesh(T, TH, img, cmap="Greys", shading="auto", vmin=0, vmax=2.4)
    tht_all, ok_all = tangent_theta(params, taus)
    ax2.plot(taus[ok_all], tht_all[ok_all], color="gold", lw=2, label="tangent set ±θ_tan(τ)")
    ax2.plot(taus[ok_all], -tht_all[ok_all], color="gold", lw=2)
    for k, tv in enumerate((params.tau1, params.tau2, params.tau3, params.tau4), 1):
        if 0 <= tv <= taus[-1]:
            ax2.axvline(tv, color="tab:red", lw=0.8, ls="--")
            ax2.text(tv, -math.pi * 0.97, f" τ{k}*", ha="left", fontsize=9, color="tab:red")
    ax2.axvline(tau, color="tab:blue", lw=0.8)
    ax2.set_xlabel("τ")
    ax2.set_ylabel("relative engagement angle θ")
    ax2.set_title("S_engage (black); one condition only (grey)", fontsize=10)
    ax2.legend(fontsize=8, loc="upper right")
    _save(fig, path)
    return fig


def fig_capture_percentage(
    params: GameParams,
    *,
    n_trials: int = 100,
    n_arrivals: int = 200,
    seed: int = 0,
    indexing: str = "start",
    result: Any = None,
    path: str | Path | None = None,
) -> Any:
    """Capture percentage against arrivals for the abstract Monte-Carlo of Algorithm 1 (every
    trial faint grey, their mean bold) with the lower and upper Markov bounds
    (Fig. capture_percentage, eq. lowmarkovpercentage / highmarkovpercentage)."""
    from cone_env.theory import abstract_monte_carlo, markov_bound_curve, p_star, q_star

    plt = _plt()
    mc = result if result is not None else abstract_monte_carlo(params, n_trials, n_arrivals, seed)
    N = mc.curve.shape[1]
    n = np.arange(1, N + 1)
    lo = markov_bound_curve(p_star(params), N, indexing)
    hi = markov_bound_curve(q_star(params), N, indexing)
    fig, ax = plt.subplots(figsize=(8, 5))
    ax.plot(n, mc.curve.T, color="0.6", lw=0.5, alpha=0.25)
    ax.plot(
        n,
        mc.curve.mean(axis=0),
        color="magenta",
        lw=2.5,
        label=f"Monte-Carlo mean ({mc.curve.shape[0]} trials): {mc.mean:.2f}%",
    )
    ax.plot(
        n,
        lo,
        color="hotpink",
        lw=2,
        ls="--",
        label=f"lower bound (p* = {p_star(params):.3f}): {lo[-1]:.2f}%",
    )
    ax.plot(
        n,
        hi,
        color="teal",
        lw=2,
        ls="--",
        label=f"upper bound (q* = {q_star(params):.3f}): {hi[-1]:.2f}%",
    )
    ax.set_xlabel("number of arrivals N")
    ax.set_ylabel("capture percentage")
    ax.set_ylim(40, 100.5)
    ax.set_xlim(1, N)
    ax.grid(alpha=0.3)
    ax.set_title(f"Abstract Monte-Carlo of Algorithm 1   [{params.short()}]", fontsize=10)
    ax.legend(fontsize=9, loc="upper right")
    _save(fig, path)
    return fig
