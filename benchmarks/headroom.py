"""Headroom: how much better than ``queue_aware`` any allocation could do, measured by the rollout planner.

For each regime and seed, ``queue_aware`` and ``rollout`` (``policies/rollout.py``: every epoch, each
candidate decision simulated on a copy of the model under ``queue_aware``) run the same cycle. The gain
``(T_queue_aware - T_rollout) / T_queue_aware`` on the energy-neutral makespan is the measured headroom,
reported with a paired 95 % t interval over the seeds, beside the plain makespan, the lower bound and the
planner's decision time. The regimes (issue 24): the paper scenario, a dense fleet (30 robots on the paper
layout), a larger warehouse (60 robots, 12 x 14 blocks, 10 stations) and Poisson arrivals with due
times and breakdowns; and the paper scenario with charging as a decision (``paper_charging``: the planner
may also send its lowest-battery free robot to "charge now" to 50, 80 or 95 %), and the same on top of
the best fixed charging rule (``best_rule_charging``: charge below 30 % to 80 %, both policies).

Run: ``.venv/bin/python benchmarks/headroom.py --regimes paper,dense --seeds 700-704 --out
runs/headroom.json`` (the results are appended run by run: an interrupted run keeps what it measured, and
``--resume`` skips what the file holds). ``--table`` prints the markdown table of a results file.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from rmfs_agents.experiments.compare_stats import t_interval
from rmfs_agents.model import RMFSModel

#: The regimes: overrides, and the planner's settings there (a horizon where full rollouts cost hours).
REGIMES: dict[str, dict[str, Any]] = {
    "paper": {"overrides": {}, "planner": {}},
    # charging as a decision (issue 24, item 3): the planner may also send a robot to "charge now to T"
    "paper_charging": {"overrides": {"energy.charge_options_pct": [50.0, 80.0, 95.0]}, "planner": {}},
    # ... on top of the best fixed rule of every heuristic on validation seeds (docs/results.md, "Charging")
    "best_rule_charging": {
        "overrides": {
            "energy.threshold_pct": 30.0,
            "energy.charge_target_pct": 80.0,
            "energy.charge_options_pct": [50.0, 80.0, 95.0],
        },
        "planner": {},
    },
    "dense": {"overrides": {"n_robots": 30}, "planner": {}},
    "large": {
        "overrides": {"n_robots": 60, "n_tasks": 360, "block_rows": 12, "block_cols": 14, "n_stations": 10},
        "planner": {"horizon_s": 300.0},
    },
    "poisson_faults": {
        "overrides": {
            "orders.arrival": "poisson",
            "orders.arrival_rate_per_h": 300.0,
            "orders.due_s": 1200.0,
            "faults.robot_rate_per_h": 1.0,
            "faults.robot_repair_s": 120.0,
        },
        "planner": {},
    },
}


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out.extend(range(int(lo), int(hi or lo) + 1))
    return out


def run_one(regime: str, seed: int, policy: str) -> dict[str, Any]:
    """One cycle of ``policy`` on ``regime`` with ``seed``: its KPIs and wall time."""
    spec = REGIMES[regime]
    kwargs = {"policy_kwargs": spec["planner"]} if policy == "rollout" else {}
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        model = RMFSModel(policy=policy, seed=seed, **spec["overrides"], **kwargs)
        s = model.run()
    row = {
        "regime": regime,
        "seed": seed,
        "policy": policy,
        "complete": s["complete"],
        "makespan_s": s["makespan_s"],
        "energy_neutral_makespan_s": s["energy_neutral_makespan_s"],
        "energy_borrowed_pct": s["energy_borrowed_pct"],
        "bound_s": s.get("lower_bound_s"),
        "decision_ms_per_epoch": s["decision_ms_per_epoch"],
        "decision_epochs": s["decision_epochs"],
        "wall_s": round(time.perf_counter() - t0, 2),
    }
    if policy == "rollout":
        row["changed_epochs"] = model.policy.changed
        row["simulated"] = model.policy.simulated
    return row


def table(rows: list[dict[str, Any]]) -> str:
    """The markdown table of the paired gains per regime."""
    out = [
        "| regime | seeds | queue_aware T_en (s) | rollout T_en (s) | gain T_en (95 % CI) "
        "| gain plain makespan (95 % CI) | bound (s) | rollout ms / epoch | queue_aware ms / epoch |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    by = {(r["regime"], r["seed"], r["policy"]): r for r in rows}
    for regime in REGIMES:
        seeds = sorted(
            s for (g, s, p) in by if g == regime and p == "rollout" and (g, s, "queue_aware") in by
        )
        pairs = [(by[(regime, s, "queue_aware")], by[(regime, s, "rollout")]) for s in seeds]
        pairs = [(b, r) for b, r in pairs if b["complete"] and r["complete"]]
        if not pairs:
            continue

        def gain(key: str, pairs: list = pairs) -> str:
            m, h = t_interval([100 * (b[key] - r[key]) / b[key] for b, r in pairs])
            return f"{m:+.2f} % +- {h:.2f}" if h == h else f"{m:+.2f} %"

        def mean(side: int, key: str, pairs: list = pairs) -> float:
            return float(np.mean([p[side][key] for p in pairs]))

        out.append(
            f"| {regime} | {len(pairs)} | {mean(0, 'energy_neutral_makespan_s'):.0f} | "
            f"{mean(1, 'energy_neutral_makespan_s'):.0f} | "
            f"{gain('energy_neutral_makespan_s')} | {gain('makespan_s')} | "
            f"{np.mean([b['bound_s'] or np.nan for b, _ in pairs]):.0f} | "
            f"{np.mean([r['decision_ms_per_epoch'] for _, r in pairs]):.0f} | "
            f"{np.mean([b['decision_ms_per_epoch'] for b, _ in pairs]):.2f} |"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--regimes", default=",".join(REGIMES))
    parser.add_argument("--seeds", default="700-704", help="seeds: 700-704 or 700,701")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--resume", action="store_true")
    parser.add_argument("--table", action="store_true", help="print the table of --out and stop")
    args = parser.parse_args(argv)
    rows: list[dict[str, Any]] = []
    if args.out.exists() and (args.resume or args.table):
        rows = [json.loads(line) for line in args.out.read_text().splitlines() if line.strip()]
    if args.table:
        print(table(rows))
        return 0
    done = {(r["regime"], r["seed"], r["policy"]) for r in rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.open("a" if args.resume else "w") as fh:
        for regime in args.regimes.split(","):
            for seed in _seeds(args.seeds):
                for policy in ("queue_aware", "rollout"):
                    if (regime, seed, policy) in done:
                        continue
                    row = run_one(regime, seed, policy)
                    rows.append(row)
                    fh.write(json.dumps(row) + "\n")
                    fh.flush()
                    print(json.dumps(row), flush=True)
    print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
