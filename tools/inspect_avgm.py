"""Print an AVGM run's decision at each step of one greedy episode: what each agent sees, the
categories its encoder emits for the candidate neighbour actions of the z* search (all lazy; the m
nearest take b, the rest lazy), Q_p, Q_alone, Q_coll at those categories and the search's z*
(with ``avgm.encoder_output=continuous``: Q_coll at each candidate set's code).

    .venv/bin/python tools/inspect_avgm.py RUN_DIR [--seed 0] [--steps 4] [--actions reach,grasp_lift]

``--actions`` forces the first macro-actions of every agent (e.g. ``reach`` to look at the state
with both arms on the handles) and lets the greedy policy act after them.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from avgm_arms.modules import select_neighbours
from avgm_arms.modules.avgm import candidate_actions, neighbour_actions
from avgm_arms.run import load_run


def fmt(values) -> str:
    return "[" + ", ".join(f"{float(v):+.2f}" for v in values) + "]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--seed", type=int, default=0, help="env seed of the episode")
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--actions", default="", help="comma-separated forced first actions")
    args = ap.parse_args()
    env, learner = load_run(args.run_dir)
    if not hasattr(learner, "candidate_categories"):
        raise SystemExit(f"{args.run_dir} is not an AVGM run")
    names, agents = env.info.action_names, env.possible_agents
    forced = [names.index(a) for a in args.actions.split(",") if a]
    obs, infos = env.reset(seed=args.seed)
    for t in range(args.steps):
        o = torch.from_numpy(np.stack([obs[a] for a in agents]))[None]
        vis = torch.from_numpy(np.stack([infos[a]["visible"] for a in agents]))[None, None]
        rel = torch.from_numpy(np.stack([infos[a]["relative"] for a in agents]))[None, None]
        with torch.no_grad():
            x = learner.agent_inputs(o).unsqueeze(1)
            coll, alone = learner.critic_values("", x)
            q_p, _ = learner.nets["policy"](x)
            idx, valid, _ = select_neighbours(vis, rel, learner.cfg.avgm.max_neighbours)
            lazy = learner.lazy(alone)
            sets = candidate_actions(neighbour_actions(idx, lazy), len(names))[0, 0]  # (N, C, K)
            emitted = learner.candidate_categories(learner.attend(x, idx, valid, rel), idx, lazy)[0, 0]
            z_star = learner.explain(o, None, visible=vis[:, 0], relative=rel[:, 0])["z"][0]
            feat, _ = learner.nets["critic"].features(x)
            q_cand = learner.nets["coll_head"].at(feat, learner.candidate_categories(
                learner.attend(x, idx, valid, rel), idx, lazy))[0, 0]  # (N, C, A)
        continuous = emitted.dim() == 3  # codes (N, C, Z) rather than categories (N, C)
        act = q_p[0, 0].argmax(-1)
        if t < len(forced):
            act = torch.full_like(act, forced[t])
        print(f"step {t}: actions {[names[i] for i in act]}")
        for i, agent in enumerate(agents):
            sees = [agents[j] for j in np.flatnonzero(vis[0, 0, i])]
            print(f"  {agent} sees {sees or 'nobody'}  Q_p {fmt(q_p[0, 0, i])}  Q_alone {fmt(alone[0, 0, i])}")
            if sees and continuous:  # one code per candidate set: Q_coll at each
                near = [agents[j] for j in idx[0, 0, i][valid[0, 0, i]]]
                print(f"    Q_coll per neighbour actions ({', '.join(near)}, nearest first)")
                for c in range(sets.shape[1]):
                    star = "  <- z*" if torch.equal(emitted[i, c], z_star[i]) else ""
                    label = "+".join(names[b] for b in sets[i, c][: len(near)])
                    print(f"      {label:40s} {fmt(q_cand[i, c])}{star}")
            elif sees:
                near = [agents[j] for j in idx[0, 0, i][valid[0, 0, i]]]
                cats = {"+".join(names[b] for b in sets[i, c][: len(near)]): int(emitted[i, c])
                        for c in range(sets.shape[1])}
                print(f"    category per neighbour actions ({', '.join(near)}, nearest first) {cats}")
                for z in sorted(set(cats.values())):
                    star = "  <- z*" if z == int(z_star[i]) else ""
                    print(f"    Q_coll(z={z:2d}) {fmt(coll[0, 0, i, z])}{star}")
        obs, rewards, term, trunc, infos = env.step({a: int(act[i]) for i, a in enumerate(agents)})
        print(f"  team reward {rewards[agents[0]]:+.3f}")
        if any(term.values()) or any(trunc.values()):
            break


if __name__ == "__main__":
    main()
