"""Baseline policies and the loader for SB3-trained challengers."""

from cone_env.baselines.simple import (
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
