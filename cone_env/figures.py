"""Figures of the paper's theory (matplotlib, imported lazily, Agg backend, headless).

Each ``fig_xxx(params, ..., path=None)`` returns a matplotlib ``Figure`` and writes a PNG
when ``path`` is given.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cone_env.params import GameParams

__all__ = [
    "atomic_path",
    "close_figure",
    "fig_algo_compare",
    "fig_angle_variation",
    "fig_capture_distribution",
    "fig_capture_percentage",
    "fig_capture_percentage_full",
    "fig_convergence",
    "fig_engagement_set",
]


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (same suffix); on success it replaces
    ``path`` with ``os.replace``, on error it is removed: no half-written file is left."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it 0600; give the usual permissions
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _save(fig: Any, path: str | Path | None) -> None:
    if path is not None:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=150, bbox_inches="tight")


def close_figure(fig: Any) -> None:
    """Release a figure returned by one of the ``fig_xxx`` functions."""
    _plt().close(fig)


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


# --------------------------------------------------------------------- full dynamics
def _band(curves: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over trials of capture-percentage curves (trials x arrivals) and, per arrival
    count ``n``, the 95% interval of the report (:func:`cone_env.stats.capture_ci95`, the
    first ``n`` arrivals of each trial a cluster): the band ends at the printed interval."""
    from cone_env.stats import capture_ci95

    curves = np.asarray(curves, dtype=np.float64)
    m = curves.mean(axis=0)
    if curves.shape[0] < 2:
        return m, m, m
    ci = np.array([capture_ci95(curves[:, j], j + 1)[1] for j in range(curves.shape[1])])
    return m, ci[:, 0], ci[:, 1]


def _difference_band(diff: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over trials of paired differences of curves and its Student-t 95% band."""
    from cone_env.stats import t_quantile_975

    diff = np.asarray(diff, dtype=np.float64)
    m = diff.mean(axis=0)
    t_n = diff.shape[0]
    if t_n < 2:
        return m, m, m
    half = t_quantile_975(t_n - 1) * diff.std(axis=0, ddof=1) / math.sqrt(t_n)
    return m, m - half, m + half


def _final_ci(curves: np.ndarray) -> tuple[float, float, float]:
    """The final capture percentage and its interval, as the report prints them."""
    from cone_env.stats import capture_ci95

    c = np.asarray(curves)
    m, (lo, hi) = capture_ci95(c[:, -1], c.shape[1])
    return m, lo, hi


def _bounds(params: GameParams, n: int, indexing: str) -> tuple[np.ndarray, np.ndarray]:
    from cone_env.theory import markov_bound_curve, p_star, q_star

    return (
        markov_bound_curve(p_star(params), n, indexing),
        markov_bound_curve(q_star(params), n, indexing),
    )


def _integer_x(ax: Any) -> None:
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))


def _ylim_low(curves: np.ndarray, *extra: np.ndarray) -> float:
    skip = min(5, curves.shape[1] - 1)  # the first arrivals swing between 0 and 100
    low = min([float(np.min(curves[:, skip:]))] + [float(np.min(e)) for e in extra])
    return max(0.0, 10.0 * math.floor(low / 10.0) - 5.0)


def fig_capture_percentage_full(
    params: GameParams,
    curves: np.ndarray,
    *,
    abstract_mean: float | None = None,
    paper_mean: float | None = None,
    bounds: bool = True,
    indexing: str = "start",
    title: str | None = None,
    path: str | Path | None = None,
) -> Any:
    """Capture percentage against arrivals in full dynamics (Fig. capture_percentage, full-
    dynamics version): ``curves`` (T, N) from ``EvalResult.curve``, every trial faint grey,
    their mean bold magenta, the Markov bounds (eq. lowmarkovpercentage /
    highmarkovpercentage) and, as dotted levels, the abstract Monte-Carlo and paper means."""
    plt = _plt()
    curves = np.asarray(curves, dtype=np.float64)
    t_n, n_arr = curves.shape
    n = np.arange(1, n_arr + 1)
    m, lo_b, hi_b = _band(curves)
    fm, flo, fhi = _final_ci(curves)
    fig, ax = plt.subplots(figsize=(8, 5))
    ax.plot(n, curves.T, color="0.55", lw=0.5, alpha=min(0.5, 12.0 / t_n + 0.1))
    ax.fill_between(n, lo_b, hi_b, color="magenta", alpha=0.18, lw=0)
    ax.plot(
        n,
        m,
        color="magenta",
        lw=2.5,
        label=f"full-dynamics mean ({t_n} trials): {fm:.2f}% [95% CI {flo:.2f}, {fhi:.2f}]",
    )
    extra: list[np.ndarray] = []
    if bounds:
        lo, hi = _bounds(params, n_arr, indexing)
        extra = [lo]
        ax.plot(n, lo, color="hotpink", lw=2, ls="--", label=f"lower bound (p*): {lo[-1]:.2f}%")
        ax.plot(n, hi, color="teal", lw=2, ls="--", label=f"upper bound (q*): {hi[-1]:.2f}%")
    for value, colour, text in (
        (abstract_mean, "tab:purple", "abstract Monte-Carlo (Algorithm 1)"),
        (paper_mean, "k", "paper's Monte-Carlo"),
    ):
        if value is not None:
            ax.axhline(value, color=colour, lw=1.2, ls=":", label=f"{text}: {value:.2f}%")
            extra.append(np.array([value]))
    ax.set_xlabel("number of arrivals N")
    ax.set_ylabel("capture percentage")
    ax.set_ylim(_ylim_low(curves, *extra), 100.5)
    ax.set_xlim(1, max(n_arr, 2))
    _integer_x(ax)
    ax.grid(alpha=0.3)
    ax.set_title(title or f"Full dynamics, analytic vs analytic   [{params.short()}]", fontsize=10)
    ax.legend(fontsize=8.5, loc="lower right")
    _save(fig, path)
    return fig


_SERIES_COLOURS = ("goldenrod", "tab:blue", "tab:red", "tab:green", "tab:purple")


def fig_angle_variation(
    angles_deg: Sequence[float],
    series: Sequence[dict[str, Any]],
    *,
    title: str | None = None,
    path: str | Path | None = None,
) -> Any:
    """Capture percentage against the half-angle Phi (Fig. angle_variation). Each entry of
    ``series`` has ``label``, ``mean``, ``ci_low``, ``ci_high`` (full dynamics, one value per
    angle, drawn with 95% CI error bars) and optionally ``abstract`` (abstract Monte-Carlo
    means, dashed) and ``colour``; the paper draws the base set yellow, rho_a=0.9 blue and
    nu=0.8 red."""
    plt = _plt()
    x = np.asarray(angles_deg, dtype=np.float64)
    fig, ax = plt.subplots(figsize=(8, 5))
    k = len(series)
    width = 0.012 * (x.max() - x.min() if len(x) > 1 else 60.0)
    for i, s in enumerate(series):
        col = s.get("colour") or _SERIES_COLOURS[i % len(_SERIES_COLOURS)]
        m = np.asarray(s["mean"], dtype=np.float64)
        err = np.stack([m - np.asarray(s["ci_low"]), np.asarray(s["ci_high"]) - m])
        xs = x + (i - (k - 1) / 2) * width  # side by side, so the error bars stay legible
        ax.errorbar(
            xs,
            m,
            yerr=err,
            color=col,
            marker="o",
            ms=5,
            lw=2,
            capsize=4,
            label=f"{s['label']}: full dynamics (mean, 95% CI)",
        )
        if s.get("abstract") is not None:
            ax.plot(
                x,
                s["abstract"],
                color=col,
                ls="--",
                lw=1.2,
                marker="s",
                ms=4,
                mfc="white",
                label=f"{s['label']}: abstract Monte-Carlo",
            )
    ax.set_xlabel("cone half-angle Φ [degrees]")
    ax.set_ylabel("capture percentage")
    ax.set_xticks(x)
    ax.grid(alpha=0.3)
    ax.set_title(title or "Capture percentage against Φ (Fig. angle_variation)", fontsize=10)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2)
    _save(fig, path)
    return fig


def fig_algo_compare(
    params: GameParams,
    panels: Sequence[tuple[str, np.ndarray]],
    *,
    indexing: str = "start",
    path: str | Path | None = None,
) -> Any:
    """Capture percentage against arrivals for defender/attacker pairings (Fig. algo_compare):
    one panel per ``(label, curves (T, N))``, trials faint, mean bold, the analytic pair's
    Markov bounds dashed for reference; all panels share the axes."""
    plt = _plt()
    k = len(panels)
    ncols = 2 if k > 1 else 1
    nrows = math.ceil(k / ncols)
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(6.2 * ncols, 3.9 * nrows), sharex=True, sharey=True, squeeze=False
    )
    n_arr = np.asarray(panels[0][1]).shape[1]
    n = np.arange(1, n_arr + 1)
    lo, hi = _bounds(params, n_arr, indexing)
    for i, (label, curves) in enumerate(panels):
        ax = axes[i // ncols][i % ncols]
        curves = np.asarray(curves, dtype=np.float64)
        col = _SERIES_COLOURS[(i + 1) % len(_SERIES_COLOURS)] if i else "magenta"
        fm, flo, fhi = _final_ci(curves)
        ax.plot(n, curves.T, color="0.6", lw=0.5, alpha=min(0.5, 12.0 / curves.shape[0] + 0.1))
        ax.plot(n, curves.mean(axis=0), color=col, lw=2.5, label="mean")
        ax.plot(n, lo, color="hotpink", lw=1.2, ls="--", label="bounds (analytic pair)")
        ax.plot(n, hi, color="teal", lw=1.2, ls="--")
        ax.set_title(f"{label}: {fm:.2f}%  [95% CI {flo:.2f}, {fhi:.2f}]", fontsize=10)
        ax.grid(alpha=0.3)
        ax.set_ylim(0, 100.5)
        ax.set_xlim(1, max(n_arr, 2))
        _integer_x(ax)
        if i // ncols == nrows - 1:
            ax.set_xlabel("number of arrivals N")
        if i % ncols == 0:
            ax.set_ylabel("capture percentage")
        if i == 0:
            ax.legend(fontsize=8, loc="lower right")
    for j in range(k, nrows * ncols):
        axes[j // ncols][j % ncols].set_visible(False)
    fig.suptitle(f"Algorithm comparison, defender – attacker   [{params.short()}]", fontsize=11)
    fig.tight_layout()
    _save(fig, path)
    return fig


def fig_convergence(
    params: GameParams,
    curves_a: np.ndarray,
    curves_b: np.ndarray,
    *,
    labels: tuple[str, str] = ("default", "half"),
    names: tuple[str, str] | None = None,
    tolerance: float = 1.0,
    path: str | Path | None = None,
) -> Any:
    """Step-size convergence of the full-dynamics Fig. capture_percentage: mean curves (95% CI
    bands) of two runs with the same seeds, and their paired difference per arrival with the
    ``±tolerance`` percentage-point band. ``names``: short names for the difference's label
    (default: ``labels``)."""
    plt = _plt()
    a = np.asarray(curves_a, dtype=np.float64)
    b = np.asarray(curves_b, dtype=np.float64)
    n = np.arange(1, a.shape[1] + 1)
    fig, (ax, ax2) = plt.subplots(
        2, 1, figsize=(8, 6.5), sharex=True, gridspec_kw={"height_ratios": [2, 1]}
    )
    for curves, lab, col in ((a, labels[0], "magenta"), (b, labels[1], "tab:blue")):
        m, lo, hi = _band(curves)
        fm, flo, fhi = _final_ci(curves)
        ax.fill_between(n, lo, hi, color=col, alpha=0.18, lw=0)
        ax.plot(n, m, color=col, lw=2, label=f"{lab}: {fm:.2f}% [{flo:.2f}, {fhi:.2f}]")
    ax.set_ylabel("capture percentage")
    ax.set_ylim(_ylim_low(np.concatenate([a, b])), 100.5)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8.5, loc="lower right")
    ax.set_title(f"Step-size convergence, analytic vs analytic   [{params.short()}]", fontsize=10)
    d, dlo, dhi = _difference_band(b - a)
    fd = float(np.mean(np.asarray(b - a)[:, -1]))
    ax2.fill_between(n, dlo, dhi, color="0.5", alpha=0.3, lw=0, label="95% CI (paired)")
    short = names or labels
    ax2.plot(n, d, color="k", lw=1.5, label=f"{short[1]} − {short[0]}: {fd:+.2f} pp")
    for s in (tolerance, -tolerance):
        ax2.axhline(s, color="tab:red", lw=1, ls="--")
    ax2.axhline(0.0, color="0.3", lw=0.8)
    ax2.set_xlabel("number of arrivals N")
    ax2.set_ylabel("difference [pp]")
    lim = max(2.0 * tolerance, float(np.nanmax(np.abs(d[min(5, len(d) - 1) :]))) * 1.2)
    ax2.set_ylim(-lim, lim)
    ax2.set_xlim(1, max(len(n), 2))
    _integer_x(ax2)
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8.5, loc="upper right")
    fig.tight_layout()
    _save(fig, path)
    return fig
