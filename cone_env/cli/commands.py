"""``cone-eval run``, ``bounds``, ``abstract`` and ``convert``."""

from __future__ import annotations

import argparse
import shlex
import time
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    pass

from cone_env.cli.args import (
    UserError,
    _game_params,
)
from cone_env.cli.io import (
    _check_output,
    _check_size,
    _ci_text,
    _make_policies,
    _pct,
    _progress,
    _save_figure,
    _table_stream,
    _write_json,
)


def cmd_run(args: argparse.Namespace) -> int:
    """``cone-eval run``."""
    from cone_env.evaluate import evaluate

    params = _game_params(args)
    _check_size(params, args.trials)
    _check_output(args.json, "--json")
    _check_output(args.plot, "--plot", figure=True)
    pol_d, pol_a = _make_policies(args.defender, args.attacker, params, args.trust_model)
    res = evaluate(
        pol_d,
        pol_a,
        params,
        trials=args.trials,
        seed=args.seed,
        progress=_progress(args),
        workers=args.workers,
    )
    res.defender, res.attacker = args.defender, args.attacker
    d = res.to_dict()
    m = d["capture_pct_mean"]
    n_eng = res.trials * res.attackers
    lines = [
        f"{args.defender} (defender) vs {args.attacker} (attacker): "
        f"{res.trials} trials x {res.attackers} arrivals, seed {args.seed}",
        f"params: {params.short()}, dt={params.dt:g}, capture_radius={params.capture_radius:g}",
        "",
        f"  capture %     {_pct(m)}   95% CI {_ci_text(d['capture_pct_ci95'])}",
    ]
    for k in ("captures", "breaches", "evasions", "timeouts"):
        lines.append(f"  {k:<12}{d[k]:>8}   ({100.0 * d[k] / n_eng:.1f}% of {n_eng} engagements)")
    rate = d["env_steps_per_s"]
    lines.append(
        f"  env steps   {d['env_steps']:>8}   ({rate:,.0f} steps/s)"
        if rate
        else f"  env steps   {d['env_steps']:>8}"
    )
    lines.append(f"  wall time   {d['wall_s']:>8.2f} s")
    print("\n".join(lines), file=_table_stream(args))
    if args.json:
        _write_json(d, args.json)
    if args.plot:
        from cone_env.figures import fig_capture_percentage_full

        fig = fig_capture_percentage_full(
            params,
            res.curve,
            bounds=True,
            title=f"{args.defender} (defender) vs {args.attacker} (attacker)   [{params.short()}]",
        )
        _save_figure(fig, args.plot)
    return 0


def cmd_bounds(args: argparse.Namespace) -> int:
    """``cone-eval bounds``."""
    from cone_env.experiments import theory_bounds

    params = _game_params(args)
    _check_size(params, steps=False)  # the bound curves are N long
    _check_output(args.json, "--json")
    b = theory_bounds(params, args.attackers)
    a = params.assumptions()
    print(
        "\n".join(
            [
                f"bounds on the capture percentage (Lemmas 4-5)   [{params.short()}]",
                f"  p* (lower, capture-cone corner)   {b['p_star']:.4f}",
                f"  q* (upper, AC mid-TSR)            {b['q_star']:.4f}",
                f"  lower bound at N={args.attackers:<6}         {b['lower_pct']:.2f} %",
                f"  upper bound at N={args.attackers:<6}         {b['upper_pct']:.2f} %",
                f"  lower bound, stationary           {b['stationary_lower_pct']:.2f} %",
                f"  upper bound, stationary           {b['stationary_upper_pct']:.2f} %",
                f"  Assumption 1: {'holds' if a.assumption1 else 'does NOT hold'}; "
                f"Assumption 2: {'holds' if a.assumption2 else 'does NOT hold'}",
            ]
        ),
        file=_table_stream(args),
    )
    if args.json:
        _write_json(b, args.json)
    return 0


def cmd_abstract(args: argparse.Namespace) -> int:
    """``cone-eval abstract``."""
    from cone_env.experiments import abstract_run, abstract_to_dict, theory_bounds

    params = _game_params(args)
    _check_size(params, args.trials, steps=False)  # no dynamics: dt plays no part
    _check_output(args.json, "--json")
    _check_output(args.plot, "--plot", figure=True)
    t0 = time.perf_counter()
    mc = abstract_run(params, args.trials, args.attackers, args.seed, progress=_progress(args))
    wall = time.perf_counter() - t0
    d = abstract_to_dict(mc, params, args.seed, wall)
    b = theory_bounds(params, args.attackers)
    for k in ("p_star", "q_star", "lower_pct", "upper_pct"):
        d[k] = b[k]
    n_eng = args.trials * args.attackers
    print(
        "\n".join(
            [
                f"abstract Monte-Carlo of Algorithm 1: {args.trials} trials x {args.attackers} "
                f"arrivals, seed {args.seed}   [{params.short()}]",
                "",
                f"  capture %     {_pct(d['capture_pct_mean'])}   95% CI "
                f"{_ci_text(d['capture_pct_ci95'])}",
                f"  captures    {d['captures']:>8}   "
                f"({100.0 * d['captures'] / n_eng:.1f}% of {n_eng})",
                f"  breaches    {d['breaches']:>8}",
                f"  bounds at N   {b['lower_pct']:.2f} .. {b['upper_pct']:.2f} %",
                f"  wall time   {wall:>8.2f} s",
            ]
        ),
        file=_table_stream(args),
    )
    if args.json:
        _write_json(d, args.json)
    if args.plot:
        from cone_env.figures import fig_capture_percentage

        fig = fig_capture_percentage(
            params, n_trials=args.trials, n_arrivals=args.attackers, result=mc
        )
        _save_figure(fig, args.plot)
    return 0


# ------------------------------------------------------------------------------ main
def cmd_convert(args: argparse.Namespace) -> int:
    from cone_env.baselines.sb3 import load_model, policy_file_from_sb3

    if not args.out.endswith(".npz"):
        raise UserError(f"OUT {args.out}: a policy file ends in .npz")
    try:
        model = load_model(args.model, trusted=args.trust_model)
        command = shlex.join(["cone-eval", "convert", args.model, args.out, "--role", args.role,
                              "--trust-model"])
        path = policy_file_from_sb3(model, args.out, args.role, name=args.name, command=command)
    except ValueError as e:
        raise UserError(str(e)) from None
    print(f"wrote {path}")
    return 0
