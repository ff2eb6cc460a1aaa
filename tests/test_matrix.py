"""The non-monotonic matrix game: payoff table for N agents, infos contract, PettingZoo API."""

import itertools
import math

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from avgm_arms import make_env
from avgm_arms.config import ConfigError
from avgm_arms.envs.matrix import Config, Env, eq5_boundary


@pytest.mark.parametrize("n_agents,n_actions,k", [(2, 3, None), (3, 2, None), (4, 3, None), (3, 3, 2), (4, 2, 3),
                                                  (5, 2, 1)])
def test_payoff_table(n_agents, n_actions, k):
    """R when at least k (default all) cooperate, -P when 1..k-1 do, 0 when nobody does."""
    env = make_env("matrix", n_agents=n_agents, n_actions=n_actions, reward=1.5, penalty=0.7, min_cooperators=k)
    need = n_agents if k is None else k
    for joint in itertools.product(range(n_actions), repeat=n_agents):
        env.reset(seed=0)
        _, rew, term, trunc, infos = env.step(dict(zip(env.possible_agents, joint)))
        coop = np.array(joint) == 0
        won = coop.sum() >= need
        expected = 1.5 if won else -0.7 if coop.any() else 0.0
        assert all(r == pytest.approx(expected) for r in rew.values())
        assert all(term.values()) and not any(trunc.values())
        for i, a in enumerate(env.possible_agents):
            info = infos[a]
            assert info["success"] == bool(won)
            assert bool(info["lone_lift"]) == bool(coop[i] and not won)
            assert info["visible"].shape == (n_agents,) and info["visible"].sum() == n_agents - 1
            assert not info["visible"][i]
            assert info["relative"].shape == (n_agents, env.info.rel_dim)
        assert sum(float(infos[a]["energy"]) for a in env.possible_agents) == pytest.approx(
            0.7 if coop.any() and not won else 0.0)


def test_repeated_game_and_api():
    env = make_env("matrix", episode_limit=3)
    parallel_api_test(env, num_cycles=10)
    env.reset(seed=1)
    for t in range(3):
        obs, _, term, _, _ = env.step({a: 0 for a in env.possible_agents})
        assert obs["agent_0"][1] == pytest.approx((t + 1) / 3)
        assert all(term.values()) == (t == 2)
    assert env.info.coop_action == 0 and env.action_names[0] == "cooperate"


def test_bad_config():
    with pytest.raises(ConfigError, match="n_agents"):
        make_env("matrix", n_agents=1)
    with pytest.raises(ConfigError, match="min_cooperators"):
        make_env("matrix", n_agents=3, min_cooperators=4)
    with pytest.raises(ConfigError, match="unknown config key 'env.players'"):
        make_env("matrix", players=2)


def test_episode_stats_by_hand():
    """The one definition of an episode's numbers (training, evaluation, rollouts, recordings)."""
    from avgm_arms.rollout import EpisodeStats

    st = EpisodeStats(n_agents=2)
    info = lambda success, lone, energy, **kw: {"success": success, "lone_lift": lone, "energy": energy, **kw}  # noqa: E731
    assert st.add({"a": -0.5, "b": -0.5}, {"a": info(False, True, 0.5), "b": info(False, False, 0.0)}) is False
    assert st.add({"a": 1.0, "b": 1.0}, {"a": info(True, False, 0.1, payload_lift=0.12, n_success=2),
                                         "b": info(True, False, 0.2)}) is True
    assert st.steps == 2 and st.return_per_agent == pytest.approx(0.5) and st.success
    assert st.successes == 2 and st.lone_lifts == 1 and st.lone_lift_rate == pytest.approx(0.25)
    assert st.energy == pytest.approx(0.8) and st.peak_lift == pytest.approx(0.12)
    assert st.summary(3) == {"episode": 3, "return": 0.5, "success": True, "successes": 2, "peak_lift_m": 0.12,
                             "steps": 2, "energy": 0.8, "lone_lifts": 1}


# -- the paper's Eq. 5, generalised to k of N -------------------------------------------------------
def lazy_minus_cooperate(n_agents: int, k: int, n_actions: int, reward: float, penalty: float) -> float:
    """E[r(lazy, u_-i) - r(cooperate, u_-i)] over every joint action of the others, uniform: the appendix's
    Eq. 7 by enumeration, through the env's own payoff."""
    env = Env(Config(n_agents=n_agents, min_cooperators=k, n_actions=n_actions, reward=reward, penalty=penalty))
    gap = 0.0
    for others in itertools.product(range(n_actions), repeat=n_agents - 1):
        lazy = env.payoff(np.array([1, *others]))
        coop = env.payoff(np.array([0, *others]))
        gap += (lazy - coop) / n_actions ** (n_agents - 1)
    return gap


def test_eq5_boundary_is_the_papers_for_two_agents():
    for p in (0.5, 2 / 3, 0.8, 0.9):
        assert eq5_boundary(2, 2, p) == pytest.approx((2 * p - 1) / (1 - p))
    assert eq5_boundary(2, 2, 2 / 3) == pytest.approx(1.0)  # A = 3: any P > R defeats Q_i
    assert eq5_boundary(2, 1, 0.9) == -math.inf


@pytest.mark.parametrize("n_agents,k", [(2, 2), (3, 2), (3, 3), (4, 3), (4, 4)])
@pytest.mark.parametrize("n_actions", [2, 3, 5])
def test_eq5_boundary_separates_the_sign_of_the_enumerated_gap(n_agents, k, n_actions):
    """Just below the bound the lazy action is worth more to Q_i under uniform exploration, just above less."""
    bound = eq5_boundary(n_agents, k, (n_actions - 1) / n_actions)
    assert bound == pytest.approx((n_actions - 1) ** (k - 1) / math.comb(n_agents - 1, k - 1) - 1)
    below, above = bound * 0.9 - 0.05, bound * 1.1 + 0.05
    if below > 0:  # R > 0 and P > 0: a bound <= 0 has no payoff below it
        assert lazy_minus_cooperate(n_agents, k, n_actions, reward=below, penalty=1.0) > 0, (below, bound)
    for ratio in (above, 0.5 * above, 0.01):
        if ratio > max(bound, 0.0):
            assert lazy_minus_cooperate(n_agents, k, n_actions, reward=ratio, penalty=1.0) < 0, (ratio, bound)
