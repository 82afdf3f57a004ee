"""``REPORT.md`` of ``cone-eval paper`` from its ``summary.json`` (:func:`report_markdown`):
paper vs ours, the claims with their verdicts, every experiment's table, the
diagnostics, wall times and the command."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from cone_env.params import GameParams

__all__ = ["report_markdown"]


def _f(x: float | None, spec: str = ".2f") -> str:
    return "–" if x is None else format(x, spec)


def _ci(ci: Sequence[float] | None) -> str:
    return "" if ci is None else f" [{ci[0]:.2f}, {ci[1]:.2f}]"


def _row(*cells: str) -> str:
    return "| " + " | ".join(cells) + " |"


def _verdict(h: bool | None) -> str:
    return "not tested" if h is None else ("**holds**" if h else "**does not hold**")


def report_markdown(summary: dict[str, Any]) -> str:
    """``REPORT.md`` of ``cone-eval paper``: paper vs ours, the claims with verdicts, every
    experiment's table, the diagnostics, wall times and the command."""
    s = summary
    out: list[str] = []
    w = out.append
    w("# cone-eval paper: the paper's experiments, theory and full dynamics\n")
    w(f"Command: `{s['command'] or 'cone-eval paper'}`  ")
    w(
        f"cone-env {s['version']}; {s['trials']} trials × {s['attackers']} arrivals per run, "
        f"seed {s['seed']} (every run uses the same per-trial seeds, hence the same arrival "
        f"angles); total wall time {s['wall_s']:.1f} s, "
        + (
            f"every run a Ray task of one process ({s['ray']['cpus']} CPUs, "
            f"{s['ray']['nodes']} node(s)).  "
            if s.get("ray")
            else f"full-dynamics runs on {s['full_dynamics'].get('workers', 1)} process(es) "
            "each.  "
        )
    )
    p = GameParams.from_dict(s["params"])
    w(f"Base parameters: {p.short()}, dt={p.dt:g}, capture_radius={p.capture_radius:g}.")
    if s["trials"] != 100 or s["attackers"] != 200:
        w(
            "\n> The paper's numbers are for 100 trials × 200 arrivals; this run used other "
            "sizes, so its differences are not a reproduction check."
        )
    w("\n## Paper vs ours\n")
    w("| quantity | paper | ours (95% CI) | ours − paper |")
    w("| --- | ---: | ---: | ---: |")
    for r in s["numbers"]:
        fmt = ".4f" if r["quantity"].startswith(("p*", "q*")) else ".2f"
        w(
            _row(
                r["quantity"],
                _f(r["paper"], fmt),
                _f(r["ours"], fmt) + _ci(r["ours_ci95"]),
                _f(r["diff"], "+" + fmt),
            )
        )
    w("\n## The paper's qualitative claims, decided from the numbers\n")
    w("| where | claim | verdict | rule | evidence |")
    w("| --- | --- | --- | --- | --- |")
    for c in s["claims"]:
        w(_row(c["where"], c["claim"], _verdict(c["holds"]), c["rule"], c["evidence"]))

    fd = s["full_dynamics"]
    th = s["theory"]
    w("\n## Experiment 1: theory (Fig. capture_distribution, engagementset, capture_percentage)\n")
    w(
        _row(
            "p*",
            "q*",
            "lower at N",
            "upper at N",
            "stationary lower",
            "stationary upper",
            "abstract MC (95% CI)",
        )
    )
    w("| ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    ab = th["abstract"]
    w(
        _row(
            f"{th['p_star']:.4f}",
            f"{th['q_star']:.4f}",
            f"{th['lower_pct']:.2f}",
            f"{th['upper_pct']:.2f}",
            f"{th['stationary_lower_pct']:.2f}",
            f"{th['stationary_upper_pct']:.2f}",
            f"{ab['capture_pct_mean']:.2f}{_ci(ab['capture_pct_ci95'])}",
        )
    )
    w("\n## Experiment 2: full dynamics, analytic vs analytic (Fig. capture_percentage)\n")
    w(
        f"Mean capture percentage after {s['attackers']} arrivals: "
        f"**{fd['capture_pct_mean']:.2f}%**{_ci(fd['capture_pct_ci95'])}; paper (Monte-Carlo) "
        f"{s['paper']['mc_mean_pct']:.2f}, our abstract Monte-Carlo {ab['capture_pct_mean']:.2f}. "
        f"Outcomes: {fd['captures']} captures, {fd['breaches']} breaches, {fd['evasions']} "
        f"evasions, {fd['timeouts']} timeouts; {fd['env_steps']:,} steps in {fd['wall_s']:.1f} s.\n"
    )
    w("Diagnostics (`cone_env.diagnostics.diagnostics`):\n")
    w("| diagnostic | value |")
    w("| --- | --- |")
    for k, v in _flatten(fd["diagnostics"]):
        w(f"| {k} | {_fmt_any(v)} |")

    sw = s.get("angle_sweep")
    if sw:
        w("\n## Experiment 3: capture percentage against Φ (Fig. angle_variation)\n")
        head = " | ".join(f"{st['label']}: full (95% CI) | abstract" for st in sw["sets"])
        w(f"| Φ [°] | {head} |")
        w("| ---: |" + " ---: | ---: |" * len(sw["sets"]))
        for i, deg in enumerate(sw["angles_deg"]):
            cells = []
            for st in sw["sets"]:
                f_, a_ = st["full"][i], st["abstract"][i]
                cells.append(
                    f"{f_['capture_pct_mean']:.2f}{_ci(f_['capture_pct_ci95'])} | "
                    f"{a_['capture_pct_mean']:.2f}"
                )
            w(f"| {deg:g} | " + " | ".join(cells) + " |")
    comp = s.get("algo_compare")
    if comp:
        w("\n## Experiment 4: algorithm comparison (Fig. algo_compare)\n")
        w(
            _row(
                "defender – attacker",
                "capture % (95% CI)",
                "captures",
                "breaches",
                "evasions",
                "timeouts",
                "wall [s]",
            )
        )
        w("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
        for r in comp["pairings"]:
            w(
                _row(
                    f"{r['label']} ({r['defender']} vs {r['attacker']})",
                    f"{r['capture_pct_mean']:.2f}{_ci(r['capture_pct_ci95'])}",
                    *(str(r[k]) for k in ("captures", "breaches", "evasions", "timeouts")),
                    f"{r['wall_s']:.1f}",
                )
            )
    conv = s.get("convergence")
    w("\n## Experiment 5: step-size convergence\n")
    if conv:
        w("| run | dt | capture_radius | capture % (95% CI) | env steps | wall [s] |")
        w("| --- | ---: | ---: | ---: | ---: | ---: |")
        for name in ("default", "half"):
            r = conv[name]
            w(
                f"| {name} | {r['dt']:g} | {r['capture_radius']:g} | {r['capture_pct_mean']:.2f}"
                f"{_ci(r['capture_pct_ci95'])} | {r['env_steps']:,} | {r['wall_s']:.1f} |"
            )
        d = conv["difference"]
        w(
            f"\nPaired difference (half − default, same seeds): **{d['mean']:+.3f}** pp "
            f"[{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}]; tolerance ±{conv['tolerance_pp']:g} pp."
        )
    else:
        w("Skipped (`--skip-convergence`).")
    w("\n## Wall times\n")
    w("| run | parameters | wall [s] | env steps |")
    w("| --- | --- | ---: | ---: |")
    for r in s["runs"]:
        who = (
            f"{r['defender']} vs {r['attacker']}"
            if r["kind"] == "full"
            else "abstract (Algorithm 1)"
        )
        steps = "–" if r["env_steps"] is None else f"{r['env_steps']:,}"
        w(f"| {who} | {r['params']} | {r['wall_s']:.2f} | {steps} |")
    figs = s.get("figures") or []
    if figs:
        w("\n## Figures\n")
        for f in figs:
            w(f"### {f}\n\n![{f}]({f})\n")
    return "\n".join(out) + "\n"


def _flatten(d: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    for k, v in d.items():
        if isinstance(v, dict):
            out.extend(_flatten(v, f"{prefix}{k}."))
        else:
            out.append((f"{prefix}{k}", v))
    return out


def _fmt_any(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)
