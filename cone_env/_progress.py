"""Progress bars: tqdm when shown, a no-op otherwise.

A hidden tqdm bar still starts tqdm's monitor thread, which outlives the bar; the
evaluator forks worker processes, and a process that forks should have no other
threads. So a bar that is not shown is not a tqdm bar at all.
"""

from __future__ import annotations

import sys
from typing import Any


class NoBar:
    """The parts of tqdm's interface the package uses, doing nothing."""

    def __enter__(self) -> NoBar:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def update(self, n: int = 1) -> None:
        pass

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        pass


def progress_bar(total: int, desc: str, unit: str, enabled: bool | None, **kw: Any) -> Any:
    """A tqdm bar of ``total`` ``unit``s, or a :class:`NoBar` when not ``enabled``
    (None: only on a terminal)."""
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        return NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, **kw)
