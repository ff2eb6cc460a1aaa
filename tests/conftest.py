"""Shared fixtures: scripted macro-action sequences for the co-lift physics tests."""

import numpy as np
import pytest

from avgm_arms import make_env
from avgm_arms.envs.colift.env import OBS_AT_HANDLE

IDLE, REACH, GRASP_LIFT, RELEASE = 0, 1, 2, 3


def spread(n: int, count: int) -> list[int]:
    """``count`` arm indices spread evenly around an n-arm ring."""
    return [int(i) for i in np.round(np.arange(count) * n / count).astype(int) % n]


def play(env, lifters: list[int], lift_steps: int, seed: int = 0):
    """Reset, let ``lifters`` reach (one macro-step) and grasp_lift for ``lift_steps``; others idle.

    Returns (return of arm_0, list of per-step infos of arm_0, terminated flags).
    """
    env.reset(seed=seed)
    agents = env.possible_agents
    ret, infos, terms = 0.0, [], []
    for t in range(1 + lift_steps):
        if not env.agents:
            break
        action = REACH if t == 0 else GRASP_LIFT
        acts = {a: (action if i in lifters else IDLE) for i, a in enumerate(agents)}
        _, rewards, term, _, info = env.step(acts)
        ret += rewards[agents[0]]
        infos.append(info)
        terms.append(term[agents[0]])
    return ret, infos, terms


def play_reached(env, lifters: list[int], others: str, lift_steps: int, seed: int = 0):
    """Arms reach until their pads are on their handles, then ``lifters`` grasp_lift, the others idle.

    ``others``: "handle" (every arm reaches; the others idle on their handles), "reaching" (the same,
    but the others keep doing ``reach`` while the lifters lift), "released" (every arm reaches, the
    others release for one macro-step while the lifters idle, then idle retracted) or "never" (only
    the lifters reach; the others idle where they started). Lifting stops at success.
    Returns (return of arm_0, per-step infos of arm_0 while lifting, terminated flags while lifting,
    (N,) pad-on-handle flags when the lift starts).
    """
    obs, _ = env.reset(seed=seed)
    agents = env.possible_agents
    reaching = set(lifters) if others == "never" else set(range(len(agents)))
    on = lambda obs: np.array([obs[a][OBS_AT_HANDLE] > 0.5 for a in agents])  # noqa: E731
    ret = 0.0
    for _ in range(3):  # reach until on the handle (one macro-step from the start pose)
        at = on(obs)
        acts = {a: (REACH if i in reaching and not at[i] else IDLE) for i, a in enumerate(agents)}
        obs, rewards, _, _, _ = env.step(acts)
        ret += rewards[agents[0]]
        if on(obs)[list(reaching)].all():
            break
    if others == "released":
        obs, rewards, _, _, _ = env.step({a: (IDLE if i in lifters else RELEASE) for i, a in enumerate(agents)})
        ret += rewards[agents[0]]
    at_lift = on(obs)
    infos, terms = [], []
    for _ in range(lift_steps):
        if not env.agents:
            break
        other = REACH if others == "reaching" else IDLE
        _, rewards, term, _, info = env.step({a: (GRASP_LIFT if i in lifters else other) for i, a in enumerate(agents)})
        ret += rewards[agents[0]]
        infos.append(info)
        terms.append(term[agents[0]])
    return ret, infos, terms, at_lift


@pytest.fixture
def colift():
    return lambda **kw: make_env("colift", **kw)
