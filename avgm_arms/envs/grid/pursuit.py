"""Pursuit (paper Table 2): 4 agents, 4 prey on a 7 x 7 map (5 x 5 inside MAgent's border walls).
Prey escape at random (a uniformly random move, ``stay`` included, each step) and are never killed;
a prey attacked by ``min_attackers`` (2) or more agents in one step is captured and pays R = 1.5;
every attacking agent that captured nothing pays P = 0.3. Episodes last ``max_steps`` (100).
"""

from __future__ import annotations

from typing import Literal

import pydantic
from pydantic import Field

from avgm_arms.config import StrictModel
from avgm_arms.envs.grid import core


class Config(StrictModel):
    """Grid pursuit (the ``env`` section of a config file)."""

    task: Literal["grid_pursuit"] = "grid_pursuit"
    n_agents: int = Field(4, ge=1, le=64, description="number of agents (predators)")
    n_prey: int = Field(4, ge=1, le=64, description="number of prey (random movers, never killed)")
    min_attackers: int = Field(2, ge=1, description="k: agents that must attack a prey together to capture it")
    map_size: core.MapSize = 7
    reward: core.Reward = 1.5
    penalty: core.Penalty = 0.3
    view_range: core.ViewRange = 5
    max_neighbours: core.MaxNeighbours = 3
    max_steps: core.MaxSteps = 100
    seed: core.Seed = None

    @pydantic.model_validator(mode="after")
    def _fits(self):
        core.check_fits(self, self.n_agents, self.n_prey, self.min_attackers)
        return self


class Env(core.GridEnv):
    """Grid pursuit; agents ``agent_0 .. agent_{N-1}``."""

    metadata = {"name": "grid_pursuit_v0", "render_modes": [], "is_parallelizable": True}
    targets_move = True

    def __init__(self, cfg: Config):
        super().__init__(cfg, cfg.n_agents, cfg.n_prey, cfg.min_attackers)
