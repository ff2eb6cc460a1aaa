"""Train several algorithms x seeds on one config, then tabulate and plot the results.

    .venv/bin/python tools/train_sweep.py configs/colift_2arms.yaml --algos avgm qmix vdn \\
        --seeds 0 1 2 --jobs 2 --out results/colift_2arms [key=value ...]

Each run is ``avgm-arms train CONFIG algo=A seed=S ... --out OUT/runs/A__S`` in its own process
(``--jobs`` at a time, one torch thread each). Finished runs are reused, so a sweep can be
extended or re-plotted (``--plot-only``). Writes ``OUT/table.md`` (final greedy success rate,
lone-lift rate and return per agent, mean and every seed) and ``OUT/curves.png`` (greedy
evaluation success rate and return against env steps, mean and min-max band across seeds).
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np


def run_one(config: str, algo: str, seed: int, out: Path, overrides: list[str]) -> dict:
    run_dir = out / "runs" / f"{algo}__{seed}"
    summary = run_dir / "summary.json"
    if summary.is_file():
        return json.loads(summary.read_text())
    cmd = [sys.executable, "-m", "avgm_arms.cli", "train", config, f"algo={algo}", f"seed={seed}",
           "train.progress=false", *overrides]
    cmd += ["--resume", str(run_dir)] if (run_dir / "checkpoint.pt").is_file() else ["--out", str(run_dir)]
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    with (out / "runs" / f"{algo}__{seed}.log").open("w") as log:
        rc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT).returncode
    if rc != 0 or not summary.is_file():
        return {"algo": algo, "seed": seed, "failed": True}
    return json.loads(summary.read_text())


def read_curve(run_dir: Path):
    with (run_dir / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    steps = np.array([float(r["env_steps"]) for r in rows])
    succ = np.array([float(r["eval_success_rate"]) for r in rows])
    ret = np.array([float(r["eval_return_per_agent"]) for r in rows])
    wall = np.array([float(r["wall_time"]) for r in rows])
    return steps, succ, ret, wall


def table(summaries: list[dict], algos: list[str], seeds: list[int]) -> str:
    lines = ["| algorithm | success rate (mean) | lone-lift rate (mean) | return per agent (mean) | "
             "success per seed | wall s per run (mean) |", "|---|---|---|---|---|---|"]
    for a in algos:
        runs = [s for s in summaries if s["algo"] == a and not s.get("failed")]
        failed = [s for s in summaries if s["algo"] == a and s.get("failed")]
        if not runs:
            lines.append(f"| {a} | failed | | | | |")
            continue
        mean = lambda k: float(np.mean([r[k] for r in runs]))  # noqa: E731
        per_seed = ", ".join(f"{r['success_rate']:.2f}" for r in sorted(runs, key=lambda r: r["seed"]))
        per_seed += f" ({len(failed)} failed)" if failed else ""
        lines.append(f"| {a} | {mean('success_rate'):.2f} | {mean('lone_lift_rate'):.3f} | "
                     f"{mean('return_per_agent'):.3f} | {per_seed} | {mean('wall_seconds'):.0f} |")
    return "\n".join(lines) + "\n"


def plot(out: Path, algos: list[str], seeds: list[int], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    styles = ["-", "--", "-.", ":"]
    markers = ["o", "s", "^", "v", "D", "x", "+"]
    for k, a in enumerate(algos):
        curves = [read_curve(out / "runs" / f"{a}__{s}") for s in seeds
                  if (out / "runs" / f"{a}__{s}" / "metrics.csv").is_file()]
        if not curves:
            continue
        length = min(len(c[0]) for c in curves)
        steps = curves[0][0][:length]
        for ax, idx in zip(axes, (1, 2)):
            vals = np.stack([c[idx][:length] for c in curves])
            line, = ax.plot(steps, vals.mean(0), styles[k % 4], marker=markers[k % 7], markersize=4,
                            label=f"{a} ({len(curves)} seeds)")
            ax.fill_between(steps, vals.min(0), vals.max(0), color=line.get_color(), alpha=0.2)
    axes[0].set_ylabel("greedy success rate")
    axes[1].set_ylabel("greedy return per agent")
    for ax in axes:
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="best")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=120)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config")
    ap.add_argument("overrides", nargs="*", help="key=value overrides for every run")
    ap.add_argument("--algos", nargs="+", default=["avgm", "qmix", "vdn", "iql", "ow_qmix", "cw_qmix", "qplex"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", required=True)
    ap.add_argument("--plot-only", action="store_true")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.time()
    jobs = [(a, s) for s in args.seeds for a in args.algos]
    if args.plot_only:
        summaries = [json.loads(p.read_text()) for p in sorted(out.glob("runs/*/summary.json"))]
        summaries = [s for s in summaries if s["algo"] in args.algos and s["seed"] in args.seeds]
    else:
        with ThreadPoolExecutor(args.jobs) as pool:
            summaries = list(pool.map(lambda j: run_one(args.config, j[0], j[1], out, args.overrides), jobs))
    cmd = " ".join(["tools/train_sweep.py", args.config, *args.overrides, "--algos", *args.algos, "--seeds",
                    *map(str, args.seeds), "--jobs", str(args.jobs), "--out", args.out])
    text = (f"# {Path(args.config).stem}: {', '.join(args.algos)} x seeds {args.seeds}\n\n"
            f"Command: `.venv/bin/python {cmd}` ({time.strftime('%Y-%m-%d')}, {args.jobs} runs at a time; "
            + ("table and plot rebuilt from the run directories)\n\n" if args.plot_only
               else f"sweep wall time {time.time() - start:.0f} s)\n\n")
            + "Final greedy evaluation of each run (summary.json).\n\n" + table(summaries, args.algos, args.seeds))
    (out / "table.md").write_text(text)
    (out / "summaries.json").write_text(json.dumps(summaries, indent=1))
    plot(out, args.algos, args.seeds, Path(args.config).stem)
    print(text)


if __name__ == "__main__":
    main()
