"""Parameter sweeps: a grid of cells, each one ``cone-eval run``, on Ray or in this process.

A *cell* is one evaluation: game parameters, a defender and an attacker, a seed, trials and
arrivals. A *grid* is the product of lists of each (plus optional parameter *sets*, crossed
with the product), read from a YAML (or JSON) mapping and/or ``cone-eval sweep``'s flags:

.. code-block:: yaml

    defender: analytic            # a policy spec, or a list of them
    attacker: [analytic, pure-evader]
    seeds: [0, 1]
    trials: 100                   # per cell
    arrivals: 200                 # per cell
    params:                       # the product of the lists
      phi_deg: [15, 30, 45, 60, 75, 90]
    sets:                         # alternatives crossed with params (optional)
      - {label: base}
      - {label: "ρA=0.9", rho_a: 0.9}

Each cell is computed by :func:`run_cell`: the policies built as ``cone-eval run`` builds
them and :func:`cone_env.evaluate.evaluate` with the same arguments, so a cell's numbers are
``cone-eval run``'s bit for bit for the same seed.
:func:`~cone_env.ray_tasks.map_unordered` runs calls as Ray tasks (one CPU each: Ray does
the parallelism, so ``workers=1`` inside) or one after the other in this process,
yielding each result as it finishes. The results are JSON lines keyed by
:attr:`Cell.key` (a hash of everything that determines the numbers), which is what lets
a rerun skip the cells already in the file.

Ray is optional (the ``cluster`` extra); nothing here imports it until it is asked for.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import itertools
import json
import math
import numbers
import os
import socket
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cone_env.params import GameParams
from cone_env.ray_tasks import (
    OBJECT_STORE_MB,
    map_unordered,
    ray_available,
    ray_info,
    ray_session,
)

__all__ = [
    "GRID_KEYS",
    "MACHINE_KEYS",
    "OBJECT_STORE_MB",
    "PARAM_NAMES",
    "Cell",
    "Grid",
    "GridError",
    "grid_from_mapping",
    "load_grid_file",
    "map_unordered",
    "plot_sweep",
    "policy_identity",
    "ray_available",
    "ray_info",
    "ray_session",
    "read_results",
    "result_line",
    "run_cell",
    "summary_table",
    "table_markdown",
    "table_text",
]

OPTION_NAMES: tuple[str, ...] = (
    "entry_angle", "entry_mean_deg", "entry_concentration", "arrival_times", "period",
    "arrival_rate", "arrivals_at_once", "max_active", "rho_d",
)
"""The game options a grid may vary (docs/variants.md; the mean entry angle in degrees, as
``cone-eval run --entry-mean-deg``). ``entry_weights`` is not an axis: a list of weights
would read as a list of values."""

_TEXT_OPTIONS = ("entry_angle", "arrival_times")
_COUNT_OPTIONS = ("arrivals_at_once", "max_active")

PARAM_NAMES: tuple[str, ...] = (
    "r0", "rho_a", "rho_t", "nu", "phi_deg", "dt", "capture_radius", "max_engagement_time",
    *OPTION_NAMES,
)
"""The game parameters a grid may vary: those of ``cone-eval run``'s flags (r0, rho_a, rho_t,
nu, phi_deg, dt, capture_radius, max_engagement_time; Φ in degrees, and the game options
:data:`OPTION_NAMES`), so the two agree."""

_DEGREES = {"phi_deg": "phi", "entry_mean_deg": "entry_mean"}

GRID_KEYS: tuple[str, ...] = ("defender", "attacker", "seeds", "trials", "arrivals", "params",
                              "sets")
"""The keys of a grid file."""

DEFAULTS: dict[str, Any] = {
    "defender": ["analytic"],
    "attacker": ["analytic"],
    "seeds": [0],
    "trials": 100,
    "arrivals": 200,
}
"""What a grid leaves out: ``cone-eval run``'s defaults."""

MACHINE_KEYS: tuple[str, ...] = ("wall_s", "env_steps_per_s", "workers", "host")
"""Keys of a result line that depend on where and how fast it ran, not on the cell: two lines
of the same cell are equal without them."""


class GridError(ValueError):
    """A bad grid: the message names the field and its value."""


# ------------------------------------------------------------------------------ cells
def _file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def policy_identity(spec: str) -> str:
    """What a policy spec contributes to a cell's key: the spec, and for a model file its
    content's hash too (a model retrained at the same path is a new cell)."""
    p = Path(spec)
    if p.is_file():
        return f"{spec}@sha256:{_file_digest(p)}"
    return spec


@dataclass(frozen=True)
class Cell:
    """One evaluation of a sweep: what ``cone-eval run`` would be given."""

    defender: str
    attacker: str
    seed: int
    trials: int
    arrivals: int
    values: tuple[tuple[str, float], ...] = ()
    """The parameters the grid sets, ``(name, value)`` in grid order (Φ as ``phi_deg``)."""
    label: str | None = None
    """The parameter set's label (the table's, not part of the key)."""
    identities: tuple[str, str] | None = field(default=None, compare=False)
    """(defender, attacker) as in the key (:func:`policy_identity`); None: the specs."""

    def game_params(self) -> GameParams:
        """The parameters exactly as ``cone-eval run`` builds them from its flags
        (``cone_env.cli.args._game_params``: Φ through ``math.radians``, ``num_attackers``
        = arrivals), so the numbers are the same bit for bit."""
        kw: dict[str, Any] = {
            _DEGREES.get(k, k): (math.radians(v) if k in _DEGREES else v)
            for k, v in self.values
        }
        kw["num_attackers"] = self.arrivals
        return GameParams(**kw)

    @functools.cached_property
    def key(self) -> str:
        """A stable key (16 hex digits): the hash of everything that determines the cell's
        numbers (every game parameter, the policies, the seed, trials and arrivals), not of
        how the grid spelled them (``6`` or ``6.0``, key order, the set's label)."""
        d, a = self.identities or (self.defender, self.attacker)
        ident = {
            "params": self.game_params().to_dict(),
            "defender": d,
            "attacker": a,
            "seed": self.seed,
            "trials": self.trials,
            "arrivals": self.arrivals,
        }
        text = json.dumps(ident, sort_keys=True)  # inf, should a parameter be one: "Infinity"
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def readable(self) -> dict[str, Any]:
        """The cell's fields as the results file records them beside the key."""
        return {
            "defender": self.defender,
            "attacker": self.attacker,
            "seed": self.seed,
            "trials": self.trials,
            "arrivals": self.arrivals,
            # (an unlimited rho_d as None, as GameParams.to_dict writes it: JSON has no inf)
            "params": {k: None if v == math.inf else v for k, v in self.values},
        }

    def short(self) -> str:
        """One line naming the cell (progress bar, errors)."""
        vals = ", ".join(f"{k}={_fmt_value(v)}" for k, v in self.values)
        lab = f"[{self.label}] " if self.label else ""
        return f"{lab}{self.defender} vs {self.attacker}, seed {self.seed}" + (
            f", {vals}" if vals else ""
        )


@dataclass
class Grid:
    """Lists of each field of a cell; :meth:`cells` is their product."""

    defenders: list[str]
    attackers: list[str]
    seeds: list[int]
    trials: int
    arrivals: int
    params: dict[str, list[float]] = field(default_factory=dict)
    """Product axes, in order (the first varies slowest)."""
    sets: list[tuple[str | None, dict[str, float]]] = field(default_factory=lambda: [(None, {})])
    """(label, overrides) alternatives, crossed with ``params``."""

    def cells(self, identity: Callable[[str], str] = policy_identity) -> list[Cell]:
        """Every cell once (a cell the grid names twice, with the same key, is kept the
        first time): sets, then the parameter axes, defender, attacker, seed. ``identity``:
        what a policy spec contributes to the key (:func:`policy_identity`). ``GridError``
        for a cell whose parameters are invalid or too large to run, naming it."""
        from cone_env.evaluate import check_size

        names = list(self.params)
        ids = {s: identity(s) for s in (*self.defenders, *self.attackers)}
        out: dict[str, Cell] = {}
        for label, over in self.sets:
            for combo in itertools.product(*(self.params[n] for n in names)):
                values = (*zip(names, combo, strict=True), *over.items())
                try:  # once per parameter combination: the policies and seeds do not matter
                    check_size(
                        Cell("", "", 0, self.trials, self.arrivals, values).game_params(),
                        self.trials,
                    )
                except ValueError as e:
                    vals = ", ".join(f"{k}={_fmt_value(v)}" for k, v in values) or "the defaults"
                    lab = f" (set {label!r})" if label else ""
                    raise GridError(f"cell {vals}{lab}: invalid game parameter: {e}") from None
                for d, a, s in itertools.product(self.defenders, self.attackers, self.seeds):
                    c = Cell(d, a, s, self.trials, self.arrivals, values, label, (ids[d], ids[a]))
                    out.setdefault(c.key, c)
        return list(out.values())


# ------------------------------------------------------------------------ grid input
def load_grid_file(path: str | Path) -> dict[str, Any]:
    """The mapping of a grid file: YAML (PyYAML), or JSON for a ``.json`` file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise GridError(f"{path}: cannot read ({e.strerror or e})") from None
    if p.suffix.lower() == ".json":
        try:
            raw = json.loads(text)
        except json.JSONDecodeError as e:
            raise GridError(f"{path}: not valid JSON ({e})") from None
    else:
        try:
            import yaml
        except ImportError:
            raise GridError(
                f'{path}: reading YAML needs PyYAML: pip install "cone-env[cluster]" '
                "(or write the grid as JSON, a .json file)"
            ) from None
        try:
            raw = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise GridError(f"{path}: not valid YAML ({' '.join(str(e).split())})") from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise GridError(f"{path}: a grid is a mapping of {', '.join(GRID_KEYS)}; "
                        f"got a {type(raw).__name__}")
    return raw


def _as_list(v: Any) -> list[Any]:
    return list(v) if isinstance(v, (list, tuple)) else [v]


def _number(where: str, v: Any) -> float:
    if isinstance(v, str):  # PyYAML reads 1e-3 (no dot) as a string
        with contextlib.suppress(ValueError):
            v = float(v)
    if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
        raise GridError(f"{where} = {v!r}: must be a finite number")
    return float(v)


def _param(where: str, name: str, v: Any) -> Any:
    if name in _TEXT_OPTIONS:
        if not isinstance(v, str):
            raise GridError(f"{where} = {v!r}: must be a name")
        return v
    if name in _COUNT_OPTIONS:
        return _count(where, v, 1)
    if name == "rho_d" and (v == math.inf or str(v).strip().lower() in ("inf", ".inf")):
        return math.inf  # (unlimited sensing: the paper's game)
    x = _number(where, v)
    if name == "phi_deg" and not 0.0 < x < 180.0:
        raise GridError(f"{where} = {v!r}: must lie in (0, 180) degrees")
    return x


def _count(where: str, v: Any, low: int) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < low:
        what = "an integer >= 1" if low == 1 else "a non-negative integer"
        raise GridError(f"{where} = {v!r}: must be {what}")
    return int(v)


def _param_name(where: str, name: Any) -> str:
    if name not in PARAM_NAMES:
        hint = " (Φ is given in degrees: phi_deg)" if name == "phi" else ""
        raise GridError(
            f"{where}: unknown parameter {name!r}{hint}; expected one of {', '.join(PARAM_NAMES)}"
        )
    return str(name)


def grid_from_mapping(raw: Mapping[str, Any], source: str = "grid",
                      origins: Mapping[str, str] | None = None) -> Grid:
    """Validate a grid mapping (a grid file's, with flags merged in) into a :class:`Grid`.

    ``source`` names the file in messages; ``origins`` maps a field (``trials``,
    ``params.nu``, ...) to the flag that gave it, which messages name instead. Every
    :class:`GridError` names the field and the value."""
    origins = origins or {}

    def where(fld: str) -> str:
        return origins.get(fld) or f"{source}: {fld}"

    unknown = [k for k in raw if k not in GRID_KEYS]
    if unknown:
        raise GridError(
            f"{source}: unknown key {unknown[0]!r}; expected one of {', '.join(GRID_KEYS)}"
        )
    g = {**DEFAULTS, **{k: v for k, v in raw.items() if v is not None or k in DEFAULTS}}
    lists: dict[str, list[Any]] = {}
    for k in ("defender", "attacker", "seeds"):
        vals = _as_list(g[k])
        if not vals:
            raise GridError(f"{where(k)} is empty: the grid has no cells")
        lists[k] = vals
    for role in ("defender", "attacker"):
        for i, v in enumerate(lists[role]):
            if not isinstance(v, str) or not v:
                raise GridError(f"{where(role)}[{i}] = {v!r}: must be a policy name or model path")
    seeds = [_count(f"{where('seeds')}[{i}]", v, 0) for i, v in enumerate(lists["seeds"])]
    trials = _count(where("trials"), g["trials"], 1)
    arrivals = _count(where("arrivals"), g["arrivals"], 1)

    params_raw = g.get("params") or {}
    if not isinstance(params_raw, Mapping):
        raise GridError(f"{where('params')} = {params_raw!r}: must be a mapping of parameter "
                        "names to a value or a list of values")
    params: dict[str, list[float]] = {}
    for name, v in params_raw.items():
        fld = f"params.{name}"
        _param_name(where("params"), name)
        vals = _as_list(v)
        if not vals:
            raise GridError(f"{where(fld)} is empty: the grid has no cells")
        params[name] = [_param(f"{where(fld)}[{i}]" if isinstance(v, (list, tuple))
                               else where(fld), name, x) for i, x in enumerate(vals)]

    sets_raw = g.get("sets")
    sets: list[tuple[str | None, dict[str, float]]] = [(None, {})]
    if sets_raw is not None:
        if not isinstance(sets_raw, (list, tuple)) or not sets_raw:
            raise GridError(f"{where('sets')} = {sets_raw!r}: must be a non-empty list of "
                            "mappings (parameter overrides, and an optional label)")
        sets = []
        for i, s in enumerate(sets_raw):
            w = f"{where('sets')}[{i}]"
            if s is None:
                s = {}
            if not isinstance(s, Mapping):
                raise GridError(f"{w} = {s!r}: must be a mapping of parameter overrides")
            label = s.get("label")
            if label is not None and not isinstance(label, (str, int, float)):
                raise GridError(f"{w}.label = {label!r}: must be a string")
            over: dict[str, float] = {}
            for name, v in s.items():
                if name == "label":
                    continue
                _param_name(w, name)
                if name in params:
                    raise GridError(
                        f"{w}.{name} = {v!r}: {name} is also an axis of params "
                        f"({where('params.' + str(name))}); give it in one place"
                    )
                over[name] = _param(f"{w}.{name}", name, v)
            sets.append((None if label is None else str(label), over))
    return Grid(
        defenders=[str(v) for v in lists["defender"]],
        attackers=[str(v) for v in lists["attacker"]],
        seeds=seeds,
        trials=trials,
        arrivals=arrivals,
        params=params,
        sets=sets,
    )


# -------------------------------------------------------------------------- one cell
def run_cell(
    params: GameParams,
    defender: str,
    attacker: str,
    seed: int,
    trials: int,
    trusted: bool = False,
    workers: int | str = 1,
    names: tuple[str, str] | None = None,
) -> dict[str, Any]:
    """One cell, computed as ``cone-eval run`` computes it: the policies from
    :func:`~cone_env.registry.make_policy` and :func:`~cone_env.evaluate.evaluate`; the JSON of
    ``cone-eval run --json`` (plus ``host``, the machine that computed it). ``names``: the
    specs as the user wrote them, recorded in place of ``defender``/``attacker`` (which may
    be resolved paths, so that a Ray worker with another working directory finds them)."""
    from cone_env.evaluate import evaluate
    from cone_env.registry import make_policy

    pol_d = make_policy(defender, "defender", params, trusted=trusted)
    pol_a = make_policy(attacker, "attacker", params, trusted=trusted)
    res = evaluate(pol_d, pol_a, params, trials=trials, seed=seed, progress=False,
                   workers=workers)
    res.defender, res.attacker = names or (defender, attacker)
    return {**res.to_dict(), "host": socket.gethostname()}


def result_line(cell: Cell, result: Mapping[str, Any]) -> dict[str, Any]:
    """A line of the results file: the key, the set's label and the cell's readable fields,
    then the cell's ``cone-eval run --json``."""
    return {"key": cell.key, "label": cell.label, "cell": cell.readable(), **result}


def read_results(path: str | Path, *, repair: bool = False) -> tuple[dict[str, dict], int]:
    """The lines of a results file by key (the last line of a key wins) and how many
    trailing bytes were not a whole line (a run killed while writing). With ``repair`` that
    tail is cut off, so the next line appended starts on its own line. ``GridError`` for a
    line in the middle that is not a result."""
    p = Path(path)
    if not p.exists():
        return {}, 0
    data = p.read_bytes()
    end = data.rfind(b"\n") + 1
    tail = len(data) - end
    if tail:
        with contextlib.suppress(ValueError, UnicodeDecodeError):  # a whole line, no newline
            if isinstance(json.loads(data[end:]), dict):
                end, tail = len(data), 0
                if repair:
                    with p.open("ab") as f:
                        f.write(b"\n")
    out: dict[str, dict] = {}
    for i, line in enumerate(data[:end].splitlines(), 1):
        if not line.strip():
            continue
        try:
            d = json.loads(line)
        except (ValueError, UnicodeDecodeError):
            d = None
        if not isinstance(d, dict) or not isinstance(d.get("key"), str):
            raise GridError(f"{path}: line {i} is not a sweep result (a JSON object with a "
                            "'key'); use another file")
        out[d["key"]] = d
    if tail and repair:
        os.truncate(p, end)
    return out, tail


# ---------------------------------------------------------------------- summaries
def _fmt_value(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _param_value(cell: Cell, name: str) -> float:
    """A parameter the cell leaves at its default (a set that does not override it)."""
    p = cell.game_params()
    if name in _DEGREES:
        return math.degrees(getattr(p, _DEGREES[name]))
    v = getattr(p, name)
    return v if isinstance(v, str) else float(v)


def _fields(cells: Sequence[Cell]) -> tuple[dict[str, Callable[[Cell], Any]], list[str], str]:
    """A cell's fields as (name -> getter), the names of those that differ between
    ``cells``, and a caption naming the values of the others."""
    fields: dict[str, Callable[[Cell], Any]] = {"label": lambda c: c.label or ""}
    for n in dict.fromkeys(k for c in cells for k, _ in c.values):
        fields[n] = lambda c, n=n: dict(c.values).get(n, _param_value(c, n))
    for k in ("defender", "attacker", "seed", "trials", "arrivals"):
        fields[k] = lambda c, k=k: getattr(c, k)
    varying = [k for k, f in fields.items() if len({_fmt_value(f(c)) for c in cells}) > 1]
    caption = ", ".join(
        f"{k} {_fmt_value(f(cells[0]))}"
        for k, f in fields.items()
        if k not in varying and cells and _fmt_value(f(cells[0])) != ""
    )
    return fields, varying, caption


def summary_table(cells: Sequence[Cell], lines: Mapping[str, Mapping[str, Any]]
                  ) -> tuple[str, list[str], list[list[str]]]:
    """The summary of the cells that have a result: a caption (the fields every cell
    shares), the header and the rows. A field is a column only where the cells differ."""
    cells = [c for c in cells if c.key in lines]
    fields, varying, caption = _fields(cells)
    header = [*varying, "capture % [95% CI]", "captures", "breaches", "evasions", "timeouts",
              "env steps", "wall [s]"]
    rows = []
    for c in cells:
        r = lines[c.key]
        ci = r.get("capture_pct_ci95")
        ci_text = "n/a" if ci is None else f"[{ci[0]:.2f}, {ci[1]:.2f}]"
        rows.append([
            *(_fmt_value(fields[k](c)) for k in varying),
            f"{r['capture_pct_mean']:.2f} {ci_text}",
            *(str(r[k]) for k in ("captures", "breaches", "evasions", "timeouts")),
            f"{r['env_steps']:,}",
            f"{r['wall_s']:.2f}",
        ])
    return caption, header, rows


def table_markdown(caption: str, header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """The summary as a Markdown table (numbers right-aligned)."""
    n_text = len(header) - 7  # the cell's fields, then the numbers
    out = [f"{caption}\n" if caption else "", "| " + " | ".join(header) + " |",
           "| " + " | ".join("---" if i < n_text else "---:" for i in range(len(header))) + " |"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(x for x in out if x) + "\n"


def table_text(caption: str, header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """The summary as aligned plain text."""
    n_text = len(header) - 7
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h)
              for i, h in enumerate(header)]

    def line(cells: Sequence[str]) -> str:
        return "  ".join(
            c.ljust(w) if i < n_text else c.rjust(w)
            for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        ).rstrip()

    out = [caption] if caption else []
    out += [line(header), line(["-" * w for w in widths])]
    out += [line(r) for r in rows]
    return "\n".join(out)


def plot_sweep(cells: Sequence[Cell], lines: Mapping[str, Mapping[str, Any]],
               x: str | None = None) -> Any:
    """Capture percentage (mean, 95% CI error bars) against the parameter ``x`` (default: the
    one with the most values), one series per combination of the other fields that differ
    (a set's overrides go by its label); with no parameter that varies, one point per cell.
    Needs matplotlib (the ``render`` extra)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    cells = [c for c in cells if c.key in lines]
    fields, varying, caption = _fields(cells)
    values = [dict(c.values) for c in cells]
    names = dict.fromkeys(k for v in values for k in v)
    axes = {k: {v[k] for v in values if k in v} for k in names}
    if x is None:
        cand = [k for k in varying if k in axes]
        x = max(cand, key=lambda k: len(axes[k])) if cand else None
    elif x not in axes:
        raise GridError(f"--x {x}: not a parameter of the grid ({', '.join(axes) or 'none'})")

    def differs_within_a_label(k: str) -> bool:  # else the label names it already
        seen: dict[str, set[str]] = {}
        for c in cells:
            seen.setdefault(c.label or "", set()).add(_fmt_value(fields[k](c)))
        return any(len(v) > 1 for v in seen.values())

    legend = [k for k in varying if k != x and (k == "label" or differs_within_a_label(k))]
    fig, ax = plt.subplots(figsize=(8, 5))
    series: dict[str, list[tuple[float, Mapping[str, Any]]]] = {}
    for i, c in enumerate(cells):
        name = ", ".join(
            _fmt_value(fields[k](c)) if k == "label" else f"{k} {_fmt_value(fields[k](c))}"
            for k in legend
        )
        xv = dict(c.values)[x] if x is not None else float(i)
        series.setdefault(name if x is not None else "", []).append((xv, lines[c.key]))
    for name, pts in series.items():
        pts.sort(key=lambda p: p[0])
        m = [p[1]["capture_pct_mean"] for p in pts]
        ci = [p[1]["capture_pct_ci95"] or [mi, mi] for mi, p in zip(m, pts, strict=True)]
        err = [[mi - lo for mi, (lo, _) in zip(m, ci, strict=True)],
               [hi - mi for mi, (_, hi) in zip(m, ci, strict=True)]]
        ax.errorbar([p[0] for p in pts], m, yerr=err, marker="o", ms=4, capsize=3, lw=1.5,
                    ls="-" if x is not None else "none", label=name or None)
    if x is None:
        ax.set_xticks(range(len(cells)), [c.short() for c in cells], rotation=60, ha="right",
                      fontsize=7)
    else:
        ax.set_xlabel("cone half-angle Φ [degrees]" if x == "phi_deg" else x)
    ax.set_ylabel("capture percentage (mean, 95% CI)")
    ax.grid(alpha=0.3)
    ax.set_title(f"cone-eval sweep: {len(cells)} cells" + (f"\n{caption}" if caption else ""),
                 fontsize=9)
    if x is not None and legend:
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2)
    return fig
