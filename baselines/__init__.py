"""Baseline policies and the loader for SB3-trained challengers."""

from baselines.simple import (
    CenterDefender,
    PureEvaderAttacker,
    PurePursuitDefender,
    RadialAttacker,
    RandomPolicy,
)

__all__ = [
    "CenterDefender",
    "PureEvaderAttacker",
    "PurePursuitDefender",
    "RadialAttacker",
    "RandomPolicy",
]
