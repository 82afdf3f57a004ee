"""MkDocs hook: ``<!-- cone-eval-help SUB -->`` in a page becomes ``cone-eval SUB --help``.

The text is the console script's own (``cone_env.cli.main([SUB, "--help"])``, 88
columns), generated at every build, so the command-line page cannot drift from the
parser. ``<!-- cone-eval-help -->`` without a subcommand gives the top-level help.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
from typing import Any

MARKER = re.compile(r"<!--\s*cone-eval-help(?:\s+(?P<sub>[a-z-]+))?\s*-->")
COLUMNS = "88"


def cone_eval_help(sub: str | None) -> str:
    """The output of ``cone-eval [SUB] --help`` at :data:`COLUMNS` columns."""
    from cone_env.cli import main

    argv = [sub, "--help"] if sub else ["--help"]
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = COLUMNS
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):
            status = main(argv)
    finally:
        if old is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = old
    if status != 0:
        raise RuntimeError(f"cone-eval {' '.join(argv)} exited with {status}")
    return out.getvalue().rstrip()


def on_page_markdown(markdown: str, **kwargs: Any) -> str:
    def block(m: re.Match[str]) -> str:
        sub = m["sub"]
        title = f"cone-eval {sub} --help" if sub else "cone-eval --help"
        return f'```text title="{title}"\n{cone_eval_help(sub)}\n```'

    return MARKER.sub(block, markdown)
