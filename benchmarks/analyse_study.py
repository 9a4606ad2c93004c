"""Summarise a training study (``bench_training.py study``): episodes to convergence by several criteria.

The issue's criterion is on total revenue: the first episode after which the moving average stays within
5 % of its final value. In this MDP every task is executed whatever the policy, so revenue hardly moves;
the same criterion on the makespan and on the loss is reported beside it.

Run: ``.venv/bin/python benchmarks/analyse_study.py runs/study300 [--window 100]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from bench_training import VARIANTS, convergence_episode


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("study", type=Path)
    p.add_argument("--window", type=int, default=100)
    args = p.parse_args()
    print(
        "| variant | seed | episodes | revenue | makespan | loss | mean makespan, last window (s) | "
        "conflicts/episode, last window |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for variant in VARIANTS:
        for run in sorted(args.study.glob(f"{variant}_s*")):
            rows = np.genfromtxt(run / "history.csv", delimiter=",", names=True)
            n = len(rows)
            w = min(args.window, max(1, n // 3))
            loss = np.nan_to_num(rows["mean_loss"], nan=float(np.nanmax(rows["mean_loss"])))
            conv = [convergence_episode(rows[c], w) for c in ("total_revenue", "makespan_s")]
            conv.append(convergence_episode(loss, w))
            cells = ["-" if c is None else str(c) for c in conv]
            print(
                f"| {variant} | {run.name.split('_s')[-1]} | {n} | {' | '.join(cells)} | "
                f"{rows['makespan_s'][-w:].mean():.0f} | {rows['conflicts'][-w:].mean():.1f} |"
            )


if __name__ == "__main__":
    main()
