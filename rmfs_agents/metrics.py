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

import bisect
from typing import TYPE_CHECKING, Any

import numpy as np
from mesa import DataCollector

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
        "n_orders": len(model.order_processing.pending),
        "open_orders": sum(1 for o in model.order_processing.pending if o.done_s is None),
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
        "messages": int(model.bus.sent),
        "invariant_violations": len(model.violations),
        "wall_s": float(model._wall_s),
        **_bound_and_gap(model, float(makespan)),
    }


def _bound_and_gap(model: RMFSModel, makespan: float) -> dict[str, float]:
    """The makespan lower bound (:mod:`rmfs_agents.bound`) and the optimality gap = makespan / bound - 1."""
    from rmfs_agents.bound import bound_reporter

    bound = bound_reporter(model)
    gap = makespan / bound - 1 if bound and bound == bound and bound > 0 else float("nan")
    return {"lower_bound_s": float(bound), "gap": float(gap)}


def _makespan(m: RMFSModel) -> float:
    return float(m.picking.last_completion_s)


def _throughput(m: RMFSModel) -> float:
    t = m.picking.last_completion_s
    return float(m.picking.completed * 3600.0 / t) if t > 0 else 0.0


def _utilisation_so_far(m: RMFSModel) -> float:
    st = m.info.state_time
    total = st.sum()
    return float(st[:, _BUSY_COLS].sum() / total) if total else 0.0


_BUSY_COLS = sorted(int(s) for s in BUSY_STATES)
_BUSY_LUT = np.zeros(len(RobotState), dtype=bool)
_BUSY_LUT[_BUSY_COLS] = True

#: Model reporters of the DataCollector (cheap: counters, no scans of tasks). ``mesa.batch_run``
#: returns these for the final step, so a sweep gets the KPIs directly.
MODEL_REPORTERS = {
    "time_s": lambda m: m.time_s,
    "tasks_created": lambda m: len(m.info.tasks),
    "completed_tasks": lambda m: m.picking.completed,
    "open_tasks": lambda m: len(m.info.tasks) - m.picking.completed,
    "complete": lambda m: bool(m.cycle_complete),
    "makespan_s": _makespan,
    "throughput_tasks_per_h": _throughput,
    "total_revenue": lambda m: m.picking.total_reward,
    "utilisation": _utilisation_so_far,
    "busy_now": lambda m: float(_BUSY_LUT[m.info.state].mean()),
    "mean_battery": lambda m: float(m.info.battery.mean()),
    "charging": lambda m: int((m.info.state == int(RobotState.CHARGING)).sum()),
    "queue_length": lambda m: int(m.info.station_bound.sum()),
    "waits": lambda m: m.env.waits,
    "deadlocks": lambda m: m.env.deadlocks,
    "conflicts": lambda m: m.picking.conflicts,
    "invariant_violations": lambda m: len(m.violations),
    "wall_s": lambda m: m._wall_s,
}


def _lower_bound(m: RMFSModel) -> float:
    from rmfs_agents.bound import bound_reporter

    return bound_reporter(m)


MODEL_REPORTERS["lower_bound_s"] = _lower_bound


class _StepSeries(list):
    """Values collected every few ticks, readable by tick.

    ``series[i]`` is the latest value collected at or before tick ``i + 1`` (Mesa's batch runner
    reads ``values[model.steps - 1]`` for the final state, and a collection period larger than one
    would otherwise index the wrong entry).
    """

    def __init__(self, steps: list[int]) -> None:
        super().__init__()
        self._steps = steps

    def __getitem__(self, i):  # type: ignore[override]
        if isinstance(i, slice) or i < 0:
            return list.__getitem__(self, i)
        j = bisect.bisect_right(self._steps, i + 1) - 1
        return list.__getitem__(self, max(j, 0))


class KPICollector(DataCollector):
    """Mesa DataCollector of :data:`MODEL_REPORTERS`, collected every ``every`` ticks and at the end."""

    def __init__(self, every: int) -> None:
        super().__init__(model_reporters=MODEL_REPORTERS)
        self.every = every
        self.steps: list[int] = []
        for name in self.model_vars:
            self.model_vars[name] = _StepSeries(self.steps)

    def collect(self, model: RMFSModel) -> None:
        """Collect now (the model calls this every ``every`` ticks and once at the end)."""
        if self.steps and self.steps[-1] == model.steps:
            return
        self.steps.append(model.steps)
        super().collect(model)
