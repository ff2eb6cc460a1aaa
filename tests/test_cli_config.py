"""The command line around configs: preset names wherever a config goes, ``config show`` / ``config
list``, ``--version``, and ``--help`` with examples and no raw markup."""

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import yaml

from avgm_arms import __version__
from avgm_arms.cli import main
from avgm_arms.config import preset_names
from avgm_arms.envs import make_env
from avgm_arms.learners import ALGOS
from avgm_arms.run import load_config
from avgm_arms.train import train

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = ["rollout", "record", "train", "eval", "sweep", "config"]


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "avgm_arms.cli", *args], capture_output=True, text=True, cwd=ROOT)


def test_version_is_the_package_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"avgm-arms {__version__}"
    assert __version__ == tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]


@pytest.mark.parametrize("command", [None, *COMMANDS])
def test_help_has_examples_and_no_raw_markup(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"] if command is None else [command, "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "examples:\n  avgm-arms " in text
    for markup in ("``", ":class:", ":func:", ":mod:", "**", "`("):
        assert markup not in text, (command, markup)
    if command is None:
        assert all(c in text for c in COMMANDS) and "preset" in text


def test_config_show_prints_what_train_runs(capsys):
    assert main(["config", "show", "colift_4arms_48k", "algo=qmix", "train.gamma=0.99"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("# colift_4arms_48k, resolved")
    shown = yaml.safe_load(out)
    assert shown == load_config("colift_4arms_48k", ["algo=qmix", "train.gamma=0.99"]).model_dump(exclude={"provenance"})
    assert (shown["env_steps"], shown["env"]["n_arms"], shown["train"]["gamma"]) == (48000, 4, 0.99)
    assert list(shown["env"])[0] == "task"


def test_config_show_output_trains_as_the_preset(tmp_path, capsys):
    """`config show NAME > mine.yaml` is a config file that resolves to the preset."""
    main(["config", "show", "grid_lift_330k_gamma09_upc24"])
    mine = tmp_path / "mine.yaml"
    mine.write_text(capsys.readouterr().out)
    assert load_config(mine).model_dump() == load_config("grid_lift_330k_gamma09_upc24").model_dump()


def test_config_show_env_only_preset(capsys):
    assert main(["config", "show", "grid_tiger", "env.penalty=0"]) == 0
    out = capsys.readouterr().out
    assert "an env config" in out.splitlines()[0]
    assert yaml.safe_load(out)["env"] == make_env("grid_tiger", penalty=0.0).cfg.model_dump()


def test_config_list_names_every_preset(capsys):
    assert main(["config", "list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == preset_names()
    row = dict(line.split(maxsplit=1) for line in lines)
    assert row["colift_4arms_48k"].startswith("colift ring: 4 agents, k = 3, P = 0.3; avgm, 48k env steps")
    assert "env only" in row["grid_lift"]


@pytest.mark.parametrize("args", [["config", "show", "colift_5arms"], ["train", "colift_5arms"],
                                  ["sweep", "colift_5arms", "--out", "/tmp/never"],
                                  ["rollout", "colift_5arms"], ["record", "colift_5arms", "--out", "x.rrd"]])
def test_unknown_preset_is_one_line_listing_the_presets(args):
    out = _cli(*args)
    assert out.returncode == 2, out.stderr
    (line,) = out.stderr.strip().splitlines()
    assert "colift_5arms" in line and "colift_2arms, colift_3arms" in line and "Traceback" not in line


def test_config_show_bad_override_names_the_field():
    out = _cli("config", "show", "colift_2arms", "train.gama=0.9")
    assert out.returncode == 2 and "unknown config key 'train.gama'" in out.stderr


def test_train_a_task_name_trains_its_preset(tmp_path):
    """`train colift` (where `rollout colift` plays the task's defaults) trains the colift preset."""
    tiny = ["env_steps=50", "train.n_envs=2", "train.env_workers=0", "train.physics_threads=1",
            "train.progress=false", "train.eval_episodes=2", "train.eval_interval=50", "train.learning_starts=2",
            "train.batch_size=2"]
    summary = train("colift", tiny, out=tmp_path / "run")
    assert summary["task"] == "colift" and summary["env_steps"] >= 50
    saved = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())
    assert saved["env"] == make_env("colift").cfg.model_dump()
    assert saved["train"]["gamma"] == 0.9  # the preset's, not the default 0.99


def test_rollout_and_record_take_preset_names(tmp_path):
    assert make_env("colift_beam_8arms").cfg == make_env("configs/colift_beam_8arms.yaml").cfg
    out = _cli("rollout", "colift_beam_4arms", "--policy", "scripted", "--episodes", "1")
    assert out.returncode == 0, out.stderr
    assert '"success": true' in out.stdout


def test_train_an_env_only_preset_asks_for_algo():
    out = _cli("train", "grid_lift")
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        "avgm-arms train: error: algo: missing (an env-only config?); add algo=NAME, one of: "
        + ", ".join(ALGOS)]


def test_a_reader_that_closes_stdout_early_ends_the_command_quietly():
    # `avgm-arms config list | head -0`: the reader is gone before the first write
    proc = subprocess.Popen([sys.executable, "-m", "avgm_arms.cli", "config", "list"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, cwd=ROOT)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141, err
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
