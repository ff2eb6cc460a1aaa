"""What ``avgm-arms record SOURCE`` plays: a trained run (greedy) or a config with a reference policy."""

from __future__ import annotations

from pathlib import Path

from avgm_arms.config import ConfigError, parse_overrides
from avgm_arms.envs import make_env
from avgm_arms.rollout import make_policy


def load_source(source: str, policy: str | None, overrides: list[str], seed: int = 0):
    """Return (env, policy) for a run directory or a config file / task name."""
    path = Path(source)
    if path.is_dir():
        if policy is not None:
            raise ConfigError("--policy: a run directory is played by its own greedy policy; omit --policy")
        from avgm_arms.run import load_run

        env, learner = load_run(path, overrides)
        return env, GreedyPolicy(env, learner)
    if not path.exists() and source.endswith((".yaml", ".yml")):
        raise ConfigError(f"SOURCE: '{source}' does not exist (expected a run directory or a config file)")
    env = make_env(source, **parse_overrides(overrides).get("env", {}))
    return env, make_policy(env, policy or "scripted", seed=seed)


class GreedyPolicy:
    """Greedy decentralised actions from a learner, with its credit assignment as extras.

    ``extras`` holds what the learner's ``explain`` reports (AVGM: ``q_p``, ``phi``, ``z``; the
    value-decomposition baselines: ``q``), each with a leading agent axis.
    """

    def __init__(self, env, learner):
        self.env, self.learner = env, learner
        self.hidden = None

    def reset(self) -> None:
        self.hidden = self.learner.init_hidden(1, len(self.env.possible_agents))

    def __call__(self, obs: dict, infos: dict):
        import numpy as np
        import torch

        agents = self.env.possible_agents
        x = torch.from_numpy(np.stack([obs[a] for a in agents]))[None]  # (1, N, obs_dim)
        with torch.no_grad():
            explain = getattr(self.learner, "explain", None)
            extras = {}
            if explain is not None:
                sight = {}
                if all("visible" in infos.get(a, {}) and "relative" in infos.get(a, {}) for a in agents):
                    sight = {k: torch.from_numpy(np.stack([np.asarray(infos[a][k]) for a in agents]))[None]
                             for k in ("visible", "relative")}
                extras = explain(x, self.hidden, **sight)
            actions, self.hidden = self.learner.act(x, self.hidden, 0.0, None)
        return ({a: int(actions[0, i]) for i, a in enumerate(agents)},
                {k: np.asarray(v)[0] for k, v in extras.items()})
