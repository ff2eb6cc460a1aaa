"""The paper's Eq. 5, measured: success over R/P and the number of lazy actions on the matrix games,
a heat map per algorithm with the derived failure region hatched, and a table of where they agree.

    python tools/eq5_map.py SWEEP_DIR_OR_CSV... --out results/landscape/eq5 [--png F] [--metric eval_success_rate]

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
import math
import sys
from pathlib import Path

from avgm_arms.compare import Run, group, heatmap_cells, load_sources, plot_heatmap, write_tidy
from avgm_arms.envs.matrix import eq5_boundary

RATIO, LAZY = "R/P", "lazy actions (A - 1)"
SOLVED = 0.5  # IQM success at or above this counts as solved


def game_of(run: Run) -> tuple[int, int]:
    n = int(run.key("env.n_agents"))
    k = run.key("env.min_cooperators")
    return n, int(k) if k else n


def predicted_failure(run: Run) -> bool:
    """Eq. 5 at uniform exploration: R/P below the bound for this game and action count."""
    n, k = game_of(run)
    a = int(run.key("env.n_actions"))
    return float(run.key("env.reward")) / float(run.key("env.penalty")) < eq5_boundary(n, k, (a - 1) / a)


NEEDED = ("env.task", "env.n_agents", "env.min_cooperators", "env.n_actions", "env.reward", "env.penalty")


def annotate(runs: list[Run], config: str | None = None) -> list[Run]:
    """Give each run its R/P and lazy-action count as keys (the heat map's axes). A tidy table keeps only
    the keys that vary among its runs: the others come from ``config``, the config the sweep ran."""
    base = {}
    if config is not None:
        from avgm_arms.compare import key_texts
        from avgm_arms.run import load_config

        base = key_texts(load_config(config, []).model_dump(mode="json"))
    for r in runs:
        for key in NEEDED:
            if key not in r.keys:
                if key not in base:
                    raise SystemExit(f"eq5_map: the runs do not say {key}; name the config they ran with --config")
                r.keys[key] = base[key]
        if r.key("env.task") != "matrix":
            raise SystemExit(f"eq5_map: run {r.key('run')} is not a matrix game (env.task={r.key('env.task')})")
        penalty = float(r.key("env.penalty"))
        r.keys[RATIO] = f"{float(r.key('env.reward')) / penalty:g}" if penalty > 0 else "inf"
        r.keys[LAZY] = str(int(r.key("env.n_actions")) - 1)
    return runs


def report(runs: list[Run], metric: str, png: Path) -> str:
    """The agreement table and the cells, and one figure: a heat map per game and algorithm."""
    lines = ["| game (N, k) | algorithm | cells | agree with Eq. 5 | solved where predicted to fail | "
             "failed where predicted to solve |", "|---|---|---:|---:|---|---|"]
    cells = ["", "| game (N, k) | algorithm | lazy actions | R/P | bound | predicted | runs | IQM success |",
             "|---|---|---:|---:|---:|---|---:|---:|"]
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
                    a = int(yv) + 1
                    bound = eq5_boundary(n, k, (a - 1) / a)
                    fail = float(xv) < bound
                    solved = grid[j, i] >= SOLVED
                    total += 1
                    agree += solved != fail
                    if fail and solved:
                        against_fail.append(f"R/P={xv}, {yv} lazy")
                    if not fail and not solved:
                        against_solve.append(f"R/P={xv}, {yv} lazy")
                    cells.append(f"| ({n}, {k}) | {algo} | {yv} | {xv} | {bound:g} | {'fail' if fail else 'solve'} | "
                                 f"{count[j, i]} | {grid[j, i]:.2f} |")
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
    ap.add_argument("--config", default=None, help="the config the runs were swept from (a tidy table leaves out "
                    "the keys its runs share), e.g. matrix")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = annotate(load_sources(args.sources), args.config)
    if not runs:
        print("eq5_map: no runs in the sources", file=sys.stderr)
        return 2
    text = (f"# Eq. 5 measured ({len(runs)} runs; metric: final {args.metric}, IQM over seeds; solved: IQM >= "
            f"{SOLVED})\n\nCommand: `python tools/eq5_map.py {' '.join(args.sources)} --out {args.out}"
            + (f" --png {args.png}" if args.png else "") + (f" --config {args.config}" if args.config else "")
            + "`\n\n"
            + report(runs, args.metric, Path(args.png) if args.png else out / "eq5.png"))
    (out / "table.md").write_text(text)
    if not any(Path(s).suffix == ".csv" for s in args.sources):
        write_tidy(out / "runs.csv", runs)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
