"""Runner: steps ``n_envs`` environments together, one batched forward pass per step, and fills
episode arrays for the replay buffer (layout of :class:`~avgm_arms.buffer.EpisodeBatch`).
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch

from avgm_arms.buffer import empty_episodes
from avgm_arms.rollout import EpisodeStats


class Runner:
    """Owns ``n_envs`` environments of one task; ``run`` plays one episode in each."""

    def __init__(self, make_env: Callable[[], object], n_envs: int):
        self.envs = [make_env() for _ in range(n_envs)]
        self.info = self.envs[0].info
        self.agents = list(self.envs[0].possible_agents)

    def _store(self, data, e: int, t: int, env, obs: dict, infos: dict) -> None:
        data["obs"][e, t] = np.stack([obs[a] for a in self.agents])
        data["state"][e, t] = env.state()
        data["visible"][e, t] = np.stack([infos[a]["visible"] for a in self.agents])
        data["relative"][e, t] = np.stack([infos[a]["relative"] for a in self.agents])

    def run(self, learner, epsilon: float, seeds: list[int], generator: torch.Generator):
        """One episode per env (env e reset with ``seeds[e]``); returns (episode arrays, [EpisodeStats])."""
        n_envs, limit, n = len(self.envs), self.info.episode_limit, self.info.n_agents
        data = empty_episodes(self.info, n_envs)
        for e, env in enumerate(self.envs):
            obs, infos = env.reset(seed=int(seeds[e]))
            self._store(data, e, 0, env, obs, infos)
        active = np.ones(n_envs, bool)
        stats = [EpisodeStats(n) for _ in range(n_envs)]
        hidden = learner.init_hidden(n_envs, n)
        for t in range(limit):
            acts, hidden = learner.act(torch.from_numpy(data["obs"][:, t]), hidden, epsilon, generator)
            acts = acts.numpy()
            for e in np.flatnonzero(active):
                env = self.envs[e]
                obs, rew, term, trunc, infos = env.step({a: int(acts[e, i]) for i, a in enumerate(self.agents)})
                self._store(data, e, t + 1, env, obs, infos)
                data["actions"][e, t] = acts[e]
                data["reward"][e, t] = np.mean([rew[a] for a in self.agents])
                done_term = any(term.values())
                data["terminated"][e, t] = float(done_term)
                data["mask"][e, t] = 1.0
                data["success"][e, t] = float(stats[e].add(rew, infos))
                if done_term or any(trunc.values()):
                    active[e] = False
            if not active.any():
                break
        return data, stats


def summarise(stats: list[EpisodeStats]) -> dict[str, float]:
    """Means over episodes: return_per_agent, success_rate, lone_lift_rate, episode length."""
    if not stats:
        return {}
    return {
        "return_per_agent": float(np.mean([s.return_per_agent for s in stats])),
        "success_rate": float(np.mean([s.success for s in stats])),
        "lone_lift_rate": float(np.mean([s.lone_lift_rate for s in stats])),
        "episode_length": float(np.mean([s.steps for s in stats])),
        "episodes": len(stats),
    }
