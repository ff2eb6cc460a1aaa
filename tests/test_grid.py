"""The MAgent2 grid tasks: PettingZoo conformance, the payoff table with scripted positions and
actions, visibility, health in tiger, bad configs, and a tiny training smoke run."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from avgm_arms import make_env
from avgm_arms.config import ConfigError

TASKS = ["grid_lift", "grid_triplelift", "grid_pursuit", "grid_tiger"]
UP, LEFT, STAY, RIGHT, DOWN = range(5)
A_UP, A_LEFT, A_RIGHT, A_DOWN = range(5, 9)


def step(env, *actions):
    obs, rew, term, trunc, infos = env.step({a: int(x) for a, x in zip(env.possible_agents, actions)})
    return rew["agent_0"], infos


@pytest.mark.parametrize("task", TASKS)
def test_pettingzoo_api(task):
    parallel_api_test(make_env(task, seed=0), num_cycles=60)


@pytest.mark.parametrize("task", TASKS)
def test_pettingzoo_seed(task):
    parallel_seed_test(lambda: make_env(task), num_cycles=30)


@pytest.mark.parametrize("task", TASKS)
def test_config_files_and_spaces(task):
    env = make_env(f"configs/{task}.yaml")
    assert env.cfg.task == task and env.cfg.max_steps == 100
    names = env.action_names
    assert names[:5] == ("up", "left", "stay", "right", "down") and len(names) == 9
    assert names[env.info.coop_action].startswith("attack_")
    env.reset(seed=3)
    assert env.state().shape == env.state_space.shape and env.state().dtype == np.float32
    assert env.observation_space("agent_0").shape == (11 * 11 * 5 + 3 + 9 + 3 * 3,)
    n = len(env.possible_agents)
    _, infos = env.reset(seed=0)
    for i, agent in enumerate(env.possible_agents):
        info = infos[agent]
        assert info["visible"].shape == (n,) and info["visible"].dtype == bool and not info["visible"][i]
        assert info["relative"].shape == (n, 2) and info["relative"].dtype == np.float32
        assert info["energy"] == 0 and not info["success"] and not info["lone_lift"]
        assert ("payload_lift" in info) == ("lift" in task)


def test_table2_defaults():
    lift, triple = make_env("grid_lift").cfg, make_env("grid_triplelift").cfg
    pursuit, tiger = make_env("grid_pursuit").cfg, make_env("grid_tiger").cfg
    assert (lift.n_agents, lift.n_cargo, lift.map_size, lift.reward, lift.penalty, lift.min_lifters) == (3, 3, 6, 1, 0.3, 2)
    assert (triple.n_agents, triple.n_cargo, triple.map_size, triple.reward, triple.penalty, triple.min_lifters) == (3, 3, 6, 2, 0.005, 3)
    assert (pursuit.n_agents, pursuit.n_prey, pursuit.map_size, pursuit.reward, pursuit.penalty) == (4, 4, 7, 1.5, 0.3)
    assert (tiger.n_agents, tiger.n_prey, tiger.map_size, tiger.reward, tiger.penalty) == (4, 4, 7, 1.5, 0.3)


def test_border_walls_leave_interior():
    env = make_env("grid_lift", seed=0)
    for s in range(20):
        env.reset(seed=s)
        cells = np.concatenate([env.pos, env.target_pos])
        assert cells.min() >= 1 and cells.max() <= 4, "6 x 6 map: 4 x 4 inside the border walls"
        assert len({tuple(c) for c in cells}) == 6


# -- payoff table ------------------------------------------------------------------------------------
# cargo 0 at (2, 2); agent 0 left of it, agent 1 right of it, agent 2 below it; cargo 1, 2 far away
LIFT_AGENTS, LIFT_CARGO = [(1, 2), (3, 2), (2, 3)], [(2, 2), (4, 4), (4, 1)]


@pytest.mark.parametrize("actions,reward,lone,success", [
    ((A_RIGHT, STAY, STAY), -0.3, (1, 0, 0), False),  # a lone attack on a cargo costs P
    ((A_RIGHT, A_LEFT, STAY), 1.0, (0, 0, 0), True),  # two together lift it: R
    ((A_RIGHT, A_LEFT, A_UP), 1.0, (0, 0, 0), True),  # three on one cargo: still one lift, no penalty
    ((A_RIGHT, A_LEFT, A_DOWN), 1.0 - 0.3, (0, 0, 1), True),  # the third attacks an empty cell
    ((A_LEFT, STAY, STAY), -0.3, (1, 0, 0), False),  # attacking the border wall
    ((A_DOWN, STAY, A_RIGHT), -0.6, (1, 0, 1), False),  # attacking empty cells / the other agents
    ((UP, DOWN, RIGHT), 0.0, (0, 0, 0), False),  # moving costs nothing
    ((STAY, STAY, STAY), 0.0, (0, 0, 0), False),  # staying costs nothing
])
def test_lift_payoff(actions, reward, lone, success):
    env = make_env("grid_lift")
    env.place(LIFT_AGENTS, LIFT_CARGO)
    r, infos = step(env, *actions)
    assert r == pytest.approx(reward)
    assert [bool(infos[a]["lone_lift"]) for a in env.possible_agents] == [bool(x) for x in lone]
    assert [infos[a]["energy"] for a in env.possible_agents] == pytest.approx([0.3 * x for x in lone])
    assert infos["agent_0"]["success"] == success and infos["agent_0"]["payload_lift"] == float(success)


def test_lift_penalty_and_count_are_config_values():
    env = make_env("grid_lift", penalty=0.0)
    env.place(LIFT_AGENTS, LIFT_CARGO)
    assert step(env, A_RIGHT, STAY, STAY)[0] == 0.0
    big = make_env("grid_lift", n_agents=8, n_cargo=8, map_size=8, seed=0)
    assert len(big.possible_agents) == 8
    big.reset(seed=0)


def test_two_cargo_lifted_in_one_step():
    env = make_env("grid_lift", n_agents=4, n_cargo=2)
    env.place([(1, 1), (3, 1), (1, 4), (3, 4)], [(2, 1), (2, 4)])
    r, infos = step(env, A_RIGHT, A_LEFT, A_RIGHT, A_LEFT)
    assert r == pytest.approx(2.0) and infos["agent_0"]["n_success"] == 2


def test_triplelift_needs_three():
    env = make_env("grid_triplelift")
    env.place(LIFT_AGENTS, LIFT_CARGO)
    r, infos = step(env, A_RIGHT, A_LEFT, STAY)
    assert r == pytest.approx(-2 * 0.005) and not infos["agent_0"]["success"]
    r, infos = step(env, A_RIGHT, A_LEFT, A_UP)
    assert r == pytest.approx(2.0) and infos["agent_0"]["success"]


def test_cargo_is_immobile_and_repeated_lifts_pay():
    env = make_env("grid_lift")
    env.place(LIFT_AGENTS, LIFT_CARGO)
    total = sum(step(env, A_RIGHT, A_LEFT, STAY)[0] for _ in range(5))
    assert total == pytest.approx(5.0) and env.target_pos[0].tolist() == [2, 2]


PURSUIT_AGENTS = [(2, 3), (4, 3), (1, 1), (5, 5)]
PURSUIT_PREY = [(3, 3), (1, 5), (5, 1), (3, 1)]


def test_pursuit_capture_and_random_prey():
    env = make_env("grid_pursuit")
    env.place(PURSUIT_AGENTS, PURSUIT_PREY)
    r, infos = step(env, A_RIGHT, A_LEFT, STAY, STAY)  # attacks act on the positions before the moves
    assert r == pytest.approx(1.5) and infos["agent_0"]["success"] and "payload_lift" not in infos["agent_0"]
    env.place(PURSUIT_AGENTS, PURSUIT_PREY)
    assert step(env, A_RIGHT, STAY, STAY, STAY)[0] == pytest.approx(-0.3)
    moved = 0
    for s in range(10):
        env.place(PURSUIT_AGENTS, PURSUIT_PREY, seed=s)
        step(env, STAY, STAY, STAY, STAY)
        moved += int((env.target_pos != np.array(PURSUIT_PREY)).any())
    assert moved >= 5, "prey escape at random"
    assert env.target_alive.all(), "pursuit prey are never killed"


def test_tiger_health_and_death():
    env = make_env("grid_tiger")  # prey_hp 5, recover 0.5, damage 1 per attack
    env.place(PURSUIT_AGENTS, PURSUIT_PREY)
    r, _ = step(env, A_RIGHT, A_LEFT, STAY, STAY)
    assert r == pytest.approx(1.5)  # full health before the attack
    assert env.target_health[0] == pytest.approx((5 - 2 + 0.5) / 5)
    env.place(PURSUIT_AGENTS, PURSUIT_PREY)
    r, _ = step(env, A_RIGHT, STAY, STAY, STAY)
    assert r == pytest.approx(-0.3) and env.target_health[0] == pytest.approx((5 - 1 + 0.5) / 5)
    weak = make_env("grid_tiger", prey_hp=1.5)  # 1.5 - 2 < 0: MAgent removes it
    weak.place(PURSUIT_AGENTS, PURSUIT_PREY)
    r, infos = step(weak, A_RIGHT, A_LEFT, STAY, STAY)
    assert r == pytest.approx(1.5) and not weak.target_alive[0] and infos["agent_0"]["targets_alive"] == 3
    assert weak.state().shape == weak.state_space.shape


def test_tiger_ends_when_all_prey_die():
    env = make_env("grid_tiger", n_agents=2, n_prey=1, prey_hp=1.0, map_size=5)
    env.place([(1, 2), (3, 2)], [(2, 2)])
    _, _, term, trunc, _ = env.step({"agent_0": A_RIGHT, "agent_1": A_LEFT})
    assert term["agent_0"] and not trunc["agent_0"] and env.agents == []


# -- visibility --------------------------------------------------------------------------------------
def test_visibility_follows_view_range():
    env = make_env("grid_pursuit", map_size=12, view_range=2)
    # agent 1 two cells right (visible), agent 2 at (1, 1) diagonal (visible), agent 3 three cells down
    _, infos = env.place([(2, 2), (4, 2), (3, 3), (2, 5)], [(9, 9), (9, 8), (8, 9), (10, 10)])
    vis = infos["agent_0"]["visible"]
    assert vis.tolist() == [False, True, True, False]
    assert infos["agent_0"]["relative"].tolist() == [[0, 0], [2, 0], [1, 1], [0, 3]]
    assert infos["agent_3"]["visible"].tolist() == [False, False, False, False]  # (1, 2) from agent 2: 5 > 4
    assert infos["agent_1"]["visible"].tolist() == [True, False, True, False]
    # the MAgent view agrees: teammates in channel 1 exactly where the env says they are visible
    obs, _, _, _, infos = env.step({a: STAY for a in env.possible_agents})
    v = obs["agent_0"][: 5 * 5 * 5].reshape(5, 5, 5)
    seen = {(int(c) - 2, int(r) - 2) for r, c in np.argwhere(v[..., 1] > 0)} - {(0, 0)}
    assert seen == {(2, 0), (1, 1)}
    # and the agent steps out of view: agent 1 moves right, now 3 cells away
    _, infos = step(env, STAY, RIGHT, STAY, STAY)
    assert infos["agent_0"]["visible"].tolist() == [False, False, True, False]


# -- bad input ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("overrides,match", [
    ({"penalty": -0.1}, "penalty"),
    ({"map_size": 2}, "map_size"),
    ({"n_agents": 0}, "n_agents"),
    ({"min_lifters": 4}, "min_lifters|must not exceed"),
    ({"n_agents": 10, "n_cargo": 10}, "interior cells"),
    ({"n_cargoes": 3}, "unknown config key 'env.n_cargoes'; valid keys: .*n_cargo"),
])
def test_bad_config(overrides, match):
    with pytest.raises(ConfigError, match=match):
        make_env("grid_lift", **overrides)


def test_bad_action():
    env = make_env("grid_lift", seed=0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="agent_1.*valid range \\[0, 8\\]"):
        env.step({"agent_0": 0, "agent_1": 9, "agent_2": 0})


def test_place_rejects_bad_cells():
    env = make_env("grid_lift")
    with pytest.raises(ValueError, match="inside the border walls"):
        env.place([(0, 0), (1, 1), (2, 2)], [(3, 3), (4, 4), (1, 4)])


# -- training smoke ----------------------------------------------------------------------------------
@pytest.mark.parametrize("algo", ["avgm", "qmix"])
def test_train_smoke(tmp_path, algo):
    from avgm_arms.train import train

    summary = train("configs/grid_lift.yaml", [f"algo={algo}", "env_steps=600", "train.n_envs=2",
                                               "train.batch_size=2", "train.learning_starts=2",
                                               "train.eval_interval=600", "train.eval_episodes=2",
                                               "train.progress=false"], out=tmp_path / algo)
    assert summary["env_steps"] >= 600 and (tmp_path / algo / "metrics.csv").is_file()


# -- scripted reference ----------------------------------------------------------------------------
@pytest.mark.parametrize("task,k", [("grid_lift", 2), ("grid_triplelift", 3)])
def test_scripted_cooperation_pays(task, k):
    from avgm_arms.rollout import make_policy, run_episodes

    env = make_env(task)
    eps = list(run_episodes(env, make_policy(env, "scripted"), 10))
    returns, lifts, lone = (np.array([e[k] for e in eps]) for k in ("return", "successes", "lone_lifts"))
    assert lone.sum() == 0, "the scripted team never attacks alone"
    assert np.allclose(returns, env.cfg.reward * lifts)
    assert np.median(lifts) >= 80, "k agents beside one cargo lift it every step"


def test_scripted_grid_team_from_the_cli():
    import json
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "avgm_arms.cli", "rollout", "configs/grid_lift.yaml", "--policy",
                          "scripted", "--episodes", "1"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    ep = json.loads(out.stdout.strip().splitlines()[-1])
    assert ep["success"] and ep["lone_lifts"] == 0 and ep["return"] == ep["successes"] > 50
