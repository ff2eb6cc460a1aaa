"""avgm-arms: cooperative multi-arm manipulation for studying AVGM and value-decomposition MARL."""

from avgm_arms.config import ConfigError
from avgm_arms.envs import make_env

__all__ = ["ConfigError", "make_env"]
__version__ = "0.1.0"
