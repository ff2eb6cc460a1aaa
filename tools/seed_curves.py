"""One panel per seed, one line per folder: the greedy-evaluation return per agent (or another
metrics.csv column, --column) of runs that differ in one option, seed by seed (where seeds disagree
more than options do, a mean hides it).

    .venv/bin/python tools/seed_curves.py results/grid/runs_330k_policy_all_eps231k \
        results/grid/runs_330k_policy_all_alone_separate --png results/grid/grid_lift_options_by_seed.png

Each folder holds run directories (``avgm-arms train --out``) whose config.yaml gives the seed and the
algorithm; ``FOLDER@ALGO`` takes only that algorithm's runs (a folder of several algorithms). A line is
labelled with the argument, or with --labels.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from compare_runs import find_runs, load_run  # tools/ is on the path of a script run from it


def runs_by_seed(spec: str, column: str = "eval_return_per_agent") -> dict[int, tuple[list[float], list[float]]]:
    """{seed: (env_steps, column)} for the run directories under FOLDER[@ALGO]; a column that a run's
    metrics.csv lacks is a ValueError naming the columns it has."""
    folder, _, algo = spec.partition("@")
    runs = [r for r in (load_run(path) for path in find_runs([Path(folder)])) if r is not None and algo in ("", r.algo)]
    for r in runs:
        if column not in r.columns:
            raise ValueError(f"--column: '{column}' is not a numeric column of {r.path / 'metrics.csv'}; "
                             f"valid: {', '.join(sorted(r.columns))}")
    return {r.seed: (list(r.steps), list(r.columns[column])) for r in runs}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", metavar="FOLDER[@ALGO]")
    ap.add_argument("--labels", nargs="+", help="one per folder (default: the folder names)")
    ap.add_argument("--png", type=Path, required=True)
    ap.add_argument("--target", type=float, help="draw this value as a dashed line")
    ap.add_argument("--column", default="eval_return_per_agent",
                    help="the metrics.csv column to draw (e.g. eval_lone_lift_rate)")
    args = ap.parse_args(argv)
    labels = args.labels or [Path(f).name for f in args.folders]
    if len(labels) != len(args.folders):
        ap.error(f"--labels: {len(labels)} given for {len(args.folders)} folders")
    try:
        data = [runs_by_seed(f, args.column) for f in args.folders]
    except ValueError as e:
        ap.error(str(e))
    seeds = sorted(set().union(*data))
    if not seeds:
        ap.error("no run directories (config.yaml + metrics.csv) under the folders")
    fig, axes = plt.subplots(1, len(seeds), figsize=(4.2 * len(seeds), 3.4), sharey=True, squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, seed in zip(axes[0], seeds):
        for k, (runs, label) in enumerate(zip(data, labels)):  # one colour per folder in every panel
            if seed in runs:
                steps, ret = runs[seed]
                ax.plot([x / 1000 for x in steps], ret, label=label, lw=1.2, c=colours[k % len(colours)])
        if args.target is not None:
            ax.axhline(args.target, ls="--", c="grey", lw=0.8)
        ax.set_title(f"seed {seed}")
        ax.set_xlabel("env steps (thousands)")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("greedy return per agent" if args.column == "eval_return_per_agent" else args.column)
    handles = {h.get_label(): h for ax in axes[0] for h in ax.get_lines() if not h.get_label().startswith("_")}
    fig.legend(handles.values(), handles.keys(), fontsize=8, loc="lower center", ncol=min(len(handles), 3))
    fig.tight_layout(rect=(0, 0.06 * (1 + (len(handles) - 1) // 3), 1, 1))
    args.png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.png, dpi=110)
    print(args.png)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
