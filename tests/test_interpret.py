"""tools/interpret_avgm.py's measures over training, on a hand-built analysis, and its run end to end
on a tiny AVGM run with snapshots."""

from __future__ import annotations

import csv
import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from avgm_arms.train import train

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("interpret_avgm", ROOT / "tools" / "interpret_avgm.py")
interpret = importlib.util.module_from_spec(spec)
spec.loader.exec_module(interpret)


def hand_built():
    """3 agents, actions stay (0), lift (1), move (2); every agent's code for the others' (b1, b2) is
    (how many lift, how many move); its category: 1 if any lifts, else 0."""
    n, a = 3, 3
    zmap = np.zeros((n, a, a), int)
    codes = {}
    for i in range(n):
        for b1 in range(a):
            for b2 in range(a):
                lifts, moves = (b1 == 1) + (b2 == 1), (b1 == 2) + (b2 == 2)
                zmap[i, b1, b2] = int(lifts >= 1)
                codes[(i, b1, b2)] = torch.tensor([float(lifts), float(moves)])
    phi = {(i, c): {"lift": 0.5 * i + k, "stay": -k} for i in range(n) for k, c in enumerate(interpret.CONDITIONS)}
    return {"zmap": zmap, "codes": codes, "lift": [1, 1, 1], "phi": phi}


def test_measures_by_hand():
    rows = {(i, m): v for i, m, v in interpret.measures(hand_built())}
    assert set(m for _, m in rows) == set(interpret.PHI_MEASURES + interpret.CODE_MEASURES)
    for i in range(3):
        # both lift (2, 0); neither: (0, 0), (0, 1) twice, (0, 2)
        assert rows[(i, "d_both_vs_neither")] == pytest.approx((2 + 2 * math.sqrt(5) + math.sqrt(8)) / 4)
        # one lifts: (1, 0) twice, (1, 1) twice
        assert rows[(i, "d_both_vs_one")] == pytest.approx((2 * 1 + 2 * math.sqrt(2)) / 4)
        # neither's 6 distinct pairs: 1, 1, 2, 0, 1, 1
        assert rows[(i, "d_within_neither")] == pytest.approx(1.0)
        # one (1,0)x2, (1,1)x2 against neither (0,0), (0,1)x2, (0,2)
        one, neither = [(1, 0), (1, 0), (1, 1), (1, 1)], [(0, 0), (0, 1), (0, 1), (0, 2)]
        expect = np.mean([math.dist(p, q) for p in one for q in neither])
        assert rows[(i, "d_one_vs_neither")] == pytest.approx(expect)
        assert rows[(i, "same_category_one")] == 1.0 and rows[(i, "same_category_neither")] == 0.0
        assert rows[(i, "categories")] == 2
        assert rows[(i, "phi_lift_given_one")] == 0.5 * i + 1 and rows[(i, "phi_stay_given_stay")] == -2


def test_over_training_end_to_end(tmp_path):
    """A 1600-step grid-lift AVGM run with train.snapshots=2: one analysis per snapshot (0, 800, 1600)
    in the tidy table, and a figure drawn from it."""
    run = tmp_path / "run"
    train("configs/grid_lift_330k_gamma09_upc24.yaml", ["algo=avgm", "env_steps=1600", "train.snapshots=2",
          "train.progress=false", "train.learning_starts=8", "train.eval_episodes=2"], out=run)
    table, png = tmp_path / "t.csv", tmp_path / "f.png"
    tool = [sys.executable, str(ROOT / "tools" / "interpret_avgm.py")]
    subprocess.run(tool + [str(run), "--over-training", str(table)], check=True, capture_output=True, cwd=ROOT)
    with table.open() as f:
        rows = list(csv.DictReader(f))
    assert sorted({int(r["env_steps"]) for r in rows}) == [0, 800, 1600]
    assert len(rows) == 3 * 3 * len(interpret.PHI_MEASURES + interpret.CODE_MEASURES)
    first = {(r["agent"], r["measure"]): r["value"] for r in rows if r["env_steps"] == "0"}
    last = {(r["agent"], r["measure"]): r["value"] for r in rows if r["env_steps"] == "1600"}
    assert first != last  # the updates moved the networks
    subprocess.run(tool + ["--draw", str(table), "--png", str(png)], check=True, capture_output=True, cwd=ROOT)
    assert png.stat().st_size > 10_000


def _tidy(path, steps, scale):
    """A tidy table over ``steps`` whose every value is scale x (snapshot index + 1) x (agent + 1),
    but phi(stay | ...), 0."""
    lines = ["env_steps,agent,measure,value"]
    for k, step in enumerate(steps):
        lines += [f"{step},{i},{m},{0 if m.startswith('phi_stay') else scale * (k + 1) * (i + 1)}" for i in range(3)
                  for m in interpret.PHI_MEASURES + interpret.CODE_MEASURES]
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def test_seeds_share_a_column_by_snapshot_index(tmp_path):
    # two seeds whose snapshots fall a few env steps apart, one with every value doubled
    a = _tidy(tmp_path / "a.csv", [0, 1609, 3224], 1.0)
    b = _tidy(tmp_path / "b.csv", [0, 1612, 3220], 2.0)
    steps, data = interpret.read_seeds([a, b])
    assert steps == [0, 1610.5, 3222]
    assert data["d_both_vs_neither"].shape == (3, 2, 3)  # snapshots, runs, agents
    assert data["d_both_vs_neither"][1].tolist() == [[2, 4, 6], [4, 8, 12]]
    lines = interpret.summary_table([a, b], "t")
    assert lines[0] == "### t (2 runs: mean [lowest, highest run])"
    # every distance over the spread is 1; the gap phi(lift) - phi(stay) at the second snapshot is the
    # agents' mean of 2 x (agent + 1), 4, in run a and twice that in run b: 6 [4, 8]
    assert lines[5] == "| 1610 | " + " | ".join(["1.00 [1.00, 1.00]"] * 3) + " | " + " | ".join(["+6.000 [+4.000, +8.000]"] * 3) + " |"
    short = _tidy(tmp_path / "c.csv", [0, 1600], 1.0)
    with pytest.raises(SystemExit, match="as many snapshots"):
        interpret.read_seeds([a, short])
