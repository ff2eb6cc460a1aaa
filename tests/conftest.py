"""Shared fixtures: scripted macro-action sequences for the co-lift physics tests."""

import numpy as np
import pytest

from avgm_arms import make_env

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


@pytest.fixture
def colift():
    return lambda **kw: make_env("colift", **kw)
