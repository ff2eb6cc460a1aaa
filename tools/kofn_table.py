"""Combine the k-of-N matrix-game sweeps (``tools/train_sweep.py`` outputs under one folder) into one
table of greedy success per algorithm and game, every seed shown, and a bar chart.

    .venv/bin/python tools/kofn_table.py results/matrix_kofn --md results/matrix_kofn/table.md \\
        --png results/matrix_kofn/success.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import yaml

#: run folders ``runs/ALGO__SEED``; ``avgm-paper-encoder``: AVGM with avgm.encoder_pool=softmax
#: avgm.encoder_output=categorical (the paper's encoder)
ALGOS = ("avgm", "avgm-paper-encoder", "vdn", "qmix", "ow_qmix", "qplex")


def game_label(sweep: Path) -> str:
    """'N = 3, k = 2, 6 actions' from any run's resolved config."""
    cfg = yaml.safe_load(next(sweep.glob("runs/*/config.yaml")).read_text())["env"]
    k = cfg.get("min_cooperators") or cfg["n_agents"]
    return f"N={cfg['n_agents']}, k={k}, A={cfg['n_actions']}, P={cfg['penalty']:g}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root")
    ap.add_argument("--md", required=True)
    ap.add_argument("--png", required=True)
    args = ap.parse_args()
    sweeps = sorted(p for p in Path(args.root).iterdir() if (p / "runs").is_dir() and any(p.glob("runs/*/summary.json")))
    labels = [game_label(s) for s in sweeps]
    success: dict[str, list[list[float]]] = {a: [] for a in ALGOS}
    for s in sweeps:
        for a in ALGOS:
            runs = sorted(s.glob(f"runs/{a}__*/summary.json"))
            success[a].append([json.loads(r.read_text())["success_rate"] for r in runs])
    head = "| algorithm | " + " | ".join(f"{s.name} ({lab})" for s, lab in zip(sweeps, labels)) + " |"
    lines = ["Greedy success rate after training, mean (every seed); 8 evaluation episodes per run.", "",
             head, "|---|" + "---|" * len(sweeps)]
    for a in ALGOS:
        cells = [f"{np.mean(v):.2f} ({', '.join(f'{x:.2f}' for x in v)})" if v else "" for v in success[a]]
        lines.append(f"| {a} | " + " | ".join(cells) + " |")
    Path(args.md).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    fig, ax = plt.subplots(figsize=(2.2 * len(sweeps) + 2, 3.6))
    width = 0.8 / len(ALGOS)
    for i, a in enumerate(ALGOS):
        x = np.arange(len(sweeps)) + (i - (len(ALGOS) - 1) / 2) * width
        means = [np.mean(v) if v else np.nan for v in success[a]]
        ax.bar(x, means, width, label=a)
        for xi, v in zip(x, success[a]):
            ax.scatter([xi] * len(v), v, color="k", s=8, zorder=3)
    ax.set_xticks(range(len(sweeps)), [lab.replace(", P", "\nP") for lab in labels], fontsize=8)
    ax.set_ylabel("greedy success (dots: seeds)")
    ax.set_ylim(-0.05, 1.05)
    ax.legend(fontsize=7, ncol=len(ALGOS), loc="upper center", bbox_to_anchor=(0.5, 1.15))
    fig.tight_layout()
    fig.savefig(args.png, dpi=110)


if __name__ == "__main__":
    main()
