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
