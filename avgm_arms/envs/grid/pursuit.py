"""Pursuit (paper Table 2): 4 agents, 4 prey on a 7 x 7 map (5 x 5 inside MAgent's border walls).
Prey escape at random (a uniformly random move, ``stay`` included, each step) and are never killed;
a prey attacked by ``min_attackers`` (2) or more agents in one step is captured and pays R = 1.5;
every attacking agent that captured nothing pays P = 0.3. Episodes last ``max_steps`` (100).
"""

from __future__ import annotations

from typing import Literal

from avgm_arms.envs.grid import core


class Config(core.PreyConfig):
    """Grid pursuit (the ``env`` section of a config file)."""

    task: Literal["grid_pursuit"] = "grid_pursuit"


class Env(core.PreyEnv):
    """Grid pursuit; agents ``agent_0 .. agent_{N-1}``."""

    metadata = {"name": "grid_pursuit_v0", "render_modes": [], "is_parallelizable": True}
