"""Rerun recordings of rollouts (``avgm-arms record``, and periodic recordings during training)."""

from __future__ import annotations

import math
from pathlib import Path

from avgm_arms.config import ConfigError
from avgm_arms.recording.stream import Recording
from avgm_arms.rollout import Policy, run_episodes

DEFAULT_HZ = 50.0


class NoScene:
    """Tasks with nothing to draw (the matrix game): only the time series are recorded."""

    def view(self):
        import rerun.blueprint as rrb

        return rrb.TimeSeriesView(origin="team", name="team")

    def series_views(self) -> list:
        return []

    def log_reset(self) -> None:
        pass

    def log_step(self, infos: dict, t0: float) -> None:
        pass


def scene_logger(rec: Recording, env, hz: float):
    """The task's scene logger: 3D MuJoCo scene for co-lift, 2D grid for the grid tasks."""
    task = env.cfg.task
    if task == "colift":
        from avgm_arms.recording.mujoco_scene import MujocoSceneLogger

        return MujocoSceneLogger(rec, env, hz)
    if task.startswith("grid_"):
        from avgm_arms.recording.grid_scene import GridSceneLogger

        return GridSceneLogger(rec, env)
    return NoScene()


def record_episodes(env, act: Policy, path: str | Path, episodes: int, seed: int = 0,
                    hz: float = DEFAULT_HZ) -> list[dict]:
    """Roll out ``episodes`` episodes with ``act`` and write them to ``path`` (.rrd). Returns summaries."""
    if not (isinstance(hz, (int, float)) and math.isfinite(hz) and hz > 0):
        raise ConfigError(f"--hz: frames per simulated second must be a positive number, got {hz!r}")
    if not (isinstance(episodes, int) and episodes >= 1):
        raise ConfigError(f"--episodes: must be a positive integer, got {episodes!r}")
    with Recording(path, env.possible_agents, env.action_names) as rec:
        scene = scene_logger(rec, env, hz)
        rec.blueprint(scene.view(), scene.series_views())
        step_seconds = getattr(env, "last_step_seconds", lambda: 1.0)  # grid tasks: 1 s per step

        def on_reset(obs, infos):
            rec.begin_episode()
            scene.log_reset()

        def on_step(actions, rewards, infos, extras):
            t0 = rec.sim_time
            scene.log_step(infos, t0)
            rec.log_step(actions, rewards, infos, extras, duration=step_seconds())

        return list(run_episodes(env, act, episodes, seed=seed, on_reset=on_reset, on_step=on_step))
