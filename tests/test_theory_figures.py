"""The theory figures render headless and write PNGs."""

from __future__ import annotations

from pathlib import Path

import pytest

from cone_env.params import GameParams

pytest.importorskip("matplotlib")


def test_figures_write_pngs(tmp_path: Path) -> None:
    import matplotlib.pyplot as plt

    from cone_env.figures import (
        fig_capture_distribution,
        fig_capture_percentage,
        fig_engagement_set,
    )

    p = GameParams()
    for name, fn, kw in (
        ("cd.png", fig_capture_distribution, {"resolution": 80}),
        ("es.png", fig_engagement_set, {"theta_a0": 0.8}),
        ("cp.png", fig_capture_percentage, {"n_trials": 5, "n_arrivals": 30}),
    ):
        fig = fn(p, path=tmp_path / name, **kw)
        assert (tmp_path / name).stat().st_size > 10_000
        assert fig.axes
        plt.close(fig)


def test_capture_bands_are_the_reports_intervals_and_stay_in_bounds() -> None:
    """The figures' band ends at the interval the report prints (wilson-deff), and no
    band leaves [0, 100], also where every trial captured everything."""
    import numpy as np

    from cone_env.evaluate import capture_ci95
    from cone_env.figures import _band, _final_ci

    rng = np.random.default_rng(0)
    hits = rng.random((5, 30)) < 0.9
    curves = 100.0 * np.cumsum(hits, axis=1) / np.arange(1, 31)
    m, lo, hi = _band(curves)
    fm, flo, fhi = _final_ci(curves)
    assert (fm, (flo, fhi)) == capture_ci95(curves[:, -1], 30)
    assert (lo[-1], hi[-1]) == (flo, fhi) and m[-1] == fm
    full = np.full((4, 10), 100.0)
    _, lo, hi = _band(full)
    assert (lo >= 0).all() and (hi <= 100).all() and (lo < 100).all()
