"""Zero-shot transfer table: trained runs evaluated greedily on other envs (agent counts).

    .venv/bin/python tools/transfer_table.py --runs results/colift_avgm_v3/3arms/runs/avgm__* \\
        --envs "" "env.n_arms=4" "env.n_arms=5" "env.n_arms=4 env.min_lifters=3" \\
        --episodes 32 --md results/transfer/colift_3arms.md

Each cell is ``avgm-arms eval RUN --episodes E OVERRIDES`` (greedy, the run's fixed evaluation seeds):
success rate and return per agent, one row per run and env, then the mean over runs per env.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from avgm_arms.train import evaluate_dir  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", nargs="+", required=True, type=Path)
    p.add_argument("--envs", nargs="+", default=[""], help='override sets, e.g. "env.n_arms=4" ("" = as trained)')
    p.add_argument("--episodes", type=int, default=32)
    p.add_argument("--md", type=Path, help="write the table here (default: print)")
    args = p.parse_args(argv)
    lines = ["| run | trained on | evaluated on | success | return per agent |", "|---|---|---|---|---|"]
    per_env: dict[str, list[tuple[float, float]]] = {}
    for run in args.runs:
        for spec in args.envs:
            ov = shlex.split(spec)
            ev = evaluate_dir(run, args.episodes, ov)
            trained = _trained(run)
            label = spec or "as trained"
            per_env.setdefault(label, []).append((ev["success_rate"], ev["return_per_agent"]))
            lines.append(f"| {run} | {trained} | {label} ({ev['n_agents']} agents) | {ev['success_rate']:.2f} | "
                         f"{ev['return_per_agent']:.3f} |")
            print(lines[-1], flush=True)
    lines += ["", "| evaluated on | runs | success (mean) | per run | return per agent (mean) |", "|---|---|---|---|---|"]
    for label, vals in per_env.items():
        s, r = np.array(vals).T
        lines.append(f"| {label} | {len(vals)} | {s.mean():.2f} | {', '.join(f'{x:.2f}' for x in s)} | {r.mean():.3f} |")
    text = "\n".join(lines) + "\n"
    if args.md:
        args.md.parent.mkdir(parents=True, exist_ok=True)
        args.md.write_text(text)
    print(text)
    return 0


def _trained(run: Path) -> str:
    import yaml

    env = yaml.safe_load((run / "config.yaml").read_text())["env"]
    n = env.get("n_arms", env.get("n_agents"))
    k = env.get("min_lifters", env.get("min_cooperators"))
    return f"{env['task']} N={n} k={k}"


if __name__ == "__main__":
    sys.exit(main())
