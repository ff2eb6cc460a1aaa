"""Co-lift k-of-N with scripted arms: does the physics let any k arms lift, and never k - 1, whatever
the other arms do?

For every supported (n_arms, k), ``count`` = k or k - 1 arms (spread around the ring) reach their
handles and grasp_lift; the other arms either reach too and then idle on their handles ("idle on
handle"), keep doing ``reach`` ("reach on handle"), reach and then release ("released"), or never
leave their start pose ("never reached"). Each cell: seeds that succeed within ``--lift-steps``
macro-steps of lifting / seeds, and the mean return of the episode (reward minus energy).

    .venv/bin/python tools/kofn_physics_check.py [--seeds 4] [--lift-steps 4] [--md results/colift_kofn_physics.md]
"""

from __future__ import annotations

import argparse
import subprocess
import time
from pathlib import Path

import numpy as np

from avgm_arms import make_env
from avgm_arms.envs.colift import controllers as ctl
from avgm_arms.envs.colift.env import OBS_AT_HANDLE

OTHERS = {"handle": "idle on handle", "reaching": "reach on handle", "released": "released", "never": "never reached"}


def spread(n: int, count: int) -> list[int]:
    return [int(i) for i in np.round(np.arange(count) * n / count).astype(int) % n]


def episode(env, lifters: list[int], others: str, lift_steps: int, seed: int) -> tuple[bool, float, float]:
    """(success, return, largest payload lift in m) of one scripted episode."""
    obs, _ = env.reset(seed=seed)
    agents = env.possible_agents
    reaching = set(lifters) if others == "never" else set(range(len(agents)))
    on = lambda obs: np.array([obs[a][OBS_AT_HANDLE] > 0.5 for a in agents])  # noqa: E731
    ret, lift = 0.0, 0.0
    for _ in range(3):
        at = on(obs)
        obs, rew, _, _, _ = env.step({a: ctl.REACH if i in reaching and not at[i] else ctl.IDLE
                                      for i, a in enumerate(agents)})
        ret += rew[agents[0]]
        if on(obs)[sorted(reaching)].all():
            break
    if others == "released":
        obs, rew, _, _, _ = env.step({a: ctl.IDLE if i in lifters else ctl.RELEASE for i, a in enumerate(agents)})
        ret += rew[agents[0]]
    other = ctl.REACH if others == "reaching" else ctl.IDLE
    for _ in range(lift_steps):
        _, rew, term, _, info = env.step({a: ctl.GRASP_LIFT if i in lifters else other for i, a in enumerate(agents)})
        ret += rew[agents[0]]
        lift = max(lift, info[agents[0]]["payload_lift"])
        if term[agents[0]]:
            return True, ret, lift
    return False, ret, lift


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--lift-steps", type=int, default=4)
    ap.add_argument("--max-arms", type=int, default=8)
    ap.add_argument("--md", default=None, help="also write the table to this file")
    args = ap.parse_args()
    t0 = time.time()
    head = "| n_arms | k | weight | lifters | " + " | ".join(OTHERS.values()) + " |"
    lines = [head, "|---:|---:|---:|---:|" + "---|" * len(OTHERS)]
    wrong = 0
    for n in range(2, args.max_arms + 1):
        for k in range(2, min(n, 5) + 1):
            env = make_env("colift", n_arms=n, min_lifters=k)
            for count in (k, k - 1):
                cells = []
                for others in OTHERS:
                    runs = [episode(env, spread(n, count), others, args.lift_steps, s) for s in range(args.seeds)]
                    wins = sum(r[0] for r in runs)
                    mean_ret = float(np.mean([r[1] for r in runs]))
                    expected = wins == (args.seeds if count == k else 0) and (mean_ret > 0) == (count == k)
                    wrong += not expected
                    cell = f"{wins}/{args.seeds}, {mean_ret:+.2f}"
                    if count < k:
                        cell += f", lift {1000 * max(r[2] for r in runs):.1f} mm"
                    cells.append(cell if expected else f"**{cell}**")
                weight = f"{env.physics.spec.payload_weight:.0f} N" if count == k else ""
                lines.append(f"| {n} | {k} | {weight} | {count} | " + " | ".join(cells) + " |")
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    except OSError:
        commit = "?"
    lines += ["", f"{wrong} cells not as expected (bold); {time.time() - t0:.0f} s; HEAD {commit}"]
    text = "\n".join(lines)
    print(text)
    if args.md:
        Path(args.md).write_text(text + "\n")


if __name__ == "__main__":
    main()
