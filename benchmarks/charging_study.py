"""Charging rules side by side: the paper's threshold rule against opportunistic charging.

For each scenario, policy and seed, the same run is simulated twice, with ``energy.charging =
"threshold"`` and ``"opportunistic"`` (everything else equal, same seed), and the paired differences of
makespan and mean order-line cycle time are reported with 95 % t intervals.

Usage::

    python benchmarks/charging_study.py [--seeds 10] [--jobs 2] [--out runs/charging]

Writes ``runs.csv`` (one row per run) and prints a Markdown table (the one in ``docs/results.md``).
"""

from __future__ import annotations

import argparse
import csv
import itertools
import math
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from rmfs_agents import RMFSModel, build_config

#: name -> config overrides. Batch: all orders at the start (the paper); Poisson: orders arrive over
#: time, so robots idle between tasks and may charge then.
SCENARIOS: dict[str, dict[str, object]] = {
    "paper (batch, 180 tasks)": {},
    "batch, 600 tasks": {"orders.n_tasks": 600},
    "Poisson 300 orders/h, 600 tasks": {
        "orders.n_tasks": 600,
        "orders.arrival": "poisson",
        "orders.arrival_rate_per_h": 300,
    },
    "Poisson 150 orders/h, 600 tasks": {
        "orders.n_tasks": 600,
        "orders.arrival": "poisson",
        "orders.arrival_rate_per_h": 150,
    },
}
POLICIES = ("queue_aware", "market", "greedy")
MODES = ("threshold", "opportunistic")
FIELDS = ("makespan_s", "cycle_time_mean_s", "charging_events", "min_battery_pct", "complete")


def one(job: tuple[str, str, str, int]) -> dict[str, object]:
    """Run one (scenario, policy, mode, seed) and return its CSV row."""
    scenario, policy, mode, seed = job
    cfg = build_config(None, **SCENARIOS[scenario], **{"energy.charging": mode})
    s = RMFSModel(cfg, policy=policy, seed=seed).run()
    return {"scenario": scenario, "policy": policy, "mode": mode, "seed": seed} | {f: s[f] for f in FIELDS}


def paired(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Mean and 95 % t half-width of the relative difference (b - a) / a, in percent."""
    from scipy import stats

    d = (b - a) / a * 100.0
    if len(d) < 2:
        return float(d.mean()), math.nan
    return float(d.mean()), float(stats.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / math.sqrt(len(d)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", type=Path, default=Path("runs/charging"))
    args = p.parse_args()
    jobs = list(itertools.product(SCENARIOS, POLICIES, MODES, range(args.seeds)))
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(one, jobs, chunksize=4))
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "runs.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(
        "| scenario | policy | makespan, threshold (s) | makespan, opportunistic vs threshold | "
        "cycle time, opportunistic vs threshold | charging events (thr / opp) | incomplete |"
    )
    print("|---|---|---|---|---|---|---|")
    for scenario, policy in itertools.product(SCENARIOS, POLICIES):

        def col(mode: str, field: str, sc: str = scenario, po: str = policy) -> np.ndarray:
            return np.array(
                [r[field] for r in rows if (r["scenario"], r["policy"], r["mode"]) == (sc, po, mode)],
                dtype=float,
            )

        mk = [col(m, "makespan_s") for m in MODES]
        ct = [col(m, "cycle_time_mean_s") for m in MODES]
        ev = [col(m, "charging_events").mean() for m in MODES]
        bad = int(sum((col(m, "complete") == 0).sum() for m in MODES))
        dm, hm = paired(*mk)
        dc, hc = paired(*ct)
        print(
            f"| {scenario} | {policy} | {mk[0].mean():.0f} | {dm:+.1f} +- {hm:.1f} % | "
            f"{dc:+.1f} +- {hc:.1f} % | {ev[0]:.1f} / {ev[1]:.1f} | {bad} |"
        )


if __name__ == "__main__":
    main()
