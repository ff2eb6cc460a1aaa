"""Learner update speed: time of one update of every algorithm on the same batch, for several N.

    .venv/bin/python tools/bench_learners.py [--agents 2 4 8 12] [--batch 32] [--steps 25] [--repeats 10]
        [--rnn] [--components] [--flops] [--avgm KEY=VALUE ...]
    .venv/bin/python tools/bench_learners.py --presets configs/grid_lift_330k_gamma09_upc24.yaml
        configs/colift_2arms.yaml [--reference] [--repeats 20] [--out F]

Writes ``results/bench_learners.md`` (a table of milliseconds per update, and AVGM / QMIX), timed
as process CPU time by default (one torch thread), so other jobs on the machine do not distort it. The
batch mimics co-lift: observation 34, state 37, relative features 3, 5 actions, every agent
visible to every other (the AVGM encoder attends to its K = 4 nearest). ``--rnn`` gives every
learner GRU agent networks (the paper's baselines' body) instead of MLPs. ``--flops`` counts the
matrix-multiply FLOPs of one update (forward and backward, torch's FlopCounterMode): machine-independent,
the arithmetic each algorithm must do whatever its overheads.

``--presets``: instead, for each run config, AVGM and QMIX (each with that config's own options) on one
batch of that config's ``train.batch_size`` episodes collected from its env by a random policy (so the
grid preset's 626-wide observations and 100-step episodes, or co-lift's physics); ``--reference`` adds
the AVGM update frozen before issue #24's speed work (``tests/avgm_reference.py``, the same maths), so
that before and after are timed in one invocation. The updates take turns in a shuffled order; the
table gives the best (least) and the median time of each.
"""

from __future__ import annotations

import argparse
import os
import platform
import random
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch
from torch.utils.flop_counter import FlopCounterMode

from avgm_arms.buffer import EpisodeBatch
from avgm_arms.config import ConfigError, parse_overrides
from avgm_arms.envs.base import EnvInfo
from avgm_arms.learners import ALGOS
from avgm_arms.learners.base import keep_freed_memory
from avgm_arms.modules import select_neighbours
from avgm_arms.modules.avgm import neighbour_actions, straight_through
from avgm_arms.run import resolve_config


CPU_TIME = True  # process CPU time: robust to other processes sharing the machine (one torch thread)


DEFAULT_ALGOS = ["avgm", "qmix"]  # --presets: the learners timed beside QMIX unless --algos says

def make_batch(info: EnvInfo, b: int, seed: int = 0) -> EpisodeBatch:
    g = torch.Generator().manual_seed(seed)
    t, n = info.episode_limit, info.n_agents
    return EpisodeBatch(
        obs=torch.randn(b, t + 1, n, info.obs_dim, generator=g),
        state=torch.randn(b, t + 1, info.state_dim, generator=g),
        visible=~torch.eye(n, dtype=torch.bool).expand(b, t + 1, n, n),
        relative=torch.randn(b, t + 1, n, n, info.rel_dim, generator=g),
        actions=torch.randint(info.n_actions, (b, t, n), generator=g),
        reward=torch.randn(b, t, generator=g),
        terminated=torch.zeros(b, t),
        mask=torch.ones(b, t),
        latent=torch.randint(2, (b, 1), generator=g).expand(b, t),  # MAVEN's episode latent
    )


RNN = False  # GRU agent networks for every learner (--rnn)
AVGM_SET: dict = {}  # avgm config options for the AVGM learner (--avgm KEY=VALUE ...)


def make_learner(algo: str, info: EnvInfo):
    torch.manual_seed(0)
    data = {"algo": algo, "env": {"task": "matrix"}, "model": {"rnn": RNN}}
    if algo == "avgm" and AVGM_SET:
        data["avgm"] = AVGM_SET
    return ALGOS[algo](info, resolve_config(data))


def time_updates(n: int, b: int, t: int, repeats: int) -> dict[str, float]:
    """Median milliseconds per update of every algorithm for N = n agents, on one batch.

    The algorithms take turns, one update each per round in a shuffled order, so that a slow spell
    of the machine falls on all of them alike and the ratios stay meaningful."""
    info = EnvInfo(n, 5, 34, 37, 3, t, tuple("abcde"), 2)
    batch = make_batch(info, b)
    learners = {a: make_learner(a, info) for a in ALGOS}
    for learner in learners.values():
        for _ in range(3):  # warm-up
            learner.update(batch)
    times: dict[str, list[float]] = {a: [] for a in ALGOS}
    order, rng = list(ALGOS), random.Random(n)
    for _ in range(repeats):
        rng.shuffle(order)  # no algorithm always follows the same one (caches)
        for a in order:
            times[a].append(_once(lambda: learners[a].update(batch)))
    return {a: statistics.median(v) * 1e3 for a, v in times.items()}


def time_maven_observe(n: int, t: int, repeats: int, envs: int = 8) -> float:
    """Median milliseconds of MAVEN's latent-policy update after one collection of ``envs``
    episodes (``Learner.observe``: bandit_iters steps of bandit_batch episodes), beside its update."""
    import numpy as np

    info = EnvInfo(n, 5, 34, 37, 3, t, tuple("abcde"), 2)
    learner = make_learner("maven", info)
    rng = np.random.default_rng(0)
    episodes = {"state": rng.standard_normal((envs, t + 1, 37)).astype(np.float32),
                "latent": np.repeat(rng.integers(2, size=(envs, 1)), t, 1),
                "reward": rng.standard_normal((envs, t)).astype(np.float32), "mask": np.ones((envs, t), np.float32)}
    return _timed(lambda: learner.observe(episodes), repeats)


def count_flops(algo: str, n: int, b: int, t: int) -> float:
    """GFLOP of the matrix multiplies in one update (forward and backward)."""
    info = EnvInfo(n, 5, 34, 37, 3, t, tuple("abcde"), 2)
    learner, batch = make_learner(algo, info), make_batch(info, b)
    learner.update(batch)
    with FlopCounterMode(display=False) as counter:
        learner.update(batch)
    return counter.get_total_flops() / 1e9


def _once(fn) -> float:
    start = time.process_time() if CPU_TIME else time.perf_counter()
    fn()
    return (time.process_time() if CPU_TIME else time.perf_counter()) - start


def _timed(fn, repeats: int) -> float:
    fn()
    return statistics.median(_once(fn) for _ in range(repeats)) * 1e3


def time_components(n: int, b: int, t: int, repeats: int) -> dict[str, float]:
    """Forward + backward of each network an update trains, on the rows the update feeds it: what
    the updates cost before any target, search or optimiser work (AVGM's floor against QMIX)."""
    info = EnvInfo(n, 5, 34, 37, 3, t, tuple("abcde"), 2)
    avgm, qmix = make_learner("avgm", info), make_learner("qmix", info)
    batch = make_batch(info, b)
    x, a = avgm.agent_inputs(batch.obs), batch.actions
    idx, valid, _ = select_neighbours(batch.visible, batch.relative, 4)
    enc = avgm.nets["encoder"]
    qc = torch.randn(b, t, n, requires_grad=True)

    def critic():  # as the update: all Z x A values without gradient, the TD's (z, a) rows with it
        feat, _ = avgm.nets["critic"].features(x[:, :-1])
        with torch.no_grad():
            avgm.nets["coll_head"].all(feat)
        q_coll = avgm.gather(avgm.nets["coll_head"](feat, torch.zeros_like(a)), a)
        (q_coll.sum() + avgm.alone_values("", x[:, :-1], feat).sum()).backward()

    def encoder():
        att = avgm.attend(x, idx, valid, batch.relative)
        z, _ = straight_through(enc.logits(att[:, :-1], neighbour_actions(idx[:, :-1], a)))
        avgm.nets["reward_model"](x[:, :-1], z, a).sum().backward()

    parts = {
        "qmix: agent net (T+1 steps)": lambda: qmix.nets["agent"](x)[0].sum().backward(),
        "qmix / avgm: mixer": lambda: qmix.nets["mixer"](qc, batch.state[:, :-1]).sum().backward(),
        "avgm: critic trunk + Q_alone + Q_coll heads": critic,
        "avgm: policy Q_p (T+1 steps)": lambda: avgm.nets["policy"](x)[0].sum().backward(),
        "avgm: encoder + reward model": encoder,
    }
    return {name: _timed(fn, repeats) for name, fn in parts.items()}


def preset_batch(path: str, seed: int = 0) -> tuple[EnvInfo, EpisodeBatch]:
    """One batch of ``train.batch_size`` episodes from the config's env, collected at epsilon 1."""
    import numpy as np
    from functools import partial

    from avgm_arms.buffer import ReplayBuffer
    from avgm_arms.envs import env_from_config
    from avgm_arms.run import load_config
    from avgm_arms.runner import Runner

    cfg = load_config(path, [f"seed={seed}"])
    runner = Runner(partial(env_from_config, cfg.env_model), cfg.train.n_envs)
    try:
        actor = ALGOS["qmix"](runner.info, load_config(path, ["algo=qmix"]))
        buffer = ReplayBuffer(runner.info, cfg.train.batch_size + cfg.train.n_envs)
        rng, gen = np.random.default_rng(seed), torch.Generator().manual_seed(seed)
        while len(buffer) < cfg.train.batch_size:
            seeds = [int(s) for s in rng.integers(0, 2**31 - 1, cfg.train.n_envs)]
            buffer.add(runner.run(actor, 1.0, seeds, gen)[0])
        return runner.info, buffer.sample(cfg.train.batch_size, rng)
    finally:
        runner.close()


def time_presets(paths: list[str], repeats: int, reference: bool,
                 algos: tuple[str, ...] = ("avgm", "qmix")) -> dict[str, dict[str, tuple[float, float]]]:
    """path -> learner -> (best, median) milliseconds per update, the learners (and QMIX) taking turns."""
    from avgm_arms.run import load_config

    out = {}
    for path in paths:
        info, batch = preset_batch(path)
        make = {a: (lambda a=a: ALGOS[a]) for a in dict.fromkeys([*algos, "qmix"])}
        if reference:
            sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
            from avgm_reference import ReferenceAVGMLearner

            make["avgm_before"] = lambda: ReferenceAVGMLearner
        learners = {}
        for name, cls in make.items():
            torch.manual_seed(0)
            learners[name] = cls()(info, load_config(path, [f"algo={'avgm' if name == 'avgm_before' else name}"]))
        for learner in learners.values():
            for _ in range(3):  # warm-up
                learner.update(batch)
        times: dict[str, list[float]] = {a: [] for a in learners}
        order, rng = list(learners), random.Random(0)
        for _ in range(repeats):
            rng.shuffle(order)
            for a in order:
                times[a].append(_once(lambda: learners[a].update(batch)))
        out[path] = {a: (min(v) * 1e3, statistics.median(v) * 1e3) for a, v in times.items()}
        out[path]["shape"] = tuple(batch.obs.shape)
    return out


def presets_report(args) -> str:
    res = time_presets(args.presets, args.repeats, args.reference, tuple(args.algos))
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                           text=True).stdout.strip()
    lines = [
        f"# {', '.join(a.upper() for a in args.algos if a != 'qmix')} and QMIX updates on the presets' batches ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())})",
        "",
        f"{'Wall-clock' if args.wall else 'Process CPU'} milliseconds per update, best and median of {args.repeats} "
        f"updates per learner (after 3 warm-up updates; the learners take turns in a shuffled order), one batch "
        f"per config collected from its env at epsilon 1; torch {torch.__version__}, {args.threads} thread(s), "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs; allocator {args.malloc}; commit {commit}{' + changes' if dirty else ''}.",
        "",
        "Command: `python tools/bench_learners.py --presets " + " ".join(args.presets)
        + (" --reference" if args.reference else "") + f" --repeats {args.repeats}"
        + (f" --algos {' '.join(args.algos)}" if args.algos != DEFAULT_ALGOS else "")
        + (" --wall" if args.wall else "") + (" --malloc default" if args.malloc == "default" else "")
        + (f" --out {args.out}" if args.out != "results/bench_learners.md" else "") + "`",
        "",
        "| config | batch obs (B, T+1, N, O) | learner | best ms | median ms | / qmix (best) | / qmix (median) |",
        "|---|---|---|---:|---:|---:|---:|",
    ]
    for path, r in res.items():
        q = r["qmix"]
        for a in [k for k in ("avgm_before", *args.algos) if k in r and k != "qmix"] + ["qmix"]:
            lines.append(f"| {Path(path).name} | {r['shape']} | {a} | {r[a][0]:.1f} | {r[a][1]:.1f} | "
                         f"{r[a][0] / q[0]:.2f}x | {r[a][1] / q[1]:.2f}x |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, nargs="+", default=[2, 4, 8, 12])
    ap.add_argument("--batch", type=int, default=32, help="episodes per batch")
    ap.add_argument("--steps", type=int, default=25, help="steps per episode")
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (training default: 1)")
    ap.add_argument("--out", default="results/bench_learners.md")
    ap.add_argument("--wall", action="store_true", help="wall-clock time instead of process CPU time")
    ap.add_argument("--components", action="store_true",
                    help="also time the forward + backward of each network on its own")
    ap.add_argument("--flops", action="store_true", help="also count AVGM's and QMIX's matmul FLOPs per update")
    ap.add_argument("--rnn", action="store_true", help="GRU agent networks for every learner")
    ap.add_argument("--avgm", nargs="+", default=[], metavar="KEY=VALUE",
                    help="options of the avgm config section for the AVGM learner, e.g. encoder_output=categorical "
                         "z_search=usage (not with --presets, which take each config's own)")
    ap.add_argument("--presets", nargs="+", metavar="CONFIG",
                    help="time AVGM and QMIX on a batch collected from each run config's env instead")
    ap.add_argument("--algos", nargs="+", choices=sorted(ALGOS), default=list(DEFAULT_ALGOS),
                    help="with --presets: the learners to time beside QMIX")
    ap.add_argument("--reference", action="store_true",
                    help="with --presets: also the AVGM update before issue #24 (tests/avgm_reference.py)")
    ap.add_argument("--malloc", choices=("keep", "default"), default="keep",
                    help="keep: the allocator keeps freed memory, as training does (learners.base.keep_freed_memory); "
                         "default: the C library's own settings (as training did before issue #24)")
    args = ap.parse_args()
    if args.presets and args.avgm:
        ap.error("--avgm: not with --presets (each preset's config sets its own avgm options)")
    if args.malloc == "keep":
        keep_freed_memory()
    global CPU_TIME, RNN, AVGM_SET
    CPU_TIME, RNN = not args.wall, args.rnn
    try:  # a wrong key or value: one line naming it, before anything is timed
        AVGM_SET = parse_overrides(args.avgm)
        resolve_config({"algo": "avgm", "env": {"task": "matrix"}, "avgm": AVGM_SET})
    except ConfigError as exc:
        ap.error(f"--avgm: {exc}")
    torch.set_num_threads(args.threads)
    if args.presets:
        text = presets_report(args)
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text)
        print(text)
        return
    by_n = {n: time_updates(n, args.batch, args.steps, args.repeats) for n in args.agents}
    ms = {a: {n: by_n[n][a] for n in args.agents} for a in ALGOS}
    head = "| algorithm | " + " | ".join(f"N={n}" for n in args.agents) + " |"
    lines = [
        f"# Learner update speed ({time.strftime('%Y-%m-%d')})",
        "",
        f"Median {'wall-clock' if args.wall else 'process CPU'} milliseconds per update over {args.repeats} updates (after 3 warm-up updates; the algorithms take turns) on one batch of "
        f"{args.batch} episodes x {args.steps} steps; observation 34, state 37, 5 actions, {'GRU' if args.rnn else 'MLP'} agents "
        f"(hidden 64), torch {torch.__version__}, {args.threads} thread(s), {platform.processor() or platform.machine()}, "
        f"{torch.get_num_threads()} torch thread(s).",
        "",
        f"Command: `.venv/bin/python tools/bench_learners.py --agents {' '.join(map(str, args.agents))} "
        f"--batch {args.batch} --steps {args.steps} --repeats {args.repeats} --threads {args.threads}"
        + "".join(f" --{f}" for f in ("wall", "rnn", "components", "flops") if getattr(args, f))
        + (" --avgm " + " ".join(args.avgm) if args.avgm else "")
        + (f" --out {args.out}" if args.out != ap.get_default("out") else "") + "`",
        "",
        head,
        "|" + "---|" * (len(args.agents) + 1),
    ]
    for a, row in ms.items():
        lines.append(f"| {a} | " + " | ".join(f"{row[n]:.1f}" for n in args.agents) + " |")
    lines.append("| **avgm / qmix** | " + " | ".join(f"{ms['avgm'][n] / ms['qmix'][n]:.2f}x" for n in args.agents) + " |")
    lines.append("| avgm ms per agent | " + " | ".join(f"{ms['avgm'][n] / n:.1f}" for n in args.agents) + " |")
    for a in ("qpd", "shapley"):  # issue 23: the explicit-credit learners' cost next to QMIX's
        lines.append(f"| **{a} / qmix** | " + " | ".join(f"{ms[a][n] / ms['qmix'][n]:.2f}x" for n in args.agents) + " |")
    for a in ("qtran", "maven"):  # the paper's comparison set (issue 23), next to QMIX
        lines.append(f"| {a} / qmix | " + " | ".join(f"{ms[a][n] / ms['qmix'][n]:.2f}x" for n in args.agents) + " |")
    lines.append("| maven latent policy per collection (ms) | "
                 + " | ".join(f"{time_maven_observe(n, args.steps, args.repeats):.1f}" for n in args.agents) + " |")
    if args.components:
        parts = {n: time_components(n, args.batch, args.steps, args.repeats) for n in args.agents}
        lines += ["", "Forward + backward of each network on its own (the same batch; ms):", "", head,
                  "|" + "---|" * (len(args.agents) + 1)]
        for name in parts[args.agents[0]]:
            lines.append(f"| {name} | " + " | ".join(f"{parts[n][name]:.1f}" for n in args.agents) + " |")
        floor = {n: sum(v for k, v in parts[n].items() if not k.startswith("qmix:")) for n in args.agents}
        lines.append("| **avgm networks alone / qmix update** | "
                     + " | ".join(f"{floor[n] / ms['qmix'][n]:.2f}x" for n in args.agents) + " |")
    if args.flops:
        gf = {a: {n: count_flops(a, n, args.batch, args.steps) for n in args.agents} for a in ("avgm", "qmix")}
        lines += ["", "Matrix-multiply GFLOP per update (forward + backward, torch's FlopCounterMode):", "", head,
                  "|" + "---|" * (len(args.agents) + 1)]
        for a, row in gf.items():
            lines.append(f"| {a} | " + " | ".join(f"{row[n]:.3f}" for n in args.agents) + " |")
        lines.append("| **avgm / qmix FLOPs** | "
                     + " | ".join(f"{gf['avgm'][n] / gf['qmix'][n]:.2f}x" for n in args.agents) + " |")
    text = "\n".join(lines) + "\n"
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
