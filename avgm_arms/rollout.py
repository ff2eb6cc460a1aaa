"""Rollouts with non-learning policies: ``scripted`` (k arms reach, then lift together) and ``random``.

These are the reference behaviours for the co-lift payoff and the ``avgm-arms rollout`` command.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np

Policy = Callable[[dict, dict], dict]


def scripted_policy(env) -> Policy:
    """k arms (spread around the ring) reach their handles, then grasp_lift together; the rest idle."""
    from avgm_arms.envs.colift.env import OBS_AT_HANDLE

    names = env.action_names
    reach, lift, idle = names.index("reach"), names.index("grasp_lift"), names.index("idle")
    n, k = env.info.n_agents, env.cfg.min_lifters
    team = [env.possible_agents[int(i)] for i in np.round(np.arange(k) * n / k).astype(int)]

    def act(obs: dict, infos: dict) -> dict:
        ready = all(obs[a][OBS_AT_HANDLE] > 0.5 for a in team)
        return {a: ((lift if ready else reach) if a in team else idle) for a in env.possible_agents}

    return act


def random_policy(env, seed: int) -> Policy:
    rng = np.random.default_rng(seed)
    n_act = env.info.n_actions

    def act(obs: dict, infos: dict) -> dict:
        return {a: int(rng.integers(n_act)) for a in env.possible_agents}

    return act


POLICIES = ("scripted", "random")


def run_episodes(env, policy: str, episodes: int, seed: int = 0) -> Iterator[dict]:
    """Yield one summary per episode: return per agent, success, peak lift, steps, energy."""
    act = scripted_policy(env) if policy == "scripted" else random_policy(env, seed)
    for ep in range(episodes):
        obs, infos = env.reset(seed=seed + ep)
        ret, energy, peak, steps, success, lone = 0.0, 0.0, 0.0, 0, False, 0
        while env.agents:
            obs, rewards, term, trunc, infos = env.step(act(obs, infos))
            first = env.possible_agents[0]
            ret += rewards[first]
            energy += sum(float(i["energy"]) for i in infos.values())
            lone += sum(bool(i["lone_lift"]) for i in infos.values())
            peak = max(peak, float(infos[first].get("payload_lift", 0.0)))
            success = success or bool(infos[first]["success"])
            steps += 1
        yield {"episode": ep, "return": round(ret, 4), "success": success, "peak_lift_m": round(peak, 4),
               "steps": steps, "energy": round(energy, 4), "lone_lifts": lone}
