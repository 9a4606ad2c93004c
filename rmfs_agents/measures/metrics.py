"""KPIs of a run, as warehouse engineers and the paper name them.

* ``makespan_s``: time until every task of the cycle is done, shelves back home (the paper's
  "total task allocation time", Fig. 8); ``None`` for an incomplete cycle;
* ``complete``, ``stalled`` and ``incomplete_reason``: whether the cycle finished, and if not, why
  (it hit ``max_ticks``, or it stalled: no task finished for ``traffic.stall_s`` seconds);
* throughput in tasks/h and order lines/h, over the makespan of a complete cycle and over the elapsed
  time ``elapsed_s`` of an incomplete one (``throughput_over`` names which); task cycle time
  (created -> done) mean and p95;
* robot utilisation (share of robot-time in task states) and time by state; distance; energy;
  charging events; station idle share;
* total revenue (sum of Eq. 7 over executed assignments);
* waits and livelocks; decision epochs, conflicts, wall time per decision;
* invariant violations (must be zero; a run with one is never ``complete``, and says why);
* faults (:func:`fault_kpis`): ``breakdowns``, ``energy_stops``, ``fault_robot_h``,
  ``watchdog_interventions``, ``rescue_energy_pct``;
* energy at the end against the start (:func:`energy_kpis`): ``fleet_energy_start_pct``,
  ``fleet_energy_end_pct``, ``energy_borrowed_pct``, ``energy_payback_s`` and the energy-neutral
  makespan ``energy_neutral_makespan_s`` (the makespan plus the charger time to give back what the
  cycle borrowed: no comparison can be won by draining the fleet);
* order priority and due times (:func:`lateness_kpis`; ``orders.priority_classes``, ``orders.due_s``):
  ``lines_with_due``, ``late_lines``, ``late_share``, ``lateness_mean_s``, ``tardiness_mean_s``, and per
  priority class ``cycle_time_by_class_s`` and ``late_lines_by_class``.

An incomplete cycle never reports a makespan or an optimality gap (the time of its last finished task
is not the time to finish the cycle); its lower bound ``lower_bound_s`` is still reported.
"""

from __future__ import annotations

import bisect
import types
from copy import deepcopy
from typing import TYPE_CHECKING, Any

import numpy as np
from mesa import DataCollector

from rmfs_agents.entities import BUSY_STATES, RobotState, TaskState

if TYPE_CHECKING:
    from rmfs_agents.world import Warehouse


def incomplete_reason(model: Warehouse) -> str | None:
    """Why the model's cycle is not complete, in a short sentence; ``None`` when it is complete.

    Args:
        model: The model, finished or not.

    Returns:
        ``None`` for a complete cycle; else, e.g., ``"stalled: no task finished for 6000 s"``,
        ``"2 invariant violation(s), the first: ..."`` (a cycle that broke an invariant is never complete),
        ``"hit max_ticks = 200000"``, or, for a run stopped earlier by its caller or still going,
        ``"stopped after 50 ticks, before the cycle completed"``.
    """
    if model.violations:
        first = model.violations[0]
        return f"{len(model.violations)} invariant violation(s), the first: {first}"
    if model.cycle_complete:
        return None
    if getattr(model, "stalled", False):
        stall_s = getattr(getattr(model.config, "traffic", None), "stall_s", None)
        if stall_s is None:
            return "stalled: no task finished any more"
        return f"stalled: no task finished for {stall_s:.0f} s"
    if model.steps >= model.config.max_ticks:
        return f"hit max_ticks = {model.config.max_ticks}"
    if getattr(model, "finished", False):
        return f"stopped after {model.steps} ticks, before the cycle completed"
    return f"still running at tick {model.steps}"


def compute_summary(model: Warehouse) -> dict[str, Any]:
    """The KPI dictionary of ``model`` (JSON-serialisable).

    Args:
        model: The model, usually after :meth:`~rmfs_agents.model.Warehouse.run`.

    Returns:
        The KPIs (see the module docstring). For an incomplete cycle ``complete`` is false,
        ``makespan_s`` and ``gap`` are ``None``, ``incomplete_reason`` says why, and the throughput
        figures are taken over ``elapsed_s`` (``throughput_over == "elapsed_s"``).
    """
    cfg = model.config
    tasks = list(model.info.tasks.values())
    done = [t for t in tasks if t.state is TaskState.DONE]
    n_lines = sum(len(t.lines) for t in done)
    complete = run_complete(model)
    elapsed = float(model.time_s)
    makespan = float(max((t.done_s for t in done), default=0.0)) if complete else None
    basis = makespan if complete else elapsed
    hours = basis / 3600.0 if basis and basis > 0 else float("nan")
    cycle = np.array([t.done_s - t.created_s for t in done]) if done else np.zeros(0)
    state_time = model.info.state_time
    total_time = float(state_time.sum())
    busy_cols = sorted(int(s) for s in BUSY_STATES)
    utilisation = float(state_time[:, busy_cols].sum() / total_time) if total_time else 0.0
    by_state = {
        RobotState(i).name.lower(): round(float(state_time[:, i].sum() / total_time), 4)
        if total_time
        else 0.0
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
        "n_orders": len(model.order_processing.orders),
        "open_orders": sum(1 for o in model.order_processing.orders if o.done_s is None),
        "n_order_lines": sum(len(o.lines) for o in model.order_processing.orders),
        "n_tasks": len(tasks),
        "completed_tasks": len(done),
        "open_tasks": len(tasks) - len(done),
        "complete": complete,
        "stalled": bool(getattr(model, "stalled", False)),
        "incomplete_reason": incomplete_reason(model),
        "makespan_s": makespan,
        "elapsed_s": elapsed,
        "ticks": int(model.steps),
        "throughput_over": "makespan_s" if complete else "elapsed_s",
        "throughput_tasks_per_h": float(len(done) / hours) if done and hours == hours else 0.0,
        "throughput_lines_per_h": float(n_lines / hours) if done and hours == hours else 0.0,
        "cycle_time_mean_s": float(cycle.mean()) if len(cycle) else 0.0,
        "cycle_time_p95_s": float(np.percentile(cycle, 95)) if len(cycle) else 0.0,
        "utilisation": utilisation,
        "time_by_state": by_state,
        "distance_cells": int(sum(r.distance for r in model.robots)),
        "energy_used_pct": float(sum(r.energy_used for r in model.robots)),
        "min_battery_pct": float(model.info.battery.min()),
        "charging_events": int(sum(r.charging_events for r in model.robots)),
        "charge_orders": int(picking.charge_orders),
        "station_idle_share": float(np.mean(station_idle)) if station_idle else 0.0,
        "total_revenue": float(picking.total_reward),
        "sum_omega": float(sum(t.revenue for t in done)),
        "waits": int(model.env.waits),
        "livelocks": int(getattr(model.env, "livelocks", 0)),
        "decision_epochs": int(picking.epochs),
        "conflicts": int(picking.conflicts),
        "infeasible_accepts": int(picking.infeasible),
        "decision_ms_per_epoch": float(1000 * picking.decision_seconds / max(1, picking.epochs)),
        "messages": int(model.bus.sent),
        "invariant_violations": len(model.violations),
        "wall_s": float(model._wall_s),
        **fault_kpis(model),
        **energy_kpis(model, makespan),
        **_bound_and_gap(model, makespan),
        **lateness_kpis(model),
        **pruning_kpis(model),
    }


def run_complete(model: Warehouse) -> bool:
    """Whether the run completed its cycle: every task done and no invariant broken on the way."""
    return bool(model.cycle_complete) and not model.violations


def fault_kpis(model: Warehouse) -> dict[str, Any]:
    """What faults did: breakdowns, energy stops, robot-hours lost, watchdog interventions.

    Returns:
        ``breakdowns``: robot breakdowns (``faults.robot_rate_per_h``); ``energy_stops``: robots that ran
        dry and stopped (a fault with reason ``energy``); ``fault_robot_h``: robot-hours standing broken
        down or stopped; ``watchdog_interventions``: robots the livelock watchdog found without progress
        and gave way to; ``rescue_energy_pct``: energy given by technicians after energy stops.
    """
    robots = model.robots
    stops = sum(r.energy_stops for r in robots)
    return {
        "breakdowns": int(sum(r.faults for r in robots) - stops),
        "energy_stops": int(stops),
        "fault_robot_h": float(sum(r.fault_ticks for r in robots) * model.config.tick_s / 3600.0),
        "watchdog_interventions": int(getattr(model.env, "livelocks", 0)),
        "rescue_energy_pct": float(sum(r.rescue_pct for r in robots)),
    }


def energy_kpis(model: Warehouse, makespan: float | None) -> dict[str, Any]:
    """The fleet's energy at the end of the cycle against its start, and the energy-neutral makespan.

    A cycle can look short by draining the fleet: what it borrowed must be charged back before the next
    cycle can start as this one did. ``energy_borrowed_pct`` is the fleet's start energy minus its end
    energy (energy given by technicians counts as borrowed too); the chargers give it back at best all
    at once, so ``energy_neutral_makespan_s = makespan_s + max(0, borrowed) / (charge_pct_per_s *
    chargers)`` (``None`` without a makespan). Compare policies on it, not on the plain makespan alone.
    """
    robots = model.robots
    start = float(sum(r.start_battery for r in robots))
    end = float(sum(r.battery for r in robots))
    rescued = float(sum(r.rescue_pct for r in robots))
    borrowed = start - (end - rescued)
    e = model.config.energy
    payback = max(0.0, borrowed) / (e.charge_pct_per_s * max(1, len(model.chargers)))
    return {
        "fleet_energy_start_pct": start,
        "fleet_energy_end_pct": end,
        "energy_borrowed_pct": float(borrowed),
        "energy_payback_s": float(payback),
        "energy_neutral_makespan_s": None if makespan is None else float(makespan + payback),
    }


def rollout_cost(model: Warehouse) -> float:
    """A planning copy's cost in seconds, lower is better (the objective of :mod:`policies.rollout`).

    A complete cycle costs its energy-neutral makespan. An unfinished one (a copy run to a horizon, or
    one that stalled or hit ``max_ticks``) costs an estimate: the time so far, plus the loaded drives and
    picks of every unfinished task spread over the robots (the empty drives left out), plus the energy
    payback so far. An incomplete cycle is thus always worse than the same copy finishing.
    """
    payback = energy_kpis(model, None)["energy_payback_s"]
    if run_complete(model):
        done = max((t.done_s for t in model.info.tasks.values()), default=0.0)
        return float(done + payback)
    tick = model.config.tick_s
    work = sum(
        (t.carry_cells + t.return_cells) * tick + model.pick_seconds(t)
        for t in model.info.tasks.values()
        if t.state is not TaskState.DONE
    )
    return float(model.time_s + work / max(1, len(model.robots)) + payback)


def pruning_kpis(model: Warehouse) -> dict[str, Any]:
    """Say so when candidate pruning turned on by itself (``max_candidates_per_robot`` unset).

    Returns:
        ``{}`` if no epoch was pruned automatically (the summary is as before); else
        ``auto_pruned_epochs`` (how many epochs) and ``candidate_pruning`` (the rule, in words).
    """
    from rmfs_agents.config.scenario import AUTO_CANDIDATES, AUTO_PRUNE_MIN_PAIRS

    picking = model.picking
    n = int(getattr(picking, "auto_pruned_epochs", 0))
    if not n:
        return {}
    return {
        "auto_pruned_epochs": n,
        "candidate_pruning": (
            f"auto: {AUTO_CANDIDATES} nearest open tasks per free robot in {n} of {picking.epochs} epochs "
            f"(those of at least {AUTO_PRUNE_MIN_PAIRS:,} robot x task pairs; max_candidates_per_robot "
            "unset; 0 turns it off)"
        ),
    }


def lateness_kpis(model: Warehouse) -> dict[str, Any]:
    """Due-time and priority-class KPIs of the order lines (``orders.due_s``, ``orders.priority_classes``).

    A line is picked when its task's pick ends (``Task.picked_s``). It is *late* if it has a due time and
    was picked after it, or is still unpicked when the due time has passed (``model.time_s``).

    Args:
        model: The model, finished or not.

    Returns:
        ``lines_with_due``: lines with a due time; ``late_lines``: late lines; ``late_share``: late lines /
        lines with a due time; ``lateness_mean_s``: mean of pick end minus due time over the picked lines
        with a due time (negative: early); ``tardiness_mean_s``: the same with early lines counted as 0
        (the last three ``None`` without a line to average); ``cycle_time_by_class_s``: per priority class,
        the mean seconds from order arrival to pick of its picked lines; ``late_lines_by_class``: per
        class, its late lines (both empty without priority classes).
    """
    orders = model.info.orders
    now = float(model.time_s)
    classes = [c.name for c in model.config.orders.priority_classes]
    cycle: dict[str, list[float]] = {name: [] for name in classes}
    late_by: dict[str, int] = dict.fromkeys(classes, 0)
    with_due = late = 0
    lateness: list[float] = []
    for task in model.info.tasks.values():
        picked = task.picked_s
        for line in task.lines:
            order = orders[line.order]
            if picked is not None and order.priority_class in cycle:
                cycle[order.priority_class].append(picked - order.arrival_s)
            if line.due_s is None:
                continue
            with_due += 1
            is_late = now > line.due_s if picked is None else picked > line.due_s
            if picked is not None:
                lateness.append(picked - line.due_s)
            if is_late:
                late += 1
                if order.priority_class in late_by:
                    late_by[order.priority_class] += 1
    arr = np.asarray(lateness, dtype=np.float64)
    return {
        "lines_with_due": with_due,
        "late_lines": late,
        "late_share": late / with_due if with_due else None,
        "lateness_mean_s": float(arr.mean()) if len(arr) else None,
        "tardiness_mean_s": float(np.maximum(arr, 0.0).mean()) if len(arr) else None,
        "cycle_time_by_class_s": {k: float(np.mean(v)) if v else None for k, v in cycle.items()},
        "late_lines_by_class": late_by,
    }


def _bound_and_gap(model: Warehouse, makespan: float | None) -> dict[str, float | None]:
    """The makespan lower bound (:mod:`.bound`) and the optimality gap = makespan / bound - 1.

    The gap is ``None`` without a makespan (an incomplete cycle), NaN without a bound.
    """
    from rmfs_agents.measures.bound import bound_reporter

    bound = float(bound_reporter(model))
    if makespan is None:
        return {"lower_bound_s": bound, "gap": None}
    gap = makespan / bound - 1 if bound == bound and bound > 0 else float("nan")
    return {"lower_bound_s": bound, "gap": float(gap)}


def _makespan(m: Warehouse) -> float | None:
    """The makespan once the cycle is complete; ``None`` before (never the time of the last task done)."""
    return float(m.picking.last_completion_s) if run_complete(m) else None


def _throughput(m: Warehouse) -> float:
    """Tasks per hour: over the makespan of a complete cycle, over the elapsed time before."""
    t = m.picking.last_completion_s if m.cycle_complete else m.time_s
    return float(m.picking.completed * 3600.0 / t) if t > 0 else 0.0


def _utilisation_so_far(m: Warehouse) -> float:
    st = m.info.state_time
    total = st.sum()
    return float(st[:, _BUSY_COLS].sum() / total) if total else 0.0


_BUSY_COLS = sorted(int(s) for s in BUSY_STATES)
_CHARGING = frozenset({RobotState.CHARGING})

#: Model reporters of the DataCollector (cheap: counters, no scans of tasks). ``mesa.batch_run``
#: returns these for the final step, so a sweep gets the KPIs directly. ``makespan_s`` is ``None``
#: while the cycle is not complete (so an incomplete run's row never shows a makespan), and then
#: ``incomplete_reason`` says why; ``throughput_tasks_per_h`` is over the elapsed time until then.
MODEL_REPORTERS = {
    "time_s": lambda m: m.time_s,
    "tasks_created": lambda m: len(m.info.tasks),
    "completed_tasks": lambda m: m.picking.completed,
    "open_tasks": lambda m: len(m.info.tasks) - m.picking.completed,
    "complete": run_complete,
    "stalled": lambda m: bool(getattr(m, "stalled", False)),
    "incomplete_reason": incomplete_reason,
    "makespan_s": _makespan,
    "throughput_tasks_per_h": _throughput,
    "total_revenue": lambda m: m.picking.total_reward,
    "utilisation": _utilisation_so_far,
    "busy_now": lambda m: m.info.count_states(BUSY_STATES) / len(m.robots),  # = the share's np.mean
    "mean_battery": lambda m: float(m.info.battery.mean()),
    "charging": lambda m: m.info.count_states(_CHARGING),
    "queue_length": lambda m: int(m.info.station_bound.sum()),
    "waits": lambda m: m.env.waits,
    "livelocks": lambda m: int(getattr(m.env, "livelocks", 0)),
    "conflicts": lambda m: m.picking.conflicts,
    "invariant_violations": lambda m: len(m.violations),
    "breakdowns": lambda m: int(sum(r.faults - r.energy_stops for r in m.robots)),
    "energy_stops": lambda m: int(sum(r.energy_stops for r in m.robots)),
    "fault_robot_h": lambda m: float(sum(r.fault_ticks for r in m.robots) * m.config.tick_s / 3600.0),
    "watchdog_interventions": lambda m: int(getattr(m.env, "livelocks", 0)),
    "fleet_energy_pct": lambda m: float(m.info.battery.sum()),
    "wall_s": lambda m: m._wall_s,
}


def _lower_bound(m: Warehouse) -> float:
    from rmfs_agents.measures.bound import bound_reporter

    return bound_reporter(m)


MODEL_REPORTERS["lower_bound_s"] = _lower_bound


def _end_energy(m: Warehouse) -> dict[str, Any]:
    """:func:`energy_kpis` of a run with its makespan (``None`` for an incomplete one)."""
    return energy_kpis(m, _makespan(m))


def _when_finished(key: str, kpis=lateness_kpis):  # noqa: ANN001, ANN202 - a reporter factory
    """A reporter of one figure of ``kpis(model)``: ``None`` until the run has ended (no scan per tick)."""

    def report(m: Warehouse) -> Any:
        return kpis(m)[key] if getattr(m, "finished", False) else None

    return report


#: Late order lines of the run (``orders.due_s``), for ``mesa.batch_run`` rows; ``None`` until it ends.
MODEL_REPORTERS["late_lines"] = _when_finished("late_lines")
MODEL_REPORTERS["late_share"] = _when_finished("late_share")
#: What the cycle borrowed from the batteries and its energy-neutral makespan; ``None`` until it ends.
MODEL_REPORTERS["energy_borrowed_pct"] = _when_finished("energy_borrowed_pct", _end_energy)
MODEL_REPORTERS["energy_neutral_makespan_s"] = _when_finished("energy_neutral_makespan_s", _end_energy)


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


_ATOMS = frozenset({int, float, bool, str, type(None)})


class KPICollector(DataCollector):
    """Mesa DataCollector of :data:`MODEL_REPORTERS`, collected every ``every`` ticks and at the end."""

    def __init__(self, every: int) -> None:
        super().__init__(model_reporters=MODEL_REPORTERS)
        self.every = every
        self.steps: list[int] = []
        for name in self.model_vars:
            self.model_vars[name] = _StepSeries(self.steps)

    def collect(self, model: Warehouse) -> None:
        """Collect now (the model calls this every ``every`` ticks and once at the end)."""
        if self.steps and self.steps[-1] == model.steps:
            return
        self.steps.append(model.steps)
        if not self._plain_reporters():
            super().collect(model)
            return
        # Mesa's collect for function reporters, without deep-copying values that are immutable atoms
        # (a deep copy of an int, float, bool, str or None is that same object): the same series
        for var, reporter in self.model_reporters.items():
            value = reporter(model)
            self.model_vars[var].append(value if type(value) in _ATOMS else deepcopy(value))

    def _plain_reporters(self) -> bool:
        """Whether Mesa has validated the reporters and each is a function (and no agent reporters)."""
        return (
            self._validated
            and not self.agent_reporters
            and not self.agenttype_reporters
            and all(isinstance(r, types.FunctionType) for r in self.model_reporters.values())
        )
