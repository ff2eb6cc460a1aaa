"""Side-by-side learning curves and a final-results table for run directories of any task.

    .venv/bin/python tools/compare_runs.py results/grid/runs runs/colift_* \
        --png results/grid/grid_lift_curves.png --table results/grid/grid_lift_table.md

Each argument is a run directory (``avgm-arms train --out``: config.yaml + metrics.csv) or a folder
searched recursively for them. Runs are grouped into *worlds* (one figure row: the task and its
penalty, plus the agent/arm count) and, within a world, into *lines* (the algorithm); the seeds of a
line are aggregated as mean with a shaded band of +/- one standard deviation (``--spread minmax``:
the range). Columns: greedy-evaluation return per agent, success rate (share of evaluation episodes
with at least one lift/capture) and lone-lift rate (share of agent-steps whose cooperative action
achieved no cooperation). The table reports the last evaluation of every run, mean +/- std over seeds,
and the commit the runs come from (their recorded provenance): runs of different commits are refused in
one line unless ``--mixed-commits``; runs written before provenance was recorded count as "unknown".
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

METRICS = (("return_per_agent", "return per agent"), ("success_rate", "success rate"),
           ("lone_lift_rate", "lone-lift rate"))
COUNT_KEYS = ("n_agents", "n_arms")  # shown in the world label when present


@dataclass
class Run:
    path: Path
    world: str
    algo: str
    seed: int
    columns: dict[str, np.ndarray]
    commit: str | None = None  # from config.yaml / summary.json provenance; None: not recorded
    dirty: bool | None = None

    @property
    def steps(self) -> np.ndarray:
        return self.columns["env_steps"]


def find_runs(paths: list[Path]) -> list[Path]:
    found: list[Path] = []
    for p in paths:
        if (p / "metrics.csv").is_file():
            found.append(p)
        elif p.is_dir():
            found += sorted(m.parent for m in p.rglob("metrics.csv"))
        else:
            raise SystemExit(f"compare_runs: {p} is neither a run directory nor a folder of runs")
    return list(dict.fromkeys(found))


def world_label(cfg: dict) -> str:
    env = cfg.get("env", {})
    parts = [env.get("task", "?")]
    for key in COUNT_KEYS:
        if key in env:
            parts.append(f"{key.split('_')[1]}={env[key]}")
    if "penalty" in env:
        parts.append(f"P={env['penalty']:g}")
    if "reward" in env:
        parts.append(f"R={env['reward']:g}")
    return " ".join(parts)


def load_run(path: Path) -> Run | None:
    cfg = yaml.safe_load((path / "config.yaml").read_text()) if (path / "config.yaml").is_file() else {}
    with (path / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return None
    cols = {}
    for key in rows[0]:
        try:
            cols[key] = np.array([float(r[key]) if r[key] != "" else np.nan for r in rows])
        except ValueError:
            continue
    prov = cfg.get("provenance") or {}
    if not prov.get("commit") and (path / "summary.json").is_file():
        try:
            prov = json.loads((path / "summary.json").read_text()).get("provenance") or {}
        except (OSError, ValueError, AttributeError):
            prov = {}
    return Run(path, world_label(cfg), str(cfg.get("algo", path.name)), int(cfg.get("seed", 0)), cols,
               prov.get("commit") or None, prov.get("dirty"))


def code_line(runs: list[Run]) -> str:
    """The commit(s) of the runs, for the table's last line."""
    commits = sorted({r.commit[:10] for r in runs if r.commit})
    dirty = sum(bool(r.dirty) for r in runs)
    unknown = sum(r.commit is None for r in runs)
    text = ("mixed commits " + ", ".join(commits)) if len(commits) > 1 else \
        (f"commit {commits[0]}" if commits else "commit unknown")
    if dirty:
        text += f" ({dirty} with uncommitted changes)"
    if unknown and commits:
        text += f"; {unknown} runs without provenance (commit unknown)"
    return f"Code: {text}.\n"


def aggregate(runs: list[Run], key: str):
    """Common x (steps up to the shortest run) and the per-seed values interpolated onto it (S, X)."""
    end = min(r.steps.max() for r in runs)
    x = np.unique(np.concatenate([r.steps[r.steps <= end] for r in runs]))
    ys = np.stack([np.interp(x, r.steps, r.columns[key]) for r in runs])
    return x, ys


def plot(groups: dict[str, dict[str, list[Run]]], prefix: str, spread: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    worlds = list(groups)
    fig, axes = plt.subplots(len(worlds), len(METRICS), figsize=(4.6 * len(METRICS), 3.2 * len(worlds)),
                             squeeze=False)
    algos = sorted({a for w in groups.values() for a in w})
    colours = {a: plt.cm.tab10(i % 10) for i, a in enumerate(algos)}
    for row, world in enumerate(worlds):
        for col, (metric, title) in enumerate(METRICS):
            ax = axes[row, col]
            for algo, runs in sorted(groups[world].items()):
                x, ys = aggregate(runs, prefix + metric)
                mean = ys.mean(0)
                lo, hi = ((mean - ys.std(0), mean + ys.std(0)) if spread == "std" else (ys.min(0), ys.max(0)))
                ax.plot(x, mean, color=colours[algo], marker="o", markersize=2.5, label=f"{algo} ({len(runs)})")
                ax.fill_between(x, lo, hi, color=colours[algo], alpha=0.2, linewidth=0)
            ax.set_title(f"{world}: {title}", fontsize=9)
            ax.set_xlabel("env steps")
            ax.grid(alpha=0.3)
            if col == 0:
                ax.legend(fontsize=7, title="algo (seeds)", title_fontsize=7)
    fig.suptitle(f"{prefix.rstrip('_')} metrics: mean, band = {'+/- 1 std' if spread == 'std' else 'min-max'} "
                 "over seeds", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def table(groups: dict[str, dict[str, list[Run]]], prefix: str) -> str:
    head = ["world", "algo", "seeds", "env steps", "return/agent", "success", "lone-lift", "wall (min)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for world, algos in groups.items():
        for algo, runs in sorted(algos.items()):
            last = {m: np.array([r.columns[prefix + m][-1] for r in runs]) for m, _ in METRICS}
            steps = sorted({int(r.steps[-1]) for r in runs})
            wall = np.mean([r.columns["wall_time"][-1] for r in runs]) / 60 if all(
                "wall_time" in r.columns for r in runs) else float("nan")
            cells = [world, algo, str(len(runs)), "/".join(map(str, steps))]
            cells += [f"{v.mean():.3g} ± {v.std():.2g}" for v in last.values()]
            cells.append(f"{wall:.1f}")
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=Path, help="run directories or folders of them")
    p.add_argument("--png", type=Path, default=Path("compare_runs.png"))
    p.add_argument("--table", type=Path, default=None, help="also write the Markdown table here")
    p.add_argument("--source", choices=("eval", "train"), default="eval",
                   help="greedy evaluation columns (eval_*) or the training episodes' (train_*)")
    p.add_argument("--spread", choices=("std", "minmax"), default="std")
    p.add_argument("--tag-folder", action="store_true",
                   help="label lines 'algo [folder]' so runs of one algorithm from different folders "
                        "(code versions, settings) stay apart")
    p.add_argument("--mixed-commits", action="store_true",
                   help="tabulate runs recorded at different git commits together")
    args = p.parse_args(argv)
    prefix = "eval_" if args.source == "eval" else "train_"
    runs = [r for r in (load_run(d) for d in find_runs(args.runs)) if r is not None]
    if not runs:
        print("compare_runs: no runs with metrics found", file=sys.stderr)
        return 1
    commits = sorted({r.commit for r in runs if r.commit})
    if len(commits) > 1 and not args.mixed_commits:
        print(f"compare_runs: the runs come from {len(commits)} different commits "
              f"({', '.join(c[:10] for c in commits)}); pass --mixed-commits to put them in one table",
              file=sys.stderr)
        return 2
    unknown = sum(r.commit is None for r in runs)
    if unknown:
        print(f"compare_runs: note: {unknown} of {len(runs)} runs record no commit (written before "
              "provenance was recorded): their code version is unknown", file=sys.stderr)
    if prefix == "train_":  # the training columns are named train_return, train_success_rate, ...
        for r in runs:
            r.columns.setdefault("train_return_per_agent", r.columns.get("train_return"))
    if args.tag_folder:
        for r in runs:
            r.algo = f"{r.algo} [{r.path.parent.name}]"
    groups: dict[str, dict[str, list[Run]]] = {}
    for r in sorted(runs, key=lambda r: (r.world, r.algo, r.seed)):
        groups.setdefault(r.world, {}).setdefault(r.algo, []).append(r)
    plot(groups, prefix, args.spread, args.png)
    text = table(groups, prefix) + "\n" + code_line(runs)
    print(text, end="")
    print(f"curves: {args.png}")
    if args.table:
        args.table.parent.mkdir(parents=True, exist_ok=True)
        args.table.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
