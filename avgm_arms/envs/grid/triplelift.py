"""TripleLift (paper Table 2): 3 agents, 3 immobile cargo on a 6 x 6 map (4 x 4 inside MAgent's border
walls); a cargo attacked by ``min_lifters`` (3) or more agents in one step is lifted and pays
R = 2; every attacking agent that lifted nothing pays P = 0.005. Cargo never breaks, so an episode
always lasts ``max_steps`` (100). See :mod:`avgm_arms.envs.grid.core` for observations and state.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from avgm_arms.envs.grid import core


class Config(core.CargoConfig):
    """Grid triplelift (the ``env`` section of a config file)."""

    task: Literal["grid_triplelift"] = "grid_triplelift"
    min_lifters: int = Field(3, ge=1, description="k: agents that must attack a cargo together to lift it")
    reward: core.Reward = 2.0
    penalty: core.Penalty = 0.005


class Env(core.CargoEnv):
    """Grid triplelift; agents ``agent_0 .. agent_{N-1}``."""

    metadata = {"name": "grid_triplelift_v0", "render_modes": [], "is_parallelizable": True}
