"""Training from a config: matrix-game learning, determinism, resume, run directory, CLI errors."""

import csv
import json
from pathlib import Path

import pytest
import yaml

from avgm_arms.cli import main
from avgm_arms.run import load_config
from avgm_arms.train import COST_KEYS, train

MATRIX = "configs/matrix.yaml"
QUIET = ["train.progress=false"]


def rows(run_dir: Path):
    with (run_dir / "metrics.csv").open() as f:
        return [{k: v for k, v in r.items() if k != "wall_time"} for r in csv.DictReader(f)]


def without_wall(summary: dict) -> dict:
    """A summary without its cost figures (times differ between runs that are otherwise the same)."""
    return {k: v for k, v in summary.items() if k not in COST_KEYS}


# -- learning on the non-monotonic matrix game ---------------------------------------------------------
def test_matrix_config_defeats_monotonic_factorisation():
    """configs/matrix.yaml is chosen with the paper's Eq. 5: R/P < (2 p_l - 1)/(1 - p_l)."""
    env = load_config(MATRIX).env
    p_l = 1 - 1 / env["n_actions"]  # the other agent, exploring uniformly, does not cooperate
    assert env["reward"] / env["penalty"] < (2 * p_l - 1) / (1 - p_l)


@pytest.mark.parametrize("algo", ["avgm", "vdn", "qmix"])
def test_matrix_learning(algo, tmp_path):
    seeds = (0, 1, 2)
    success = [
        train(MATRIX, QUIET + [f"algo={algo}", f"seed={s}", "env_steps=2500"], out=tmp_path / f"s{s}")["success_rate"]
        for s in seeds
    ]
    # 2500 steps: past the epsilon decay (2000 steps), where the greedy joint action has settled
    if algo == "avgm":  # greedy joint action all-cooperate for most seeds
        assert sum(s == 1.0 for s in success) >= 2, success
    else:  # monotonic factorisations settle on the lazy joint action
        assert all(s == 0.0 for s in success), success


# -- determinism and resume -------------------------------------------------------------------------
def test_same_seed_same_metrics(tmp_path):
    args = QUIET + ["algo=qmix", "env_steps=800"]
    a = train(MATRIX, args, out=tmp_path / "a")
    b = train(MATRIX, args, out=tmp_path / "b")
    c = train(MATRIX, args + ["seed=5"], out=tmp_path / "c")
    assert rows(tmp_path / "a") == rows(tmp_path / "b")
    assert without_wall(a) == without_wall(b)
    assert rows(tmp_path / "a") != rows(tmp_path / "c")


def test_thread_counts_do_not_change_a_seeds_numbers(tmp_path):
    """Physics threads and torch threads are runtime settings: one seed, the same metrics row for row."""
    import torch
    before = torch.get_num_threads()
    tiny = QUIET + ["algo=qmix", "env_steps=240", "train.n_envs=2", "train.env_workers=0", "train.eval_episodes=2",
                    "train.eval_interval=120", "train.learning_starts=20", "train.batch_size=8"]
    try:
        train("colift_2arms", tiny + ["train.physics_threads=1", "train.torch_threads=1"], out=tmp_path / "one")
        train("colift_2arms", tiny + ["train.physics_threads=2", "train.torch_threads=2"], out=tmp_path / "two")
    finally:
        torch.set_num_threads(before)
    assert rows(tmp_path / "one") == rows(tmp_path / "two") and len(rows(tmp_path / "one")) >= 2


@pytest.mark.parametrize("extra", [["algo=avgm", "avgm.neighbours=half_visible"], ["algo=cw_qmix", "model.rnn=true"]])
def test_resume_matches_uninterrupted(tmp_path, extra):
    args = QUIET + extra + ["train.eval_interval=200", "train.checkpoint_interval=400"]
    full = train(MATRIX, args + ["env_steps=1200"], out=tmp_path / "full")
    half = train(MATRIX, args + ["env_steps=600"], out=tmp_path / "part")
    assert half["env_steps"] == 600
    resumed = train(None, ["env_steps=1200"], resume=tmp_path / "part")
    assert rows(tmp_path / "part") == rows(tmp_path / "full")
    assert without_wall(resumed) == without_wall(full)
    for key in COST_KEYS[:-1]:  # the resumed run's costs count the part before the resume too
        assert resumed[key] > half[key], key


def test_the_summary_carries_the_cost_of_the_run(tmp_path):
    """wall, collection, evaluation, env-step and update seconds and updates per second, consistent
    with each other: the parts within the whole, the env steps within collection and evaluation."""
    s = train(MATRIX, QUIET + ["algo=avgm", "env_steps=600", "train.eval_interval=200"], out=tmp_path / "r")
    assert all(isinstance(s[k], float) and s[k] > 0 for k in COST_KEYS), s
    assert s["collect_seconds"] + s["eval_seconds"] + s["update_seconds"] <= s["wall_seconds"]
    assert s["env_step_seconds"] <= s["collect_seconds"] + s["eval_seconds"]
    assert s["updates_per_second"] == pytest.approx(s["updates"] / s["update_seconds"], rel=1e-2)
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["update_seconds"] == s["update_seconds"]


# -- run directory and CLI ----------------------------------------------------------------------------
def test_summary_records_the_provenance_the_run_started_with(tmp_path, monkeypatch):
    """The checkout may move while a run trains: summary.json names the commit config.yaml recorded at the
    start (one provenance per process), and when the run finished."""
    import itertools

    import avgm_arms.run as run_module
    calls = itertools.count()
    monkeypatch.setattr(run_module, "provenance", lambda device="cpu": {"commit": f"c{next(calls)}", "dirty": False})
    out = tmp_path / "run"
    assert main(["train", MATRIX, "algo=qmix", "env_steps=200", "train.progress=false", "--out", str(out)]) == 0
    prov = json.loads((out / "summary.json").read_text())["provenance"]
    assert prov["commit"] == yaml.safe_load((out / "config.yaml").read_text())["provenance"]["commit"] == "c0"
    assert prov["finished"]


def test_run_directory_and_eval(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", MATRIX, "algo=avgm", "env_steps=600", "seed=3", "train.progress=false",
                 "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("algo", "seed", "env_steps", "wall_seconds", "success_rate", "return_per_agent", "lone_lift_rate"):
        assert key in summary
    saved = json.loads((out / "summary.json").read_text())
    provenance = saved.pop("provenance")  # summary.json adds where and with what the run ran
    assert saved == summary
    assert provenance["versions"]["torch"] and provenance["cpu_count"] >= 1 and "dirty" in provenance
    assert provenance["cpu"] and provenance["cpu_capability"]  # a seed's numbers depend on the CPU kind
    assert load_config(out / "config.yaml").provenance is None  # read back, provenance is not config
    assert "provenance" in (out / "config.yaml").read_text()
    resolved = load_config(out / "config.yaml")  # the resolved config loads back as it is
    assert resolved.algo == "avgm" and resolved.seed == 3 and resolved.env["episode_limit"] == 1
    header = (out / "metrics.csv").read_text().splitlines()[0].split(",")
    for col in ("env_steps", "episodes", "train_return", "eval_return_per_agent", "eval_success_rate",
                "eval_lone_lift_rate", "td_loss", "policy_loss", "encoder_loss", "epsilon", "wall_time"):
        assert col in header
    assert list((out / "tb").glob("events.out.tfevents.*"))
    assert (out / "checkpoint.pt").is_file() and not list(out.glob(".*.tmp"))
    assert main(["eval", str(out), "--episodes", "5"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev["episodes"] == 5 and ev["success_rate"] == summary["success_rate"]
    # a second train into the same directory is refused; --resume is the way
    assert main(["train", MATRIX, "--out", str(out)]) == 2
    assert "--resume" in capsys.readouterr().err


@pytest.mark.parametrize("override,needle", [
    ("algo=qmx", "unknown algorithm 'qmx'; valid: avgm"),
    ("trian.lr=0.1", "unknown config key 'trian'"),
    ("train.bogus=1", "unknown config key 'train.bogus'"),
    ("train.lr=fast", "train.lr"),
    ("avgm.credit=lucky", "avgm.credit"),
    ("env.n_agnets=3", "unknown config key 'env.n_agnets'"),
    ("env_steps=many", "env_steps"),
    ("train.device=tpu", "train.device"),
])
def test_bad_config_is_one_clear_line(tmp_path, capsys, override, needle):
    assert main(["train", MATRIX, override, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_trains_on_colift(tmp_path):
    """The trainer takes every size from env.info, so the co-lift task trains unchanged."""
    pytest.importorskip("mujoco")
    cfg = Path("configs/colift_2arms.yaml")
    args = QUIET + ["algo=avgm", "env_steps=60", "train.n_envs=2", "train.batch_size=2",
                    "train.learning_starts=2", "train.eval_episodes=2", "env.max_steps=5"]
    summary = train(cfg, args, out=tmp_path / "colift")
    assert summary["env_steps"] >= 60 and 0.0 <= summary["success_rate"] <= 1.0


def test_eval_of_a_mismatched_checkpoint_is_a_clear_error(tmp_path, capsys):
    """A checkpoint from other networks (here: a renamed parameter) fails in one line, exit 2."""
    import torch

    train(MATRIX, QUIET + ["env_steps=200"], out=tmp_path / "run")
    path = tmp_path / "run" / "checkpoint.pt"
    ckpt = torch.load(path, weights_only=False)
    nets = ckpt["learner"]["nets"]
    nets["encoder.extra"] = nets.pop(next(k for k in nets if k.startswith("encoder.")))
    torch.save(ckpt, path)
    assert main(["eval", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "does not match" in err and "Traceback" not in err


# -- zero-shot transfer: a trained policy on another agent count ------------------------------------
def test_eval_and_record_on_another_agent_count(tmp_path, capsys):
    """The agents share one network, so a 2-arm policy acts for 3 arms (eval and record)."""
    pytest.importorskip("mujoco")
    run = tmp_path / "colift"
    train("configs/colift_2arms.yaml", QUIET + ["env_steps=40", "train.n_envs=2", "train.batch_size=2",
                                                "train.learning_starts=2", "train.eval_episodes=2",
                                                "env.max_steps=5"], out=run)
    assert main(["eval", str(run), "--episodes", "2", "env.n_arms=3", "env.min_lifters=2"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev["n_agents"] == 3 and ev["env"]["n_arms"] == 3 and ev["episodes"] == 2
    out = tmp_path / "three.rrd"
    assert main(["record", str(run), "env.n_arms=3", "--out", str(out)]) == 0
    assert out.is_file()


def test_transfer_the_networks_cannot_take_is_one_line(tmp_path, capsys):
    run = tmp_path / "ids"
    train(MATRIX, QUIET + ["env_steps=200", "model.agent_id=true"], out=run)
    assert main(["eval", str(run), "env.n_agents=3", "env.min_cooperators=2"]) == 2
    err = capsys.readouterr().err.strip()
    assert "one-hot agent id of 2 agents" in err and len(err.splitlines()) == 1
    assert main(["eval", str(run), "train.lr=0.1"]) == 2
    assert "only env.<field>=value" in capsys.readouterr().err


def test_transfer_checks_observation_and_action_sizes():
    from dataclasses import replace

    from avgm_arms.config import ConfigError
    from avgm_arms.envs import make_env
    from avgm_arms.run import check_transfer, resolve_config

    cfg = resolve_config({"algo": "qmix", "env": {"task": "matrix"}})
    trained = make_env("matrix").info
    check_transfer(trained, replace(trained, n_agents=5), cfg)  # more agents: fine
    with pytest.raises(ConfigError, match="observation has 7 values here and 2 in training"):
        check_transfer(trained, replace(trained, obs_dim=7), cfg)
    with pytest.raises(ConfigError, match="actions differ"):
        check_transfer(trained, replace(trained, action_names=("a", "b")), cfg)


def test_colift_training_is_the_same_whatever_the_physics_thread_count(tmp_path):
    """train.physics_threads spreads the n_envs simulations over threads, train.env_workers the envs
    over processes; the run must not change."""
    pytest.importorskip("mujoco")
    args = QUIET + ["algo=qmix", "env_steps=120", "train.n_envs=3", "train.batch_size=2", "train.learning_starts=2",
                    "train.eval_episodes=3", "train.eval_interval=60", "env.max_steps=6", "env.substeps=60"]
    runs = {t: train("configs/colift_2arms.yaml", args + [f"train.physics_threads={t}"], out=tmp_path / f"t{t}")
            for t in (1, 2, 3)}
    runs["w"] = train("configs/colift_2arms.yaml", args + ["train.env_workers=2"], out=tmp_path / "tw")
    assert rows(tmp_path / "t1") == rows(tmp_path / "t2") == rows(tmp_path / "t3") == rows(tmp_path / "tw")
    assert without_wall(runs[1]) == without_wall(runs[2]) == without_wall(runs[3]) == without_wall(runs["w"])


def test_device_cuda_without_a_gpu_is_one_line(tmp_path, capsys):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    assert main(["train", MATRIX, "train.device=cuda", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "train.device" in err[0] and "no GPU" in err[0]


def test_device_auto_is_the_cpu_run_here(tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("auto is the GPU on this machine")
    args = QUIET + ["algo=avgm", "env_steps=600"]
    cpu = train(MATRIX, args + ["train.device=cpu"], out=tmp_path / "cpu")
    auto = train(MATRIX, args + ["train.device=auto"], out=tmp_path / "auto")
    assert rows(tmp_path / "cpu") == rows(tmp_path / "auto") and without_wall(cpu) == without_wall(auto)


@pytest.mark.parametrize("algo", ["avgm", "qmix", "ow_qmix", "qplex"])
def test_a_gpu_update_matches_the_cpu_update(algo):
    """The same learner state and batch give the same losses and parameters on a GPU as on the CPU,
    up to floating-point noise. Runs only where torch sees a GPU."""
    import numpy as np
    import torch

    from avgm_arms.buffer import ReplayBuffer
    from avgm_arms.envs import env_from_config
    from avgm_arms.learners import learner_class
    from avgm_arms.runner import Runner

    if not torch.cuda.is_available():
        pytest.skip("no GPU")
    cfg_cpu = load_config(MATRIX, [f"algo={algo}"])
    cfg_gpu = load_config(MATRIX, [f"algo={algo}", "train.device=cuda"])
    runner = Runner(lambda: env_from_config(cfg_cpu.env_model), 4)
    cpu = learner_class(algo)(runner.info, cfg_cpu)
    gpu = learner_class(algo)(runner.info, cfg_gpu)
    gpu.load_state_dict(cpu.state_dict())
    buffer = ReplayBuffer(runner.info, 8)
    buffer.add(runner.run(cpu, 1.0, [0, 1, 2, 3], torch.Generator().manual_seed(0))[0])
    batch = buffer.sample(4, np.random.default_rng(0))
    for _ in range(3):
        a, b = cpu.update(batch), gpu.update(batch)
        for k in a:
            assert b[k] == pytest.approx(a[k], rel=1e-4, abs=1e-5), k
    for (name, p), q in zip(cpu.nets.named_parameters(), gpu.nets.parameters()):
        torch.testing.assert_close(q.cpu(), p, rtol=1e-4, atol=1e-5, msg=name)
    obs = torch.from_numpy(batch.obs[:, 0].numpy())
    assert torch.equal(cpu.act(obs, None, 0.0, None)[0], gpu.act(obs, None, 0.0, None)[0])


def test_gpu_check_without_a_gpu_fails_in_one_line(tmp_path):
    """tools/gpu_check.sh never falls back to the cpu: without a GPU it exits 1 naming why, having run nothing."""
    import subprocess
    import sys

    import torch

    if torch.cuda.is_available():
        pytest.skip("a GPU is here: run tools/gpu_check.sh itself")
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([str(root / "tools/gpu_check.sh"), str(tmp_path)], capture_output=True, text=True,
                          env={"PATH": "/usr/bin:/bin", "PYTHON": sys.executable}, timeout=120)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [done.stderr.strip()] and "torch sees no GPU" in done.stderr
    assert not list(tmp_path.iterdir())  # no test, no run


def test_a_run_written_before_an_option_existed_is_read_with_the_behaviour_it_ran_with(tmp_path):
    """avgm.alone_net came with the default separate; a config.yaml without it ran with the shared trunk,
    and eval / record / --resume must build that network, not today's default."""
    import yaml

    from avgm_arms.run import RunDir, resolve_config

    assert load_config(None, ["algo=avgm", "env.task=matrix"]).avgm.alone_net == "separate"
    data = load_config(None, ["algo=avgm", "env.task=matrix"]).model_dump()
    del data["avgm"]["alone_net"]
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(data))
    assert resolve_config(RunDir.open(tmp_path, "eval").saved_config()).avgm.alone_net == "shared"
    data["avgm"]["alone_net"] = "separate"  # a run that recorded it keeps it
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(data))
    assert resolve_config(RunDir.open(tmp_path, "eval").saved_config()).avgm.alone_net == "separate"


# -- train.async_collect ----------------------------------------------------------------------------
ASYNC = QUIET + ["train.async_collect=true", "env_steps=800", "train.eval_interval=200",
                 "train.updates_per_collect=2", "train.learning_starts=16"]


@pytest.mark.parametrize("algo", ["avgm", "qmix"])
def test_async_collection_is_reproducible(tmp_path, algo):
    a = train(MATRIX, ASYNC + [f"algo={algo}"], out=tmp_path / "a")
    b = train(MATRIX, ASYNC + [f"algo={algo}"], out=tmp_path / "b")
    sync = train(MATRIX, ASYNC + [f"algo={algo}", "train.async_collect=false"], out=tmp_path / "sync")
    assert rows(tmp_path / "a") == rows(tmp_path / "b") and without_wall(a) == without_wall(b)
    # the same rounds, less the first round of updates (the buffer reaches learning_starts a round later)
    assert a["updates"] == sync["updates"] - 2 and rows(tmp_path / "a") != rows(tmp_path / "sync")


def test_async_collection_acts_one_round_behind_the_updates(tmp_path, monkeypatch):
    """Each round's episodes are acted by the policy as it was when the round's updates began (the end
    of the round before), and those updates sample a buffer without them: a lag of exactly one round."""
    import torch

    from avgm_arms.train import Trainer

    log = {"acted": [], "before": [], "after": [], "buffer": [], "episodes": []}
    real_collect, real_update = Trainer.collect, Trainer.update

    def params(net):
        return [p.detach().clone() for p in net.parameters()]

    def collect(self, learner, eps, seeds):
        assert learner is self.acting and learner is not self.learner
        log["acted"].append(params(learner.actor))
        return real_collect(self, learner, eps, seeds)

    def update(self):
        log["before"].append(params(self.learner.actor))
        log["buffer"].append(len(self.buffer))
        log["episodes"].append(self.episodes)
        real_update(self)
        log["after"].append(params(self.learner.actor))

    monkeypatch.setattr(Trainer, "collect", collect)
    monkeypatch.setattr(Trainer, "update", update)
    train(MATRIX, ASYNC + ["algo=avgm", "env_steps=400"], out=tmp_path / "r")
    rounds = len(log["acted"])
    assert rounds == len(log["before"]) >= 10
    changed = 0
    for r in range(rounds):
        assert all(torch.equal(p, q) for p, q in zip(log["acted"][r], log["before"][r]))  # as the round began
        assert log["buffer"][r] == log["episodes"][r]  # this round's episodes are not in the buffer yet
        updated = not all(torch.equal(p, q) for p, q in zip(log["before"][r], log["after"][r]))
        changed += updated
        if updated and r + 1 < rounds:  # the next round acts with what these updates made
            assert all(torch.equal(p, q) for p, q in zip(log["acted"][r + 1], log["after"][r]))
    assert changed >= rounds // 2  # updates ran in most rounds, beside the collection


# -- snapshots over training ------------------------------------------------------------------------------
def test_snapshots_keep_the_learner_at_evenly_spaced_steps_and_change_nothing(tmp_path):
    """train.snapshots=4 over 800 env steps (8 per round): the learner at 0, 200, 400, 600 and 800; the
    run's rows are those of the same run without snapshots; the last is the final checkpoint's learner,
    the first the untrained one; an absent step is a one-line error naming those kept."""
    import torch

    from avgm_arms.config import ConfigError
    from avgm_arms.run import RunDir, load_run

    args = QUIET + ["algo=avgm", "env_steps=800", "train.eval_interval=400"]
    train(MATRIX, args, out=tmp_path / "plain")
    train(MATRIX, args + ["train.snapshots=4"], out=tmp_path / "kept")
    assert rows(tmp_path / "plain") == rows(tmp_path / "kept")
    assert not (tmp_path / "plain" / "snapshots").exists()
    assert [s for s, _ in RunDir(tmp_path / "kept").snapshots()] == [0, 200, 400, 600, 800]

    def params(learner):
        return torch.cat([p.detach().flatten() for p in learner.nets.parameters()])

    _, final = load_run(tmp_path / "kept")
    _, last = load_run(tmp_path / "kept", snapshot=800)
    _, first = load_run(tmp_path / "kept", snapshot=0)
    _, middle = load_run(tmp_path / "kept", snapshot=400)
    assert torch.equal(params(final), params(last))
    assert not torch.equal(params(first), params(last)) and not torch.equal(params(middle), params(last))
    env, _ = load_run(tmp_path / "kept")
    torch.manual_seed(0)  # the run's seed: its networks as built, before any update
    assert torch.equal(params(first), params(type(final)(env.info, final.cfg)))
    with pytest.raises(ConfigError, match="no snapshot at env step 300; it has 0, 200, 400, 600, 800"):
        load_run(tmp_path / "kept", snapshot=300)
    with pytest.raises(ConfigError, match="none"):
        load_run(tmp_path / "plain", snapshot=0)
