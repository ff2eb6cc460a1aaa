"""The paper's Eq. 5, measured: success over R/P and the number of lazy actions on the matrix games,
a heat map per algorithm with the derived failure region hatched, and a table of where they agree.

    python tools/eq5_map.py SWEEP_DIR_OR_CSV... --out results/landscape/eq5 [--png F] [--metric eval_success_rate]
        [--config NAME [--set KEY=VALUE ...]]

The sweeps vary ``env.penalty`` (R/P = env.reward / env.penalty) and ``env.n_actions`` (A - 1 lazy
actions, so p_l = (A - 1) / A under uniform exploration) on one or more matrix games, e.g.

    avgm-arms sweep matrix --grid env.penalty=4,2,1,0.5,0.25,0.125 --grid env.n_actions=2,3,5,9 \\
        --algos vdn qmix ow_qmix avgm --seeds 0 1 2 --out results/landscape/eq5/matrix

The derived region is :func:`avgm_arms.envs.matrix.eq5_boundary` at uniform exploration: Q_i(tau_i, a_i)
prefers a lazy action when R/P is below it. A cell "agrees" when the measured IQM success is below 0.5
exactly where the region predicts failure. The prediction is about methods whose policy is Q_i (VDN,
QMIX); it is drawn on every algorithm's map so that the ones built to escape it can be read against it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from avgm_arms.compare import Run, group, heatmap_cells, key_texts, load_sources, plot_heatmap, write_tidy
from avgm_arms.config import ConfigError
from avgm_arms.envs.matrix import eq5_boundary

RATIO, LAZY = "R/P", "lazy actions (A - 1)"
SOLVED = 0.5  # IQM success at or above this counts as solved
TIE = 1e-9  # R/P within this of the bound is on it (Eq. 7's difference is 0: not predicted to fail)
NEEDED = ("env.task", "env.n_agents", "env.min_cooperators", "env.n_actions", "env.reward", "env.penalty")


def game_of(run: Run) -> tuple[int, int]:
    n = int(run.key("env.n_agents"))
    k = run.key("env.min_cooperators")
    return n, int(k) if k else n


def prediction(run: Run) -> tuple[float, float, bool]:
    """(R/P, Eq. 5's bound at uniform exploration, predicted to fail) for a run's game; P = 0: R/P = inf."""
    n, k = game_of(run)
    a = int(run.key("env.n_actions"))
    reward, penalty = float(run.key("env.reward")), float(run.key("env.penalty"))
    ratio = reward / penalty if penalty > 0 else float("inf")
    bound = eq5_boundary(n, k, (a - 1) / a)
    return ratio, bound, ratio < bound - TIE


def predicted_failure(run: Run) -> bool:
    return prediction(run)[2]


def annotate(runs: list[Run], config: str | None = None, overrides: list[str] = ()) -> tuple[list[Run], dict]:
    """Give each run its R/P and lazy-action count as keys (the heat map's axes). A tidy table keeps only
    the keys that vary among its runs: the others come from ``config`` with the sweep's ``overrides``, the
    config the runs were swept from. Returns the runs and the values filled in that way."""
    base: dict[str, str] = {}
    if config is not None:
        from avgm_arms.run import load_config

        base = key_texts(load_config(config, list(overrides)).model_dump(mode="json"))
    filled: dict[str, str] = {}
    for r in runs:
        for key in NEEDED:
            if key not in r.keys:
                if key not in base:
                    raise ConfigError(f"eq5_map: the runs do not say {key}; name the config they were swept from "
                                      "(--config NAME [--set KEY=VALUE ...])")
                r.keys[key] = filled[key] = base[key]
        if r.key("env.task") != "matrix":
            raise ConfigError(f"eq5_map: run {r.key('run')} is not a matrix game (env.task={r.key('env.task')})")
        ratio = prediction(r)[0]
        r.keys[RATIO] = f"{ratio:g}"
        r.keys[LAZY] = str(int(r.key("env.n_actions")) - 1)
    return runs, filled


def report(runs: list[Run], metric: str, png: Path) -> str:
    """The agreement table and the cells, and one figure: a heat map per game and algorithm."""
    lines = ["| game (N, k) | algorithm | cells | agree with Eq. 5 | solved where predicted to fail | "
             "failed where predicted to solve |", "|---|---|---:|---:|---|---|"]
    cells = ["", "| game (N, k) | algorithm | lazy actions | R/P | bound | predicted | runs | IQM success | per run |",
             "|---|---|---:|---:|---:|---|---:|---:|---|"]
    panels: dict[str, list[Run]] = {}
    for game_runs in group(runs, ["env.n_agents", "env.min_cooperators"]).values():
        n, k = game_of(game_runs[0])
        for algo, rs in group(game_runs, ["algo"]).items():
            panels[f"N = {n}, k = {k}: {algo}"] = rs
            xs, ys, grid, count = heatmap_cells(rs, RATIO, LAZY, metric)
            agree, against_fail, against_solve, total = 0, [], [], 0
            for j, yv in enumerate(ys):
                for i, xv in enumerate(xs):
                    if not count[j, i]:
                        continue
                    cell = [r for r in rs if r.key(RATIO) == xv and r.key(LAZY) == yv]
                    _, bound, fail = prediction(cell[0])
                    solved = grid[j, i] >= SOLVED
                    total += 1
                    agree += solved != fail
                    if fail and solved:
                        against_fail.append(f"R/P={xv}, {yv} lazy")
                    if not fail and not solved:
                        against_solve.append(f"R/P={xv}, {yv} lazy")
                    seeds = ", ".join(f"{r.final.get(metric, float('nan')):.2f}" for r in cell)
                    cells.append(f"| ({n}, {k}) | {algo} | {yv} | {xv} | {bound:g} | {'fail' if fail else 'solve'} | "
                                 f"{count[j, i]} | {grid[j, i]:.2f} | {seeds} |")
            lines.append(f"| ({n}, {k}) | {algo} | {total} | {agree} of {total} | {'; '.join(against_fail) or '-'} | "
                         f"{'; '.join(against_solve) or '-'} |")
    plot_heatmap(panels, metric, png, RATIO, LAZY, mark=predicted_failure,
                 mark_label="where Eq. 5 predicts Q_i lazy under uniform exploration",
                 title="Matrix games", x_label="R / P", y_label=LAZY)
    return "\n".join(lines + cells) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sources", nargs="+", help="sweep folders, run folders or tidy tables of matrix-game runs")
    ap.add_argument("--out", required=True, help="folder for table.md (and runs.csv from run folders)")
    ap.add_argument("--png", default=None, help="the heat maps here (default: OUT/eq5.png)")
    ap.add_argument("--metric", default="eval_success_rate")
    ap.add_argument("--config", default=None, help="the config the runs were swept from (a tidy table written before 2026-12-23 leaves out "
                    "the env keys its runs share), e.g. matrix")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="with --config: the sweep's overrides (repeatable)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    try:
        runs, filled = annotate(load_sources(args.sources), args.config, args.set)
        if not runs:
            raise ConfigError("eq5_map: the sources hold no run")
        command = (f"python tools/eq5_map.py {' '.join(args.sources)} --out {args.out}"
                   + (f" --png {args.png}" if args.png else "") + (f" --config {args.config}" if args.config else "")
                   + "".join(f" --set {kv}" for kv in args.set))
        shared = ", ".join(f"{k}={v or 'null'}" for k, v in sorted(filled.items()))
        text = (f"# Eq. 5 measured ({len(runs)} runs; metric: final {args.metric}, IQM over seeds; solved: IQM >= "
                f"{SOLVED})\n\nCommand: `{command}`\n\n"
                + (f"Keys the runs share, from the config: {shared}.\n\n" if shared else "")
                + report(runs, args.metric, Path(args.png) if args.png else out / "eq5.png"))
    except ConfigError as e:
        print(e, file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(text)
    if not any(Path(s).suffix == ".csv" for s in args.sources):
        write_tidy(out / "runs.csv", runs)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
