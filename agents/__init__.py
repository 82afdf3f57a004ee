"""The paper's analytic defender and attacker as scripted policies."""

from cone_env.agents.attacker import MODE_NAMES, AnalyticAttacker
from cone_env.agents.defender import AnalyticDefender

__all__ = ["MODE_NAMES", "AnalyticAttacker", "AnalyticDefender"]
