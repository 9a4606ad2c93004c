"""Behaviour fingerprint: every policy on a handful of scenarios, the robot-position trace and the KPIs.

Used to prove that a refactoring changes nothing run by run: run it on two commits and compare the JSON::

    .venv/bin/python benchmarks/behaviour_trace.py --out /tmp/before.json
    # ... change the code ...
    .venv/bin/python benchmarks/behaviour_trace.py --out /tmp/after.json --compare /tmp/before.json

It imports only the public names (``rmfs_agents.RMFSModel``, ``policies.base.registered_policies``), so the
same script runs on both sides of a move of modules.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

#: name -> flat overrides. Faults, low batteries, opportunistic charging, a pruned larger fleet.
SCENARIOS: dict[str, dict] = {
    "paper": {"n_tasks": 40},
    "faults": {
        "n_tasks": 40,
        "faults.robot_rate_per_h": 3,
        "faults.robot_repair_s": 90,
        "faults.station_closures": [{"station": 1, "start_s": 100, "duration_s": 300}],
        "faults.charger_outages": [{"charger": 0, "start_s": 0, "duration_s": 400}],
    },
    "low_battery": {
        "n_tasks": 40,
        "energy.initial_min_pct": 16,
        "energy.initial_max_pct": 30,
        "energy.threshold_pct": 15,
    },
    "opportunistic": {"n_tasks": 30, "energy.charging": "opportunistic"},
    "dense_pruned": {"n_tasks": 60, "n_robots": 30, "max_candidates_per_robot": 4},
}

#: Summary keys that measure wall-clock time, not behaviour.
WALL_CLOCK = frozenset({"wall_s", "decision_ms_per_epoch"})


def fingerprint(policy: str, overrides: dict, seed: int) -> dict:
    """Run one cycle and return its KPI summary and a hash of every tick's robot positions."""
    from rmfs_agents import RMFSModel

    model = RMFSModel(policy=policy, seed=seed, **overrides)
    digest = hashlib.sha256()
    guard = 0
    while model.running and guard < 20000:
        model.step()
        guard += 1
        digest.update(np.asarray(model.info.pos, dtype=np.int64).tobytes())
        digest.update(np.asarray(model.info.battery, dtype=np.float64).tobytes())
    summary = model.summary()
    model.close()
    keep = {
        k: v
        for k, v in summary.items()
        if isinstance(v, (int, float, str, bool, type(None))) and k not in WALL_CLOCK
    }
    return {"ticks": guard, "trace": digest.hexdigest()[:16], "summary": keep}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--compare", type=Path)
    parser.add_argument("--policies", default="")
    args = parser.parse_args(argv)
    from policies.base import registered_policies

    policies = args.policies.split(",") if args.policies else registered_policies(planners=False)
    result = {}
    for scen, overrides in SCENARIOS.items():
        for policy in policies:
            key = f"{scen}/{policy}"
            try:
                result[key] = fingerprint(policy, overrides, seed=3)
            except Exception as exc:  # noqa: BLE001 - a policy that fails is part of the fingerprint
                result[key] = {"error": f"{type(exc).__name__}: {exc}"}
            print(key, result[key].get("trace", result[key].get("error")), flush=True)
    args.out.write_text(json.dumps(result, indent=1, sort_keys=True))
    if args.compare:
        before = json.loads(args.compare.read_text())
        diff = [k for k in sorted(set(before) | set(result)) if before.get(k) != result.get(k)]
        for k in diff:
            print("DIFFERS:", k, before.get(k), "->", result.get(k))
        print(f"{len(result) - len(diff)} of {len(set(before) | set(result))} identical")
        return 1 if diff else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
