"""``avgm-arms sweep`` (Ray tasks) and the experiment tools that read run folders."""

from __future__ import annotations

import csv
import io
import json
import sys
import time
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from avgm_arms.cli import main
from avgm_arms.run import load_config
from avgm_arms.sweep import plan, run_one
from avgm_arms.train import train

ROOT = Path(__file__).resolve().parents[1]
MATRIX = str(ROOT / "configs/matrix.yaml")
TINY = ["env_steps=400", "train.eval_interval=200"]


def cli(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def table_rows(out: Path, cost: bool = False) -> dict[str, list[str]]:
    """The rows of table.md's final-value table by algorithm (``cost``: of its cost table)."""
    text = (out / "table.md").read_text()
    head, _, tail = text.partition("Cost of each run")
    rows = {}
    for line in (tail if cost else head).splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if line.startswith("| ") and cells[0] not in ("algo",):
            rows[cells[0]] = cells
    return rows


@pytest.fixture(scope="module")
def ray_sweep(tmp_path_factory):
    """One real local Ray sweep: vdn and qmix train (two tiny matrix runs); iql__0's directory holds a
    damaged checkpoint, so that run fails without stopping the others."""
    out = tmp_path_factory.mktemp("sweep")
    bad = out / "runs" / "iql__0"
    bad.mkdir(parents=True)
    cfg = load_config(MATRIX, [*TINY, "algo=iql", "seed=0"]).model_dump()
    (bad / "config.yaml").write_text(yaml.safe_dump(cfg))
    (bad / "checkpoint.pt").write_bytes(b"not a checkpoint")
    start = time.time()
    printed = io.StringIO()
    with redirect_stdout(printed):
        code = cli(["sweep", MATRIX, "--algos", "vdn", "qmix", "iql", "--seeds", "0", *TINY, "--jobs", "2",
                    "--out", str(out)])
    return out, code, time.time() - start, printed.getvalue()


def test_sweep_on_local_ray_tabulates_the_runs_and_reports_a_failure(ray_sweep, capsys):
    out, code, seconds, printed = ray_sweep
    assert code == 1  # one run failed
    lines = [ln for ln in printed.splitlines() if "__0" in ln and ("done" in ln or "FAILED" in ln)]
    assert len(lines) == 3 and "FAILED iql__0: ConfigError:" in printed, printed  # one line per run
    assert "done vdn__0" in printed and "done qmix__0" in printed
    rows = table_rows(out)
    for algo in ("vdn", "qmix"):
        summary = json.loads((out / "runs" / f"{algo}__0" / "summary.json").read_text())
        assert summary["env_steps"] >= 400 and summary["provenance"]["commit"]
        # algo | runs | success IQM [CI] | per seed | lone-lift IQM [CI] | per seed | return IQM [CI] | per seed
        assert rows[algo][1] == "1" and rows[algo][3] == f"{summary['success_rate']:.3f}"
        assert rows[algo][2] == f"{summary['success_rate']:.3f} [{summary['success_rate']:.3f}, {summary['success_rate']:.3f}]"
        assert rows[algo][7] == f"{summary['return_per_agent']:.3f}"
        assert table_rows(out, cost=True)[algo][1:] == [
            f"{summary['wall_seconds']:.0f}", f"{summary['env_step_seconds']:.0f}",
            f"{summary['update_seconds']:.0f}", f"{summary['updates_per_second']:.1f}"]
    assert rows["iql"][1] == "failed"
    text = (out / "table.md").read_text()
    assert "iql__0: ConfigError:" in text and "not a readable checkpoint" in text
    assert "Code: commit " in text and "Command: `avgm-arms sweep " in text
    assert (out / "curves.png").stat().st_size > 1000
    assert (out / "runs.csv").read_text().startswith("run,folder,commit,seed,algo,")  # the tidy table
    # its runs named as `compare OUT` names them, so that rebuilding it from the folders keeps one row each
    from avgm_arms.compare import load_sources, read_tidy, write_tidy
    tidy = sorted(r.key("run") for r in read_tidy(out / "runs.csv"))
    assert tidy == ["runs/qmix__0", "runs/vdn__0"]
    write_tidy(out / "runs.csv", load_sources([out]))
    assert sorted(r.key("run") for r in read_tidy(out / "runs.csv")) == tidy
    assert "not a readable checkpoint" in (out / "runs" / "iql__0.log").read_text()
    print(f"ray sweep of 3 runs took {seconds:.1f} s")


def test_a_sweep_stopped_before_its_table_has_the_tidy_table_of_its_finished_runs(tmp_path, monkeypatch):
    """OUT/runs.csv is written as each run finishes, not only at the end (a sweep stopped by SIGTERM
    between runs would otherwise leave its finished runs in ignored folders only)."""
    import avgm_arms.sweep as sweep
    from avgm_arms.compare import read_tidy

    def stopped(*args, **kwargs):
        raise RuntimeError("stopped before the table")

    monkeypatch.setattr(sweep, "tabulate", stopped)
    out = tmp_path / "sweep"
    with pytest.raises(RuntimeError, match="stopped before the table"), redirect_stdout(io.StringIO()):
        main(["sweep", MATRIX, "--algos", "vdn", "--seeds", "0", *TINY, "--jobs", "1", "--out", str(out)])
    runs = read_tidy(out / "runs.csv")
    assert [r.key("run") for r in runs] == ["runs/vdn__0"] and runs[0].final


def test_the_cost_table_gives_each_algorithm_the_mean_cost_of_its_runs():
    """Wall, env-step and update seconds per run and updates per second, means over the seeds; blank
    (not zero) where a run's summary was written before summaries carried them."""
    from types import SimpleNamespace

    from avgm_arms.sweep import cost_table

    run = lambda **final: SimpleNamespace(final=final)  # noqa: E731
    groups = {"avgm": [run(wall_seconds=100.0, env_step_seconds=40.0, update_seconds=50.0, updates_per_second=20.0),
                       run(wall_seconds=120.0, env_step_seconds=60.0, update_seconds=40.0, updates_per_second=25.0)],
              "qmix": [run(wall_seconds=70.0, env_step_seconds=30.0), run(wall_seconds=80.0)]}
    cells = {ln.split("|")[1].strip(): [c.strip() for c in ln.strip("|").split("|")]
             for ln in cost_table(groups).splitlines()[2:]}
    assert cells["avgm"][1:] == ["110", "50", "45", "22.5"]
    assert cells["qmix"][1:] == ["75", "", "", ""]


def test_finished_runs_are_skipped_without_starting_ray(ray_sweep, capsys):
    out = ray_sweep[0]
    capsys.readouterr()
    stamps = {a: (out / "runs" / f"{a}__0" / "summary.json").stat().st_mtime_ns for a in ("vdn", "qmix")}
    start = time.time()
    assert cli(["sweep", MATRIX, "--algos", "vdn", "qmix", "--seeds", "0", *TINY, "--out", str(out)]) == 0
    assert time.time() - start < 10
    printed = capsys.readouterr().out
    assert "skip vdn__0: finished" in printed and "skip qmix__0: finished" in printed
    assert "local Ray" not in printed  # nothing to run: no Ray started
    assert stamps == {a: (out / "runs" / f"{a}__0" / "summary.json").stat().st_mtime_ns for a in ("vdn", "qmix")}
    assert set(table_rows(out)) == {"vdn", "qmix"}


def test_interrupted_and_shorter_runs_are_resumed(tmp_path):
    """The task body without Ray: a run with a checkpoint and no summary (killed), or a finished run
    with a smaller budget, continues in its directory to the sweep's env_steps."""
    out = tmp_path / "sweep"
    train(MATRIX, ["train.progress=false", "algo=vdn", "train.eval_interval=200", "env_steps=200"],
          out=out / "runs" / "vdn__0")
    train(MATRIX, ["train.progress=false", "algo=qmix", "train.eval_interval=200", "env_steps=400"],
          out=out / "runs" / "qmix__0")
    (out / "runs" / "qmix__0" / "summary.json").unlink()  # as if killed after its last checkpoint
    states = {j.name: j.state for j in plan(MATRIX, ["vdn", "qmix", "iql"], [0], TINY, out)}
    assert states == {"vdn__0": "resume", "qmix__0": "resume", "iql__0": "new"}
    assert {j.name: j.state for j in plan(MATRIX, ["vdn"], [0], ["env_steps=200", "train.eval_interval=200"], out)} \
        == {"vdn__0": "done"}
    for algo in ("vdn", "qmix"):
        res = run_one(MATRIX, [*TINY, f"algo={algo}", "seed=0", "train.progress=false"],
                      str(out / "runs" / f"{algo}__0"), resume=True)
        assert res["ok"], res
        assert res["summary"]["env_steps"] >= 400
        with (out / "runs" / f"{algo}__0" / "metrics.csv").open() as f:
            steps = [int(float(r["env_steps"])) for r in csv.DictReader(f)]
        assert steps == sorted(set(steps)) and steps[-1] >= 400  # continued, no duplicate rows


def test_bad_sweep_arguments_are_one_line(tmp_path, capsys):
    for argv, needle in [
        (["--algos", "nosuch"], "nosuch"),
        (["--algos", "vdn", "train.nosuch=1"], "nosuch"),
        (["--algos", "vdn", "--seeds", "x"], "--seeds"),
    ]:
        assert cli(["sweep", MATRIX, *argv, "--out", str(tmp_path / "s")]) == 2
        err = capsys.readouterr().err.strip()
        assert needle in err and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert not (tmp_path / "s" / "runs").exists()


def test_the_grid_sweep_presets_are_configs():
    """tools/grid_sweep.py's trainer settings live in configs/grid_lift_60k.yaml and grid_lift_fast.yaml."""
    short, long = load_config(ROOT / "configs/grid_lift_60k.yaml"), load_config(ROOT / "configs/grid_lift_fast.yaml")
    assert (short.env_steps, short.train.epsilon_anneal_steps) == (60_000, 30_000)
    assert short.train.model_dump(exclude={"epsilon_anneal_steps"}) == long.train.model_dump(
        exclude={"epsilon_anneal_steps"})
    assert short.env == long.env
    # the 330k preset of the #10 results: the same task, epsilon over 70% of the run, two updates per episode
    two = load_config(ROOT / "configs/grid_lift_330k.yaml")
    assert two.env == long.env and two.env_steps == long.env_steps == 330_000
    assert (two.train.epsilon_anneal_steps, two.train.updates_per_collect) == (231_000, 2 * two.train.n_envs)
    assert two.train.model_dump(exclude={"epsilon_anneal_steps", "updates_per_collect"}) == long.train.model_dump(
        exclude={"epsilon_anneal_steps", "updates_per_collect"})


# -- the experiment tools over fake run directories ---------------------------------------------------
def fake_run(path: Path, algo: str, commit: str | None) -> None:
    path.mkdir(parents=True)
    cfg = {"algo": algo, "seed": 0, "env": {"task": "matrix", "penalty": 2.0}}
    if commit is not None:
        cfg["provenance"] = {"commit": commit, "dirty": False}
    (path / "config.yaml").write_text(yaml.safe_dump(cfg))
    (path / "metrics.csv").write_text("env_steps,eval_return_per_agent,eval_success_rate,eval_lone_lift_rate,"
                                      "wall_time\n100,0.5,1.0,0.0,3.0\n")


def test_final_eval_re_evaluates_every_checkpoint(tmp_path, monkeypatch):
    """tools/final_eval.py: one row per run under a folder, the checkpoint evaluated on --episodes;
    a run without a checkpoint is named, not skipped."""
    sys.path.insert(0, str(ROOT / "tools"))
    import final_eval

    train(MATRIX, TINY, out=tmp_path / "runs" / "trained")
    fake_run(tmp_path / "runs" / "no_ckpt", "vdn", "a" * 40)
    md = tmp_path / "t.md"
    asked = []
    real = final_eval.evaluate_dir
    monkeypatch.setattr(final_eval, "evaluate_dir", lambda d, n, o: asked.append(n) or real(d, n, o))
    assert final_eval.main([str(tmp_path / "runs"), "--episodes", "4", "--md", str(md)]) == 0
    assert asked == [4]  # the checkpoint on --episodes, not the run's own eval_episodes
    rows = md.read_text().splitlines()[2:]
    assert len(rows) == 2 and "not evaluated (no checkpoint)" in rows[0] and "| vdn |" in rows[0]
    cells = [c.strip() for c in rows[1].split("|")[1:-1]]
    assert cells[:3] == ["runs", "avgm", "0"] and 0.0 <= float(cells[5]) <= 1.0


def test_lone_lifts_sorts_lone_attacks_and_counts_them_as_the_env(tmp_path, monkeypatch):
    """tools/lone_lifts.py: a hand-placed grid lift step gives each kind of lone attack; over greedy
    episodes of a (barely) trained run the tool's lone-attack rate is the training evaluation's."""
    sys.path.insert(0, str(ROOT / "tools"))
    import lone_lifts

    from avgm_arms.envs import env_from_config
    from avgm_arms.learners import AVGMLearner
    from avgm_arms.run import env_config
    from avgm_arms.train import evaluate_dir

    env = env_from_config(env_config({"task": "grid_lift"}))
    env.place([(1, 2), (2, 1), (4, 3)], [(2, 2), (4, 4), (1, 4)])

    def aim(agent, cell):  # the action of agent that attacks cell
        hits = [a for a in range(env.attack_base, len(env.offsets))
                if tuple(env.pos[agent] + env.offsets[a]) == cell]
        return hits[0]

    # agent 0 attacks cargo (2, 2) that agent 1 stands next to; agent 1 attacks the wall above it;
    # agent 2 attacks cargo (4, 4) that nobody else stands next to
    act = np.array([aim(0, (2, 2)), aim(1, (2, 0)), aim(2, (4, 4))])
    assert lone_lifts.lone_kinds(env, act) == {0: "partner_idle", 1: "not_cargo", 2: "no_partner"}
    act[1] = aim(1, (2, 2))  # now both attack it: a lift, only agent 2 is alone
    assert lone_lifts.lone_kinds(env, act) == {2: "no_partner"}

    run = tmp_path / "grid"
    train(str(ROOT / "configs/grid_lift_330k.yaml"), ["env_steps=800", "train.eval_interval=800"], out=run)

    def attacker(self, obs, hidden, epsilon, generator):  # always attacks, in a direction set by obs
        return env.attack_base + (obs.sum(-1) * 1000).long().cpu() % 4, hidden

    monkeypatch.setattr(AVGMLearner, "act", attacker)  # an untrained greedy policy rarely attacks
    r = lone_lifts.lone_attacks(str(run), 3)
    ev = evaluate_dir(str(run), 3)
    assert r["lone_rate"] == pytest.approx(ev["lone_lift_rate"]) and r["return"] == pytest.approx(ev["return_per_agent"])
    assert r["lone_rate"] > 0.3 and r["return"] != 0.0
    # the others' actual actions are one of the candidates: the best candidate promises at least as much
    assert r["gap_lone"] > 0  # (every agent attacks here: no "other" agents, gap_other is nan)
    assert sum(r[k] for k in lone_lifts.KINDS) == pytest.approx(1.0)

    # a team that stays put is stuck in every episode; one that walks up and down never is
    from avgm_arms.envs.grid.core import MOVES
    stay, up, down = (list(MOVES).index(m) for m in ("stay", "up", "down"))
    monkeypatch.setattr(AVGMLearner, "act", lambda self, obs, h, e, g: (torch.full((1, 3), stay), h))
    assert lone_lifts.lone_attacks(str(run), 2)["stuck"] == 1.0
    ranks = torch.arange(9.0).expand(1, 3, 9)  # at the frozen steps: Q_p agrees with phi*, or ranks it backwards
    for q_p, follows in ((ranks, 1.0), (-ranks, 0.0)):
        monkeypatch.setattr(AVGMLearner, "explain", lambda self, *a, q_p=q_p: {"q_p": q_p, "phi": ranks})
        assert lone_lifts.lone_attacks(str(run), 2)["follows_stuck"] == follows
    steps = iter(range(10**6))
    monkeypatch.setattr(AVGMLearner, "act", lambda self, obs, h, e, g: (torch.full((1, 3), up if next(steps) % 2 else down), h))
    assert lone_lifts.lone_attacks(str(run), 2)["stuck"] == 0.0
