"""The numba reference loop of scripts/bench_numba.py plays the core's game bit for bit
(so the benchmark's "limit" is a limit of this game, and stays one when the core changes)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from cone_env.core import Event
from cone_env.params import GameParams

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
bench_numba = pytest.importorskip("bench_numba", reason="numba is in the bench extra")


@pytest.mark.parametrize("phi", [np.pi / 3, 0.05, 2.5, 3.1])
def test_numba_loop_equals_the_core(phi: float) -> None:
    p = GameParams(phi=phi, r0=2.0, rho_t=3.0, rho_a=0.5, dt=0.1, max_engagement_time=5.0)
    diff, counts = bench_numba.check(p, batch=128, steps=300, seed=7)
    assert diff == 0.0
    # the comparison covered every kind of ending
    for ev in (Event.CAPTURE, Event.BREACH, Event.EVASION, Event.TIMEOUT):
        assert counts[ev] > 0, Event.__dict__
