"""The cost of issue #27's study (and issue #28's scale cells, ``--families scale``) before launching it: per cell family and algorithm, a short timed
training extrapolated to core-minutes per run at the cell's full budget, and the total.

    OMP_NUM_THREADS=1 nice python tools/cost_table.py --out results/landscape/cost_table.md [--algos ...]
        [--families colift2,team,matrix,grid] [--steps-scale 1.0]

Each measurement is the real training loop (:class:`avgm_arms.train.Trainer`, one torch thread, envs in
this process on one physics thread: one core) run for a few hundred to a couple of thousand env steps,
with its parts timed: collection (``Runner.run`` while training: the env steps and the acting policy),
updates (``ReplayBuffer.sample`` + ``learner.update``), one greedy evaluation and one checkpoint.
``train.learning_starts`` is lowered to one collect so that the short run updates (it changes only when
updates begin). A run at the cell's budget B then costs

    collect s/step x B + update s x U + eval s x B / eval_interval + checkpoint s x B / checkpoint_interval

with U = updates_per_collect x B / (n_envs x L), L the mean episode length. L is fixed on the matrix
games (1) and the grid tasks (their ``max_steps``: no early end); on co-lift it falls as the team
learns, from up to ``max_steps`` (a lazy or random team) to 2 macro-steps (reach, grasp_lift), so the
table gives U and the cost at the short run's L (low) and at L = 2 (high). Per-update seconds come from a
buffer of the short run's episodes (long ones on co-lift: an upper bound there). Beside the estimate,
where ``results/`` holds full runs of the same cell (a tidy table of ``avgm-arms compare``), their median
wall seconds and episodes at the budget, as a check (those ran with other worker settings and load).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch

from avgm_arms.config import deep_merge, load_config_file, parse_overrides
from avgm_arms.learners import ALGOS
from avgm_arms.run import RunDir, resolve_config
from avgm_arms.train import Trainer

ROOT = Path(__file__).resolve().parents[1]
MAIN_ALGOS = ("avgm", "qmix", "vdn", "iql", "ow_qmix", "cw_qmix", "qplex")
TEAM_ALGOS = ("avgm", "qmix", "vdn", "ow_qmix", "qplex")  # section 2's team-size cells
EQ5_ALGOS = ("avgm", "qmix", "vdn", "ow_qmix")  # section 3


@dataclass
class Cell:
    """One measured configuration; ``runs_per_algo`` is how many of the study's runs it stands for."""

    family: str
    label: str
    base: str  # the preset it runs
    overrides: list[str] = field(default_factory=list)
    algos: tuple[str, ...] | None = None  # None: every --algos; else these (and any --algos beyond main's)
    stands_for: str = ""  # the study's cells this measurement is extrapolated to
    cells: int = 1  # how many study cells (x 3 seeds) it stands for
    min_len: int | None = None  # shortest episode (co-lift: 2 macro-steps); None: the length is fixed
    short_steps: int = 400


SEEDS = 3
COLIFT_P = "P in {0, 0.3, 1, 3}"
FAMILIES: dict[str, list[Cell]] = {
    "colift2": [Cell("2: co-lift 2 arms", "ring (2, 2)", "colift_2arms", ["env.penalty=0.3"], min_len=2,
                     stands_for=COLIFT_P + " (P changes rewards, not the physics' cost)", cells=4)],
    "team": [
        Cell("2: team size", f"ring ({n}, {k})", base, [f"env.n_arms={n}", f"env.min_lifters={k}"], algos=TEAM_ALGOS,
             min_len=2, stands_for="P = 0.3 and the smallest P where the monotonic methods fail", cells=2)
        for n, k, base in ((3, 2, "colift_3arms"), (4, 3, "colift_4arms_48k"), (6, 3, "colift_4arms_48k"),
                           (8, 4, "colift_4arms_48k"))
    ] + [
        Cell("2: team size", f"beam ({n}, {n // 2})", f"colift_beam_{n}arms", [], algos=TEAM_ALGOS, min_len=2,
             stands_for="P = 0.3 and the smallest P where the monotonic methods fail", cells=2)
        for n in (4, 8, 12)
    ],
    "matrix": [
        Cell("3: Eq. 5 matrix", "2 agents", "matrix", [], algos=EQ5_ALGOS, short_steps=400,
             stands_for="6 R/P x 4 action counts (A = 2, 3, 4, 6)", cells=24),
        Cell("3: Eq. 5 matrix", "3 agents", "matrix_3agents", [], algos=EQ5_ALGOS, short_steps=800,
             stands_for="6 R/P x 4 action counts (A = 2, 3, 4, 6)", cells=24),
    ],
    "grid": [
        Cell("4: grid", "grid lift", "grid_lift_330k_gamma09_upc24", [], short_steps=1600,
             stands_for="P in {0, 0.1, 0.2, 0.3, 0.6, 1.0}", cells=6),
        *(Cell("4: grid", name, f"grid_{name}_330k_gamma09_upc24", [], short_steps=1600,
               stands_for="the paper's settings (Table 2; the preset)", cells=1)
          for name in ("pursuit", "triplelift", "tiger")),
    ],
    # issue 28's scale study: grid lift (3, 8, 12 agents) and pursuit (4, 8, 12) with the map grown to keep
    # the interior cells per agent of the paper's map (grid lift 16 / 3, pursuit 25 / 4), one target per agent
    "scale": [
        *(Cell("scale: grid lift", f"grid lift {n} agents", "grid_lift_330k_gamma09_upc24",
               [f"env.n_agents={n}", f"env.n_cargo={n}", f"env.map_size={m}"], algos=("avgm", "qmix", "qtran"),
               short_steps=1600, stands_for="P = 0.3", cells=1) for n, m in ((8, 9), (12, 10))),
        *(Cell("scale: pursuit", f"pursuit {n} agents", "grid_pursuit_330k_gamma09_upc24",
               [f"env.n_agents={n}", f"env.n_prey={n}", f"env.map_size={m}"], algos=("avgm", "qmix", "ow_qmix"),
               short_steps=1600, stands_for="P = 0.3", cells=1) for n, m in ((8, 9), (12, 11))),
    ],
}


#: full runs of a measured cell in results/ (tidy table, and the key values a run must have)
REFERENCE = {
    "ring (2, 2)": ("results/colift_2arms/runs.csv", {"env_steps": "16000"}),
    "2 agents": ("results/matrix/runs.csv", {"env_steps": "4000"}),
    "3 agents": ("results/matrix_kofn/runs.csv", {"env_steps": "16000", "env.n_agents": "3", "env.n_actions": "3",
                                                  "env.min_cooperators": ""}),
}


def reference(label: str, algo: str) -> str:
    """"wall s, episodes (n runs)" of the full runs of this cell in results/, medians; "" if none."""
    import csv
    import statistics

    if label not in REFERENCE or not (ROOT / REFERENCE[label][0]).is_file():
        return ""
    path, want = REFERENCE[label]
    with (ROOT / path).open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = [dict(zip(header, row)) for row in reader]
    rows = [r for r in rows if r["phase"] == "final" and r["algo"] == algo
            and all(r.get(k, "") == v for k, v in want.items()) and r.get("wall_seconds")]
    if not rows:
        return ""
    walls = [float(r["wall_seconds"]) for r in rows]
    eps = [float(r["episodes"]) for r in rows]
    return f"{statistics.median(walls):.0f} s, {statistics.median(eps):.0f} ep ({len(rows)})"


def algos_of(cell: Cell, algos: list[str]) -> list[str]:
    if cell.algos is None:
        return algos
    return [a for a in algos if a in cell.algos or a not in MAIN_ALGOS]


def config_data(cell: Cell) -> dict:
    return load_config_file(cell.base)


@dataclass
class Timing:
    collect: float = 0.0
    collect_steps: int = 0
    episodes: int = 0
    update: float = 0.0
    updates: int = 0
    evaluate: float = 0.0
    evals: int = 0
    checkpoint: float = 0.0
    checkpoints: int = 0
    wall: float = 0.0


def timed(obj, name: str, timing: Timing, kind: str, count=lambda result: 1):
    """Replace ``obj.name`` by a wrapper adding its seconds (and ``count(result)``) to ``timing``."""
    inner = getattr(obj, name)

    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        result = inner(*args, **kwargs)
        setattr(timing, kind, getattr(timing, kind) + time.perf_counter() - start)
        return result

    setattr(obj, name, wrapper)


def measure(cell: Cell, algo: str, steps_scale: float, tmp: Path):
    """A short training of ``cell`` with ``algo``: (resolved full-budget config, Timing)."""
    data = deep_merge(config_data(cell), parse_overrides([*cell.overrides, f"algo={algo}", "seed=0"]))
    full = resolve_config(data)
    t = full.train
    steps = max(int(cell.short_steps * steps_scale), 1)
    short = deep_merge(data, {"env_steps": steps, "train": {
        "progress": False, "env_workers": 0, "physics_threads": 1, "torch_threads": 1, "logger": "csv",
        "learning_starts": min(t.learning_starts, t.n_envs), "eval_interval": 10**9, "checkpoint_interval": 10**9,
        "record_every": 0}})
    cfg = resolve_config(short)
    trainer = Trainer(cfg, RunDir.create(tmp / f"{cell.label.replace(' ', '_')}__{algo}", tmp))
    timing = Timing()
    in_eval = [False]
    run = trainer.runner.run

    def collect(learner, epsilon, seeds, generator):
        start = time.perf_counter()
        out = run(learner, epsilon, seeds, generator)
        if not in_eval[0]:
            timing.collect += time.perf_counter() - start
            timing.collect_steps += sum(s.steps for s in out[1])
            timing.episodes += len(out[1])
        return out

    trainer.runner.run = collect
    evaluate = trainer.evaluate

    def evaluate_timed(*a, **k):
        in_eval[0] = True
        start = time.perf_counter()
        try:
            return evaluate(*a, **k)
        finally:
            timing.evaluate += time.perf_counter() - start
            timing.evals += 1
            in_eval[0] = False

    trainer.evaluate = evaluate_timed
    timed(trainer.buffer, "sample", timing, "update")
    update = trainer.learner.update

    def update_timed(batch):
        start = time.perf_counter()
        out = update(batch)
        timing.update += time.perf_counter() - start
        timing.updates += 1
        return out

    trainer.learner.update = update_timed
    save = trainer.save_checkpoint

    def save_timed():
        start = time.perf_counter()
        save()
        timing.checkpoint += time.perf_counter() - start
        timing.checkpoints += 1

    trainer.save_checkpoint = save_timed
    start = time.perf_counter()
    trainer.train()
    timing.wall = time.perf_counter() - start
    return full, timing, trainer


#: main's baselines act with the same agent network (a GRU per agent, greedy over its Q): one
#: measured collection (QMIX's) stands for them all; AVGM acts otherwise and is measured itself
SAME_ACTING = ("qmix", "vdn", "iql", "ow_qmix", "cw_qmix", "qplex")


def measure_updates(trainer: Trainer, cell: Cell, algo: str, count: int):
    """``algo``'s learner updated ``count`` times on batches of ``trainer``'s buffer: (full config, Timing
    with the update fields; the rest is the trainer's)."""
    from avgm_arms.learners import learner_class

    data = deep_merge(config_data(cell), parse_overrides([*cell.overrides, f"algo={algo}", "seed=0"]))
    full = resolve_config(data)
    cfg = resolve_config(deep_merge(trainer.cfg.model_dump(exclude={"provenance"}), {
        "algo": algo, **{k: v for k, v in data.items() if k in ("avgm", "wqmix", "qplex")}}))
    torch.manual_seed(0)
    learner = learner_class(algo)(trainer.info, cfg)
    timing = Timing()
    for _ in range(count):
        start = time.perf_counter()
        learner.update(trainer.buffer.sample(cfg.train.batch_size, trainer.rng))
        timing.update += time.perf_counter() - start
        timing.updates += 1
    return full, timing


def extrapolate(full, timing: Timing, length: float) -> tuple[float, float]:
    """(updates, core-seconds) of a run at the full budget with mean episode length ``length``."""
    t, budget = full.train, full.env_steps
    updates = t.updates_per_collect * budget / (t.n_envs * length)
    seconds = (timing.collect / max(timing.collect_steps, 1) * budget
               + timing.update / max(timing.updates, 1) * updates
               + timing.evaluate / max(timing.evals, 1) * budget / t.eval_interval
               + timing.checkpoint / max(timing.checkpoints, 1) * budget / t.checkpoint_interval)
    return updates, seconds


def git(*args: str) -> str:
    out = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)
    return out.stdout.strip()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=list(ALGOS), help=f"default: {' '.join(ALGOS)}")
    parser.add_argument("--families", default=",".join(FAMILIES), help=f"comma-separated: {', '.join(FAMILIES)}")
    parser.add_argument("--steps-scale", type=float, default=1.0, help="scale every short run's env steps")
    parser.add_argument("--out", default=None, help="write the Markdown here (default: print only)")
    args = parser.parse_args(argv)
    bad = [a for a in args.algos if a not in ALGOS]
    families = [f.strip() for f in args.families.split(",") if f.strip()]
    if bad or any(f not in FAMILIES for f in families) or not args.steps_scale > 0:
        what = f"--algos: unknown '{bad[0]}'; valid: {', '.join(ALGOS)}" if bad else \
            "--steps-scale: expected a positive number" if not args.steps_scale > 0 else \
            f"--families: valid: {', '.join(FAMILIES)}"
        print(f"cost_table: error: {what}", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    load_start = os.getloadavg()
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    t0 = time.time()
    rows, total_lo, total_hi = [], 0.0, 0.0
    per_family: dict[str, list[float]] = {}
    per_algo: dict[str, list[float]] = {}
    items: list[tuple[float, str, float]] = []  # (core-min high, what, core-min low)
    with tempfile.TemporaryDirectory(prefix="cost_table_") as tmp:
        for fam in families:
            for cell in FAMILIES[fam]:
                algos = algos_of(cell, args.algos)
                shared = None  # QMIX's measurement: the collection of every SAME_ACTING algorithm
                for algo in sorted(algos, key=lambda a: a != "qmix"):
                    if shared is not None and algo in SAME_ACTING:
                        full, upd = measure_updates(shared[2], cell, algo, shared[1].updates)
                        tm = Timing(**{**vars(shared[1]), "update": upd.update, "updates": upd.updates})
                        how = "qmix's collection, own updates"
                    else:
                        full, tm, trainer = measure(cell, algo, args.steps_scale, Path(tmp))
                        if algo == "qmix":
                            shared = (full, tm, trainer)
                        how = "measured"
                    length = tm.collect_steps / max(tm.episodes, 1)
                    u_lo, s_lo = extrapolate(full, tm, length)
                    u_hi, s_hi = extrapolate(full, tm, cell.min_len) if cell.min_len else (u_lo, s_lo)
                    runs = cell.cells * SEEDS
                    total_lo += s_lo * runs / 60
                    total_hi += s_hi * runs / 60
                    fam_tot = per_family.setdefault(cell.family, [0.0, 0.0, 0])
                    fam_tot[0] += s_lo * runs / 60
                    fam_tot[1] += s_hi * runs / 60
                    fam_tot[2] += runs
                    by_algo = per_algo.setdefault(algo, [0.0, 0.0, 0])
                    by_algo[0] += s_lo * runs / 60
                    by_algo[1] += s_hi * runs / 60
                    by_algo[2] += runs
                    items.append((s_hi * runs / 60, f"{cell.family} {cell.label} {algo}", s_lo * runs / 60))
                    t = full.train
                    rows.append(
                        f"| {cell.family} | {cell.label} | {algo} | {full.env_steps / 1000:g}k | "
                        f"{t.updates_per_collect} / {t.n_envs} ep | {tm.collect_steps} | "
                        f"{1000 * tm.collect / max(tm.collect_steps, 1):.2f} | {length:.1f} | {tm.updates} | "
                        f"{1000 * tm.update / max(tm.updates, 1):.1f} | {tm.evaluate / max(tm.evals, 1):.1f} | {how} | "
                        f"{u_lo:,.0f}" + (f"-{u_hi:,.0f}" if cell.min_len else "") + " | "
                        f"{s_lo / 60:.1f}" + (f"-{s_hi / 60:.1f}" if cell.min_len else "") + " | "
                        f"{runs} | {s_lo * runs / 60:.0f}" + (f"-{s_hi * runs / 60:.0f}" if cell.min_len else "")
                        + f" | {reference(cell.label, algo)} |")
                    print(rows[-1], flush=True)
    elapsed = time.time() - t0
    commit = git("rev-parse", "--short=10", "HEAD")
    dirty = " (uncommitted changes)" if git("status", "--porcelain", "--untracked-files=no") else ""
    command = "OMP_NUM_THREADS=1 nice python tools/cost_table.py " + shlex.join(argv if argv is not None else sys.argv[1:])
    text = [
        f"# The cost of the cells of {', '.join(families)} (core-minutes per run at the cell's budget)",
        "",
        f"Command: `{command}`; {started}; commit {commit}{dirty}; machine: {platform.machine()} "
        f"{os.cpu_count()}-core VM, shared with other workers (load average at the start "
        f"{load_start[0]:.2f} / {load_start[1]:.2f} / {load_start[2]:.2f}, at the end "
        + " / ".join(f"{x:.2f}" for x in os.getloadavg()) + f"; `uptime` at the end: {git_uptime()}); "
        f"torch {torch.__version__}, 1 thread, envs in the process on 1 physics thread: one core per run; "
        f"measurement wall time {elapsed / 60:.1f} min.",
        "",
        "Method (tools/cost_table.py's docstring): the real training loop for a few hundred to a couple of "
        "thousand env steps, its parts timed; per run at the budget B: collect s/step x B + update s x U + "
        "eval s x B / eval_interval + checkpoint s x B / checkpoint_interval, U = updates_per_collect x B / "
        "(n_envs x L). Co-lift's L falls from the short run's (a random team: long episodes) to 2 macro-steps "
        "as a team learns, so co-lift rows give U and the cost as low-high (L = short run's, L = 2); the "
        "matrix games (L = 1) and grid tasks (L = max_steps) have one value. A shared, loaded VM: a run on "
        "an idle core is faster; read the figures as an upper estimate of one core's time. "
        "\"qmix's collection, own updates\": main's baselines act with QMIX's agent network, so their "
        "collection and evaluation are QMIX's measurement and only their updates (as many, on batches of "
        "QMIX's buffer) are timed; AVGM (and an algorithm not on main) is measured itself. The "
        "checkpoint is timed with the short run's buffer (smaller than a full one).",
        "",
        "| family | cell measured | algo | budget | updates per collect | short run env steps | "
        "collect ms / env step | episode length (short run) | short run updates | ms / update | s / eval | "
        "timed | updates at budget | core-min per run | runs (cells x 3 seeds) | core-min, these runs | "
        "full runs in results/: wall, episodes (runs), medians |",
        "|---|---|---|---:|---|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---|",
        *rows,
        "",
        "What each measured cell stands for (same physics and schedule; the cost is taken as equal):",
        "",
        *(f"- {c.family}, {c.label} (`{c.base}`" + (f", {' '.join(c.overrides)}" if c.overrides else "") + f"): {c.stands_for}; {c.cells} cell(s)"
          for f in families for c in FAMILIES[f]),
        "",
        "Totals (core-minutes; co-lift low-high):",
        "",
        *(f"- {fam}: {lo:,.0f}" + (f"-{hi:,.0f}" if hi != lo else "") + f" core-min over {n} runs "
          f"({lo / 60:,.1f}" + (f"-{hi / 60:,.1f}" if hi != lo else "") + " core-hours)"
          for fam, (lo, hi, n) in per_family.items()),
        f"- all: {total_lo:,.0f}-{total_hi:,.0f} core-min = {total_lo / 60:,.1f}-{total_hi / 60:,.1f} core-hours; "
        f"on this 2-core VM (no other load) {total_lo / 120:,.1f}-{total_hi / 120:,.1f} hours of wall time.",
        "",
        "By algorithm, every family (core-min, low-high):",
        "",
        *(f"- {a}: {lo:,.0f}" + (f"-{hi:,.0f}" if hi != lo else "") + f" over {n} runs"
          for a, (lo, hi, n) in sorted(per_algo.items(), key=lambda kv: -kv[1][1])),
        "",
        "The ten largest items (cell x algorithm, all its runs; core-min, low-high):",
        "",
        *(f"- {what}: {lo:,.0f}" + (f"-{hi:,.0f}" if hi != lo else "") for hi, what, lo in sorted(items, reverse=True)[:10]),
        "",
    ]
    out = "\n".join(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        tmp_path = Path(args.out).with_name(Path(args.out).name + ".tmp")
        tmp_path.write_text(out)
        tmp_path.replace(args.out)
    print(out)
    return 0


def git_uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


if __name__ == "__main__":
    sys.exit(main())
