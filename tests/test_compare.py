"""avgm_arms.compare: the IQM and bootstrap maths on hand-built numbers, the tidy table, the CLI."""

from __future__ import annotations

import csv
import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from avgm_arms.cli import main
from avgm_arms.config import ConfigError
from avgm_arms.compare import (bootstrap_ci, shared_axes, compare, group, heatmap_cells, iqm, load_sources, mean_band, read_tidy,
                               select, varying_keys, write_tidy)


def fake_run(path: Path, algo: str, seed: int, penalty: float, curve: list[float], *, commit: str | None = "a" * 40,
             summary: bool = True, task: str = "grid_lift") -> None:
    path.mkdir(parents=True)
    cfg = {"algo": algo, "seed": seed, "env": {"task": task, "penalty": penalty, "n_agents": 3},
           "train": {"lr": 0.0005}}
    if commit:
        cfg["provenance"] = {"commit": commit, "dirty": False}
    (path / "config.yaml").write_text(yaml.safe_dump(cfg))
    with (path / "metrics.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["env_steps", "eval_return_per_agent", "eval_success_rate", "eval_lone_lift_rate", "wall_time"])
        for i, v in enumerate(curve):
            w.writerow([1000 * (i + 1), 10 * v, v, 1 - v, 60.0 * (i + 1)])
    if summary:
        (path / "summary.json").write_text(json.dumps({
            "algo": algo, "seed": seed, "env_steps": 1000 * len(curve), "success_rate": curve[-1],
            "return_per_agent": 10 * curve[-1], "lone_lift_rate": 1 - curve[-1], "wall_seconds": 99.0}))


# -- the maths ----------------------------------------------------------------------------------------
def test_iqm_by_hand():
    # n = 8: drop 2 at each end of 1..7,100 -> mean(3, 4, 5, 6) = 4.5 (the outlier 100 is gone)
    assert iqm([100, 1, 2, 3, 4, 5, 6, 7]) == 4.5
    assert iqm([0, 1, 2, 100]) == 1.5  # n = 4: drop one at each end
    assert iqm([1, 2, 10]) == pytest.approx(13 / 3)  # n = 3: floor(3/4) = 0 dropped, the mean
    assert iqm([5.0]) == 5.0
    with pytest.raises(ValueError):
        iqm([])


def test_iqm_is_scipys_trim_mean():
    stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(1)
    for n in (3, 4, 5, 8, 10, 13):
        x = rng.normal(size=n)
        assert iqm(x) == pytest.approx(stats.trim_mean(x, 0.25))


def test_bootstrap_interval_by_hand():
    # two values 0 and 1, n = 2 (IQM = mean): resampled means are 0, 0.5, 1 with probability 1/4, 1/2,
    # 1/4, so the 2.5th and 97.5th percentiles are 0 and 1
    assert bootstrap_ci([0.0, 1.0], reps=4000) == (0.0, 1.0)
    assert bootstrap_ci([3.0, 3.0, 3.0]) == (3.0, 3.0)  # no spread, no interval
    assert bootstrap_ci([7.0]) == (7.0, 7.0)
    # 1 and 99 zeros: a resample holds the 1 with probability 1 - 0.99^100 = 0.634; the trimmed mean
    # of 100 (drop 25 at each end) is 0 unless more than 75 ... never: the interval is exactly (0, 0)
    assert bootstrap_ci([1.0] + [0.0] * 99) == (0.0, 0.0)
    lo, hi = bootstrap_ci(np.arange(20.0))
    assert lo < iqm(np.arange(20.0)) < hi
    assert bootstrap_ci(np.arange(20.0)) == (lo, hi)  # seeded: the same table every time


def test_bootstrap_interval_matches_rliable():
    rly = pytest.importorskip("rliable.library")
    metrics = pytest.importorskip("rliable.metrics")
    scores = np.random.default_rng(3).normal(size=(16, 1))
    # rliable's interval seeded too: unseeded, its upper end moved 0.065-0.106 between seeds here
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # arch: random_state is deprecated, still honoured
        _, ci = rly.get_interval_estimates({"a": scores}, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=20000,
                                           random_state=np.random.RandomState(0))
    ours = bootstrap_ci(scores[:, 0], reps=20000)
    assert metrics.aggregate_iqm(scores) == pytest.approx(iqm(scores[:, 0]))
    assert ours == pytest.approx((ci["a"][0][0], ci["a"][1][0]), abs=0.03)


def test_mean_band_by_hand():
    ys = np.array([[0.0, 2.0], [0.0, 4.0]])
    mean, lo, hi = mean_band(ys, reps=4000)
    assert list(mean) == [0.0, 3.0] and lo[0] == hi[0] == 0.0  # both runs agree at the first point
    assert (lo[1], hi[1]) == (2.0, 4.0)  # resampled means 2, 3, 4: the band spans them
    one = mean_band(ys[:1])
    assert all(list(b) == [0.0, 2.0] for b in one)


# -- runs and the tidy table --------------------------------------------------------------------------
def test_tidy_table_round_trip_and_final_values(tmp_path):
    for seed, last in enumerate([0.5, 1.0, 0.75, 0.25]):
        fake_run(tmp_path / "study" / "p03" / f"avgm__{seed}", "avgm", seed, 0.3, [0.0, last])
    fake_run(tmp_path / "study" / "p0" / "vdn__0", "vdn", 0, 0.0, [0.0, 0.4, 0.2], summary=False, commit=None)
    runs = load_sources([tmp_path / "study"])
    assert varying_keys(runs) == ["env.penalty"]  # algo and seed are always there; train.lr does not vary
    tidy = tmp_path / "runs.csv"
    assert write_tidy(tidy, runs) == 4 * 3 + 4  # a row per logged step and a final row per run
    header = tidy.read_text().splitlines()[0].split(",")
    # every env key, varying or not (env.n_agents is 3 in all), so that the table names its task
    assert header[:12] == ["run", "folder", "commit", "seed", "algo", "dirty", "env.task", "env_steps", "env.n_agents",
                           "env.penalty", "phase", "step"]  # env_steps: the budget; step: the logged step
    assert len(set(header)) == len(header)  # one name per column, as pandas needs
    back = read_tidy(tidy)
    assert [r.keys["folder"] for r in back] == ["p0", "p03", "p03", "p03", "p03"]
    stopped = back[0]
    assert stopped.stopped and stopped.key("commit") == "none recorded"
    assert stopped.final["eval_success_rate"] == 0.2 and stopped.final["env_steps"] == 3000
    a = compare([tmp_path / "study"], by="folder,algo", metrics="eval_success_rate", quiet=True)
    b = compare([tidy], by="folder,algo", metrics="eval_success_rate", quiet=True)
    assert a == b  # the same table from the run folders and from the tidy table
    row = next(line for line in a.splitlines() if line.startswith("| p03 | avgm |"))
    # IQM of 0.25, 0.5, 0.75, 1.0: drop one at each end -> 0.625; the values in seed order
    assert "| 4 | 0.625 [" in row and "| 0.500, 1.000, 0.750, 0.250 |" in row and "| 99 |" in row
    assert "0.200 (stopped at 3k)" in a and "none recorded" in a
    assert "1 of 5 runs record no commit" in a
    for source in (tmp_path / "study", tidy):  # --finished: the stopped run is left out, from folders and tables
        done = compare([source], by="folder,algo", metrics="eval_success_rate", quiet=True, finished=True)
        assert "| p0 |" not in done and "stopped" not in done and "| p03 | avgm |" in done
    with pytest.raises(ConfigError, match="none of the selected runs finished"):
        compare([tidy], where=["folder=p0"], quiet=True, finished=True)


def test_a_rebuilt_tidy_table_keeps_the_runs_whose_folders_are_gone(tmp_path, capsys):
    study = tmp_path / "study"
    for algo in ("avgm", "qmix"):
        fake_run(study / "runs" / f"{algo}__0", algo, 0, 0.3, [0.0, 1.0 if algo == "avgm" else 0.0])
    tidy = study / "runs.csv"
    assert main(["compare", str(study), "--csv", str(tidy)]) == 0
    (study / "runs" / "qmix__0" / "metrics.csv").unlink()  # qmix's raw folder lost, avgm rerun at a new commit
    for f in (study / "runs" / "avgm__0").iterdir():
        f.unlink()
    (study / "runs" / "avgm__0").rmdir()
    fake_run(study / "runs" / "avgm__0", "avgm", 0, 0.3, [0.0, 0.5], commit="b" * 40)
    capsys.readouterr()
    assert main(["compare", str(study), "--csv", str(tidy)]) == 0
    assert "kept 1 runs" in capsys.readouterr().err
    back = {r.key("algo"): r for r in read_tidy(tidy)}
    assert sorted(back) == ["avgm", "qmix"]  # one row each: the rerun replaced the old avgm run
    assert back["avgm"].key("commit") == "b" * 40 and back["avgm"].final["eval_success_rate"] == 0.5
    assert back["qmix"].final["eval_success_rate"] == 0.0
    # a table that does not record a key (blank: written before env keys were columns, or combined from
    # such tables): its runs are still the runs of the folders, not others
    rows = list(csv.reader(tidy.open()))
    blank = rows[0].index("env.n_agents")
    with tidy.open("w", newline="") as f:
        csv.writer(f).writerows([rows[0], *(r[:blank] + [""] + r[blank + 1:] for r in rows[1:])])
    fake_run(study / "runs" / "qmix__1", "qmix", 1, 0.3, [0.0, 0.0])
    assert write_tidy(tidy, load_sources([study])) == 3 * 3


def test_where_an_empty_value_keeps_the_runs_without_the_key(tmp_path):
    """Co-lift runs have ``env.n_arms``, grid runs not: ``env.n_arms=3,`` keeps the 3-arm and the grid runs."""
    fake_run(tmp_path / "grid", "qmix", 0, 0.3, [0.0])
    for n in (2, 3):
        fake_run(tmp_path / f"ring{n}", "qmix", 0, 0.3, [0.0], task="colift")
        cfg = yaml.safe_load((tmp_path / f"ring{n}" / "config.yaml").read_text())
        cfg["env"]["n_arms"] = n
        (tmp_path / f"ring{n}" / "config.yaml").write_text(yaml.safe_dump(cfg))
    runs = load_sources([tmp_path])
    kept = select(runs, ["env.n_arms=3,"])
    assert sorted(r.key("env.task") + r.key("env.n_arms") for r in kept) == ["colift3", "grid_lift"]
    assert [r.key("env.n_arms") for r in select(runs, ["env.n_arms=3"])] == ["3"]
    assert set(group(runs, ["env.n_arms"])) == {"(blank)", "2", "3"} and list(group(runs, [])) == ["all runs"]


def test_a_tidy_table_names_an_option_set_away_from_its_default_in_every_run(tmp_path):
    """A study whose one run sets avgm.credit=none (z_dim at its default, 32) has an avgm.credit column and
    no avgm.z_dim one; a study at the defaults has neither."""
    for name, credit in (("ablation", "none"), ("default", "greedy")):
        fake_run(tmp_path / name / "r", "avgm", 0, 0.3, [0.0])
        cfg = yaml.safe_load((tmp_path / name / "r" / "config.yaml").read_text())
        cfg["avgm"] = {"credit": credit, "z_dim": 32}
        (tmp_path / name / "r" / "config.yaml").write_text(yaml.safe_dump(cfg))
        write_tidy(tmp_path / f"{name}.csv", load_sources([tmp_path / name]))
    header = {name: (tmp_path / f"{name}.csv").read_text().splitlines()[0].split(",") for name in ("ablation", "default")}
    assert "avgm.credit" in header["ablation"] and "avgm.z_dim" not in header["ablation"]
    assert not any(k.startswith("avgm.") for k in header["default"])
    assert [r.key("avgm.credit") for r in read_tidy(tmp_path / "ablation.csv")] == ["none"]


def test_last_k_is_the_mean_of_the_last_k_evaluations(tmp_path):
    """An oscillating run: success 0, 0.5, 1, 0 (return 10x). Its final value is 0; the mean of the last 2
    evaluations is (1 + 0) / 2 = 0.5, of the last 3 (0.5 + 1 + 0) / 3 = 0.5, of the last 10 (all 4) 0.375;
    the tidy table keeps the final value."""
    fake_run(tmp_path / "runs" / "a0", "avgm", 0, 0.3, [0.0, 0.5, 1.0, 0.0])
    src = [tmp_path / "runs"]

    def cells(**kw):
        row = compare(src, quiet=True, metrics="eval_success_rate,eval_return_per_agent", **kw).splitlines()[2]
        return row.split(" | ")[3], row.split(" | ")[5]  # each metric's value for the one run

    assert cells() == ("0.000", "0.000")
    assert cells(last=2) == ("0.500", "5.000")
    assert cells(last=3) == ("0.500", "5.000")
    assert cells(last=10) == ("0.375", "3.750")
    assert "eval_success_rate (mean of last 2) IQM" in compare(src, quiet=True, last=2)
    compare(src, quiet=True, last=2, tidy=tmp_path / "t.csv")
    assert read_tidy(tmp_path / "t.csv")[0].final["eval_success_rate"] == 0.0


def test_compare_writes_curves_table_and_tidy_table(tmp_path, capsys):
    for seed in range(2):
        fake_run(tmp_path / "runs" / f"a{seed}", "avgm", seed, 0.3, [0.0, 0.5 + seed / 2])
        fake_run(tmp_path / "runs" / f"q{seed}", "qmix", seed, 0.3, [0.0, 0.0])
    out = tmp_path / "cmp"
    assert main(["compare", str(tmp_path / "runs"), "--out", str(out), "--where", "algo=avgm,qmix"]) == 0
    assert (out / "curves.png").stat().st_size > 1000 and (out / "runs.csv").is_file()
    assert (out / "table.md").read_text() in capsys.readouterr().out
    png = tmp_path / "seeds.png"
    assert main(["compare", str(out / "runs.csv"), "--each-seed", "--by", "algo", "--metric",
                 "eval_lone_lift_rate", "--target", "0.5", "--png", str(png), "--final-png", str(tmp_path / "f.png")]) == 0
    assert png.stat().st_size > 1000 and (tmp_path / "f.png").stat().st_size > 1000


def test_heatmap_cells_are_the_iqm_of_each_cells_runs(tmp_path, capsys):
    """Penalty x algo cells: avgm at 0.3 has final successes 0.2, 0.4, 0.9, 0.1 (IQM of four: the mean of the
    middle two, 0.3; their mean would be 0.4), at 1.0 one run of 0.1; qmix only at 1.0. Empty cells are NaN
    with count 0."""
    for seed, v in enumerate([0.2, 0.4, 0.9, 0.1]):
        fake_run(tmp_path / "runs" / f"a{seed}", "avgm", seed, 0.3, [0.0, v])
    fake_run(tmp_path / "runs" / "b0", "avgm", 0, 1.0, [0.0, 0.1])
    fake_run(tmp_path / "runs" / "q0", "qmix", 0, 1.0, [0.0, 0.7])
    runs = load_sources([tmp_path / "runs"])
    xs, ys, grid, count = heatmap_cells(runs, "env.penalty", "algo", "eval_success_rate")
    assert xs == ["0.3", "1"] and ys == ["avgm", "qmix"]
    assert grid[0].tolist() == pytest.approx([0.3, 0.1]) and count.tolist() == [[4, 1], [0, 1]]
    assert np.isnan(grid[1, 0]) and grid[1, 1] == pytest.approx(0.7)
    png = tmp_path / "h.png"
    assert main(["compare", str(tmp_path / "runs"), "--by", "env.task", "--metric", "eval_success_rate",
                 "--heatmap", "env.penalty,algo", "--heatmap-png", str(png)]) == 0
    assert png.stat().st_size > 1000 and f"heat map: {png}" in capsys.readouterr().out


@pytest.mark.parametrize("argv, needle", [
    (["--by", "algo,env.penalti"], "'env.penalti' is not a key of these runs; valid: algo, commit, dirty, env.n_agents, env.penalty, env.task"),
    (["--metric", "eval_retrun"], "'eval_retrun' is not a metric of these runs; valid: "),
    (["--where", "algo"], "--where: expected KEY=VALUE"),
    (["--where", "algo=iql"], "no run left"),
    (["--rows", "nosuch"], "--rows: 'nosuch' is not a key"),
    (["--heatmap", "env.penalty"], "--heatmap: expected two keys X,Y, got 'env.penalty'"),
    (["--heatmap", "env.penalty,env.n_arms"], "--heatmap: 'env.n_arms' is not a key"),
    (["--heatmap-png", "h.png"], "--heatmap-png: name the two keys with --heatmap X,Y"),
    (["--last", "0"], "--last: expected a count of evaluations >= 1, got 0"),
])
def test_bad_arguments_are_one_line_and_exit_2(tmp_path, capsys, argv, needle):
    fake_run(tmp_path / "runs" / "a0", "avgm", 0, 0.3, [0.0, 1.0])
    assert main(["compare", str(tmp_path / "runs"), *argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert not (tmp_path / "o").exists()  # nothing written


def test_bad_sources_are_one_line_and_exit_2(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    (tmp_path / "x.csv").write_text("a,b\n1,2\n")
    for src, needle in [(tmp_path / "nosuch", "neither a run directory"), (tmp_path / "empty", "holds no run"),
                        (tmp_path / "x.csv", "not a tidy table")]:
        assert main(["compare", str(src)]) == 2
        err = capsys.readouterr().err.strip()
        assert needle in err and len(err.splitlines()) == 1, err


def test_panels_of_different_tasks_do_not_share_axes():
    # co-lift (16k steps, returns near 1) beside the grid (330k, returns near 70): shared axes flatten one
    assert not shared_axes(["env.task"]) and not shared_axes(["folder", "env.task"])
    assert shared_axes(None) and shared_axes(["folder"])
