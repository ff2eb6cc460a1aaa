"""Lift (paper Table 2): 3 agents, 3 immobile cargo on a 6 x 6 map (4 x 4 inside MAgent's border
walls); a cargo attacked by ``min_lifters`` (2) or more agents in one step is lifted and pays
R = 1; every attacking agent that lifted nothing pays P = 0.3. Cargo never breaks, so an episode
always lasts ``max_steps`` (100). See :mod:`avgm_arms.envs.grid.core` for observations and state.
"""

from __future__ import annotations

from typing import Literal

from avgm_arms.envs.grid import core


class Config(core.CargoConfig):
    """Grid lift (the ``env`` section of a config file)."""

    task: Literal["grid_lift"] = "grid_lift"


class Env(core.CargoEnv):
    """Grid lift; agents ``agent_0 .. agent_{N-1}``."""

    metadata = {"name": "grid_lift_v0", "render_modes": [], "is_parallelizable": True}
