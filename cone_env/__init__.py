"""cone-env: sequential multi-attacker, single-defender target defense in a cone.

PettingZoo module convention: ``cone_env.env()`` (AEC, wrapped),
``cone_env.raw_env`` (AEC, unwrapped) and ``cone_env.parallel_env()``.
"""

from cone_env.core import EVENT_NAMES, BatchGame, Event
from cone_env.gym_env import register_envs
from cone_env.params import PAPER_PARAMS, Assumptions, GameParams
from cone_env.pz_env import ConeDefenseParallelEnv, env, parallel_env, raw_env

__version__ = "0.1.0"

register_envs()

__all__ = [
    "EVENT_NAMES",
    "PAPER_PARAMS",
    "Assumptions",
    "BatchGame",
    "ConeDefenseParallelEnv",
    "Event",
    "GameParams",
    "__version__",
    "env",
    "parallel_env",
    "raw_env",
]
