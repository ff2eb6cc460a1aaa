"""Co-lift speed: macro-steps per second on one core, and env step time / bare physics time.

The bare physics is ``mujoco.mj_step(model, data, substeps)`` on the same model, from a copy of the
env's data before each of its macro-steps (same state, warm start and controls), with no Python
around it; the two are interleaved so that machine noise affects both alike. The ratio is the cost of everything else:
controllers, the per-substep sensor recording of ``mujoco.rollout``, energy, observations, infos.

    python tools/bench_env.py [--arms 2 3 4 6] [--steps 400] [--out results/bench_env.md]
    python tools/bench_env.py --layout beam --arms 4 8 12 --out results/bench_env_beam.md

The ring runs with min_lifters = 2, the beam with min_lifters = n_arms / 2.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from datetime import date
from pathlib import Path

import mujoco
import numpy as np

from avgm_arms import make_env


def bench(n_arms: int, steps: int, seed: int = 0, layout: str = "ring") -> dict:
    """Interleave env steps with bare mj_step runs from the same state, so machine noise hits both."""
    k = 2 if layout == "ring" else n_arms // 2
    env = make_env("colift", layout=layout, n_arms=n_arms, min_lifters=k)
    rng = np.random.default_rng(seed)
    m, d, sub = env.physics.model, env.physics.data, env.cfg.substeps
    scratch = mujoco.MjData(m)
    env.reset(seed=seed)
    env_time = bare = 0.0
    for _ in range(steps):
        if not env.agents:
            env.reset()
        actions = {a: int(rng.integers(env.info.n_actions)) for a in env.possible_agents}
        mujoco.mj_copyData(scratch, m, d)  # same state, same warm start, same controls
        t0 = time.perf_counter()
        mujoco.mj_step(m, scratch, sub)
        t1 = time.perf_counter()
        env.step(actions)
        t2 = time.perf_counter()
        bare += t1 - t0
        env_time += t2 - t1
    return {"n_arms": n_arms, "min_lifters": k, "substeps": sub, "steps": steps, "macro_steps_per_s": steps / env_time,
            "env_ms": 1e3 * env_time / steps, "physics_ms": 1e3 * bare / steps, "ratio": env_time / bare}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arms", type=int, nargs="+", default=[2, 3, 4, 6])
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--layout", choices=["ring", "beam"], default="ring")
    parser.add_argument("--out", default=None, help="default: results/bench_env.md (ring), "
                        "results/bench_env_beam.md (beam)")
    args = parser.parse_args()
    out = args.out or ("results/bench_env.md" if args.layout == "ring" else "results/bench_env_beam.md")
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    rows = [bench(n, args.steps, layout=args.layout) for n in args.arms]
    what = "Co-lift env speed" if args.layout == "ring" else "Co-lift env speed, beam layout (min_lifters = n_arms / 2)"
    lines = [
        f"{what}, {date.today()}, {platform.processor() or platform.machine()}, one core, "
        f"mujoco {mujoco.__version__}, random macro-actions, {args.steps} macro-steps per row.",
        "",
        "| n_arms | substeps | macro-steps/s | env step (ms) | bare mj_step (ms) | ratio |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r['n_arms']} | {r['substeps']} | {r['macro_steps_per_s']:.1f} | {r['env_ms']:.2f} | "
                     f"{r['physics_ms']:.2f} | {r['ratio']:.3f} |")
    text = "\n".join(lines)
    print(text)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(text + "\n")


if __name__ == "__main__":
    main()
