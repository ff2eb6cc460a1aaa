"""Reference returns of the grid tasks: a uniformly random policy and, for the lift tasks, the scripted
cooperative team (:mod:`avgm_arms.envs.grid.scripted`). Prints a Markdown table.

    .venv/bin/python tools/grid_reference.py --episodes 100 --penalties 0 0.3
"""

from __future__ import annotations

import argparse

import numpy as np

from avgm_arms import make_env
from avgm_arms.envs.grid.scripted import ScriptedLift, rollout


def random_rollout(env, seed: int) -> tuple[float, int, int]:
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    ret, lifts, lone = 0.0, 0, 0
    while env.agents:
        _, rew, _, _, infos = env.step({a: int(rng.integers(env.info.n_actions)) for a in env.possible_agents})
        ret += rew["agent_0"]
        lifts += infos["agent_0"]["n_success"]
        lone += sum(bool(infos[a]["lone_lift"]) for a in env.possible_agents)
    return ret, lifts, lone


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
            policies = {"random": lambda s: random_rollout(env, s)}
            if "lift" in task:
                scripted = ScriptedLift()
                policies["scripted"] = lambda s: rollout(env, scripted, s)
            for name, play in policies.items():
                res = np.array([play(s) for s in range(args.episodes)])
                steps = env.cfg.max_steps * env.info.n_agents  # tiger episodes may end early: an upper bound
                print(f"| {task} | {env.cfg.penalty:g} | {name} | {res[:, 0].mean():.2f} | {res[:, 1].mean():.2f} | "
                      f"{(res[:, 1] > 0).mean():.2f} | {res[:, 2].sum() / (steps * args.episodes):.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
