"""tools/eq5_map.py: the derived failure region against hand-built matrix-game runs, cell by cell."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

import eq5_map  # noqa: E402


def matrix_run(path: Path, algo: str, seed: int, penalty: float, n_actions: int, success: float) -> None:
    path.mkdir(parents=True)
    cfg = {"algo": algo, "seed": seed, "env": {"task": "matrix", "n_agents": 2, "min_cooperators": None,
                                               "n_actions": n_actions, "reward": 1.0, "penalty": penalty}}
    (path / "config.yaml").write_text(yaml.safe_dump(cfg))
    with (path / "metrics.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["env_steps", "eval_success_rate"])
        w.writerow([1000, success])
    (path / "summary.json").write_text(json.dumps({"algo": algo, "seed": seed, "success_rate": success}))


def test_cells_agree_where_success_falls_inside_the_derived_region(tmp_path, capsys):
    """Two agents: the bound is A - 2. n_actions 3 (bound 1): P = 2 (R/P 0.5) is predicted to fail, P = 0.5
    (R/P 2) to solve; n_actions 2 (bound 0): both solve. 'vdn' fails at R/P 0.5 with A = 3 only (agrees
    everywhere); 'avgm' solves everything (disagrees once, solved where predicted to fail)."""
    for seed in range(2):
        for penalty in (2.0, 0.5):
            for a in (2, 3):
                fail = a == 3 and penalty == 2.0
                matrix_run(tmp_path / "s" / f"p{penalty}_a{a}" / f"vdn__{seed}", "vdn", seed, penalty, a, 0.0 if fail else 1.0)
                matrix_run(tmp_path / "s" / f"p{penalty}_a{a}" / f"avgm__{seed}", "avgm", seed, penalty, a, 1.0)
    assert eq5_map.main([str(tmp_path / "s"), "--out", str(tmp_path / "o")]) == 0
    text = (tmp_path / "o" / "table.md").read_text()
    assert "| (2, 2) | vdn | 4 | 4 of 4 | - | - |" in text
    assert "| (2, 2) | avgm | 4 | 3 of 4 | R/P=0.5, 2 lazy | - |" in text
    assert "| (2, 2) | vdn | 2 | 0.5 | 1 | fail | 2 | 0.00 |" in text
    assert "| (2, 2) | vdn | 1 | 0.5 | 0 | solve | 2 | 1.00 |" in text
    assert (tmp_path / "o" / "eq5.png").stat().st_size > 1000
    assert (tmp_path / "o" / "runs.csv").is_file()


def test_the_hatched_cells_are_the_predicted_failures(tmp_path):
    """R = 1, P = 2 (R/P 0.5) with 3 actions (bound 1): hatched; P = 0.5 (R/P 2): not; 2 actions never."""
    for name, penalty, a in (("in", 2.0, 3), ("out", 0.5, 3), ("two", 2.0, 2)):
        matrix_run(tmp_path / name, "vdn", 0, penalty, a, 0.0)
    runs = {r.key("run"): r for r in eq5_map.annotate(eq5_map.load_sources([tmp_path]))[0]}
    assert [eq5_map.predicted_failure(runs[n]) for n in ("in", "out", "two")] == [True, False, False]
    assert runs["in"].key(eq5_map.RATIO) == "0.5" and runs["in"].key(eq5_map.LAZY) == "2"


def test_a_penalty_of_zero_is_never_predicted_to_fail(tmp_path):
    matrix_run(tmp_path / "p0", "vdn", 0, 0.0, 3, 1.0)
    runs, _ = eq5_map.annotate(eq5_map.load_sources([tmp_path]))
    assert runs[0].key(eq5_map.RATIO) == "inf" and not eq5_map.predicted_failure(runs[0])


def test_a_tidy_table_takes_the_shared_keys_from_the_config_and_its_overrides(tmp_path, capsys):
    """A tidy table names every env key, so it is enough alone; one written before that (env keys only where
    they varied): without --config the tool says which is missing (one line, exit 2); with --config matrix
    --set env.reward=2 it reads R = 2, so R/P = 1 at P = 2."""
    for seed in range(2):
        matrix_run(tmp_path / "s" / f"a{seed}", "vdn", seed, 2.0, 3, 0.0)
    from avgm_arms.compare import compare

    compare([tmp_path / "s"], tidy=tmp_path / "runs.csv", metrics="eval_success_rate", quiet=True)
    csv_path = str(tmp_path / "runs.csv")
    assert eq5_map.main([csv_path, "--out", str(tmp_path / "new")]) == 0
    rows = list(csv.reader(open(csv_path)))
    keep = [i for i, k in enumerate(rows[0]) if not k.startswith("env.") or k in ("env.task", "env.penalty")]
    with open(csv_path, "w", newline="") as f:
        csv.writer(f).writerows([[r[i] for i in keep] for r in rows])
    assert eq5_map.main([csv_path, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "do not say env." in err and "--config" in err and len(err.splitlines()) == 1
    assert eq5_map.main([csv_path, "--out", str(tmp_path / "o"), "--config", "matrix", "--set", "env.reward=2"]) == 0
    text = (tmp_path / "o" / "table.md").read_text()
    assert "env.reward=2" in text and "| (2, 2) | vdn | 2 | 1 | 1 | solve | 2 | 0.00 | 0.00, 0.00 |" in text
