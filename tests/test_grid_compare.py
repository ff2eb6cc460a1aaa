"""tools/compare_runs.py over fake run directories: grouping by world and algorithm, the table, the PNG."""

import csv
import importlib.util
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("compare_runs", ROOT / "tools/compare_runs.py")
compare_runs = importlib.util.module_from_spec(spec)
sys.modules["compare_runs"] = compare_runs  # dataclasses look their module up
spec.loader.exec_module(compare_runs)


def fake_run(path: Path, task: str, algo: str, seed: int, penalty: float, success: list[float]) -> None:
    path.mkdir(parents=True)
    env = {"task": task, "penalty": penalty, "reward": 1.0, "n_agents": 3}
    (path / "config.yaml").write_text(yaml.safe_dump({"algo": algo, "seed": seed, "env": env}))
    with (path / "metrics.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["env_steps", "eval_return_per_agent", "eval_success_rate", "eval_lone_lift_rate", "wall_time"])
        for i, s in enumerate(success):
            w.writerow([1000 * (i + 1), 10 * s, s, 1 - s, 60.0 * (i + 1)])


def test_compare_runs(tmp_path, capsys):
    for seed, last in enumerate([0.5, 1.0]):
        fake_run(tmp_path / "runs" / f"a{seed}", "grid_lift", "avgm", seed, 0.3, [0.0, last])
        fake_run(tmp_path / "runs" / f"v{seed}", "grid_lift", "vdn", seed, 0.3, [0.0, 0.0])
    fake_run(tmp_path / "other" / "c0", "colift", "avgm", 0, 0.3, [0.0, 0.2, 0.4])
    png, table = tmp_path / "out.png", tmp_path / "table.md"
    assert compare_runs.main([str(tmp_path / "runs"), str(tmp_path / "other" / "c0"), "--png", str(png),
                              "--table", str(table)]) == 0
    text = capsys.readouterr().out
    assert png.stat().st_size > 0 and table.read_text() in text
    rows = [line for line in text.splitlines() if line.startswith("| grid_lift") or line.startswith("| colift")]
    assert len(rows) == 3  # two algorithms in grid lift, one in co-lift
    avgm = next(r for r in rows if "| avgm |" in r and "grid_lift" in r)
    assert "| 2 |" in avgm and "0.75 ± 0.25" in avgm  # mean and std over the two seeds' last success
