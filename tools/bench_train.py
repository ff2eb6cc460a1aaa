"""Training throughput on co-lift: wall time of a whole training run over the single-core bare
physics of the same macro-steps, with the physics on one core and on every core.

    python tools/bench_train.py [--algos qmix avgm] [--arms 2 4 8] [--modes t1 t0 w2] [--env-steps 16000]
        [--out results/bench_train.md]

Each row trains ``configs/colift_2arms.yaml`` (with ``env.n_arms`` and, past 3 arms, ``min_lifters``
3) in a temporary folder, in this process, with one torch thread, in each mode: ``tT`` is
``train.physics_threads=T`` (0: every core; the envs in this process), ``wW`` is
``train.env_workers=W`` (the envs split over W worker processes). "bare" is ``mujoco.mj_step(model, data, substeps)`` timed on one core from states of
random play (measured once per arm count, before any training), times the number of macro-steps
the run simulated (collection and evaluation); the
ratio wall / bare is the goal of issue 12 (<= 0.75 for QMIX on a 2-core machine). "collect" and
"update" split the wall time between stepping the envs (policy forward passes and evaluation included) and the
learner's updates; the rest is evaluation bookkeeping, checkpoints and logging.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import tempfile
import time
from datetime import date
from pathlib import Path

import mujoco
import numpy as np
import torch

from avgm_arms import make_env
from avgm_arms.run import RunDir, load_config
from avgm_arms.train import Trainer


def bare_ms(n_arms: int, k: int, steps: int = 200, seed: int = 0) -> float:
    """Milliseconds of one macro-step of bare ``mj_step`` on this thread, from states of random play."""
    env = make_env("colift", n_arms=n_arms, min_lifters=k)
    m, d, sub = env.physics.model, env.physics.data, env.cfg.substeps
    scratch = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    total = 0.0
    for _ in range(steps):
        if not env.agents:
            env.reset()
        mujoco.mj_copyData(scratch, m, d)
        t0 = time.perf_counter()
        mujoco.mj_step(m, scratch, sub)
        total += time.perf_counter() - t0
        env.step({a: int(rng.integers(env.info.n_actions)) for a in env.possible_agents})
    return 1e3 * total / steps


class Timed:
    """Wraps a callable, summing its wall time (and, for ``Runner.run``, the macro-steps it simulated:
    training and evaluation episodes, padding episodes included)."""

    def __init__(self, fn, count_steps: bool = False):
        self.fn, self.seconds, self.count_steps, self.macro_steps = fn, 0.0, count_steps, 0

    def __call__(self, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            out = self.fn(*args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - t0
        if self.count_steps:
            self.macro_steps += sum(s.steps for s in out[1])
        return out


def train_row(algo: str, n_arms: int, mode: str, env_steps: int, seed: int, bare_step_ms: float) -> dict:
    k = 2 if n_arms <= 3 else 3
    key = {"t": "train.physics_threads", "w": "train.env_workers"}[mode[0]]
    overrides = [f"algo={algo}", f"seed={seed}", f"env_steps={env_steps}", f"env.n_arms={n_arms}",
                 f"env.min_lifters={k}", f"{key}={int(mode[1:])}", "train.progress=false",
                 "train.torch_threads=1", "train.save_buffer=false"]
    cfg = load_config("configs/colift_2arms.yaml", overrides)
    with tempfile.TemporaryDirectory() as tmp:
        run = RunDir.create(Path(tmp) / "run", None)
        trainer = Trainer(cfg, run)
        trainer.runner.run = collect = Timed(trainer.runner.run, count_steps=True)
        trainer.learner.update = update = Timed(trainer.learner.update)
        cpu0, t0 = time.process_time(), time.perf_counter()
        summary = trainer.train()
        wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    macro_steps = collect.macro_steps
    bare = bare_step_ms * macro_steps / 1e3
    return {"algo": algo, "n_arms": n_arms, "k": k, "mode": mode, "wall": wall,
            "cpu": cpu, "collect": collect.seconds, "update": update.seconds, "macro_steps": macro_steps,
            "bare": bare, "ratio": wall / bare, "success": summary.get("success_rate")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=["qmix", "avgm"])
    parser.add_argument("--arms", type=int, nargs="+", default=[2, 4, 8])
    parser.add_argument("--modes", nargs="+", default=["t1", "t0", "w2"],
                        help="tT: train.physics_threads=T (0: every core); wW: train.env_workers=W")
    parser.add_argument("--env-steps", type=int, default=16000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="results/bench_train.md")
    args = parser.parse_args()
    for mode in args.modes:
        if mode[:1] not in ("t", "w") or not mode[1:].isdigit():
            parser.error(f"--modes: '{mode}' is not tT or wW (T, W integers)")
    torch.set_num_threads(1)
    # the bare physics first, on a quiet process (no thread pool started yet)
    bare = {n: bare_ms(n, 2 if n <= 3 else 3) for n in args.arms}
    print("bare mj_step ms per macro-step:", bare, flush=True)
    rows = []
    for n in args.arms:
        for algo in args.algos:
            for mode in args.modes:
                r = train_row(algo, n, mode, args.env_steps, args.seed, bare[n])
                print(r, flush=True)
                rows.append(r)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    lines = [
        f"Training throughput on co-lift, {date.today()}, commit {commit}, {platform.processor() or platform.machine()}, "
        f"{cores} cores, mujoco {mujoco.__version__}, torch {torch.__version__} (1 thread), {args.env_steps} env "
        f"steps per run, seed {args.seed}, `configs/colift_2arms.yaml` with env.n_arms / min_lifters.",
        "",
        "Command: `python tools/bench_train.py " + " ".join(
            [f"--algos {' '.join(args.algos)}", f"--arms {' '.join(map(str, args.arms))}",
             f"--modes {' '.join(args.modes)}", f"--env-steps {args.env_steps}"]) + "`",
        "",
        "| algo | n_arms (k) | mode | wall (s) | CPU (s) | collect (s) | update (s) | macro-steps | "
        "bare mj_step, 1 core (s) | wall / bare | greedy success |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r['algo']} | {r['n_arms']} ({r['k']}) | {r['mode']} | {r['wall']:.1f} | {r['cpu']:.1f} | "
                     f"{r['collect']:.1f} | {r['update']:.1f} | {r['macro_steps']} | {r['bare']:.1f} | "
                     f"{r['ratio']:.2f} | {r['success']} |")
    text = "\n".join(lines)
    print(text)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
