"""Tiger (paper Table 2): 4 agents, 4 prey on a 7 x 7 map (5 x 5 inside MAgent's border walls).
Prey move at random as in pursuit, but every attack deals 1 damage; a prey dies (MAgent removes it)
when its health falls below 0 (MAgent's rule: exactly 0 survives) and recovers ``prey_recover``
health each step, up to ``prey_hp``. A prey attacked by ``min_attackers`` (2)
or more agents in one step is captured and pays R = 1.5 times its health fraction *before* the attack,
so healthy prey pay most and a killed prey pays nothing for the rest of the episode; every attacking
agent that captured nothing pays P = 0.3. The episode ends when every prey is dead (terminated) or
after ``max_steps`` (100).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from avgm_arms.envs.grid import core


class Config(core.PreyConfig):
    """Grid tiger (the ``env`` section of a config file)."""

    task: Literal["grid_tiger"] = "grid_tiger"
    prey_hp: float = Field(5.0, gt=0, description="prey health; each attack deals 1")
    prey_recover: float = Field(0.5, ge=0, description="health a prey recovers each step (up to prey_hp)")


class Env(core.PreyEnv):
    """Grid tiger; agents ``agent_0 .. agent_{N-1}``."""

    metadata = {"name": "grid_tiger_v0", "render_modes": [], "is_parallelizable": True}
    lethal = True
    health_scaled = True

    def __init__(self, cfg: Config):
        super().__init__(cfg, target_hp=cfg.prey_hp, target_recover=cfg.prey_recover)
