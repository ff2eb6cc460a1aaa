"""avgm-arms: cooperative multi-arm manipulation for studying AVGM and value-decomposition MARL."""

from avgm_arms.config import ConfigError
from avgm_arms.envs import make_env
from avgm_arms.envs import gym_face as _gym_face  # registers the Gymnasium ids avgm_arms/<task>-v0

__all__ = ["ConfigError", "make_env"]
__version__ = "0.1.0"
