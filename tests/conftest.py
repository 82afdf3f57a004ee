"""Shared test setup.

pygame's ``human`` render mode needs a video driver; this machine (and CI) has no
display, so SDL's dummy driver is selected before anything imports pygame. Both
variables are only defaults: a developer with a display can override them.
"""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
