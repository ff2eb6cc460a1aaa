"""Grid-lift penalty sweep: AVGM and the value-decomposition baselines at P = 0 and P = 0.3, several
seeds, trained with ``avgm-arms train`` in parallel low-priority subprocesses; then the comparison
(``tools/compare_runs.py``) of the finished runs.

    .venv/bin/python tools/grid_sweep.py                       # the default sweep (see --help)
    .venv/bin/python tools/grid_sweep.py --env-steps 200000 --jobs 4 --out results/grid/runs_long
    .venv/bin/python tools/grid_sweep.py --dry-run             # print the commands only

Run directories: ``OUT/grid_lift__P{penalty}__{algo}__{seed}``. A finished run (summary.json) is
skipped; an unfinished one with a checkpoint is resumed; ``--env-steps`` larger than a finished run's
budget extends it (``--resume`` with a new ``env_steps``). Every run's stdout/stderr goes to
``train.log`` in its directory.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ALGOS = ("avgm", "vdn", "qmix", "ow_qmix", "qplex")
#: the trainer settings of the sweep (the paper's 700k-step epsilon schedule and 1M steps do not fit
#: a shared 2-core machine: epsilon anneals over half the budget, one update per collected episode)
TRAIN = {
    "train.n_envs": 8,
    "train.batch_size": 16,
    "train.updates_per_collect": 8,
    "train.learning_starts": 32,
    "train.buffer_size": 1000,
    "train.target_update_interval": 200,
    "train.eval_interval": 5000,
    "train.eval_episodes": 16,
    "train.save_buffer": "false",
    "train.checkpoint_interval": 30_000,  # a killed run loses at most this many steps
    "train.progress": "false",
}


def run_dir(out: Path, penalty: float, algo: str, seed: int) -> Path:
    return out / f"grid_lift__P{penalty:g}__{algo}__{seed}"


def command(args, penalty: float, algo: str, seed: int) -> list[str]:
    d = run_dir(args.out, penalty, algo, seed)
    exe = [sys.executable, "-m", "avgm_arms.cli"]
    nice = ["nice", "-n", str(args.nice)] if args.nice else []
    budget = [f"env_steps={args.env_steps}"]
    if (d / "checkpoint.pt").is_file():
        return nice + exe + ["train", "--resume", str(d)] + budget
    over = {"algo": algo, "seed": seed, "env.penalty": penalty,
            "train.epsilon_anneal_steps": args.epsilon_anneal or args.env_steps // 2,
            **TRAIN}
    return nice + exe + ["train", str(args.config)] + budget + [f"{k}={v}" for k, v in over.items()] + \
        list(args.override) + ["--out", str(d)]


def finished(d: Path, env_steps: int) -> bool:
    path = d / "summary.json"
    return path.is_file() and json.loads(path.read_text())["env_steps"] >= env_steps


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", type=Path, default=ROOT / "configs/grid_lift.yaml")
    p.add_argument("--algos", nargs="+", default=list(ALGOS))
    p.add_argument("--penalties", nargs="+", type=float, default=[0.0, 0.3])
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--env-steps", type=int, default=60_000)
    p.add_argument("--epsilon-anneal", type=int, default=0, help="default: half of --env-steps")
    p.add_argument("--jobs", type=int, default=2, help="runs in parallel (one torch thread each)")
    p.add_argument("--nice", type=int, default=10)
    p.add_argument("--out", type=Path, default=ROOT / "results/grid/runs")
    p.add_argument("--override", nargs="*", default=[], help="extra key=value passed to every new run")
    p.add_argument("--dry-run", action="store_true")
    p.add_argument("--no-compare", action="store_true", help="skip tools/compare_runs.py at the end")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    # seeds outermost: a sweep stopped early still holds every algorithm and penalty for seed 0
    jobs = [(pen, algo, seed) for seed in args.seeds for pen in args.penalties for algo in args.algos
            if not finished(run_dir(args.out, pen, algo, seed), args.env_steps)]
    print(f"{len(jobs)} runs to do, {args.jobs} at a time, {args.env_steps} env steps each", flush=True)

    def launch(job):
        pen, algo, seed = job
        cmd = command(args, pen, algo, seed)
        if args.dry_run:
            print(shlex.join(cmd))
            return 0
        d = run_dir(args.out, pen, algo, seed)
        d.mkdir(parents=True, exist_ok=True)
        t0 = time.time()
        with (d / "train.log").open("a") as log:
            log.write(shlex.join(cmd) + "\n")
            log.flush()
            rc = subprocess.call(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
        print(f"{time.strftime('%H:%M:%S')} rc={rc} {time.time() - t0:6.0f}s {d.name}", flush=True)
        return rc

    with ThreadPoolExecutor(args.jobs) as pool:
        codes = list(pool.map(launch, jobs))
    if args.dry_run or args.no_compare:
        return int(any(codes))
    # named after --out (runs -> grid_lift_curves.png, runs_150k -> grid_lift_150k_curves.png), so
    # one sweep's comparison does not overwrite another's
    tag = "" if args.out.name == "runs" else "_" + args.out.name.removeprefix("runs_")
    compare = [sys.executable, str(ROOT / "tools/compare_runs.py"), str(args.out),
               "--png", str(args.out.parent / f"grid_lift{tag}_curves.png"),
               "--table", str(args.out.parent / f"grid_lift{tag}_table.md")]
    print(shlex.join(compare), flush=True)
    return int(any(codes)) or subprocess.call(compare, cwd=ROOT)


if __name__ == "__main__":
    sys.exit(main())
