"""The episode loop and the policy protocol every non-learning use shares (rollouts, recordings,
scripted references), :class:`EpisodeStats` (the one definition of an episode's return, success,
lone lifts and energy, also used by the batched training runner) and the reference policies.

A policy is ``act(obs, infos) -> (actions, extras)``: ``actions`` maps agents to action indices;
``extras`` maps names to (N, ...) arrays a recorder may log (for AVGM: ``q_p``, ``phi``, ``z``). A
policy with a ``reset()`` method is reset at the start of each episode. Policies read observations
and infos only. Reference policies: ``scripted`` (co-lift: k arms reach, then lift together; grid
lift tasks: :class:`~avgm_arms.envs.grid.scripted.ScriptedLift`) and ``random``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from avgm_arms.config import ConfigError


@dataclass
class EpisodeStats:
    """One episode's numbers, accumulated step by step with :meth:`add`."""

    n_agents: int
    steps: int = 0
    return_per_agent: float = 0.0  # sum over steps of the agents' mean reward (= the team return)
    success: bool = False  # the team reached the cooperative goal at some step
    successes: int = 0  # cooperative successes (grid: cargo lifts; a step may count several)
    lone_lifts: int = 0  # agent-steps with infos["lone_lift"]
    energy: float = 0.0  # summed over agents and steps
    peak_lift: float = 0.0  # the highest infos["payload_lift"]

    def add(self, rewards: dict, infos: dict) -> bool:
        """Count one step; returns whether the team succeeded in it."""
        first = next(iter(infos.values()))
        won = any(bool(i["success"]) for i in infos.values())
        self.steps += 1
        self.return_per_agent += float(np.mean([rewards[a] for a in infos]))
        self.success |= won
        self.successes += int(first.get("n_success", won))
        self.lone_lifts += sum(bool(i["lone_lift"]) for i in infos.values())
        self.energy += sum(float(i["energy"]) for i in infos.values())
        self.peak_lift = max(self.peak_lift, float(first.get("payload_lift", 0.0)))
        return won

    @property
    def lone_lift_rate(self) -> float:
        return self.lone_lifts / (self.n_agents * max(self.steps, 1))

    def summary(self, episode: int) -> dict:
        """The JSON line of ``avgm-arms rollout`` / ``record``."""
        return {"episode": episode, "return": round(self.return_per_agent, 4), "success": self.success,
                "successes": self.successes, "peak_lift_m": round(self.peak_lift, 4), "steps": self.steps,
                "energy": round(self.energy, 4), "lone_lifts": self.lone_lifts}


Policy = Callable[[dict, dict], tuple[dict, dict]]
POLICIES = ("scripted", "random")


def scripted_policy(env) -> Policy:
    """Co-lift: k arms (spread around the ring) reach their handles, then grasp_lift together; the
    rest idle. Grid lift tasks: the scripted cooperative team."""
    if env.cfg.task in ("grid_lift", "grid_triplelift"):
        from avgm_arms.envs.grid.scripted import ScriptedLift

        return ScriptedLift(env)
    if env.cfg.task != "colift":
        raise ConfigError(f"--policy scripted: defined for colift, grid_lift and grid_triplelift, not "
                          f"'{env.cfg.task}'; use random")
    from avgm_arms.envs.colift.env import OBS_AT_HANDLE

    names = env.action_names
    reach, lift, idle = names.index("reach"), names.index("grasp_lift"), names.index("idle")
    n, k = env.info.n_agents, env.cfg.min_lifters
    team = [env.possible_agents[int(i)] for i in np.round(np.arange(k) * n / k).astype(int)]

    def act(obs: dict, infos: dict) -> tuple[dict, dict]:
        ready = all(obs[a][OBS_AT_HANDLE] > 0.5 for a in team)
        return {a: ((lift if ready else reach) if a in team else idle) for a in env.possible_agents}, {}

    return act


def random_policy(env, seed: int) -> Policy:
    rng = np.random.default_rng(seed)
    n_act = env.info.n_actions

    def act(obs: dict, infos: dict) -> tuple[dict, dict]:
        return {a: int(rng.integers(n_act)) for a in env.possible_agents}, {}

    return act


def make_policy(env, name: str, seed: int = 0) -> Policy:
    if name not in POLICIES:
        raise ConfigError(f"--policy: unknown policy '{name}'; valid: {', '.join(POLICIES)}")
    return scripted_policy(env) if name == "scripted" else random_policy(env, seed)


def run_episodes(env, act: Policy, episodes: int, seed: int = 0, on_reset=None, on_step=None) -> Iterator[dict]:
    """Run ``episodes`` episodes (reset seeds ``seed``, ``seed + 1``, ...); yield one summary each.

    ``on_reset(obs, infos)`` and ``on_step(actions, rewards, infos, extras)`` let a recorder watch.
    """
    for ep in range(episodes):
        obs, infos = env.reset(seed=seed + ep)
        if hasattr(act, "reset"):
            act.reset()
        if on_reset:
            on_reset(obs, infos)
        stats = EpisodeStats(len(env.possible_agents))
        while env.agents:
            actions, extras = act(obs, infos)
            obs, rewards, term, trunc, infos = env.step(actions)
            if on_step:
                on_step(actions, rewards, infos, extras)
            stats.add(rewards, infos)
        yield stats.summary(ep)
