"""``cone-eval``: evaluate policies, print the paper's bounds, run Algorithm 1, reproduce the
paper's experiments, render an episode.

Each subcommand only parses its arguments, calls :mod:`cone_env.evaluate`,
:mod:`cone_env.experiments` or :mod:`cone_env.figures`, prints and writes. Files are
written to a temporary file beside the target and moved into place (``os.replace``), so a
crash or Ctrl-C never leaves a half-written JSON, figure or animation. User errors (bad
policy, model file, parameter, size) exit with status 2 and one line on stderr.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from gymnasium.error import DependencyNotInstalled

from cone_env.cli.args import (
    PROG,
    ROLE_POLICIES,
    UserError,
    positive_int,
)
from cone_env.cli.commands import (
    cmd_abstract,
    cmd_bounds,
    cmd_convert,
    cmd_run,
)
from cone_env.cli.io import (
    _discard_outputs,
)
from cone_env.cli.paper import (
    cmd_paper,
)
from cone_env.cli.parser import (
    build_parser,
)
from cone_env.cli.render import (
    cmd_render,
)

__all__ = ["ROLE_POLICIES", "UserError", "build_parser", "main", "positive_int"]


# the optional packages behind each extra, for a one-line error when one is missing
EXTRAS = {
    "matplotlib": "render", "imageio": "render", "PIL": "render", "imageio_ffmpeg": "render",
    "pygame": "render", "stable_baselines3": "train", "torch": "train",
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``cone-eval`` console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help, --version and argparse errors
        return int(e.code) if isinstance(e.code, int) else (0 if e.code is None else 2)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        if args.command == "run":
            return cmd_run(args)
        if args.command == "bounds":
            return cmd_bounds(args)
        if args.command == "abstract":
            return cmd_abstract(args)
        if args.command == "paper":
            return cmd_paper(args, argv)
        if args.command == "sweep":
            from cone_env.cli.sweep import cmd_sweep

            return cmd_sweep(args)
        if args.command == "convert":
            return cmd_convert(args)
        return cmd_render(args)
    except UserError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    except DependencyNotInstalled as e:  # gymnasium's, raised by the renderer
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as e:
        top = (e.name or "").split(".")[0]
        if top not in EXTRAS:
            raise
        print(f'{PROG}: error: this needs {top}: pip install "cone-env[{EXTRAS[top]}]"',
              file=sys.stderr)
        return 2
    except OSError as e:  # e.g. the disk filled up while writing
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    finally:
        _discard_outputs()  # the temporary files of outputs the command did not write

