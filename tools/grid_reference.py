"""Reference returns of the grid tasks: a uniformly random policy and, for the lift tasks, the scripted
cooperative team (:mod:`avgm_arms.envs.grid.scripted`). Prints a Markdown table.

    .venv/bin/python tools/grid_reference.py --episodes 100 --penalties 0 0.3
"""

from __future__ import annotations

import argparse

import numpy as np

from avgm_arms import make_env
from avgm_arms.rollout import make_policy, run_episodes


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", nargs="+", default=["grid_lift", "grid_triplelift", "grid_pursuit", "grid_tiger"])
    p.add_argument("--penalties", nargs="*", type=float, default=[], help="default: each task's own P")
    p.add_argument("--episodes", type=int, default=100)
    args = p.parse_args(argv)
    print("| task | P | policy | return per agent | successes / episode | share with a success | lone-lift rate |")
    print("|---|---|---|---|---|---|---|")
    for task in args.tasks:
        for pen in args.penalties or [None]:
            env = make_env(task, **({} if pen is None else {"penalty": pen}))
            for name in ("random", "scripted") if "lift" in task else ("random",):
                eps = list(run_episodes(env, make_policy(env, name, seed=0), args.episodes))
                res = np.array([[e["return"], e["successes"], e["lone_lifts"]] for e in eps])
                steps = env.cfg.max_steps * env.info.n_agents  # tiger episodes may end early: an upper bound
                print(f"| {task} | {env.cfg.penalty:g} | {name} | {res[:, 0].mean():.2f} | {res[:, 1].mean():.2f} | "
                      f"{(res[:, 1] > 0).mean():.2f} | {res[:, 2].sum() / (steps * args.episodes):.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
