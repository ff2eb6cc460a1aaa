"""Outside frameworks on our envs with no adapter: the PettingZoo space dicts on every task, and the
Gymnasium face (avgm_arms/envs/gym_face.py) driven the way EPyMARL's gymma wrapper drives it."""

import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.spaces import flatdim, flatten
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import TimeLimit
from pettingzoo.test import parallel_api_test

import avgm_arms  # noqa: F401  (registers the Gymnasium ids)
from avgm_arms import ConfigError, make_env
from avgm_arms.envs import TASKS
from avgm_arms.envs.gym_face import env_id, split_reward

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
#: what gymnasium's checker says of every multi-agent face: unbounded Boxes, a list reward
EXPECTED_WARNINGS = ("observation space minimum value is -infinity", "maximum value is infinity",
                     "reward returned by `step()` must be a float")


@pytest.mark.parametrize("task", sorted(TASKS))
def test_every_task_has_the_space_dicts_and_passes_parallel_api_test(task):
    env = make_env(task, seed=0)
    assert list(env.observation_spaces) == env.possible_agents == list(env.action_spaces)
    for a in env.possible_agents:
        assert env.observation_spaces[a] == env.observation_space(a)
        assert env.action_spaces[a] == env.action_space(a)
    parallel_api_test(env, num_cycles=10)


def test_every_task_is_registered_and_registration_loads_no_simulator():
    code = ("import sys, gymnasium, avgm_arms; "
            "print(sorted(k for k in gymnasium.registry if k.startswith('avgm_arms/'))); "
            "print('mujoco' in sys.modules, 'magent2' in sys.modules, 'torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    ids, loaded = out.splitlines()
    assert ids == str(sorted(env_id(t) for t in TASKS))
    assert loaded == "False False False"


@pytest.mark.parametrize("task", ["matrix", "colift", "grid_lift"])
def test_gymnasium_check_env(task):
    env = gymnasium.make(env_id(task))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    unexpected = [str(w.message) for w in caught if not any(e in str(w.message) for e in EXPECTED_WARNINGS)]
    assert not unexpected


def test_driven_the_way_gymma_drives_it():
    """The calls of EPyMARL's GymmaWrapper and EpisodeRunner (src/envs/gymma.py,
    src/runners/episode_runner.py at uoe-agents/epymarl main), against the PettingZoo env."""
    limit, seed = 3, 7
    env = gymnasium.make("avgm_arms:" + env_id("colift"), n_arms=3, max_steps=limit)  # gymma: gym.make(key, **kw)
    env = TimeLimit(env, max_episode_steps=limit)
    n = env.unwrapped.n_agents
    assert n == 3
    n_actions = int(max(env.action_space, key=lambda x: x.n).n)
    assert n_actions == env.unwrapped.env_info.n_actions
    obs_space = max(env.observation_space, key=lambda x: x.shape)
    assert not hasattr(env.unwrapped, "state_size")  # gymma would size its state buffer from it
    try:
        env.unwrapped.seed(seed)
    except AttributeError:
        env.reset(seed=seed)
    twin = make_env("colift", n_arms=3, max_steps=limit)  # the same episodes through PettingZoo
    twin.reset(seed=seed)
    rng = np.random.default_rng(0)
    for _episode in range(2):
        obs, info = env.reset(seed=None, options=None)
        twin_obs, _ = twin.reset()
        assert isinstance(obs, tuple) and len(obs) == n
        np.testing.assert_array_equal(obs[1], twin_obs["arm_1"])
        assert all(flatten(s, o).shape == (flatdim(obs_space),) for s, o in zip(env.observation_space, obs))
        done, t = False, 0
        while not done:
            state = env.unwrapped.state()
            assert state in env.unwrapped.state_space
            np.testing.assert_array_equal(state, twin.state())
            actions = [int(a) for a in rng.integers(0, n_actions, size=n)]
            obs, reward, terminated, truncated, info = env.step(actions)
            _, twin_rew, _, _, _ = twin.step(dict(zip(twin.possible_agents, actions)))
            assert isinstance(reward, list) and len(reward) == n
            assert float(sum(reward)) == twin_rew["arm_0"]  # gymma's common_reward, scalarisation "sum"
            assert all(type(v) in (bool, int, float) for v in info.values()), info
            assert {"success", "payload_lift", "arm_2_energy", "arm_0_lone_lift", "episode_limit"} <= set(info)
            done = terminated or truncated
            t += 1
            # the runner stores "terminated" as (terminated or truncated) != info["episode_limit"]
            assert (done != info.get("episode_limit", False)) == bool(terminated)
        assert truncated and info["episode_limit"] and t == limit


def test_the_reward_list_sums_exactly_to_the_team_reward():
    rng = np.random.default_rng(0)
    for team in [1.0, -0.3, 0.1, 0.0, *rng.normal(size=200).tolist()]:
        for n in range(2, 9):
            shares = split_reward(team, n)
            assert len(shares) == n and sum(shares) == team
            assert np.allclose(shares, team / n)


def test_seeded_resets_reproduce_episodes():
    def episode(env, seed):
        out = [env.reset(seed=seed)[0]]
        for t in range(3):
            obs, rew, *_ = env.step([t % 4, 1, 2])
            out += [obs, rew]
        return out

    a = gymnasium.make(env_id("colift"), n_arms=3)
    b = gymnasium.make(env_id("colift"), n_arms=3)
    for x, y in zip(episode(a, 5) + episode(a, None), episode(b, 5) + episode(b, None)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert not np.array_equal(episode(a, 5)[0], episode(a, 6)[0])  # the seed moves the start


def test_config_files_and_misuse():
    env = gymnasium.make(env_id("colift"), config=CONFIGS / "colift_3arms.yaml", penalty=0.5)
    assert env.unwrapped.n_agents == 3 and env.unwrapped.team.cfg.penalty == 0.5
    with pytest.raises(ConfigError, match="avgm_arms/colift-v0"):
        gymnasium.make(env_id("matrix"), config=CONFIGS / "colift_3arms.yaml")
    env = gymnasium.make(env_id("matrix"), n_agents=3)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="expected 3 actions"):
        env.step([0, 0])
    with pytest.raises(ValueError, match="invalid action 3"):
        env.step([0, 0, 3])
