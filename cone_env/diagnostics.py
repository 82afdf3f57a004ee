"""What an evaluation's engagements say beyond their outcomes: the plan-versus-outcome
diagnostics of the analytic pair (:func:`diagnostics`) and the per-phase shares of any
pair (:func:`phase_diagnostics`, :func:`phase_row`), from an
:class:`~cone_env.evaluate.EvalResult`."""

from __future__ import annotations

from typing import Any

import numpy as np

from cone_env.core import Event
from cone_env.evaluate import EvalResult

__all__ = ["PHASES", "diagnostics", "phase_diagnostics", "phase_row"]


def diagnostics(result: EvalResult) -> dict[str, Any]:
    """What only full dynamics shows, for a run whose defender keeps an engagement log
    (the analytic defender):

    * ``sensed_before_plan``: share of planned captures in which the attacker sensed
      the defender before the planned engagement (Lemma 2, lemma:sufficiency, says
      never);
    * ``planned_capture_not_captured``: share of planned captures that ended
      otherwise, with the outcomes;
    * ``capture_offset_from_planned_ac``: signed distance of each capture point from
      the Apollonius circle the pursuit was built on (negative: inside);
    * ``not_at_centre_after_restart``: share of arrivals following an engagement
      without capture at which the defender was more than one step from the centre
      (Algorithm 1 puts it there at once).
    """
    log = result.policy_logs.get("defender")
    if log is None:
        raise ValueError("diagnostics need a defender that keeps an engagement log (analytic)")
    o = result.outcomes
    planned = log["capturable"]
    captured = o == Event.CAPTURE
    n_planned = int(planned.sum())
    failed = planned & ~captured
    cap_planned = planned & captured
    c = log["ac_centre"][cap_planned]
    r = log["ac_radius"][cap_planned]
    offset = np.sqrt(((result.event_points[cap_planned] - c) ** 2).sum(-1)) - r
    after = np.zeros_like(captured)
    after[:, 1:] = ~captured[:, :-1]  # the previous engagement ended without capture
    dist0 = np.sqrt((log["xd0"] ** 2).sum(-1))
    step = result.params.dt
    away = after & (dist0 > step)

    def share(num: np.ndarray | int, den: int) -> float | None:
        return float(np.sum(num)) / den if den else None

    out: dict[str, Any] = {
        "planned_captures": n_planned,
        "planned_capture_share": share(planned, planned.size),
        "sensed_before_plan": share(log["sensed_early"] & planned, n_planned),
        "planned_capture_not_captured": share(failed, n_planned),
        "planned_capture_outcomes": {
            "breach": int((failed & (o == Event.BREACH)).sum()),
            "evasion": int((failed & (o == Event.EVASION)).sum()),
            "timeout": int((failed & (o == Event.TIMEOUT)).sum()),
        },
        "unplanned_captures": int((~planned & captured).sum()),
        "capture_offset_from_planned_ac": {
            "mean": float(offset.mean()) if offset.size else None,
            "min": float(offset.min()) if offset.size else None,
            "max": float(offset.max()) if offset.size else None,
            "p95_abs": float(np.percentile(np.abs(offset), 95)) if offset.size else None,
        },
        "arrivals_after_no_capture": int(after.sum()),
        "not_at_centre_after_restart": share(away, int(after.sum())),
        "mean_distance_from_centre_after_restart": float(dist0[after].mean())
        if after.any()
        else None,
    }
    att = result.policy_logs.get("attacker")
    if att is not None and "mode" in att:
        from cone_env.agents.attacker import MODE_NAMES

        modes = att["mode"][planned]
        out["attacker_choice_when_capture_planned"] = {
            name: int((modes == i).sum()) for i, name in enumerate(MODE_NAMES) if i > 0
        } | {"never_sensed": int((modes < 0).sum())}
    return out


def phase_diagnostics(result: EvalResult) -> dict[str, float]:
    """Where any defender loses engagements, read from the analytic attacker's log.

    Shares of all engagements: ``never_sensed`` (the attacker never sensed the
    defender: the approach failed, the attacker went straight in), ``sensed_breach`` /
    ``sensed_evade`` (sensed where the Apollonius circle let the attacker win: the
    approach ended in a bad place), ``sensed_capture`` (sensed where capture was
    certain) and ``capture_lost`` (of those, the ones not captured: the pursuit
    failed). ``ValueError`` unless the attacker keeps a decision log.
    """
    log = result.policy_logs.get("attacker")
    if log is None or "mode" not in log:
        raise ValueError("phase diagnostics need an attacker that logs its decisions (analytic)")
    from cone_env.agents.attacker import BREACH, CAPTURE, EVADE

    mode = log["mode"]
    captured = result.outcomes == Event.CAPTURE
    n = mode.size
    sensed_capture = mode == CAPTURE
    return {
        "never_sensed": float((mode < 0).sum()) / n,
        "sensed_breach": float((mode == BREACH).sum()) / n,
        "sensed_evade": float((mode == EVADE).sum()) / n,
        "sensed_capture": float(sensed_capture.sum()) / n,
        "capture_lost": float((sensed_capture & ~captured).sum())
        / max(int(sensed_capture.sum()), 1),
    }


PHASES = ("never_sensed", "sensed_breach", "sensed_evade", "sensed_capture", "capture_lost")
"""The keys of :func:`phase_diagnostics`, in the order of :func:`phase_row`."""


def phase_row(result: EvalResult) -> list[float | str]:
    """:func:`phase_diagnostics` as a row of a CSV log, blank when the attacker keeps no log."""
    try:
        ph = phase_diagnostics(result)
    except ValueError:
        return [""] * len(PHASES)
    return [ph[k] for k in PHASES]
