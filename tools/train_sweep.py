"""Replaced by ``avgm-arms sweep`` (avgm_arms/sweep.py: the runs as Ray tasks, the same OUT/runs/ALGO__SEED
layout, OUT/table.md and OUT/curves.png). Kept so the commands in older result notes still run:

    .venv/bin/python tools/train_sweep.py CONFIG --algos ... --seeds ... [--jobs N] --out OUT [key=value ...]
"""

import sys

from avgm_arms.cli import main

if __name__ == "__main__":
    sys.exit(main(["sweep", *sys.argv[1:]]))
