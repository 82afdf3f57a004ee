"""The paper's analytic defender and attacker as scripted policies."""

from agents.attacker import MODE_NAMES, AnalyticAttacker
from agents.defender import AnalyticDefender

__all__ = ["MODE_NAMES", "AnalyticAttacker", "AnalyticDefender"]
