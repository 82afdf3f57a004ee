"""``cone-eval``'s argument types, shared flags and their help: one-line errors,
exit status 2."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NoReturn

from cone_env.params import GameParams

if TYPE_CHECKING:
    pass



PROG = "cone-eval"


class UserError(Exception):
    """A problem with the user's input: reported as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``prog: error: message``) and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the descriptions' layout; appends real defaults (not None/False) to the help."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        d = action.default
        if (
            "%(default)" in text
            or "[default" in text
            or d is None
            or d is False
            or d is argparse.SUPPRESS
            or not action.option_strings
        ):
            return text
        return f"{text} [default: %(default)s]"


# ------------------------------------------------------------------ argument types
def _int_at_least(low: int, what: str) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"must be {what}, got {v}")
        return v

    return parse


positive_int = _int_at_least(1, "an integer >= 1")
"""argparse type for counts (the training scripts use it too)."""
_positive_int = positive_int


_worker_count = _int_at_least(1, "an integer >= 1 or 'auto'")


def _workers(text: str) -> int | str:
    return "auto" if text == "auto" else _worker_count(text)


def _add_workers(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--workers",
        type=_workers,
        default="auto",
        metavar="W",
        help="processes sharing the trials, or 'auto': one per CPU core (1 with an SB3 "
        "model); the numbers do not depend on it, only the wall time [auto]",
    )


_seed = _int_at_least(0, "a non-negative integer")


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return v


def _angle(text: str) -> float:
    v = _finite(text)
    if not 0.0 < v < 180.0:
        raise argparse.ArgumentTypeError(f"must lie in (0, 180) degrees, got {text}")
    return v


GAME_FLAGS: tuple[tuple[str, str, str], ...] = (
    ("--r0", "r0", "target radius r0"),
    ("--rho-a", "rho_a", "attacker sensing radius rho_A"),
    ("--rho-t", "rho_t", "width rho_T of the target sensing region"),
    ("--nu", "nu", "attacker/defender speed ratio, in (0, 1)"),
    ("--phi-deg", "phi", "cone half-angle Phi in degrees, in (0, 180)"),
    ("--dt", "dt", "integration step"),
    ("--capture-radius", "capture_radius", "capture distance"),
    ("--max-engagement-time", "max_engagement_time", "an engagement this long is a timeout"),
)


def _weights(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be comma-separated numbers, e.g. 1,0,2, got {text!r}"
        ) from None


def _positive_or_inf(text: str) -> float:
    v = float(text) if text.strip().lower() in ("inf", "infinity") else _finite(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0 (or inf), got {text}")
    return v


OPTION_FLAGS: tuple[tuple[str, str, Callable[[str], Any], str], ...] = (
    ("--entry-angle", "entry_angle", str, "entry-angle distribution: uniform, vonmises, histogram"),
    ("--entry-mean-deg", "entry_mean", _finite, "mean entry angle of vonmises, in degrees"),
    ("--entry-concentration", "entry_concentration", _finite, "concentration of vonmises"),
    ("--entry-weights", "entry_weights", _weights, "histogram weights, comma-separated"),
    ("--arrival-times", "arrival_times", str, "sequential, periodic or poisson"),
    ("--period", "period", _finite, "time between waves of periodic arrivals"),
    ("--arrival-rate", "arrival_rate", _finite, "waves per unit time of poisson arrivals"),
    ("--arrivals-at-once", "arrivals_at_once", int, "attackers per wave"),
    ("--max-active", "max_active", int, "attackers on the field at once"),
    ("--rho-d", "rho_d", _positive_or_inf, "the defender's sensing radius (inf: unlimited)"),
)
"""The game options of docs/variants.md (default: the paper's game)."""


def _add_game_flags(p: argparse.ArgumentParser) -> None:
    d = GameParams()
    o = p.add_argument_group("game options (docs/variants.md; default: the paper's game)")
    for flag, name, kind, text in OPTION_FLAGS:
        shown = math.degrees(d.entry_mean) if name == "entry_mean" else getattr(d, name)
        o.add_argument(flag, dest=f"game_{name}", type=kind, default=None,
                       metavar="X", help=f"{text} [default: {shown}]")
    g = p.add_argument_group("game parameters (default: the paper's Simulation Results)")
    for flag, name, text in GAME_FLAGS:
        default = math.degrees(d.phi) if name == "phi" else getattr(d, name)
        g.add_argument(
            flag,
            dest=f"game_{name}",
            type=_angle if name == "phi" else _finite,
            default=None,
            metavar="X",
            help=f"{text} [default: {default:g}]",
        )


def add_game_flags(p: argparse.ArgumentParser) -> None:
    """The game-parameter and game-option flags of ``cone-eval run``, for scripts."""
    _add_game_flags(p)


def game_params(args: argparse.Namespace) -> GameParams:
    """The :class:`GameParams` of :func:`add_game_flags`' flags (``ValueError`` if invalid)."""
    try:
        return _game_params(args)
    except UserError as e:
        raise ValueError(str(e)) from None


def _game_params(args: argparse.Namespace) -> GameParams:
    kw: dict[str, Any] = {}
    for _, name, _ in GAME_FLAGS:
        v = getattr(args, f"game_{name}", None)
        if v is not None:
            kw[name] = math.radians(v) if name == "phi" else v
    for _, name, _, _ in OPTION_FLAGS:
        v = getattr(args, f"game_{name}", None)
        if v is not None:
            kw[name] = math.radians(v) if name == "entry_mean" else v
    if getattr(args, "attackers", None) is not None:
        kw["num_attackers"] = args.attackers
    try:
        return GameParams(**kw)
    except ValueError as e:
        raise UserError(f"invalid game parameter: {e}") from None


def _common(p: argparse.ArgumentParser, *, trials: bool = True, seed: bool = True) -> None:
    if trials:
        p.add_argument(
            "--trials", type=_positive_int, default=100, metavar="T", help="independent trials"
        )
    p.add_argument(
        "--attackers", type=_positive_int, default=200, metavar="N", help="arrivals per trial"
    )
    if seed:
        p.add_argument(
            "--seed", type=_seed, default=0, metavar="S", help="seed (same seed, same numbers)"
        )


def _quiet(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        help="no progress bars (they are also off when stderr is not a terminal)",
    )


ROLE_POLICIES: dict[str, tuple[str, ...]] = {
    "defender": ("analytic", "analytic-full", "learned", "pure-pursuit", "center", "random"),
    "attacker": ("analytic", "analytic-aware", "learned", "pure-evader", "radial", "random"),
}
"""The names of ``POLICY_NAMES`` that can play each role (listed in the help)."""


def _policy_help(role: str) -> str:
    return (
        f"{role} policy: {', '.join(ROLE_POLICIES[role])}, or a model file "
        "(.npz policy file, or an SB3 .zip with --trust-model)"
    )


def _trust(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--trust-model",
        action="store_true",
        help="allow SB3 .zip models: they are unpickled, which runs any code the file "
        "holds, so only for files you trust (.npz policy files never need it)",
    )
