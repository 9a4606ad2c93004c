"""Sequence planners in the simulation: a task sequence per robot; free robots take their next task.

:class:`SequencePlanner` is the base of the ``market`` and ``ssi`` policies. In
:meth:`~SequencePlanner.decide` it re-plans when a task appears that is in no sequence or the plannable
robots change, and every free robot accepts the first task of its sequence if the decision context
allows it. A plan is made over a
:class:`PlanningInstance`: the plannable robots and the open tasks with their cost arrays (from
:func:`policies.task_costs.follow_costs`), built from the context's read-only fleet snapshot
(:attr:`DecisionContext.fleet <rmfs_agents.decision.DecisionContext.fleet>`, :mod:`rmfs_agents.fleet`).
Subclasses implement :meth:`~SequencePlanner.plan` with an auction over those arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from policies.base import BasePolicy
from policies.task_costs import follow_costs
from rmfs_agents.decision import Decision, DecisionContext
from rmfs_agents.fleet import RobotStart, ScenarioView, TaskSnapshot
from rmfs_agents.warehouse.geometry import ticks, unloaded_distances

_INF = np.inf


@dataclass
class PlanningInstance:
    """What a sequence planner plans over: the plannable robots and the open tasks, with costs.

    Attributes:
        rows: Registry rows of the plannable robots, shape (R,).
        task_ids: Ids of the open tasks, shape (T,).
        avail: Seconds from now until each robot is available, shape (R,).
        first: Cost of each task as each robot's next task, shape (R, T).
        follow: Cost of task k right after task j, shape (T, T).
        first_dist: Unloaded seconds robot -> task shelf, shape (R, T).
        shelf, station, pick: Per-task shelf, station and picking seconds, shape (T,).
        station_load: Picking seconds of tasks assigned but not yet picked, per station.
        n_stations: Number of stations.
    """

    rows: np.ndarray
    task_ids: np.ndarray
    avail: np.ndarray
    first: np.ndarray
    follow: np.ndarray
    first_dist: np.ndarray
    shelf: np.ndarray
    station: np.ndarray
    pick: np.ndarray
    station_load: np.ndarray
    n_stations: int


class SequencePlanner(BasePolicy):
    """A policy that plans a task sequence for every robot and lets free robots take their next task.

    Subclasses implement :meth:`plan`. The planner reads the whole fleet from the decision context's
    snapshot (``ctx.fleet``) and the scenario's timing from :meth:`reset`; it re-plans when a task appears
    that is in no sequence (new orders, or an accept
    the scheduling layer refused), when a robot is lost (charging, fault) or becomes available again,
    and (``replan_on_idle``) when a free robot has run out of planned tasks while others still have some.

    Args:
        replan_on_idle: Re-plan when a free robot's sequence is empty but open tasks remain.
        chain_overhead_s: Extra seconds of a chained same-shelf task (default: one tick, the decision).
        task_overhead_s: Extra seconds added to every task's cost (e.g. expected congestion).

    Attributes:
        scenario: The :class:`~rmfs_agents.fleet.ScenarioView` of the run; None before :meth:`reset`.
        plans: Registry row -> ids of the tasks still planned for that robot, in order.
        replans: How many times the planner re-planned this episode.
    """

    learning = False

    def __init__(
        self,
        replan_on_idle: bool = False,
        chain_overhead_s: float | None = None,
        task_overhead_s: float = 0.0,
    ) -> None:
        self.replan_on_idle = bool(replan_on_idle)
        self.chain_overhead_s = chain_overhead_s
        self.task_overhead_s = float(task_overhead_s)
        self.scenario: ScenarioView | None = None
        self.plans: dict[int, list[int]] = {}
        self.replans = 0

    # ----------------------------------------------------------------------------- hooks
    def reset(self, scenario: ScenarioView) -> None:
        """Keep the scenario's layout and timing; forget earlier plans.

        Args:
            scenario: The scenario about to run.
        """
        self.scenario = scenario
        self.plans = {}
        self._planned: set[int] = set()
        self._robots: frozenset[int] = frozenset()
        self.replans = 0
        tick = scenario.tick_s
        self._chain = tick if self.chain_overhead_s is None else float(self.chain_overhead_s)

    def plan(self, inst: PlanningInstance) -> list[list[int]]:  # pragma: no cover - abstract
        """Task indices (into ``inst.task_ids``) in execution order, per robot of ``inst.rows``."""
        raise NotImplementedError

    def decide(self, ctx: DecisionContext) -> Decision:
        """Re-plan if needed, then every free robot accepts the first task of its sequence if it may.

        Args:
            ctx: The decision context of this epoch (the free robots and the open tasks).

        Returns:
            The accepts: at most one per free robot, the first task of its sequence.

        Raises:
            RuntimeError: :meth:`reset` was not called.
        """
        if self.scenario is None:
            raise RuntimeError(f"{self.name}: reset(scenario) was not called; the planner needs the layout")
        open_ids = {int(t) for t in ctx.task_ids}
        for row in list(self.plans):
            self.plans[row] = [k for k in self.plans[row] if k in open_ids]
        fleet = ctx.fleet.robots
        rows = ctx.robot_rows
        stale = bool(open_ids - self._planned) or frozenset(fleet) != self._robots
        if not stale and self.replan_on_idle:
            stale = any(not self.plans.get(int(r)) for r in rows) and any(
                len(p) > 1 for p in self.plans.values()
            )
        if stale:
            self._replan(fleet, ctx)
        col = {int(t): k for k, t in enumerate(ctx.task_ids)}
        accepts = self._heads(ctx, col)
        if not stale and self._blocked(ctx, col, accepts):
            # a free robot whose next planned task is not feasible now (its battery, a pruned candidate
            # list) while others are: plan again with this epoch's feasibility instead of waiting for ever
            self._replan(fleet, ctx)
            accepts = self._heads(ctx, col)
        return Decision(accepts)

    def _heads(self, ctx: DecisionContext, col: dict[int, int]) -> list[tuple[int, int]]:
        """Every free robot accepts the first task of its sequence if it is feasible now (and pops it)."""
        accepts = []
        for i, row in enumerate(ctx.robot_rows):
            seq = self.plans.get(int(row))
            if not seq:
                continue
            k = col.get(seq[0])
            if k is not None and ctx.feasible[i, k]:
                accepts.append((i, k))
                seq.pop(0)
                self._planned.discard(int(ctx.task_ids[k]))
        return accepts

    def _blocked(self, ctx: DecisionContext, col: dict[int, int], accepts: list[tuple[int, int]]) -> bool:
        """Whether a free robot got nothing although its plan has a head and it has feasible tasks."""
        served = {i for i, _ in accepts}
        for i, row in enumerate(ctx.robot_rows):
            seq = self.plans.get(int(row))
            if i not in served and seq and ctx.feasible[i].any():
                k = col.get(seq[0])
                if k is None or not ctx.feasible[i, k]:
                    return True
        return False

    # ----------------------------------------------------------------------------- planning
    def instance(
        self,
        fleet: dict[int, RobotStart],
        tasks: TaskSnapshot,
        ctx: DecisionContext | None = None,
    ) -> PlanningInstance:
        """The planning instance for the plannable robots ``fleet`` and all open tasks (vectorised).

        Args:
            fleet: The plannable robots (``ctx.fleet.robots``).
            tasks: The open tasks (``ctx.fleet.tasks``).
            ctx: The decision context; when given, a free robot may not start with a task the
                scheduling layer forbids it now.

        Returns:
            The robots, tasks and cost arrays to plan over.
        """
        setup = self.scenario
        layout = setup.layout
        tick = setup.tick_s
        rows = np.fromiter(fleet, dtype=np.int64, count=len(fleet))
        vals = list(fleet.values())
        avail = np.array([v.avail_s for v in vals], dtype=np.float64)
        r_shelf = np.array([v.shelf for v in vals], dtype=np.int64)
        r_station = np.array([v.station for v in vals], dtype=np.int64)
        r_back = np.array([v.back_s for v in vals], dtype=np.float64)
        r_cell = np.array([v.cell for v in vals], dtype=np.int64)
        shelf, station = tasks.shelf, tasks.station
        out_s = tasks.carry_cells * tick
        back_s = tasks.return_cells * tick
        pick = np.maximum(1.0, ticks(tasks.pick_s, tick)) * tick
        starts = np.concatenate([r_cell, layout.shelf_cells[shelf]])
        unloaded = unloaded_distances(layout, starts, shelf) * tick
        costs = follow_costs(
            np.concatenate([r_shelf, shelf]),
            np.concatenate([r_station, station]),
            np.concatenate([r_back, back_s]),
            shelf,
            station,
            out_s,
            back_s,
            pick,
            unloaded,
            setup.station_s,
            setup.lift_s,
            setup.set_down_s,
            self._chain,
            self.task_overhead_s,
        )
        first, follow = costs[: len(rows)], costs[len(rows) :]
        np.fill_diagonal(follow, _INF)
        if ctx is not None:  # a free robot may not start with a task the scheduling layer forbids it now
            row_pos = {int(r): i for i, r in enumerate(rows)}
            col = {int(t): k for k, t in enumerate(ctx.task_ids)}
            tcol = np.array([col.get(int(t), -1) for t in tasks.ids], dtype=np.int64)
            known = tcol >= 0
            for i, row in enumerate(ctx.robot_rows):
                j = row_pos.get(int(row))
                if j is None:
                    continue
                feas = np.where(known, ctx.feasible[i, np.maximum(tcol, 0)], True)
                held = int(ctx.robot_shelf[i])
                # Holding a shelf: its tasks as offered; other shelves once it is home. Otherwise a busy
                # shelf is only a wait, not a prohibition.
                ok = (shelf != held) | feas if held >= 0 else feas | tasks.busy
                first[j, ~ok] = _INF
        return PlanningInstance(
            rows=rows,
            task_ids=tasks.ids,
            avail=avail,
            first=first,
            follow=follow,
            first_dist=unloaded[: len(rows)],
            shelf=shelf,
            station=station,
            pick=pick,
            station_load=tasks.station_load,
            n_stations=len(layout.station_cells),
        )

    def _replan(self, fleet: dict[int, RobotStart], ctx: DecisionContext) -> None:
        """Plan again from scratch for ``fleet`` and all open tasks."""
        self.replans += 1
        self._robots = frozenset(fleet)
        self.plans = {}
        self._planned = set()
        if not fleet:
            return
        tasks = ctx.fleet.tasks
        if not len(tasks.ids):
            return
        inst = self.instance(fleet, tasks, ctx)
        seqs = self.plan(inst)
        for row, seq in zip(inst.rows, seqs, strict=True):
            ids = [int(inst.task_ids[k]) for k in seq]
            self.plans[int(row)] = ids
            self._planned.update(ids)
