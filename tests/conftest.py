"""Shared test setup.

pygame's ``human`` render mode needs a video driver; this machine (and CI) has no
display, so SDL's dummy driver is selected before anything imports pygame. Both
variables are only defaults: a developer with a display can override them.
"""

from __future__ import annotations

import os

from hypothesis import settings

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

# Property tests draw the same examples on every run (CI must not be flaky); set
# HYPOTHESIS_PROFILE=explore to search afresh.
settings.register_profile("repeatable", derandomize=True, database=None)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))


# The JSON keys of one evaluation run (issue 5), shared by the evaluator and CLI tests.
RUN_KEYS = {
    "capture_pct_mean",
    "capture_pct_ci95",
    "captures",
    "breaches",
    "evasions",
    "timeouts",
    "per_trial_capture_pct",
    "curve_mean",
    "params",
    "seed",
    "trials",
    "attackers",
    "env_steps",
    "wall_s",
    "workers",
    "version",
}
