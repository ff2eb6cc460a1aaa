"""What ``avgm-arms record SOURCE`` plays: a trained run (greedy) or a config with a reference policy."""

from __future__ import annotations

from pathlib import Path

from avgm_arms.config import ConfigError, parse_overrides
from avgm_arms.envs import make_env
from avgm_arms.rollout import LearnerPolicy, make_policy


def load_source(source: str, policy: str | None, overrides: list[str], seed: int = 0):
    """Return (env, policy) for a run directory or a config file / task name."""
    path = Path(source)
    if path.is_dir():
        if policy is not None:
            raise ConfigError("--policy: a run directory is played by its own greedy policy; omit --policy")
        from avgm_arms.run import load_run

        env, learner = load_run(path, overrides)
        return env, LearnerPolicy(learner, explain=True)  # greedy, with its credit assignment
    if not path.exists() and source.endswith((".yaml", ".yml")):
        raise ConfigError(f"SOURCE: '{source}' does not exist (expected a run directory or a config file)")
    env = make_env(source, **parse_overrides(overrides).get("env", {}))
    return env, make_policy(env, policy or "scripted", seed=seed)
