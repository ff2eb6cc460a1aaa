"""The paper's interpretability analysis (its Figure 3) for a trained grid-lift AVGM run: all three
agents at one cargo (the appendix's schematic: agents above, left and right of it), then

  * the encoder's category z of the two other agents' actions, for every pair of their actions
    (a 9 x 9 map per agent: does it tell "they lift" from "they move"?); with a continuous encoder
    output (the default) the map shows the argmax of the code, the category a categorical encoder
    with these logits would emit, and phi uses the code itself, and
  * agent i's marginal contribution phi(a) = Q_coll(z, a) - Q_coll(z, a_l) of lifting (attacking
    the cargo) and of staying, given that both others lift, that one lifts (the pivotal case) or
    that both stay.

Both for the untrained networks (same seed) and the run's latest checkpoint.

    .venv/bin/python tools/interpret_avgm.py RUN_DIR --png results/grid/interpret.png [--md FILE]
"""

from __future__ import annotations

import argparse
import copy
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch

from avgm_arms.modules import select_neighbours
from avgm_arms.run import load_run

CARGO = (2, 2)
#: agents above, left and right of the cargo, and the attack of each that hits it
AGENTS = ((2, 1), (1, 2), (3, 2))
LIFT = ("attack_down", "attack_right", "attack_left")
OTHER_CARGO = ((4, 4), (4, 1))
#: what the other two do: both lift, one lifts (the pivotal case: grid lift needs two), both stay
CONDITIONS = ("lift", "one", "stay")
CONDITION_LABEL = {"lift": "both others lift", "one": "one other lifts", "stay": "both others stay"}


def analyse(env, learner):
    names = list(env.info.action_names)
    obs, infos = env.place(AGENTS, (CARGO,) + OTHER_CARGO, seed=0)
    agents = env.possible_agents
    o = torch.from_numpy(np.stack([obs[a] for a in agents]))[None, None]  # (1, 1, N, O)
    vis = torch.from_numpy(np.stack([infos[a]["visible"] for a in agents]))[None, None]
    rel = torch.from_numpy(np.stack([infos[a]["relative"] for a in agents]))[None, None]
    lift = [names.index(x) for x in LIFT]
    stay = names.index("stay")
    with torch.no_grad():
        x = learner.agent_inputs(o)
        coll, alone = learner.critic_values("", x)
        feat, _ = learner.nets["critic"].features(x)
        idx, valid, _ = select_neighbours(vis, rel, learner.cfg.avgm.max_neighbours)
        att = learner.attend(x, idx, valid, rel)
        n, a = len(agents), len(names)
        zmap = np.zeros((n, a, a), int)
        codes = {}  # what the critic sees: the category, or the continuous code
        for i in range(n):
            others = [j for j in range(n) if j != i]
            for b1 in range(a):
                for b2 in range(a):
                    joint = torch.full((1, 1, n), stay)
                    joint[0, 0, others[0]], joint[0, 0, others[1]] = b1, b2
                    acts = joint[0, 0][idx[0, 0, i]].view(1, 1, 1, -1)
                    logits = learner.nets["encoder"].logits(att[:, :, i : i + 1], acts)[0, 0, 0]
                    zmap[i, b1, b2] = int(logits.argmax(-1))
                    codes[(i, b1, b2)] = learner.code(logits)
        phi = {}
        lazy = learner.lazy(alone[0, 0])
        for i in range(n):
            others = [j for j in range(n) if j != i]
            for cond in CONDITIONS:  # both others lift; the nearer-indexed one lifts, the other stays; both stay
                lifting = {"lift": others, "one": others[:1], "stay": []}[cond]
                cond_act = {j: (lift[j] if j in lifting else stay) for j in others}
                key = (i, cond_act[others[0]], cond_act[others[1]])
                z = zmap[key]
                q = learner.nets["coll_head"](feat[0, 0, i], codes[key])
                phi[(i, cond)] = {"lift": float(q[lift[i]] - q[lazy[i]]), "stay": float(q[stay] - q[lazy[i]]), "z": int(z)}
        out = learner.explain(o[:, 0], None, visible=vis[:, 0], relative=rel[:, 0])
    return {"zmap": zmap, "phi": phi, "names": names, "lazy": [names[int(v)] for v in lazy],
            "greedy": [names[int(v)] for v in out["q_p"][0].argmax(-1)],
            "z_star": out["z"][0].argmax(-1).tolist() if out["z"].dim() == 3 else out["z"][0].tolist()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--png", default=None)
    ap.add_argument("--md", default=None)
    args = ap.parse_args()
    env, trained = load_run(args.run_dir)
    if not hasattr(trained, "candidate_categories") or env.info.n_agents != 3:
        raise SystemExit(f"{args.run_dir}: expected a 3-agent grid-lift AVGM run")
    torch.manual_seed(trained.cfg.seed)
    initial = type(trained)(env.info, copy.deepcopy(trained.cfg))
    results = {"initial (untrained)": analyse(env, initial), "trained": analyse(env, trained)}
    lines = [f"Interpretability state of {args.run_dir}: agents at {AGENTS} around the cargo at {CARGO}.", ""]
    for stage, r in results.items():
        lines += [f"## {stage}", "", f"greedy actions {r['greedy']}, lazy actions a_l {r['lazy']}, z* {r['z_star']}", "",
                  "| agent | others | z | phi(lift) | phi(stay) |", "|---|---|---|---|---|"]
        for (i, cond), v in r["phi"].items():
            lines.append(f"| {i} | {cond} | {v['z']} | {v['lift']:+.3f} | {v['stay']:+.3f} |")
        cats = [len(np.unique(r["zmap"][i])) for i in range(3)]
        lines += ["", f"distinct categories over the 81 joint actions of the other two, per agent: {cats}", ""]
    text = "\n".join(lines)
    print(text)
    if args.md:
        Path(args.md).write_text(text + "\n")
    if args.png:
        names = results["trained"]["names"]
        fig, axes = plt.subplots(2, 4, figsize=(17, 8.5))
        for row, (stage, r) in enumerate(results.items()):
            for i in range(3):
                ax = axes[row, i]
                zm = r["zmap"][i]
                _, codes = np.unique(zm, return_inverse=True)
                ax.imshow(codes.reshape(zm.shape), cmap="tab20", interpolation="nearest")
                for b1 in range(len(names)):
                    for b2 in range(len(names)):
                        ax.text(b2, b1, str(zm[b1, b2]), ha="center", va="center", fontsize=6)
                others = [j for j in range(3) if j != i]
                ax.set_xticks(range(len(names)), names, rotation=90, fontsize=6)
                ax.set_yticks(range(len(names)), names, fontsize=6)
                ax.set_xlabel(f"agent {others[1]}'s action", fontsize=8)
                ax.set_ylabel(f"agent {others[0]}'s action", fontsize=8)
                ax.set_title(f"{stage}: agent {i}'s category z", fontsize=9)
            ax = axes[row, 3]
            pairs = [(act, cond) for act in ("lift", "stay") for cond in CONDITIONS]
            width = 0.8 / len(pairs)
            for k, (act, cond) in enumerate(pairs):
                vals = [r["phi"][(i, cond)][act] for i in range(3)]
                ax.bar(np.arange(3) + (k - (len(pairs) - 1) / 2) * width, vals, width,
                       label=f"phi({act} | {CONDITION_LABEL[cond]})")
            ax.axhline(0, color="k", lw=0.5)
            ax.set_xticks(range(3), [f"agent {i}" for i in range(3)])
            ax.set_title(f"{stage}: marginal contribution", fontsize=9)
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(args.png, dpi=110)
        print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
