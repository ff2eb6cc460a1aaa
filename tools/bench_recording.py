"""Cost of Rerun recording: the same rollouts with and without recording, at several frame rates.

    python tools/bench_recording.py [--episodes 6] [--out results/bench_recording.md]
    python tools/bench_recording.py --training [--out results/bench_recording_training.md]

"off" is the env as training runs it (the env only keeps references to the substep arrays it already
has, so there is nothing to switch off); "on" writes an .rrd with the 3D scene at ``hz`` frames per
simulated second plus every per-arm and team series.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from datetime import date
from pathlib import Path

from avgm_arms import make_env
from avgm_arms.recording import record_episodes
from avgm_arms.rollout import make_policy, run_episodes


def timed(fn, repeats: int = 3) -> float:
    """Best of ``repeats`` wall times (the least disturbed by other work on the machine)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench(n_arms: int, episodes: int, hz: float) -> dict:
    env = make_env("colift", n_arms=n_arms, min_lifters=2)
    list(run_episodes(env, make_policy(env, "random", 0), 1, seed=0))  # warm up
    off = timed(lambda: list(run_episodes(env, make_policy(env, "random", 0), episodes, seed=0)))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.rrd"
        on = timed(lambda: record_episodes(env, make_policy(env, "random", 0), path, episodes, seed=0, hz=hz))
        size = path.stat().st_size
    return {"n_arms": n_arms, "hz": hz, "off_s": off, "on_s": on, "overhead": on / off - 1, "mb": size / 2**20}


def bench_training(env_steps: int, eval_interval: int, record_every: int) -> dict:
    """Wall time of a short QMIX training run on 2-arm co-lift with recording every k evaluations."""
    from avgm_arms.train import train

    with tempfile.TemporaryDirectory() as tmp:
        summary = train("configs/colift_2arms.yaml", [
            "algo=qmix", f"env_steps={env_steps}", f"train.eval_interval={eval_interval}",
            f"train.record_every={record_every}", "train.progress=false"], out=Path(tmp) / "run")
    return {"record_every": record_every, "wall_s": summary["wall_seconds"]}


def training_table(args) -> str:
    steps, interval = 5000, 1000
    rows = [bench_training(steps, interval, k) for k in (0, 5, 1)]
    base = rows[0]["wall_s"]
    lines = [f"Recording during training, {date.today()}, {platform.machine()}, one core: QMIX on "
             f"configs/colift_2arms.yaml, {steps} env steps, evaluation every {interval} steps "
             "(32 greedy episodes), one recorded episode at 50 Hz every record_every evaluations.", "",
             "| record_every | training wall time (s) | overhead |", "|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['record_every'] or 'off'} | {r['wall_s']:.1f} | {100 * (r['wall_s'] / base - 1):+.1f}% |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--training", action="store_true", help="measure recording inside training runs")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    if args.training:
        text = training_table(args)
        print(text)
        out = Path(args.out or "results/bench_recording_training.md")
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")
        return
    rows = [bench(n, args.episodes, hz) for n in (2, 4) for hz in (10.0, 50.0, 250.0)]
    lines = [f"Recording cost, {date.today()}, {platform.machine()}, one core, random macro-actions, "
             f"{args.episodes} episodes of 25 macro-steps (50 s simulated) per row, best of 3.", "",
             "| n_arms | frames / sim s | rollout (s) | rollout + recording (s) | overhead | file (MiB) |",
             "|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['n_arms']} | {r['hz']:.0f} | {r['off_s']:.2f} | {r['on_s']:.2f} | "
                     f"{100 * r['overhead']:+.1f}% | {r['mb']:.1f} |")
    text = "\n".join(lines)
    print(text)
    out = Path(args.out or "results/bench_recording.md")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text + "\n")


if __name__ == "__main__":
    main()
