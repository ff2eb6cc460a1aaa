"""Every shipped config resolves: run configs through the trainer's validation, every env section
through its task's config."""

import json
from pathlib import Path

import pytest

from avgm_arms.config import PRESETS, ConfigError, load_config_file, load_yaml, preset_path
from avgm_arms.envs import TASKS, env_config, make_env
from avgm_arms.run import load_config, resolve_config

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted(PRESETS.glob("*.yaml"))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_config_resolves(path):
    data = load_config_file(path)
    env_config(data["env"])
    if "algo" in data:
        cfg = load_config(path)
        assert cfg.env["task"] == data["env"]["task"]


def test_kofn_configs_have_k():
    for name, n, k in [("matrix_k2of3", 3, 2), ("matrix_k3of4", 4, 3), ("matrix_k3of8", 8, 3), ("matrix_3agents", 3, None)]:
        env = load_config(Path(__file__).resolve().parents[1] / "configs" / f"{name}.yaml").env
        assert env["n_agents"] == n and env["min_cooperators"] == k


def test_grid_preset_is_the_330k_schedule_with_gamma_09_and_three_updates():
    """The preset behind the grid lift result is grid_lift_330k.yaml plus the two overrides its runs used."""
    root = Path(__file__).resolve().parents[1] / "configs"
    preset = load_config(root / "grid_lift_330k_gamma09_upc24.yaml").model_dump()
    runs = load_config(root / "grid_lift_330k.yaml", ["train.gamma=0.9", "train.updates_per_collect=24"]).model_dump()
    assert preset == runs


BEFORE = json.loads((Path(__file__).parent / "data" / "presets_before_extends.json").read_text())


def _resolved(data):
    """What a command makes of a config mapping: the run config, or an env-only config's env."""
    return resolve_config(data).model_dump() if "algo" in data else env_config(data["env"]).model_dump()


@pytest.mark.parametrize("name", sorted(BEFORE["presets"]))
def test_preset_resolves_to_its_full_copy_before_extends(name):
    """Every preset resolves to the same config as the full file it was at BEFORE["commit"], before the
    presets were rewritten as differences from their parents (tests/data holds those files' mappings)."""
    full = BEFORE["presets"][name]
    assert _resolved(load_config_file(name)) == _resolved(full)
    assert _resolved(load_config_file(ROOT / "configs" / f"{name}.yaml")) == _resolved(full)  # the symlink


def test_grid_preset_names_its_parent_and_two_keys():
    """The grid lift result's preset only names its parent and two keys, and resolves to its full copy."""
    own = load_yaml(PRESETS / "grid_lift_330k_gamma09_upc24.yaml")
    assert own == {"extends": "grid_lift_330k", "train": {"updates_per_collect": 24, "gamma": 0.9}}
    assert _resolved(load_config_file("grid_lift_330k_gamma09_upc24")) == _resolved(
        BEFORE["presets"]["grid_lift_330k_gamma09_upc24"])


def test_grid_lift_env_block_is_written_once():
    """The grid lift env section lies in grid_lift.yaml alone; the training presets inherit it."""
    holders = [p.name for p in PRESETS.glob("grid_lift*.yaml") if "map_size" in load_yaml(p).get("env", {})]
    assert holders == ["grid_lift.yaml"]


def test_headline_presets():
    """The 4-arm headline: colift_4arms with the overrides its runs used (results/README.md)."""
    preset = load_config("colift_4arms_48k").model_dump()
    runs = load_config("colift_4arms", ["env_steps=48000", "train.epsilon_anneal_steps=32000",
                                        "train.checkpoint_interval=8000"]).model_dump()
    assert preset == runs
    p0 = load_config("grid_lift_fast_p0").model_dump()
    assert p0 == load_config("grid_lift_fast", ["env.penalty=0"]).model_dump()


def test_task_named_presets_hold_the_task_defaults():
    """`rollout colift` (the task) and `train colift` (the preset) play the same env."""
    for task in TASKS:
        assert preset_path(task) is not None, task
        assert env_config(load_config_file(task)["env"]).model_dump() == env_config({"task": task}).model_dump()
        env = make_env(task)
        assert env.cfg.model_dump() == env_config({"task": task}).model_dump()


def _write(path, text):
    path.write_text(text, encoding="utf-8")
    return path


def test_extends_merges_deeply_relative_to_the_file(tmp_path):
    (tmp_path / "sub").mkdir()
    _write(tmp_path / "sub" / "base.yaml", "algo: avgm\nenv: {task: matrix, n_agents: 3, penalty: 2.0}\n"
                                          "train: {n_envs: 2, lr: 0.001}\n")
    child = _write(tmp_path / "sub" / "child.yaml", "extends: base.yaml\nenv: {n_agents: 4}\ntrain: {lr: 0.01}\n")
    grand = _write(tmp_path / "grand.yaml", "extends: sub/child.yaml\nseed: 3\n")
    assert load_config_file(child) == {"algo": "avgm", "env": {"task": "matrix", "n_agents": 4, "penalty": 2.0},
                                       "train": {"n_envs": 2, "lr": 0.01}}
    cfg = load_config(grand, ["env.n_agents=5"])  # overrides apply over the merged chain
    assert (cfg.seed, cfg.env["n_agents"], cfg.env["penalty"], cfg.train.lr, cfg.train.n_envs) == (3, 5, 2.0, 0.01, 2)


def test_extends_with_another_task_replaces_the_env(tmp_path):
    """A child naming another env task takes its env whole (lift's cargo keys would be invalid for
    pursuit); the same task merges key by key, as above."""
    mine = _write(tmp_path / "pursuit.yaml", "extends: grid_lift_330k_gamma09_upc24\n"
                                             "env: {task: grid_pursuit, penalty: 0.5}\n")
    cfg = load_config(mine)
    pursuit = load_config_file("grid_pursuit")["env"]
    assert cfg.env == env_config({**pursuit, "penalty": 0.5}).model_dump()
    assert cfg.train == load_config("grid_lift_330k_gamma09_upc24").train
    assert load_config(mine, ["env.task=grid_triplelift"]).env == env_config({"task": "grid_triplelift"}).model_dump()


@pytest.mark.parametrize("task", ["grid_pursuit", "grid_triplelift", "grid_tiger"])
def test_grid_task_presets_on_the_lift_schedule(task):
    """The landscape's grid rows run every grid task under lift's 330k schedule with the task's own env."""
    cfg, lift = load_config(f"{task}_330k_gamma09_upc24"), load_config("grid_lift_330k_gamma09_upc24")
    assert cfg.env == env_config(load_config_file(task)["env"]).model_dump()
    assert (cfg.train, cfg.env_steps, cfg.model) == (lift.train, lift.env_steps, lift.model)


def test_extends_a_preset_by_name(tmp_path):
    mine = _write(tmp_path / "mine.yaml", "extends: colift_4arms\nseed: 7\nenv: {penalty: 0.5}\n")
    cfg = load_config(mine)
    assert cfg.model_dump() == load_config("colift_4arms", ["seed=7", "env.penalty=0.5"]).model_dump()


def test_extends_cycle_names_the_files(tmp_path):
    a = _write(tmp_path / "a.yaml", "extends: b.yaml\nalgo: avgm\n")
    _write(tmp_path / "b.yaml", "extends: a.yaml\n")
    with pytest.raises(ConfigError, match=r"cycle: .*a\.yaml -> .*b\.yaml -> .*a\.yaml"):
        load_config_file(a)
    me = _write(tmp_path / "me.yaml", "extends: me.yaml\n")
    with pytest.raises(ConfigError, match=r"cycle: .*me\.yaml -> .*me\.yaml"):
        load_config_file(me)


@pytest.mark.parametrize("text, match", [
    ("extends: nowhere.yaml\n", r"bad\.yaml: extends: file not found: .*nowhere\.yaml"),
    ("extends: no_such_preset\n", r"bad\.yaml: extends: unknown preset 'no_such_preset'.*presets: .*colift_2arms"),
    ("extends: [a.yaml]\n", r"bad\.yaml: extends: expected a config file name or a preset name"),
])
def test_extends_bad_parent_is_one_clear_error(tmp_path, text, match):
    with pytest.raises(ConfigError, match=match):
        load_config_file(_write(tmp_path / "bad.yaml", text))


def test_unknown_preset_lists_the_presets():
    with pytest.raises(ConfigError, match=r"unknown config 'colift_5arms'.*presets: .*colift_2arms, "):
        load_config("colift_5arms")
    with pytest.raises(ConfigError, match=r"unknown task or preset 'colift_5arms'.*tasks: colift, .*presets: "):
        make_env("colift_5arms")
