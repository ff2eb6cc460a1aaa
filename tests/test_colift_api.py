"""The PettingZoo surface of co-lift: API conformance, spaces, infos, visibility, determinism."""

import numpy as np
import pytest
from gymnasium.spaces import Box, Discrete
from pettingzoo.test import parallel_api_test, parallel_seed_test

from avgm_arms import make_env
from conftest import GRASP_LIFT, IDLE, REACH


@pytest.mark.parametrize("n_arms", [2, 3, 4])
def test_pettingzoo_api(n_arms):
    parallel_api_test(make_env("colift", n_arms=n_arms, min_lifters=2, seed=0), num_cycles=40)


@pytest.mark.parametrize("n_arms", [2, 3, 4])
def test_pettingzoo_seed(n_arms):
    parallel_seed_test(lambda: make_env("colift", n_arms=n_arms), num_cycles=20)


@pytest.mark.parametrize("path,n,k", [("configs/colift_2arms.yaml", 2, 2), ("configs/colift_3arms.yaml", 3, 2),
                                      ("configs/colift_4arms.yaml", 4, 3)])
def test_config_files(path, n, k):
    env = make_env(path)
    assert env.possible_agents == [f"arm_{i}" for i in range(n)]
    assert env.cfg.min_lifters == k
    assert make_env(path, n_arms=6).possible_agents[-1] == "arm_5"  # the arm count is one value


def test_spaces_and_names():
    envs = [make_env("colift", n_arms=n, min_lifters=2) for n in (2, 3, 4, 6)]
    shapes = {env.observation_space("arm_0").shape for env in envs}
    assert len(shapes) == 1, "observation size must not depend on n_arms"
    for env in envs:
        assert isinstance(env.action_space("arm_1"), Discrete)
        space = env.observation_space("arm_1")
        assert isinstance(space, Box) and space.dtype == np.float32
        assert {"idle", "reach", "grasp_lift", "release"} <= set(env.action_names)
        assert env.action_space("arm_0").n == len(env.action_names)
        env.reset(seed=0)
        assert env.state().shape == env.state_space.shape and env.state().dtype == np.float32


def test_infos_contract():
    env = make_env("colift", n_arms=3)
    obs, infos = env.reset(seed=0)
    for agent in env.possible_agents:
        info = infos[agent]
        assert info["visible"].shape == (3,) and info["visible"].dtype == bool
        assert info["relative"].shape == (3, 3) and info["relative"].dtype == np.float32
        assert info["energy"] >= 0 and "payload_lift" in info and "success" in info
    _, _, _, _, infos = env.step({a: REACH for a in env.possible_agents})
    for i, agent in enumerate(env.possible_agents):
        assert not infos[agent]["visible"][i], "an arm never sees itself"
        assert np.allclose(infos[agent]["relative"][i], 0)


def test_visibility_follows_reach_and_release():
    env = make_env("colift", n_arms=2)
    _, infos = env.reset(seed=0)
    assert not infos["arm_0"]["visible"][1], "retracted arms are out of view of each other"
    _, _, _, _, infos = env.step({"arm_0": REACH, "arm_1": REACH})
    assert infos["arm_0"]["visible"][1] and infos["arm_1"]["visible"][0]
    _, _, _, _, infos = env.step({"arm_0": 3, "arm_1": 3})  # release: retract
    assert not infos["arm_0"]["visible"][1]


def test_observation_is_zero_padded_for_unseen_arms():
    env = make_env("colift", n_arms=2, max_neighbours=3)
    obs, _ = env.reset(seed=0)
    assert np.all(obs["arm_0"][-15:] == 0), "no visible arm: neighbour slots are zeros"
    obs, *_ = env.step({"arm_0": REACH, "arm_1": REACH})
    assert obs["arm_0"][-15] == 1 and np.all(obs["arm_0"][-10:] == 0), "one neighbour slot filled"


def test_determinism_same_seed_same_actions():
    rng = np.random.default_rng(7)
    actions = rng.integers(0, 4, size=(8, 3))

    def run():
        env = make_env("colift", n_arms=3)
        obs, _ = env.reset(seed=11)
        trace = [np.concatenate(list(obs.values()))]
        for a in actions:
            obs, rew, *_ = env.step({f"arm_{i}": int(a[i]) for i in range(3)})
            trace += [np.concatenate(list(obs.values())), np.array(list(rew.values()))]
            if not env.agents:
                break
        return trace

    first, second = run(), run()
    assert len(first) == len(second)
    for x, y in zip(first, second):
        np.testing.assert_array_equal(x, y)


def test_different_seeds_differ():
    a = make_env("colift", n_arms=2).reset(seed=1)[0]["arm_0"]
    b = make_env("colift", n_arms=2).reset(seed=2)[0]["arm_0"]
    assert not np.array_equal(a, b)


@pytest.mark.parametrize("n_arms", [5, 6, 8])
def test_many_arms_build_and_simulate(n_arms):
    env = make_env("colift", n_arms=n_arms, min_lifters=2)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(3):
        obs, *_ = env.step({a: int(rng.integers(4)) for a in env.possible_agents})
    assert all(np.all(np.isfinite(o)) for o in obs.values())


def test_observations_do_not_alias_the_simulator():
    env = make_env("colift", n_arms=2)
    obs, _ = env.reset(seed=0)
    before = obs["arm_0"].copy()
    env.step({"arm_0": REACH, "arm_1": IDLE})
    np.testing.assert_array_equal(obs["arm_0"], before)
    assert GRASP_LIFT == env.action_names.index("grasp_lift")


@pytest.mark.parametrize("threads", [0, 2, 3])
def test_stepping_envs_together_matches_stepping_them_one_by_one(threads):
    """step_many runs every env's substeps in one rollout call on threads; states, rewards, infos
    and the controls each env keeps (suction) must be those of env.step, bit for bit."""
    from avgm_arms.envs.base import step_many

    def episode(together: bool):
        envs = [make_env("colift", n_arms=3, min_lifters=2, substeps=80, max_steps=8) for _ in range(3)]
        for i, env in enumerate(envs):
            env.reset(seed=i)
        rng = np.random.default_rng(7)
        out = []
        for _ in range(8):
            acts = [{a: int(rng.integers(env.info.n_actions)) for a in env.possible_agents} for env in envs]
            res = step_many(envs, acts, threads) if together else [e.step(a) for e, a in zip(envs, acts)]
            out.append([(np.stack(list(o.values())), list(r.values()), [i["energy"] for i in inf.values()],
                         env.physics.suction, env.state()) for env, (o, r, _, _, inf) in zip(envs, res)])
            if not all(env.agents for env in envs):
                break
        return out

    a, b = episode(False), episode(True)
    assert len(a) == len(b)
    for step_a, step_b in zip(a, b):
        for env_a, env_b in zip(step_a, step_b):
            for x, y in zip(env_a, env_b):
                np.testing.assert_array_equal(np.asarray(x), np.asarray(y))



def test_worker_envs_raise_the_workers_errors_here_and_close():
    """An env worker's exception arrives with its type (a bad action is the caller's ValueError); a
    killed worker is one RuntimeError naming it."""
    from functools import partial

    from avgm_arms.envs import env_from_config
    from avgm_arms.envs.colift.env import Config
    from avgm_arms.envs.group import WorkerEnvs

    group = WorkerEnvs(partial(env_from_config, Config(n_arms=2, substeps=40)), 3, 2)
    try:
        group.reset([0, 1, 2])
        with pytest.raises(ValueError, match="invalid action 9"):
            group.step([0, 2], [{"arm_0": 0, "arm_1": 0}, {"arm_0": 9, "arm_1": 0}])
        obs, rewards, *_ = group.step([0, 1], [{"arm_0": 0, "arm_1": 0}] * 2)[1]  # the pipes stay in step
        assert set(obs) == {"arm_0", "arm_1"} and group.state(1).shape == (group.info.state_dim,)
        group.procs[1].kill()
        group.procs[1].join()
        with pytest.raises(RuntimeError, match="env worker 1 exited unexpectedly"):
            group.step([2], [{"arm_0": 0, "arm_1": 0}])
    finally:
        group.close()
    assert not group.procs
