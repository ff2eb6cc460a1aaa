"""Log a grid task (MAgent2) to Rerun in 2D: walls once, agents and cargo/prey every step.

Entity paths (grid cells are unit squares, x to the right, y down as in MAgent):
    grid/walls      the border ring (static)
    grid/agents     agents, labelled with their names (per step)
    grid/targets    cargo or prey; radius and colour follow health, dead ones are dropped (per step)
    grid/visibility lines between agents that see each other (per step)
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from avgm_arms.recording.stream import Recording

AGENT_COLOR = [230, 120, 40]
WALL_COLOR = [90, 90, 100]


class GridSceneLogger:
    def __init__(self, rec: Recording, env):
        self.rec, self.env = rec, env
        size = env.cfg.map_size
        ring = [(x, y) for x in range(size) for y in range(size) if x in (0, size - 1) or y in (0, size - 1)]
        rec.rec.log("grid/walls", rr.Boxes2D(centers=np.array(ring) + 0.5, half_sizes=[[0.5, 0.5]] * len(ring),
                                             colors=[WALL_COLOR], draw_order=1.0), static=True)

    def view(self) -> rrb.View:
        return rrb.Spatial2DView(origin="grid", name=self.env.cfg.task)

    def series_views(self) -> list[rrb.View]:
        return []

    def log_reset(self) -> None:
        self._log_cells(None)

    def log_step(self, infos: dict, t0: float) -> None:
        self._log_cells(infos)

    def _log_cells(self, infos: dict | None) -> None:
        env, rec = self.env, self.rec
        rec.set_time(rec.sim_time if infos is None else rec.sim_time + 1.0,
                     rec.macro_step if infos is None else rec.macro_step + 1)
        agents = env.pos + 0.5
        rec.rec.log("grid/agents", rr.Points2D(agents, radii=0.35, colors=[AGENT_COLOR],
                                               labels=env.possible_agents, draw_order=3.0))
        alive = env.target_alive
        health = np.clip(env.target_health[alive], 0.0, 1.0)
        colors = np.stack([40 + 0 * health, 80 + 150 * health, 200 - 100 * health], 1).astype(np.uint8)
        rec.rec.log("grid/targets", rr.Points2D(env.target_pos[alive] + 0.5, radii=0.15 + 0.25 * health,
                                                colors=colors, draw_order=2.0))
        if infos is not None:
            lines = [[agents[i], agents[j]] for i, a in enumerate(env.possible_agents)
                     for j in np.flatnonzero(infos[a]["visible"]) if i < j]
            rec.rec.log("grid/visibility", rr.LineStrips2D(lines, colors=[[250, 200, 60]], radii=0.03))
