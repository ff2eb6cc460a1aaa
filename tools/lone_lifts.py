"""Why a grid-lift policy pays the penalty: every lone attack of its greedy episodes, sorted by what
was at the attacked cell and whether a teammate could have joined, and, for AVGM, which neighbour
actions the z* search assumed when the agent chose to attack.

    .venv/bin/python tools/lone_lifts.py RUN_DIR [RUN_DIR ...] [--episodes 32] [--md FILE]

Kinds of lone attack (an attack that lifted nothing pays P):
  partner_idle   the agent attacked a cargo that other agents stood next to, and too few of them
                 attacked it (with k = 2: the one next to it did something else)
  no_partner     the agent attacked a cargo no other agent stood next to (nobody could join)
  not_cargo      the attacked cell held no cargo (empty, wall or teammate)
For AVGM (``avgm.encoder_output=continuous``, the default search over candidate neighbour actions),
``assumed_attack`` is the share of lone attacks whose z* was a candidate where some neighbour attacks
(the optimistic belief of Eq. 10), and ``assumed_join`` the share where such a neighbour stood next to
the attacked cargo and the assumed attack would have hit it (the belief was possible at all), and
``gap_lone`` / ``gap_other`` the median, over lone attackers and over the other agents with a team,
of max Q_coll at the best candidate minus max Q_coll at the others' actual actions (how much the
optimistic belief promised over what the others did).
``stuck`` is the share of episodes that end frozen: in their last ``STUCK_WINDOW`` steps no agent moved
and nothing was lifted (a deterministic policy at a fixed point of the grid stays there); for AVGM,
``follows_stuck`` the share of agents at those frozen steps whose greedy action (argmax Q_p) is
argmax phi* (1: phi* itself keeps the team frozen; low: the policy does not follow its target).
The episodes are the training's evaluation seeds (``train.eval_seeds``), at epsilon 0.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np
import torch

from avgm_arms.modules.avgm import candidate_actions, neighbour_actions
from avgm_arms.run import atomic_write_text, load_run
from avgm_arms.train import eval_seeds

KINDS = ("partner_idle", "no_partner", "not_cargo")
STUCK_WINDOW = 20  # steps at the end of an episode without a move or a lift: the team is frozen


def search_view(learner, x, vis, rel, act):
    """What AVGM's z* search sees at one step, for agents' inputs x (1, 1, N, I) and their actions act
    (1, 1, N): per agent the candidate neighbour action set z* stands for (N, K), the neighbours'
    indices and validity (N, K), and the optimism gap (N,), max_a Q_coll at the best candidate minus
    max_a Q_coll at the category of the others' actual actions."""
    idx, valid = learner.neighbours_without_draw(vis, rel)
    feat, _ = learner.nets["critic"].features(x)
    lazy = learner.lazy(learner.alone_values("", x, feat))
    att = learner.attend(x, idx, valid, rel)
    actual = learner.code(learner.nets["encoder"].logits(att, neighbour_actions(idx, act)))
    cand = learner.candidate_categories(att, idx, lazy, actual)  # the candidates, then the actual one
    best = learner.nets["coll_head"].at(feat, cand).amax(-1)[0, 0]  # (N, C + 1)
    pick = best[:, :-1].argmax(-1)  # Eq. 10's z* as at execution (no replayed category there)
    sets = candidate_actions(neighbour_actions(idx, lazy), learner.n_actions)[0, 0]  # (N, C, K)
    chosen = sets.gather(1, pick.view(-1, 1, 1).expand(-1, 1, sets.shape[-1]))[:, 0]  # (N, K)
    gap = best.amax(-1) - best[:, -1]
    return chosen.numpy(), idx[0, 0].numpy(), valid[0, 0].numpy(), gap.numpy()


def lone_kinds(env, act: np.ndarray, payoff=None) -> dict[int, str]:
    """{agent: kind} for the agents whose attack in ``act`` (N,) lifts nothing, in the env's current
    positions (before the step); ``payoff`` is ``env.payoff(act)`` if the caller has it already."""
    _, _, target, lone = payoff if payoff is not None else env.payoff(act)
    adjacent = env.offsets[env.attack_base:]  # the four cells an agent can attack
    kinds = {}
    for i in np.flatnonzero(lone):
        t = target[i]
        if t < 0:
            kinds[int(i)] = "not_cargo"
            continue
        near = [j for j in range(env.n) if j != i
                and any((env.pos[j] + d == env.target_pos[t]).all() for d in adjacent)]
        kinds[int(i)] = "partner_idle" if near else "no_partner"
    return kinds


def lone_attacks(run_dir: str, episodes: int) -> dict:
    """Counts of lone attacks by kind over ``episodes`` greedy episodes of a grid run's checkpoint."""
    env, learner = load_run(run_dir)
    if not hasattr(env, "payoff"):
        raise SystemExit(f"{run_dir}: not a grid cargo task (lone_lifts reads the grid's payoff)")
    torch.set_num_threads(1)
    gen = torch.Generator().manual_seed(0)  # unused at epsilon 0
    kinds, steps, ret = Counter(), 0, 0.0
    assumed_attack = assumed_join = 0
    searched = (hasattr(learner, "candidate_categories") and learner.cfg.avgm.z_search == "candidates"
                and learner.cfg.avgm.z_star == "value")  # AVGM with the default search
    gaps_lone, gaps_other = [], []
    stuck, follows_stuck = 0, []
    for seed in eval_seeds(learner.cfg.seed, episodes):
        obs, infos = env.reset_arrays(seed=seed)
        hidden = learner.init_hidden(1)
        done = False
        quiet = 0  # steps since the last move or lift
        while not done:
            o = torch.from_numpy(obs)[None]
            last = (o, hidden, infos)  # the step a stuck episode ends on
            act, hidden = learner.act(o, hidden, 0.0, gen)
            act = act[0].numpy()
            payoff = env.payoff(act)
            lone = lone_kinds(env, act, payoff)
            before, lifted = env.pos.copy(), payoff[1].any()
            kinds.update(lone.values())
            if searched:
                vis = torch.from_numpy(infos["visible"])[None, None]
                rel = torch.from_numpy(infos["relative"])[None, None]
                with torch.no_grad():
                    sets, idx, valid, gap = search_view(learner, learner.agent_inputs(o).unsqueeze(1), vis, rel,
                                                        torch.from_numpy(act).view(1, 1, -1))
                for i in np.flatnonzero(infos["visible"].any(-1)):  # agents with a team
                    (gaps_lone if i in lone else gaps_other).append(float(gap[i]))
                for i in lone:
                    attackers = [(int(idx[i, k]), int(sets[i, k])) for k in range(idx.shape[1])
                                 if valid[i, k] and sets[i, k] >= env.attack_base]
                    aim = env.pos[i] + env.offsets[act[i]]
                    assumed_attack += bool(attackers)
                    assumed_join += any((env.pos[j] + env.offsets[b] == aim).all() for j, b in attackers)
            obs, rewards, term, trunc, infos = env.step_arrays(act)
            quiet = 0 if lifted or (env.pos != before).any() else quiet + 1
            ret += float(rewards[0])
            steps += env.n
            done = term or trunc
        if quiet >= STUCK_WINDOW:
            stuck += 1
            if searched:  # does the frozen policy follow phi*, or does phi* itself rank the no-op first?
                o, h, inf = last
                ex = learner.explain(o, h, torch.from_numpy(inf["visible"])[None], torch.from_numpy(inf["relative"])[None])
                follows_stuck.extend((ex["q_p"][0].argmax(-1) == ex["phi"][0].argmax(-1)).tolist())
    total = sum(kinds.values())
    out = {"run": run_dir, "algo": learner.cfg.algo, "seed": learner.cfg.seed, "episodes": episodes,
           "return": ret / episodes, "lone_rate": total / max(steps, 1), "stuck": stuck / episodes,
           **{k: kinds[k] / max(total, 1) for k in KINDS}}
    if searched:
        out["assumed_attack"] = assumed_attack / max(total, 1)
        out["assumed_join"] = assumed_join / max(total, 1)
        out["gap_lone"] = float(np.median(gaps_lone)) if gaps_lone else float("nan")
        out["gap_other"] = float(np.median(gaps_other)) if gaps_other else float("nan")
        out["follows_stuck"] = float(np.mean(follows_stuck)) if follows_stuck else float("nan")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--episodes", type=int, default=32)
    ap.add_argument("--md", type=Path, help="also write the table here")
    args = ap.parse_args(argv)
    lines = ["| run | algorithm | seed | return per agent | lone attacks per agent-step | partner_idle "
             "| no_partner | not_cargo | z* assumed an attack | z* assumed a possible join "
             "| optimism gap, lone attackers | optimism gap, others | episodes stuck | stuck: Q_p follows phi* |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for run in args.runs:
        r = lone_attacks(run, args.episodes)
        extra = [f"{r[k]:.2f}" if k in r else "-" for k in ("assumed_attack", "assumed_join", "gap_lone", "gap_other")]
        lines.append("| " + " | ".join([Path(run).parent.name + "/" + Path(run).name, r["algo"], str(r["seed"]),
                                        f"{r['return']:.1f}", f"{r['lone_rate']:.3f}",
                                        *(f"{r[k]:.2f}" for k in KINDS), *extra, f"{r['stuck']:.2f}",
                                        f"{r['follows_stuck']:.2f}" if "follows_stuck" in r else "-"]) + " |")
        print(lines[-1], flush=True)
    if args.md:
        atomic_write_text("\n".join(lines) + "\n", args.md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
