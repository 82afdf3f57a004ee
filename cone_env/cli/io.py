"""Output files written through a temporary file beside the target (made before the
work, so an unwritable path fails at once), sizes checked up front, policies from
specs, progress bars, the printed numbers."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cone_env.params import GameParams

if TYPE_CHECKING:
    pass

from cone_env.cli.args import (
    UserError,
)


# --------------------------------------------------------------------------- helpers
def _progress(args: argparse.Namespace) -> bool:
    return not getattr(args, "quiet", False) and sys.stderr.isatty()


def _make_policies(
    defender: str, attacker: str, params: GameParams, trusted: bool = False
) -> tuple[Any, Any]:
    from cone_env.registry import make_policy

    out = []
    for spec, role in ((defender, "defender"), (attacker, "attacker")):
        try:
            out.append(make_policy(spec, role, params, trusted=trusted))
        except ValueError as e:
            raise UserError(f"--{role} {spec}: {e}") from None
    return out[0], out[1]


def _check_output(path: str | None, flag: str, *, figure: bool = False) -> None:
    """Fail before any work if ``path`` cannot be written (a directory, an unwritable
    folder, or for a figure a format matplotlib cannot write)."""
    if path is None or path == "-":
        return
    p = Path(path)
    if p.is_dir():
        raise UserError(f"{flag} {path}: is a directory")
    parent = next((a for a in (p.parent, *p.parent.parents) if a.exists()), Path("."))
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise UserError(f"{flag} {path}: cannot write in {parent}")
    if figure:
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        kinds = FigureCanvasAgg.get_supported_filetypes()
        if p.suffix.lower().lstrip(".") not in kinds:
            raise UserError(
                f"{flag} {path}: unknown figure format {p.suffix or '(none)'!r}; "
                f"use one of {', '.join('.' + k for k in sorted(kinds))}"
            )
    if path in _RESERVED:
        raise UserError(f"{flag} {path}: also the path of {_RESERVED[path][0]}")
    # Make the temporary file beside the target now, not after the work: os.access passes
    # for root where no file can be made (/proc, a read-only mount), so only trying tells.
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=p.suffix, dir=p.parent)
    except OSError as e:
        raise UserError(
            f"{flag} {path}: cannot create a file in {p.parent} ({e.strerror or e})"
        ) from None
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it 0600; give the usual permissions
    _RESERVED[path] = (flag, Path(tmp))


_RESERVED: dict[str, tuple[str, Path]] = {}
"""Output path -> (its flag, the temporary file :func:`_check_output` made beside it), until
:func:`_output` moves the file into place or :func:`_discard_outputs` removes it."""


@contextlib.contextmanager
def _output(path: str) -> Iterator[Path]:
    """A temporary file for ``path``'s content, moved onto ``path`` (``os.replace``) when the
    block succeeds, removed when it fails: the one :func:`_check_output` made, else a new one
    (:func:`~cone_env.figures.atomic_path`). A failure to write names ``path``, not the
    temporary file."""
    if path not in _RESERVED:  # not checked up front (the files of cone-eval paper)
        from cone_env.figures import atomic_path

        with atomic_path(path) as tmp:
            yield tmp
        return
    flag, tmp = _RESERVED[path]
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as e:
        raise UserError(f"{flag} {path}: cannot write ({e.strerror or e})") from None
    finally:
        del _RESERVED[path]
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)


def _discard_outputs() -> None:
    """Remove the temporary files of outputs never written (the command failed)."""
    for _, tmp in _RESERVED.values():
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
    _RESERVED.clear()


def _check_size(params: GameParams, trials: int = 1, *, steps: bool = True) -> None:
    """Refuse a run too large for memory or time before any work
    (:func:`cone_env.evaluate.check_size`: engagements, and with ``steps`` the steps per
    engagement)."""
    from cone_env.evaluate import check_size

    try:
        check_size(params, trials, steps=steps)
    except ValueError as e:
        raise UserError(str(e)) from None


def _write_json(obj: dict[str, Any], path: str) -> None:
    text = json.dumps(obj, indent=2, allow_nan=False) + "\n"
    if path == "-":
        sys.stdout.write(text)
        return
    with _output(path) as tmp:
        tmp.write_text(text)


def _close(fig: Any) -> None:
    from cone_env.figures import close_figure

    close_figure(fig)


def _save_figure(fig: Any, path: str) -> None:
    """Save ``fig`` to ``path`` through its reserved file (as the figures' ``path=`` would)
    and close it."""
    try:
        with _output(path) as tmp:
            fig.savefig(tmp, dpi=150, bbox_inches="tight")
    finally:
        _close(fig)


def _pct(x: float) -> str:
    return f"{x:6.2f}"


def _ci_text(ci: Sequence[float] | None) -> str:
    """A capture-percentage interval as printed (None: the JSON's 'cannot be computed')."""
    return "n/a (needs >= 2 trials)" if ci is None else f"[{ci[0]:.2f}, {ci[1]:.2f}]"


# --------------------------------------------------------------------------- commands
def _table_stream(args: argparse.Namespace) -> Any:
    """Where the readable table goes: stderr when the JSON goes to stdout."""
    return sys.stderr if getattr(args, "json", None) == "-" else sys.stdout


def _bar(args: argparse.Namespace, total: int, desc: str) -> Any:
    from cone_env._progress import progress_bar

    return progress_bar(total, desc, "engagement", _progress(args), leave=False)
