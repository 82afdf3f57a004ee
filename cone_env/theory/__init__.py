"""The paper's theory as tested, vectorised numpy code (SPEC section 3).

Sections "Game Analysis" to "Bounds on Capture Percentage" of Pourghorban & Maity,
"Multi-Attacker Single-Defender Target Defense in Conical Environments". Every public
function cites its equation / lemma label; ``docs/theory.md`` lists where we deviate from
the printed text and why.

Conventions
-----------
* **Relative engagement angle.** ``theta = theta_eng - theta_a0``: ``0`` puts the
  engagement point radially *outward* from the attacker, ``pi`` between the attacker and
  the target centre (the angle of eq. Maxanglesep, whose ``r_eng`` has ``cos(theta)``).
* ``theta_a0`` is the attacker's entry angle; at time ``tau`` the attacker is at
  ``a(tau) u(theta_a0)`` with ``a = r0 + rho_t - nu tau`` (eq. xaxd_taue), the defender's
  engagement point at ``x_A + rho_a u(theta_a0 + theta)`` and the AC centre at
  ``x_A - beta rho_a u(theta_a0 + theta)`` with radius ``gamma rho_a`` (eq. AC2).
* Arrays broadcast over leading axes; points are ``(..., 2)``.
* No NaN leaves a public function. Sentinels: ``theta_max = -inf`` means "no separation is
  reachable" (P is then 0); a half-width of ``+inf`` means "every arrival is capturable"
  (through the centre). Bad input (wrong shapes, non-finite values) raises ``ValueError``
  naming the argument.
* Readings of ambiguous passages are options with the defaults marked:
  ``engagement`` in {"tangent"*, "full"}, ``lemma3`` in {"exact"*, "paper"},
  ``nonconvex`` in {"paper"*, "cap", "geodesic"}, closed-form ``form`` in
  {"corrected"*, "paper", "inside"}, Markov ``indexing`` in {"start"*, "end"}.
"""

from cone_env.theory.bounds import (
    INDEXINGS,
    MonteCarloResult,
    abstract_monte_carlo,
    markov_bound_curve,
    markov_stationary,
    p_star,
    q_star,
    q_star_point,
    simulate_two_state_chain,
)
from cone_env.theory.capture import (
    LEMMA3,
    NONCONVEX,
    CaptureTable,
    PModel,
    capture_point,
    capture_probability,
    capture_table,
    capture_table_lookup,
    capture_table_point,
    p_model,
)
from cone_env.theory.conditions import (
    CLOSED_FORMS,
    attacker_distance,
    critical_theta_guard_rhs,
    critical_theta_rhs,
    critical_times,
    distance_to_target,
    engagement_configuration,
    escape_condition,
    escape_condition_exact,
    escape_margin_exact,
    guard_condition,
    guard_condition_exact,
    guard_margin_exact,
    in_engagement_set,
    m_guard,
    m_hat_escape,
    max_radius_in_sector,
    tangent_attacker_distance,
    tangent_theta,
)
from cone_env.theory.full_search import stackelberg_full
from cone_env.theory.reach import (
    ENGAGEMENTS,
    ThetaMaxTable,
    approach_unsensed,
    engagement_radius,
    engagement_samples,
    lemma2_holds,
    theta_max,
    theta_max_r,
    theta_max_table,
)
from cone_env.theory.stackelberg import (
    TIE_TOL,
    StackelbergResult,
    stackelberg_simplified,
)

__all__ = [
    "CLOSED_FORMS",
    "ENGAGEMENTS",
    "INDEXINGS",
    "LEMMA3",
    "NONCONVEX",
    "TIE_TOL",
    "CaptureTable",
    "MonteCarloResult",
    "PModel",
    "StackelbergResult",
    "ThetaMaxTable",
    "abstract_monte_carlo",
    "approach_unsensed",
    "attacker_distance",
    "capture_point",
    "capture_probability",
    "capture_table",
    "capture_table_lookup",
    "capture_table_point",
    "critical_theta_guard_rhs",
    "critical_theta_rhs",
    "critical_times",
    "distance_to_target",
    "engagement_configuration",
    "engagement_radius",
    "engagement_samples",
    "escape_condition",
    "escape_condition_exact",
    "escape_margin_exact",
    "guard_condition",
    "guard_condition_exact",
    "guard_margin_exact",
    "in_engagement_set",
    "lemma2_holds",
    "m_guard",
    "m_hat_escape",
    "markov_bound_curve",
    "markov_stationary",
    "max_radius_in_sector",
    "p_model",
    "p_star",
    "q_star",
    "q_star_point",
    "simulate_two_state_chain",
    "stackelberg_full",
    "stackelberg_simplified",
    "tangent_attacker_distance",
    "tangent_theta",
    "theta_max",
    "theta_max_r",
    "theta_max_table",
]
