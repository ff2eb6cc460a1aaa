"""Lift (paper Table 2): 3 agents, 3 immobile cargo on a 6 x 6 map (4 x 4 inside MAgent's border
walls); a cargo attacked by ``min_lifters`` (2) or more agents in one step is lifted and pays
R = 1; every attacking agent that lifted nothing pays P = 0.3. Cargo never breaks, so an episode
always lasts ``max_steps`` (100). See :mod:`avgm_arms.envs.grid.core` for observations and state.
"""

from __future__ import annotations

from typing import Literal

import pydantic
from pydantic import Field

from avgm_arms.config import StrictModel
from avgm_arms.envs.grid import core


class Config(StrictModel):
    """Grid lift (the ``env`` section of a config file)."""

    task: Literal["grid_lift"] = "grid_lift"
    n_agents: int = Field(3, ge=1, le=64, description="number of agents")
    n_cargo: int = Field(3, ge=1, le=64, description="number of cargo (immobile, unbreakable)")
    min_lifters: int = Field(2, ge=1, description="k: agents that must attack a cargo together to lift it")
    map_size: core.MapSize = 6
    reward: core.Reward = 1.0
    penalty: core.Penalty = 0.3
    view_range: core.ViewRange = 5
    max_neighbours: core.MaxNeighbours = 3
    max_steps: core.MaxSteps = 100
    seed: core.Seed = None

    @pydantic.model_validator(mode="after")
    def _fits(self):
        core.check_fits(self, self.n_agents, self.n_cargo, self.min_lifters)
        return self


class Env(core.GridEnv):
    """Grid lift; agents ``agent_0 .. agent_{N-1}``."""

    metadata = {"name": "grid_lift_v0", "render_modes": [], "is_parallelizable": True}
    lift_task = True

    def __init__(self, cfg: Config):
        super().__init__(cfg, cfg.n_agents, cfg.n_cargo, cfg.min_lifters)
