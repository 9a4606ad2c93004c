"""KPIs of a run, as warehouse engineers and the paper name them.

* ``makespan_s``: time until every task of the cycle is done, shelves back home (the paper's
  "total task allocation time", Fig. 8);
* throughput in tasks/h and order lines/h; task cycle time (created -> done) mean and p95;
* robot utilisation (share of robot-time in task states) and time by state; distance; energy;
  charging events; station idle share;
* total revenue (sum of Eq. 7 over executed assignments);
* waits, replans and deadlocks; decision epochs, conflicts, wall time per decision;
* invariant violations (must be zero).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from rmfs_agents.agents.execution import BUSY_STATES, RobotState
from rmfs_agents.entities import TaskState

if TYPE_CHECKING:
    from rmfs_agents.model import RMFSModel


def compute_summary(model: RMFSModel) -> dict[str, Any]:
    """The KPI dictionary of ``model`` (JSON-serialisable)."""
    cfg = model.config
    tasks = list(model.info.tasks.values())
    done = [t for t in tasks if t.state is TaskState.DONE]
    n_lines = sum(len(t.lines) for t in done)
    makespan = max((t.done_s for t in done), default=0.0)
    hours = makespan / 3600.0 if makespan > 0 else float("nan")
    cycle = np.array([t.done_s - t.created_s for t in done]) if done else np.zeros(0)
    state_time = model.info.state_time
    total_time = float(state_time.sum())
    busy_cols = sorted(int(s) for s in BUSY_STATES)
    utilisation = float(state_time[:, busy_cols].sum() / total_time) if total_time else 0.0
    by_state = {
        RobotState(i).name.lower(): round(float(state_time[:, i].sum() / total_time), 4) if total_time else 0.0
        for i in range(state_time.shape[1])
    }
    elapsed_ticks = max(1, model.steps)
    station_idle = [1.0 - s.busy_ticks / elapsed_ticks for s in model.stations]
    picking = model.picking
    return {
        "policy": getattr(model.policy, "name", type(model.policy).__name__),
        "seed": cfg.seed,
        "n_robots": len(model.robots),
        "n_stations": len(model.stations),
        "n_orders": len(model.info.orders),
        "n_order_lines": sum(len(o.lines) for o in model.order_processing.pending),
        "n_tasks": len(tasks),
        "completed_tasks": len(done),
        "open_tasks": len(tasks) - len(done),
        "complete": bool(model.cycle_complete),
        "makespan_s": float(makespan),
        "ticks": int(model.steps),
        "throughput_tasks_per_h": float(len(done) / hours) if done else 0.0,
        "throughput_lines_per_h": float(n_lines / hours) if done else 0.0,
        "cycle_time_mean_s": float(cycle.mean()) if len(cycle) else 0.0,
        "cycle_time_p95_s": float(np.percentile(cycle, 95)) if len(cycle) else 0.0,
        "utilisation": utilisation,
        "time_by_state": by_state,
        "distance_cells": int(sum(r.distance for r in model.robots)),
        "energy_used_pct": float(sum(r.energy_used for r in model.robots)),
        "min_battery_pct": float(model.info.battery.min()),
        "charging_events": int(sum(r.charging_events for r in model.robots)),
        "station_idle_share": float(np.mean(station_idle)) if station_idle else 0.0,
        "total_revenue": float(picking.total_reward),
        "sum_omega": float(sum(t.revenue for t in done)),
        "waits": int(model.env.waits),
        "replans": int(model.env.replans),
        "deadlocks": int(model.env.deadlocks),
        "decision_epochs": int(picking.epochs),
        "conflicts": int(picking.conflicts),
        "infeasible_accepts": int(picking.infeasible),
        "decision_ms_per_epoch": float(1000 * picking.decision_seconds / max(1, picking.epochs)),
        "messages": int(model.bus._seq),
        "invariant_violations": len(model.violations),
        "wall_s": float(model._wall_s),
    }
