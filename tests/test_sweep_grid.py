"""``avgm-arms sweep --grid KEY=V1,V2 --zip K1=.. K2=..``: the cells (cartesian product of the grid axes
and the zip groups), their folders and resolved configs, bad input in one line, and a real local 2 x 2
sweep whose table has a column per grid key and whose rerun skips every run."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from avgm_arms.config import ConfigError
from avgm_arms.run import load_config
from avgm_arms.sweep import cell_name, grid_cells, plan, split_values
from cli_helpers import cli_printed as cli

ROOT = Path(__file__).resolve().parents[1]
MATRIX = str(ROOT / "configs/matrix.yaml")
COLIFT = str(ROOT / "configs/colift_2arms.yaml")
TINY = ["env_steps=300", "train.eval_interval=150"]




def resolved(job, overrides=TINY, config=MATRIX):
    return load_config(config, [*overrides, *job.overrides])


def test_the_grid_is_the_cartesian_product_seeds_outermost(tmp_path):
    jobs = plan(MATRIX, ["vdn", "qmix"], [0, 1], TINY, tmp_path, ["env.penalty=0,0.5,2", "env.n_actions=2,3"])
    assert len(jobs) == 2 * 3 * 2 * 2
    assert [j.name for j in jobs[:4]] == ["env.penalty=0,env.n_actions=2/vdn__0", "env.penalty=0,env.n_actions=2/qmix__0",
                                          "env.penalty=0,env.n_actions=3/vdn__0", "env.penalty=0,env.n_actions=3/qmix__0"]
    assert {j.seed for j in jobs[:12]} == {0} and {j.seed for j in jobs[12:]} == {1}
    assert len({j.run_dir for j in jobs}) == len(jobs)
    for j in jobs:
        cfg = resolved(j)
        assert j.run_dir == tmp_path / "runs" / f"env.penalty={cfg.env['penalty']:g},env.n_actions={cfg.env['n_actions']}" \
            / f"{j.algo}__{j.seed}"
        assert (cfg.algo, cfg.seed, cfg.env_steps) == (j.algo, j.seed, 300)
        assert j.keys == {"env.penalty": f"{cfg.env['penalty']:g}", "env.n_actions": str(cfg.env["n_actions"])}
        assert j.state == "new"
    cells = {(resolved(j).env["penalty"], resolved(j).env["n_actions"]) for j in jobs}
    assert cells == {(p, a) for p in (0.0, 0.5, 2.0) for a in (2, 3)}
    # without a grid: today's layout, so sweeps made before --grid are still resumed and skipped
    assert [j.run_dir for j in plan(MATRIX, ["vdn"], [0], TINY, tmp_path)] == [tmp_path / "runs" / "vdn__0"]


def test_zip_pairs_keys_value_by_value_and_multiplies_with_the_grid(tmp_path):
    jobs = plan(COLIFT, ["avgm"], [0], ["env_steps=1000"], tmp_path, ["env.penalty=0.3,1"],
                [["env.n_arms=2,4", "env.min_lifters=2,3"]])
    assert [j.name for j in jobs] == [
        "env.penalty=0.3,env.n_arms=2,env.min_lifters=2/avgm__0", "env.penalty=0.3,env.n_arms=4,env.min_lifters=3/avgm__0",
        "env.penalty=1,env.n_arms=2,env.min_lifters=2/avgm__0", "env.penalty=1,env.n_arms=4,env.min_lifters=3/avgm__0"]
    got = [(c.env["penalty"], c.env["n_arms"], c.env["min_lifters"]) for c in (resolved(j, ["env_steps=1000"], COLIFT)
                                                                               for j in jobs)]
    assert got == [(0.3, 2, 2), (0.3, 4, 3), (1.0, 2, 2), (1.0, 4, 3)]  # (2, 3) and (4, 2) are no cells
    # two zip groups are two axes
    assert len(grid_cells([], [["env.n_arms=2,4", "env.min_lifters=2,3"], ["env.penalty=0,1", "env.reward=1,2"]])) == 4


def test_a_cell_folder_is_its_resolved_values_and_typeable():
    assert split_values("0,[csv,tensorboard],{a: 1, b: 2}") == ["0", "[csv,tensorboard]", "{a: 1, b: 2}"]
    cells = grid_cells(["train.logger=csv,[csv,tensorboard]", "env.penalty=1.0,1e-3"], [])
    names = [cell_name(c, load_config(MATRIX, list(c))) for c in cells]
    assert names == ["train.logger=csv,env.penalty=1", "train.logger=csv,env.penalty=0.001",
                     "train.logger=csv%2Ctensorboard,env.penalty=1", "train.logger=csv%2Ctensorboard,env.penalty=0.001"]


@pytest.mark.parametrize("argv, needle", [
    (["--grid", "env.penalty"], "--grid: expected KEY=V1,V2,..., got 'env.penalty'"),
    (["--grid", "env.penalty=0,,1"], "--grid env.penalty: expected values separated by commas"),
    (["--grid", "env.penalti=0,1"], "unknown config key 'env.penalti'; valid keys: episode_limit, min_cooperators, n_actions"),
    (["--grid", "env.penalty=0,x"], "--grid cell env.penalty=x: env.penalty: Input should be a valid number"),
    (["--grid", "env.min_cooperators=2,3"], "--grid cell env.min_cooperators=3: env: "),
    (["--grid", "env.penalty=1,1.0"], "env.penalty=1 and env.penalty=1.0 are one cell (env.penalty=1)"),
    (["--grid", "seed=0,1"], "--grid seed: the algorithms and seeds are --algos and --seeds"),
    (["env.penalty=2", "--grid", "env.penalty=0,1"], "--grid env.penalty: the key is also an override"),
    (["--grid", "env.penalty=0,1", "--zip", "env.penalty=2,3", "env.n_actions=2,3"], "given twice"),
    (["--zip", "env.n_agents=2,3", "env.n_actions=2,3,4"], "env.n_agents has 2, env.n_actions has 3 values"),
    (["--zip", "env.n_agents=2,3", "env.n_actions=2,3", "train.gamma=0.9"], "put it before"),
])
def test_bad_grid_or_zip_is_one_line_and_writes_nothing(tmp_path, capsys, argv, needle):
    code, _ = cli(["sweep", MATRIX, *TINY, "--algos", "vdn", "--seeds", "0", *argv, "--out", str(tmp_path / "s")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and needle in err and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert not (tmp_path / "s").exists()


def table(out: Path) -> tuple[list[str], list[list[str]]]:
    """table.md's final-value table (header, rows), without the cost table after it."""
    text = (out / "table.md").read_text().partition("Cost of each run")[0]
    lines = [ln for ln in text.splitlines() if ln.startswith("| ")]
    split = [[c.strip() for c in ln.strip("|").split("|")] for ln in lines]
    return split[0], split[1:]


@pytest.fixture(scope="module")
def grid_sweep(tmp_path_factory):
    """A real local Ray sweep: vdn and qmix on the 2 x 2 grid P in {0, 2} x actions in {2, 3}, 300 steps."""
    out = tmp_path_factory.mktemp("grid")
    code, printed = cli(["sweep", MATRIX, *TINY, "--algos", "vdn", "qmix", "--seeds", "0", "--grid", "env.penalty=0,2",
                         "--grid", "env.n_actions=2,3", "--jobs", "2", "--out", str(out)])
    return out, code, printed


def test_a_grid_sweep_tabulates_a_column_per_grid_key(grid_sweep):
    out, code, printed = grid_sweep
    assert code == 0, printed
    head, rows = table(out)
    assert head[:4] == ["algo", "env.penalty", "env.n_actions", "runs"]
    assert head[4] == "eval_success_rate IQM [95% CI]" and head[5] == "eval_success_rate per run"
    assert [r[:4] for r in rows] == [[a, p, n, "1"] for a in ("qmix", "vdn") for p in ("0", "2") for n in ("2", "3")]
    for r in rows:
        summary = json.loads((out / "runs" / f"env.penalty={r[1]},env.n_actions={r[2]}" / f"{r[0]}__0" /
                              "summary.json").read_text())
        assert summary["env_steps"] >= 300
        s = f"{summary['success_rate']:.3f}"
        assert r[4] == f"{s} [{s}, {s}]" and r[5] == s
    text = (out / "table.md").read_text()
    assert text.startswith("# matrix: vdn, qmix x seeds [0] x env.penalty x env.n_actions (4 cells)")
    assert "--grid env.penalty=0,2 --grid env.n_actions=2,3" in text
    runs = {s["run"]: s for s in json.loads((out / "summaries.json").read_text())}
    assert runs["env.penalty=2,env.n_actions=3/qmix__0"]["cell"] == {"env.penalty": "2", "env.n_actions": "3"}
    assert (out / "curves.png").stat().st_size > 1000 and (out / "final.png").stat().st_size > 1000
    assert (out / "heatmap.png").stat().st_size > 1000 and f"heat map: {out / 'heatmap.png'}" in printed
    tidy = (out / "runs.csv").read_text().splitlines()[0].split(",")
    assert "env.penalty" in tidy and "env.n_actions" in tidy


def test_the_heat_map_takes_the_first_varying_key_and_the_first_one_not_zipped_with_it():
    from avgm_arms.sweep import heatmap_axes

    grid = [{"p": p, "n": n, "k": k} for p in ("0", "1") for n, k in (("2", "2"), ("4", "3"))]
    assert heatmap_axes(grid, ["p", "n", "k"]) == ("p", "n")
    zipped = [{"n": n, "k": k} for n, k in (("2", "2"), ("4", "3"))]
    assert heatmap_axes(zipped, ["n", "k"]) is None  # a --zip pair is one axis
    assert heatmap_axes(grid, ["p"]) is None
    single = [{"s": "1", **c} for c in grid]  # a one-value key is no axis
    assert heatmap_axes(single, ["s", "p", "n", "k"]) == ("p", "n")


def test_a_grid_sweep_rerun_skips_every_cell_and_a_changed_cell_is_refused(grid_sweep, tmp_path):
    out = grid_sweep[0]
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("summary.json")}
    assert len(stamps) == 8
    start = time.time()
    code, printed = cli(["sweep", MATRIX, *TINY, "--algos", "vdn", "qmix", "--seeds", "0", "--grid", "env.penalty=0,2",
                         "--grid", "env.n_actions=2,3", "--out", str(out)])
    assert code == 0 and time.time() - start < 20
    assert printed.count("skip env.penalty=") == 8 and "local Ray" not in printed
    assert stamps == {p: p.stat().st_mtime_ns for p in out.rglob("summary.json")}
    # the identity check is per cell: a longer budget resumes each cell's runs, another gamma refuses them
    states = {j.name: j.state for j in plan(MATRIX, ["vdn"], [0], ["env_steps=600", "train.eval_interval=150"], out,
                                            ["env.penalty=0,2", "env.n_actions=2"])}
    assert states == {"env.penalty=0,env.n_actions=2/vdn__0": "resume", "env.penalty=2,env.n_actions=2/vdn__0": "resume"}
    refused = plan(MATRIX, ["vdn"], [0], [*TINY, "train.gamma=0.5"], out, ["env.penalty=2"], [["env.n_actions=3"]])
    assert [(j.state, "train.gamma" in j.why) for j in refused] == [("refused", True)]
