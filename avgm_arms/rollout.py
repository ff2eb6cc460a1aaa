"""Episode loop for non-learning and learned policies, and the two reference policies.

A policy is ``act(obs, infos) -> (actions, extras)``: ``actions`` maps agents to action indices;
``extras`` maps names to (N, ...) arrays a recorder may log (for AVGM: ``q_p``, ``phi``, ``z``).
Reference policies: ``scripted`` (k arms reach, then lift together) and ``random``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np

from avgm_arms.config import ConfigError

Policy = Callable[[dict, dict], tuple[dict, dict]]
POLICIES = ("scripted", "random")


def scripted_policy(env) -> Policy:
    """k arms (spread around the ring) reach their handles, then grasp_lift together; the rest idle."""
    from avgm_arms.envs.colift.env import OBS_AT_HANDLE

    if env.cfg.task != "colift":
        raise ConfigError(f"--policy scripted: only defined for colift, not '{env.cfg.task}'; use random")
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

    ``on_reset(obs, infos)`` and ``on_step(actions, rewards, infos, extras)`` let a recorder watch;
    a policy with a ``reset()`` method (a recurrent one) is reset at the start of each episode.
    """
    for ep in range(episodes):
        obs, infos = env.reset(seed=seed + ep)
        if hasattr(act, "reset"):
            act.reset()
        if on_reset:
            on_reset(obs, infos)
        first = env.possible_agents[0]
        ret, energy, peak, steps, success, lone = 0.0, 0.0, 0.0, 0, False, 0
        while env.agents:
            actions, extras = act(obs, infos)
            obs, rewards, term, trunc, infos = env.step(actions)
            if on_step:
                on_step(actions, rewards, infos, extras)
            ret += rewards[first]
            energy += sum(float(i["energy"]) for i in infos.values())
            lone += sum(bool(i["lone_lift"]) for i in infos.values())
            peak = max(peak, float(infos[first].get("payload_lift", 0.0)))
            success = success or bool(infos[first]["success"])
            steps += 1
        yield {"episode": ep, "return": round(ret, 4), "success": success, "peak_lift_m": round(peak, 4),
               "steps": steps, "energy": round(energy, 4), "lone_lifts": lone}
