"""The picking agent (paper Section 2, scheduling layer): allocation by the policy.

Each tick with free robots and open tasks it builds a :class:`~rmfs_agents.decision.DecisionContext`,
calls ``policy.decide``, enforces Eq. 2-4 on the answer, computes the Eq. 7 reward of the executed joint
action and publishes the assignments.
"""

from __future__ import annotations

import time
from collections import deque
from typing import TYPE_CHECKING, Any

import numpy as np
from mesa import Agent

from rmfs_agents.bus import Message, Topic
from rmfs_agents.config.scenario import AUTO_CANDIDATES, AUTO_PRUNE_MIN_PAIRS
from rmfs_agents.decision import PAIR_MATRICES, Decision, DecisionContext, DecisionRecord
from rmfs_agents.entities import Task, TaskState
from rmfs_agents.epoch_costs import EpochCosts
from rmfs_agents.warehouse.geometry import cells_xy

if TYPE_CHECKING:
    from rmfs_agents.world import Warehouse


class PickingAgent(Agent):
    """Allocates tasks to robots by calling the policy (the paper's picking agent).

    Attributes:
        policy: The allocation policy (see :mod:`policies.base`).
        open_tasks: Tasks not yet assigned, in creation order.
        decisions: Records of the latest decision epochs (bounded).
        conflicts: Accepts dropped because two robots wanted one task (or one robot two tasks).
        infeasible: Accepts dropped for breaking the energy budget or a busy shelf.
        completed: Tasks completed.
        total_reward: Sum of the Eq. 7 rewards of all executed assignments.
    """

    def __init__(self, model: Warehouse, policy, history: int = 2000) -> None:
        super().__init__(model)
        self.policy = policy
        self.open_tasks: dict[int, Task] = {}
        self._open_by_shelf: dict[int, set[int]] = {}
        self.busy_shelves: set[int] = set()
        self.decisions: deque[DecisionRecord] = deque(maxlen=history)
        self.epochs = 0
        #: Epochs pruned automatically (``max_candidates_per_robot`` unset and a large epoch).
        self.auto_pruned_epochs = 0
        self.conflicts = 0
        self.infeasible = 0
        self.completed = 0
        self.total_reward = 0.0
        self.decision_seconds = 0.0
        self.last_completion_s = 0.0
        #: Charge orders carried out (charging as a decision, ``energy.charge_options_pct``).
        self.charge_orders = 0
        self._charge_options = tuple(float(t) for t in model.config.energy.charge_options_pct)
        self._charge_only_rows: tuple[int, ...] | None = None  # free robots of the last charge-only epoch
        ints = ("shelf", "station", "items")
        self.table: dict[str, np.ndarray] = {
            c: np.zeros(0, dtype=np.int64 if c in ints else np.float64) for c in self._COLUMNS
        }
        bus = model.bus
        bus.subscribe(Topic.TASK_CREATED, self._on_created)
        bus.subscribe(Topic.TASK_COMPLETED, self._on_completed)
        bus.subscribe(Topic.PICK_DONE, self._on_pick_done)
        bus.subscribe(Topic.TASK_RELEASED, self._on_released)
        bus.subscribe(Topic.STATION_CLOSED, self._on_station_closed)
        self.released = 0
        self.rerouted = 0

    # ----------------------------------------------------------------------------- bus handlers
    _COLUMNS = ("shelf", "station", "carry", "back", "reserve", "pick_s", "revenue", "created", "items")
    _COLUMNS += ("priority", "due")  # order priority: weight w_k, due time (inf: none)

    def _on_created(self, msg: Message) -> None:
        task = self.model.info.tasks[msg.payload["task"]]
        self.open_tasks[task.id] = task
        self._open_by_shelf.setdefault(task.shelf, set()).add(task.id)
        self._row(task)

    def update_task(self, task: Task) -> None:
        """An open task changed (an order line joined it): refresh its row of the task table."""
        self._row(task)

    def _row(self, task: Task) -> None:
        """Write a task's static features into the task table (numpy columns indexed by task id)."""
        t = self.table
        if task.id >= len(t["shelf"]):
            for name, col in t.items():
                grown = np.zeros(max(64, 2 * len(col), task.id + 1), dtype=col.dtype)
                grown[: len(col)] = col
                t[name] = grown
        i = task.id
        t["shelf"][i] = task.shelf
        t["station"][i] = task.station
        t["carry"][i] = task.carry_cells
        t["back"][i] = task.return_cells
        t["reserve"][i] = task.reserve
        t["pick_s"][i] = self.model.pick_seconds(task)
        t["revenue"][i] = task.revenue
        t["created"][i] = task.created_s
        t["items"][i] = task.items
        t["priority"][i] = task.priority
        t["due"][i] = np.inf if task.due_s is None else task.due_s

    def _on_pick_done(self, msg: Message) -> None:
        model = self.model
        task = model.info.tasks[msg.payload["task"]]
        task.picked_s = model.time_s
        for line in task.lines:
            order = model.info.orders[line.order]
            order.done_lines += 1
            if order.done_lines == len(order.lines):
                order.done_s = model.time_s

    def _on_completed(self, msg: Message) -> None:
        model = self.model
        task = model.info.tasks[msg.payload["task"]]
        if task.state is TaskState.DONE:
            model.invariant_violation(f"task {task.id} completed twice (Eq. 3)")
            return
        task.mark(TaskState.DONE, model.time_s)
        task.done_s = model.time_s
        self.completed += 1
        self.last_completion_s = model.time_s
        if not msg.payload.get("handover"):
            self.busy_shelves.discard(task.shelf)

    def _on_released(self, msg: Message) -> None:
        """A robot broke down before it lifted the shelf: the task is open again, for any robot."""
        task = self.model.info.tasks[msg.payload["task"]]
        task.robot = -1
        task.mark(TaskState.OPEN, self.model.time_s)
        self.open_tasks[task.id] = task
        self._open_by_shelf.setdefault(task.shelf, set()).add(task.id)
        self.busy_shelves.discard(task.shelf)
        self.released += 1

    def _on_station_closed(self, msg: Message) -> None:
        """A station closed: move its tasks that are not being picked yet to the open stations."""
        model = self.model
        closed = msg.payload["index"]
        load = model.order_processing.station_load_s
        open_st = [s.index for s in model.stations if s.in_service]
        if not open_st:
            return  # nowhere to go: the tasks wait for a station to open
        picking_now = model.stations[closed].current
        layout = model.layout
        before_pick = (
            TaskState.OPEN,
            TaskState.ASSIGNED,
            TaskState.TO_SHELF,
            TaskState.CARRYING,
            TaskState.AT_STATION,
        )
        for task in model.info.tasks.values():
            if task.station != closed or task.state not in before_pick:
                continue
            if picking_now is not None and picking_now[2] == task.id:
                continue
            new = min(open_st, key=lambda s: (load[s], s))
            load[new] += model.pick_seconds(task)
            if task.state is not TaskState.OPEN:
                model.info.station_bound[closed] -= 1
                model.info.station_bound[new] += 1
            task.station = new
            shelf_cell = int(layout.shelf_cells[task.shelf])
            task.carry_cells = layout.distance(shelf_cell, layout.station_cells[new], True)
            task.return_cells = layout.distance(layout.station_cells[new], shelf_cell, True)
            self._row(task)
            self.rerouted += 1
            robot = task.robot if task.robot >= 0 else None  # the robot's mailbox
            model.bus.publish(
                Topic.TASK_REROUTED, self.unique_id, robot, task=task.id, station=new, closed=closed
            )

    def has_open_task_on_shelf(self, shelf: int) -> bool:
        """Whether an unassigned task needs ``shelf`` (a robot holding it may chain that task)."""
        return bool(self._open_by_shelf.get(shelf))

    # ----------------------------------------------------------------------------- allocation
    #: The epoch waiting for an outside answer (a policy with ``external = True``, e.g. an RL env).
    pending: DecisionContext | None = None

    def step(self) -> None:
        """One allocation epoch if there are free robots and open tasks (with a feasible pair).

        A policy with ``external = True`` is not called: the context is left in :attr:`pending` and the
        tick pauses until :meth:`answer` is given the decision (``RMFSModel.resume`` does that).
        """
        if not self.open_tasks:
            ctx = self._charge_only_context()
        else:
            rows = self.model.info.free_robots()
            if len(rows) == 0:
                return
            ctx = self.build_context(rows)
            if ctx is None:
                ctx = self._charge_only_context(rows)
            else:
                self._charge_only_rows = None  # a task epoch: the next charge-only epoch asks again
        if ctx is None:
            return
        if getattr(self.policy, "external", False):
            self.pending = ctx
            return
        t0 = time.perf_counter()
        if getattr(self.policy, "plans_ahead", False):  # a planning policy simulates copies of this epoch
            self.pending = ctx  # copies taken while it decides are paused here
            self.policy.look_ahead = self.model.snapshot
        decision = self.policy.decide(ctx)
        self.answer(ctx, decision, time.perf_counter() - t0)

    def answer(self, ctx: DecisionContext, decision: Decision, seconds: float) -> DecisionRecord:
        """Execute a decision of the epoch ``ctx`` (Eq. 2-4 enforced) and let a learning policy observe it."""
        self.pending = None
        self.decision_seconds += seconds
        record = self.execute(ctx, decision, seconds)
        if getattr(self.policy, "learning", False):
            self.policy.observe(record)
        return record

    #: A pruned epoch (``max_candidates_per_robot``) of at least this many robot x task pairs, on a map
    #: without walls, is built from its candidate pairs only
    #: (:func:`rmfs_agents.warehouse.candidates.nearest_pairs`).
    sparse_min_pairs = 100_000

    def build_context(self, rows: np.ndarray) -> DecisionContext | None:
        """The decision epoch for the free robots ``rows`` and all open tasks (vectorised).

        A large pruned epoch on a map without walls is built from its candidate pairs
        (``ctx.candidates``); its robot x task matrices are computed only if a policy reads them.
        """
        model = self.model
        cfg = model.config
        layout = model.layout
        info = model.info
        robots = [model.robots[i] for i in rows]
        n_t = len(self.open_tasks)
        ids = np.fromiter(self.open_tasks, dtype=np.int64, count=n_t)  # creation order
        busy_ids = np.fromiter(self.busy_shelves, dtype=np.int64, count=len(self.busy_shelves))
        holding = np.array([r.shelf for r in robots], dtype=np.int64)
        epoch = EpochCosts(model, self.table, info.pos[rows], info.battery[rows], holding, ids, busy_ids)
        k = cfg.max_candidates_per_robot
        if k is None and len(rows) * n_t >= AUTO_PRUNE_MIN_PAIRS and n_t > AUTO_CANDIDATES:
            k = AUTO_CANDIDATES  # auto (unset): only a large epoch is pruned
            self.auto_pruned_epochs += 1
        k = k if k and n_t > k else None  # 0: never pruned
        candidates = None
        if k and not layout.has_walls and len(rows) * n_t >= self.sparse_min_pairs:
            candidates = epoch.candidates(k)
            feasible = np.zeros((len(rows), n_t), dtype=bool)
            feasible[candidates.rows, candidates.cols] = True
            matrices: dict[str, np.ndarray | None] = dict.fromkeys(PAIR_MATRICES)
        else:
            matrices, feasible = epoch.matrices(k)
        if not feasible.any():
            return None
        table = self.table
        shelf_cell = epoch.shelf_cell
        pos = epoch.pos
        station = epoch.station
        return DecisionContext(
            **self._robot_fields(robots, rows, pos, epoch.battery.copy(), epoch.holding),
            task_ids=ids,
            task_revenue=epoch.revenue,
            task_station=station,
            task_shelf=epoch.shelf,
            task_items=table["items"][ids],
            task_pick_s=epoch.pick_s,
            task_age_s=model.time_s - table["created"][ids],
            station_queue=info.station_bound[station].copy(),
            feasible=feasible,
            task_priority=epoch.priority,
            task_due_s=table["due"][ids],
            task_pos=cells_xy(shelf_cell, layout.width),
            candidates=candidates,
            matrices=None if candidates is None else lambda: epoch.matrices(feasible=feasible)[0],
            **matrices,
        )

    def _charge_only_context(self, rows: np.ndarray | None = None) -> DecisionContext | None:
        """A charge-only epoch: free robots that may charge and no task they can take (else ``None``).

        Only for a policy that decides charging (``decides_charging``) with ``energy.charge_options_pct``;
        asked once per set of free robots (not every tick while the same robots wait).
        """
        if not self._charge_options or not getattr(self.policy, "decides_charging", False):
            return None
        model = self.model
        info = model.info
        rows = info.free_robots() if rows is None else rows
        robots = [model.robots[i] for i in rows]
        top = max(self._charge_options)
        if not any(r.shelf < 0 and r.battery < top for r in robots):
            return None
        key = tuple(int(i) for i in rows)
        if key == self._charge_only_rows:
            return None
        self._charge_only_rows = key
        n_r = len(rows)
        pos = info.pos[rows]
        none_f, none_i = np.zeros(0), np.zeros(0, dtype=np.int64)
        pairs = {name: np.zeros((n_r, 0)) for name in PAIR_MATRICES}
        shelf = np.array([r.shelf for r in robots], dtype=np.int64)
        return DecisionContext(
            **self._robot_fields(robots, rows, pos, info.battery[rows].astype(np.float64), shelf),
            task_ids=none_i,
            task_revenue=none_f,
            task_station=none_i,
            task_shelf=none_i,
            task_items=none_i,
            task_pick_s=none_f,
            task_age_s=none_f,
            station_queue=none_f,
            feasible=np.zeros((n_r, 0), dtype=bool),
            task_pos=np.zeros((0, 2), dtype=np.int64),
            **pairs,
        )

    def _robot_fields(
        self, robots: list, rows: np.ndarray, pos: np.ndarray, battery: np.ndarray, shelf: np.ndarray
    ) -> dict[str, Any]:
        """The fields of a context that do not depend on its tasks: the free robots, the fleet, the info."""
        model = self.model
        info, width = model.info, model.layout.width
        return {
            "step": model.steps,
            "time_s": model.time_s,
            "robot_ids": np.array([r.unique_id for r in robots], dtype=np.int64),
            "robot_rows": rows,
            "robot_pos": cells_xy(pos, width),
            "robot_battery": battery,
            "robot_free": np.ones(len(rows), dtype=np.int8),
            "robot_shelf": shelf,
            "info": self._context_info(),
            "snapshot": info.fleet_snapshot,
            "forecast": info.station_forecast,
            "battery_threshold_pct": model.config.energy.threshold_pct,
            "fleet_size": len(model.robots),
            "charge_options_pct": self._charge_options,
        }

    def _context_info(self) -> dict[str, Any]:
        """The ``info`` extras of every context: normalisation scales, the payback rate, schema 3's extras."""
        model = self.model
        cfg = model.config
        pos, width = model.info.pos, model.layout.width
        return {
            "n_stations": len(model.stations),
            "time_scale_s": model.time_scale_s,
            "energy_scale": model.energy_scale,
            "revenue_max": cfg.orders.revenue_max,
            "priority_weight": cfg.reward.priority_weight,
            # robot-seconds of energy-neutral makespan per % of battery used (docs/learning.md)
            "payback_robot_s_per_pct": len(model.robots)
            / (cfg.energy.charge_pct_per_s * max(1, len(model.chargers))),
            # observation schema 3 (rmfs_agents/mdp.py): every robot's cell, each charger's owed seconds
            "fleet_pos": cells_xy(pos, width),
            "charger_free_s": self._charger_free_s(),
        }

    def _charger_free_s(self) -> np.ndarray:
        """Seconds until each charger in service is free, shape (C',).

        The charge owed to the robots bound to it (the information-management agent's ``charge_owed_s``,
        as ``choose_charger`` counts it).
        """
        model = self.model
        return model.info.charge_owed_s()[[ch.in_service for ch in model.chargers]]

    def execute(self, ctx: DecisionContext, decision: Decision, seconds: float) -> DecisionRecord:
        """Enforce Eq. 2-4 on the policy's answer, assign, publish and record the epoch."""
        model = self.model
        bus = model.bus
        scores = decision.scores
        accepts = list(dict.fromkeys((int(i), int(k)) for i, k in decision.accepts))
        infeasible = [p for p in accepts if not (0 <= p[0] < ctx.n_robots and 0 <= p[1] < ctx.n_tasks)]
        accepts = [p for p in accepts if p not in infeasible]
        bad = [p for p in accepts if not ctx.feasible[p]]
        n_infeasible = len(infeasible) + len(bad)
        accepts = [p for p in accepts if ctx.feasible[p]]

        score = np.zeros(len(accepts))  # what conflicts are resolved by: highest first, then lowest index
        if scores is not None and accepts:
            rows_a, cols_a = np.array(accepts, dtype=np.int64).T
            score = np.asarray(scores[rows_a, cols_a], dtype=np.float64).ravel()  # dense or sparse
        rank = dict(zip(accepts, (-score).tolist(), strict=True))

        robot_taken: set[int] = set()
        task_taken: set[int] = set()
        shelf_taken: set[int] = set()
        assigned: list[tuple[int, int]] = []
        conflicts = 0
        for i, k in sorted(accepts, key=lambda p: (rank[p], p[0], p[1])):
            sh = int(ctx.task_shelf[k])
            if i in robot_taken or k in task_taken:  # Eq. 2 and Eq. 3
                conflicts += 1
                continue
            if sh in shelf_taken:  # one shelf, one trip at a time
                n_infeasible += 1
                continue
            robot_taken.add(i)
            task_taken.add(k)
            shelf_taken.add(sh)
            assigned.append((i, k))
        assigned.sort()
        rewards = np.zeros((ctx.n_robots, ctx.n_tasks))
        step = model.steps
        for i in range(ctx.n_robots if ctx.n_tasks else 0):  # a charge-only epoch offers no task
            offered = np.flatnonzero(ctx.feasible[i])
            bus.publish(
                Topic.TASK_OFFERED,
                self.unique_id,
                int(ctx.robot_ids[i]),
                tasks=ctx.task_ids[offered].tolist(),
            )
        a_rows = np.array([i for i, _ in assigned], dtype=np.int64)
        a_cols = np.array([k for _, k in assigned], dtype=np.int64)
        a_reward = ctx.at("reward", a_rows, a_cols)  # Eq. 7
        a_energy = ctx.at("energy", a_rows, a_cols)
        for j, (i, k) in enumerate(assigned):
            task = self.open_tasks.pop(int(ctx.task_ids[k]))
            self._open_by_shelf[task.shelf].discard(task.id)
            self.busy_shelves.add(task.shelf)
            rid = int(ctx.robot_ids[i])
            rewards[i, k] = a_reward[j]
            task.robot = rid
            task.assigned_s = model.time_s
            task.reward = float(a_reward[j])
            task.energy = float(a_energy[j])
            task.mark(TaskState.ASSIGNED, model.time_s)
            bus.publish(Topic.TASK_ACCEPTED, rid, self.unique_id, task=task.id, reward=round(task.reward, 4))
            bus.publish(Topic.TASK_ASSIGNED, self.unique_id, rid, task=task.id, robot=int(ctx.robot_rows[i]))
        accepted_rows = {i for i, _ in assigned}
        charged, n_bad = self._order_charges(ctx, decision.charges, accepted_rows)
        n_infeasible += n_bad
        for i in range(ctx.n_robots if ctx.n_tasks else 0):
            if i not in accepted_rows:
                bus.publish(Topic.TASK_REFUSED, int(ctx.robot_ids[i]), self.unique_id, step=step)
        self.epochs += 1
        self.conflicts += conflicts
        self.infeasible += n_infeasible
        self.total_reward += float(rewards.sum())
        record = DecisionRecord(
            context=ctx,
            decision=decision,
            assigned=assigned,
            conflicts=conflicts,
            infeasible=n_infeasible,
            rewards=rewards,
            policy=getattr(self.policy, "name", type(self.policy).__name__),
            seconds=seconds,
            charged=charged,
        )
        self.decisions.append(record)
        return record

    def _order_charges(
        self, ctx: DecisionContext, charges: list[tuple[int, float]], assigned_rows: set[int]
    ) -> tuple[list[tuple[int, float]], int]:
        """Send the robots of a decision's charge orders to charge (charging as a decision).

        A robot assigned a task keeps it (the order is dropped as a conflict, not counted); an order the
        context does not allow (:meth:`DecisionContext.may_charge`: a target not offered, a robot holding a
        shelf or already at the target) or a second order for one robot is dropped and counted infeasible.

        Returns:
            The orders carried out, and how many were infeasible.
        """
        done: list[tuple[int, float]] = []
        bad = 0
        ordered: set[int] = set()
        for i, target in charges:
            i, target = int(i), float(target)
            if i in assigned_rows:
                continue
            if not 0 <= i < ctx.n_robots or i in ordered or not ctx.may_charge(target)[i]:
                bad += 1
                continue
            ordered.add(i)
            done.append((i, target))
            self.model.bus.publish(Topic.CHARGE_ORDERED, self.unique_id, int(ctx.robot_ids[i]), target=target)
        self.charge_orders += len(done)
        return done, bad

    def __repr__(self) -> str:
        return (
            f"PickingAgent(policy={getattr(self.policy, 'name', self.policy)!r}, "
            f"open={len(self.open_tasks)}, "
            f"epochs={self.epochs}, completed={self.completed}, conflicts={self.conflicts})"
        )
