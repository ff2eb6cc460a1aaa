"""The paper's interpretability analysis (its Figure 3) for a trained grid-lift AVGM run: all three
agents at one cargo (the appendix's schematic: agents above, left and right of it), then

  * the encoder's category z of the two other agents' actions, for every pair of their actions
    (a 9 x 9 map per agent: does it tell "they lift" from "they move"?); with a continuous encoder
    output (the default) the map shows the argmax of the code, the category a categorical encoder
    with these logits would emit, and phi uses the code itself, and
  * agent i's marginal contribution phi(a) = Q_coll(z, a) - Q_coll(z, a_l) of lifting (attacking
    the cargo) and of staying, given that both others lift, that one lifts (the pivotal case) or
    that both stay.

Both for the untrained networks (same seed) and the run's latest checkpoint. A 3-arm co-lift run is
analysed the same way at its own state: every arm on its handle, lift = ``grasp_lift``, stay = ``idle``.

    .venv/bin/python tools/interpret_avgm.py RUN_DIR --png results/grid/interpret.png [--md FILE]

Over training (the paper's figure, both panels), from a run trained with ``train.snapshots=10``: the
analysis at every snapshot into a tidy table (env_steps, agent, measure, value; see ``measures``), then
the figure from one or more such tables (the Makefile's ``figures`` line):

    .venv/bin/python tools/interpret_avgm.py RUN_DIR --over-training results/analysis/interpret_grid.csv
    .venv/bin/python tools/interpret_avgm.py --draw A.csv B.csv --titles "grid lift" "co-lift" --png FIG.png
    .venv/bin/python tools/interpret_avgm.py --draw A0.csv,A1.csv,A2.csv ... (one column over three seeds)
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


def scene(env):
    """The interpretability state of the run's task: (obs, visible, relative) as (1, 1, N, ...) tensors,
    each agent's lifting action and the stay action. Grid lift: the paper's Table 3 (agents above, left
    and right of one cargo); co-lift: every arm on its handle (one ``reach`` macro-step from reset, seed 0)."""
    names = list(env.info.action_names)
    agents = env.possible_agents
    if hasattr(env, "place"):
        obs, infos = env.place(AGENTS, (CARGO,) + OTHER_CARGO, seed=0)
        lift, stay = [names.index(x) for x in LIFT], names.index("stay")
    else:
        env.reset(seed=0)
        obs, _, _, _, infos = env.step({a: names.index("reach") for a in agents})
        lift, stay = [names.index("grasp_lift")] * len(agents), names.index("idle")
    o = torch.from_numpy(np.stack([obs[a] for a in agents]))[None, None]  # (1, 1, N, O)
    vis = torch.from_numpy(np.stack([infos[a]["visible"] for a in agents]))[None, None]
    rel = torch.from_numpy(np.stack([infos[a]["relative"] for a in agents]))[None, None]
    return o, vis, rel, lift, stay


def analyse(env, learner):
    names = list(env.info.action_names)
    agents = env.possible_agents
    o, vis, rel, lift, stay = scene(env)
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
    return {"zmap": zmap, "codes": codes, "lift": lift, "phi": phi, "names": names,
            "lazy": [names[int(v)] for v in lazy],
            "greedy": [names[int(v)] for v in out["q_p"][0].argmax(-1)],
            "z_star": out["z"][0].argmax(-1).tolist() if out["z"].dim() == 3 else out["z"][0].tolist()}


#: the measures over training, as the tidy table's "measure" column
PHI_MEASURES = tuple(f"phi_{act}_given_{cond}" for cond in CONDITIONS for act in ("lift", "stay"))
CODE_MEASURES = ("d_both_vs_neither", "d_both_vs_one", "d_one_vs_neither", "d_within_neither",
                 "same_category_one", "same_category_neither", "categories")


def measures(r) -> list[tuple[int, str, float]]:
    """(agent, measure, value) rows of one analysis: the marginal contributions phi(lift | ...) and
    phi(stay | ...), and how the encoder's output for the two others' joint actions falls into groups by
    how many of them lift (both, one, neither): the mean distance between the codes of two groups (a
    categorical code counts as one-hot), the spread within "neither", the share of the one-lifts and
    neither-lifts pairs put in the both-lift pair's category (argmax), and the categories used."""
    rows = []
    n, a = r["zmap"].shape[:2]
    for i in range(n):
        others = [j for j in range(n) if j != i]
        for cond in CONDITIONS:
            for act in ("lift", "stay"):
                rows.append((i, f"phi_{act}_given_{cond}", r["phi"][(i, cond)][act]))
        z = r["zmap"][i]
        size = z.max() + 1
        vec = {}
        for key, code in r["codes"].items():
            if key[0] == i:
                code = code.float()
                vec[key[1:]] = code if code.dim() else torch.nn.functional.one_hot(code.long(), max(size, 2)).float()
        lifts = {(b1, b2): (b1 == r["lift"][others[0]]) + (b2 == r["lift"][others[1]]) for b1 in range(a) for b2 in range(a)}
        group = {g: [k for k, v in lifts.items() if v == g] for g in (2, 1, 0)}

        def dist(g1, g2):
            d = [float((vec[p] - vec[q]).norm()) for p in group[g1] for q in group[g2] if p != q]
            return float(np.mean(d))

        both = group[2][0]
        rows += [(i, "d_both_vs_neither", dist(2, 0)), (i, "d_both_vs_one", dist(2, 1)),
                 (i, "d_one_vs_neither", dist(1, 0)), (i, "d_within_neither", dist(0, 0)),
                 (i, "same_category_one", float(np.mean([z[k] == z[both] for k in group[1]]))),
                 (i, "same_category_neither", float(np.mean([z[k] == z[both] for k in group[0]]))),
                 (i, "categories", float(len(np.unique(z))))]
    return rows


def over_training(run_dir: str, csv_path: str) -> None:
    """Analyse every snapshot of the run (``train.snapshots``) and write the tidy table."""
    from avgm_arms.run import RunDir, atomic_write_text, read_snapshot

    kept = RunDir(Path(run_dir)).snapshots()
    if not kept:
        raise SystemExit(f"{run_dir}: no snapshots (train with train.snapshots=10)")
    env, learner = load_run(run_dir, snapshot=kept[0][0])  # the env and networks once, then each state
    out = ["env_steps,agent,measure,value"]
    for step, path in kept:
        learner.load_state_dict(read_snapshot(path)["learner"])
        out += [f"{step},{i},{m},{v:.6g}" for i, m, v in measures(analyse(env, learner))]
        print(f"snapshot {step}: analysed")
    Path(csv_path).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text("\n".join(out) + "\n", Path(csv_path))
    print(f"wrote {csv_path}")


def read_over_training(path: str) -> dict[str, dict[int, list[float]]]:
    """measure -> env steps -> the agents' values, from a tidy table of ``over_training``."""
    import csv

    data: dict[str, dict[int, list[float]]] = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            data.setdefault(row["measure"], {}).setdefault(int(row["env_steps"]), []).append(float(row["value"]))
    return data


def read_seeds(paths: list[str]) -> tuple[list[float], dict[str, np.ndarray]]:
    """Several runs' (seeds') tidy tables, aligned by snapshot: the k-th snapshot of every run is the
    same fraction of its training (co-lift's rounds end on episode boundaries, so the exact env steps
    differ by a few between seeds). Returns the mean env steps of each snapshot and measure ->
    (snapshots, runs, agents)."""
    runs = [read_over_training(p) for p in paths]
    counts = {p: len(r["d_within_neither"]) for p, r in zip(paths, runs)}
    if len(set(counts.values())) != 1:
        raise SystemExit("--draw: the runs of one column need as many snapshots each; got "
                         + ", ".join(f"{p}: {c}" for p, c in counts.items()))
    steps = [sorted(r["d_within_neither"]) for r in runs]
    data = {m: np.array([[r[m][st[k]] for r, st in zip(runs, steps)] for k in range(len(steps[0]))])
            for m in runs[0]}
    return list(np.mean(steps, 0)), data


def gaps(data: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """phi(lift) - phi(stay) given each condition, (snapshots, runs, agents)."""
    return {c: data[f"phi_lift_given_{c}"] - data[f"phi_stay_given_{c}"] for c in CONDITIONS}


def summary_table(csv_paths: list[str], title: str) -> list[str]:
    """Markdown: per snapshot, the agents' mean of each group distance over the spread within "neither"
    (above 1: the group's codes stand apart from the noise among neither-lifts codes) and of
    phi(lift) - phi(stay) given both others lift, one lifts, both stay; with several runs (seeds), the
    mean over them and, in brackets, the lowest and highest run."""
    steps, data = read_seeds(csv_paths)
    spread = data["d_within_neither"]
    cols = [(data[m] / spread).mean(-1) for m in ("d_both_vs_neither", "d_one_vs_neither", "d_both_vs_one")]
    cols += [g.mean(-1) for g in gaps(data).values()]  # (snapshots, runs) each

    def cell(v: np.ndarray, fmt: str) -> str:
        return format(v.mean(), fmt) + (f" [{format(v.min(), fmt)}, {format(v.max(), fmt)}]" if v.size > 1 else "")

    runs = f" ({len(csv_paths)} runs: mean [lowest, highest run])" if len(csv_paths) > 1 else ""
    lines = [f"### {title}{runs}", "", "| env steps | both vs neither / spread | one vs neither / spread | both vs one / spread "
             "| phi(lift) - phi(stay): both lift | one lifts | both stay |", "|---:|---:|---:|---:|---:|---:|---:|"]
    for k, step in enumerate(steps):
        lines.append(f"| {round(step)} | " + " | ".join(cell(c[k], ".2f") for c in cols[:3]) + " | "
                     + " | ".join(cell(c[k], "+.3f") for c in cols[3:]) + " |")
    return lines + [""]


def draw_over_training(columns: list[list[str]], titles: list[str], png: str) -> None:
    """One column per task, each from one or more runs (seeds): top, the encoder's output by group (code
    distances); bottom, phi(lift) - phi(stay) given both others lift, one lifts, both stay; the mean
    over the runs' agents, the range over every run and agent shaded."""
    fig, axes = plt.subplots(2, len(columns), figsize=(6.5 * len(columns), 8), squeeze=False)
    for col, (paths, title) in enumerate(zip(columns, titles)):
        steps, data = read_seeds(paths)

        def band(ax, v: np.ndarray, label, **kw):
            v = v.reshape(len(steps), -1)
            line, = ax.plot(steps, v.mean(1), marker="o", ms=3, label=label, **kw)
            ax.fill_between(steps, v.min(1), v.max(1), color=line.get_color(), alpha=0.15)

        ax = axes[0, col]
        for m, label in (("d_both_vs_neither", "both lift vs neither lifts"),
                         ("d_one_vs_neither", "one lifts vs neither lifts"),
                         ("d_both_vs_one", "both lift vs one lifts"),
                         ("d_within_neither", "within neither lifts (spread)")):
            band(ax, data[m], label, ls=":" if m == "d_within_neither" else "-")
        seeds = f", {len(paths)} seeds" if len(paths) > 1 else ""
        ax.set_title(f"{title}{seeds}\nencoder output for the two others' joint actions", fontsize=9)
        ax.set_ylabel("mean distance between codes")
        ax.legend(fontsize=7)
        ax = axes[1, col]
        for cond, diff in gaps(data).items():
            band(ax, diff, f"phi(lift) - phi(stay) | {CONDITION_LABEL[cond]}")
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xlabel("env steps")
        ax.set_title("marginal contribution at the interpretability state", fontsize=9)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    print(f"wrote {png}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", nargs="?")
    ap.add_argument("--png", default=None)
    ap.add_argument("--md", default=None)
    ap.add_argument("--over-training", metavar="CSV", default=None,
                    help="analyse every snapshot of RUN_DIR (train.snapshots) into this tidy table")
    ap.add_argument("--draw", metavar="CSV[,CSV...]", nargs="+", default=None,
                    help="draw the over-training figure (--png) from these tidy tables, one column each; "
                    "comma-separated tables (one run per seed) share a column")
    ap.add_argument("--titles", nargs="+", default=None, help="one title per --draw table")
    ap.add_argument("--table", default=None, help="with --draw: also a Markdown summary per snapshot here")
    args = ap.parse_args()
    if args.draw:
        titles, columns = args.titles or args.draw, [c.split(",") for c in args.draw]
        if args.png:
            draw_over_training(columns, titles, args.png)
        if args.table:
            lines = [line for paths, title in zip(columns, titles) for line in summary_table(paths, title)]
            Path(args.table).write_text("\n".join(lines))
            print(f"wrote {args.table}")
        return
    if args.over_training:
        over_training(args.run_dir, args.over_training)
        return
    env, trained = load_run(args.run_dir)
    if not hasattr(trained, "candidate_categories") or env.info.n_agents != 3:
        raise SystemExit(f"{args.run_dir}: expected a 3-agent grid-lift or co-lift AVGM run")
    torch.manual_seed(trained.cfg.seed)
    initial = type(trained)(env.info, copy.deepcopy(trained.cfg))
    results = {"initial (untrained)": analyse(env, initial), "trained": analyse(env, trained)}
    where = f"agents at {AGENTS} around the cargo at {CARGO}" if hasattr(env, "place") else "every arm on its handle"
    lines = [f"Interpretability state of {args.run_dir}: {where}.", ""]
    for stage, r in results.items():
        lines += [f"## {stage}", "", f"greedy actions {r['greedy']}, lazy actions a_l {r['lazy']}, z* {r['z_star']}", "",
                  "| agent | others | z | phi(lift) | phi(stay) |", "|---|---|---|---|---|"]
        for (i, cond), v in r["phi"].items():
            lines.append(f"| {i} | {cond} | {v['z']} | {v['lift']:+.3f} | {v['stay']:+.3f} |")
        cats = [len(np.unique(r["zmap"][i])) for i in range(3)]
        lines += ["", f"distinct categories over the {r['zmap'][0].size} joint actions of the other two, per agent: {cats}", ""]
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
