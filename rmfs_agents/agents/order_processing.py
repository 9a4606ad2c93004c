"""Processing-layer agent (paper Section 2, layer 1): the order-processing agent.

When an order arrives the order-processing agent batches it to a picking station by a configurable
rule and turns its order lines into picking tasks:

* ``round_robin``: stations in turn;
* ``least_loaded``: the station with the least picking work (seconds) assigned so far;
* ``shelf_affinity``: the station that already has open tasks on the most of the order's shelves
  (so one shelf trip serves several lines), falling back to least loaded.

With ``merge_lines`` an order line whose shelf already has an open (unassigned) task for the same
station joins that task instead of creating a new shelf trip. Orders are drawn from the model's seed
as they arrive, all at time 0 (``batch``, the paper's allocation cycle) or with exponential
inter-arrival times (``poisson``), until the cycle has ``orders.n_tasks`` tasks.

Order priority (off by default): with ``orders.priority_classes`` each order is drawn into one class by
its share, from a stream of its own (a child of the order stream's seed, so turning priority on changes
no other draw); its lines carry the class's weight and a due time ``arrival + slack`` (the class's
``due_s``, else ``orders.due_s``; none if both are unset). A task carries the largest weight and the
earliest due time of its lines.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from mesa import Agent

from rmfs_agents.bus import Topic
from rmfs_agents.entities import Order, OrderLine, Task

if TYPE_CHECKING:
    from rmfs_agents.world import Warehouse


class OrderProcessingAgent(Agent):
    """Receives orders, batches them to stations and creates the picking tasks.

    Attributes:
        orders: Orders arrived so far, in arrival order (every order of the cycle once all arrived).
        station_load_s: Picking seconds batched to each station so far.
        sku_shelf: Shelf id storing each SKU.

    The cycle has exactly ``orders.n_tasks`` picking tasks (plus those of ``faults.order_bursts``): orders
    are drawn as they arrive until their lines have made that many tasks. With ``orders.merge_lines`` a
    line whose shelf already has an open task for the same station joins that task, so a cycle may hold
    more order lines than tasks (at most ``n_tasks`` lines join, so that a small warehouse, whose every
    shelf and station already has an open task, still reaches its count); the line that would make one
    task too many is not drawn.
    """

    def __init__(self, model: Warehouse) -> None:
        super().__init__(model)
        cfg = model.config
        # Orders have their own random stream, drawn from the model's seed here, before any policy draws:
        # the same seed gives the same orders whatever the policy does with model.rng (paired comparisons).
        order_seed = int(model.rng.integers(2**63))
        self.order_rng = rng = np.random.default_rng(order_seed)
        # Priority classes draw from a child of that seed: no draw of the order stream is added or moved.
        self.priority_rng = np.random.default_rng(np.random.SeedSequence(order_seed).spawn(1)[0])
        shares = np.array([c.share for c in cfg.orders.priority_classes], dtype=np.float64)
        self._class_cum = np.cumsum(shares) / shares.sum() if len(shares) else shares
        n_shelves = model.layout.n_shelves
        if n_shelves == 0:
            raise ValueError("layout: the warehouse has no shelf")
        oc = cfg.orders
        n_skus = n_shelves * oc.skus_per_shelf
        self.sku_shelf = rng.permutation(n_skus) // oc.skus_per_shelf
        if oc.sku_popularity == "zipf":
            weights = 1.0 / np.arange(1, n_skus + 1) ** oc.zipf_s
            self._sku_p = weights / weights.sum()
        else:
            self._sku_p = None
        self._n_skus = n_skus
        self.station_load_s = np.zeros(len(model.layout.station_cells))
        self._rr = 0
        self.orders: list[Order] = []
        self._next_arrival_s = 0.0 if oc.arrival == "batch" else self._interarrival()
        self._tasks_made = 0
        self._merged = 0
        self._bursts = sorted(cfg.faults.order_bursts, key=lambda b: b.start_s)
        self._open_key: dict[tuple[int, int], Task] = {}
        model.bus.subscribe(Topic.TASK_REROUTED, self._on_rerouted)

    def _interarrival(self) -> float:
        return float(self.order_rng.exponential(3600.0 / self.model.config.orders.arrival_rate_per_h))

    def _n_lines(self) -> int:
        oc = self.model.config.orders
        return int(self.order_rng.integers(oc.lines_per_order_min, oc.lines_per_order_max + 1))

    def _order(self, oid: int, n_lines: int, arrival_s: float) -> Order:
        """One order of ``n_lines`` random SKUs arriving at ``arrival_s``."""
        oc = self.model.config.orders
        rng = self.order_rng
        skus = rng.choice(self._n_skus, size=n_lines, replace=n_lines > self._n_skus, p=self._sku_p)
        lines = [
            OrderLine(
                oid,
                int(s),
                int(rng.integers(oc.items_per_line_min, oc.items_per_line_max + 1)),
                int(self.sku_shelf[s]),
            )
            for s in skus
        ]
        order = Order(oid, lines, arrival_s)
        self._prioritise(order)
        return order

    def _prioritise(self, order: Order) -> None:
        """Draw the class of ``order`` (``orders.priority_classes``); set its lines' weight and due time."""
        oc = self.model.config.orders
        slack = oc.due_s
        if oc.priority_classes:
            u = self.priority_rng.random()
            c = oc.priority_classes[
                min(int(np.searchsorted(self._class_cum, u, side="right")), len(oc.priority_classes) - 1)
            ]
            order.priority_class, order.priority = c.name, float(c.weight)
            if c.due_s is not None:
                slack = c.due_s
        order.due_s = None if slack is None else order.arrival_s + float(slack)
        for line in order.lines:
            line.priority, line.due_s = order.priority, order.due_s

    @property
    def all_released(self) -> bool:
        """Whether every order of the cycle has arrived (all its tasks exist)."""
        return self._tasks_made >= self.model.config.orders.n_tasks and not self._bursts

    def step(self) -> None:
        """Release the orders that arrive by now, batch them and create their tasks."""
        now = self.model.time_s
        n_tasks = self.model.config.orders.n_tasks
        poisson = self.model.config.orders.arrival == "poisson"
        while self._tasks_made < n_tasks and self._next_arrival_s <= now:
            self._release(self._order(len(self.orders), self._n_lines(), self._next_arrival_s), n_tasks)
            if poisson:
                self._next_arrival_s += self._interarrival()
        while self._bursts and self._bursts[0].start_s <= now:  # faults.order_bursts: extra orders at once
            burst = self._bursts.pop(0)
            left = burst.n_lines
            while left > 0:
                n = min(left, self._n_lines())
                self._release(self._order(len(self.orders), n, burst.start_s), None)
                left -= n

    def _release(self, order: Order, task_limit: int | None) -> None:
        """An order arrives: batch it to a station and make its tasks.

        Only the lines that fit ``task_limit`` are kept.
        """
        model = self.model
        order.station = self._batch(order)
        merge = model.config.orders.merge_lines
        made, merged, new_keys, keep, merges = self._tasks_made, self._merged, set(), [], []
        for line in order.lines:  # which lines fit: a line that merges into an open task costs no task
            key = (line.shelf, order.station)
            task = self._open_key.get(key)
            can_merge = merge and (task_limit is None or merged < task_limit)  # at most n_tasks merged lines
            joins = can_merge and (
                key in new_keys or (task is not None and task.id in model.picking.open_tasks)
            )
            if joins:
                merged += 1
            else:
                if task_limit is not None and made >= task_limit:
                    break
                made += 1
                new_keys.add(key)
            keep.append(line)
            merges.append(joins)
        order.lines = keep
        self._merged = merged
        self.orders.append(order)
        model.info.orders[order.id] = order
        model.bus.publish(Topic.ORDER_ARRIVED, self.unique_id, order=order.id, lines=len(order.lines))
        for line, joins in zip(order.lines, merges, strict=True):
            self._line_to_task(order, line, joins)

    def _batch(self, order: Order) -> int:
        """The station for ``order`` by the batching rule, among the open stations (all, if none is open)."""
        rule = self.model.config.orders.batching
        n = len(self.station_load_s)
        open_st = [s.index for s in self.model.stations if s.in_service] or list(range(n))
        if rule == "round_robin":
            s = open_st[self._rr % len(open_st)]
            self._rr += 1
            return s
        if rule == "shelf_affinity":
            votes = np.zeros(n)
            for line in order.lines:
                for s in open_st:
                    if (line.shelf, s) in self._open_key:
                        votes[s] += 1
            if votes.max() > 0:
                return int(np.argmax(votes))
        return min(open_st, key=lambda s: (self.station_load_s[s], s))

    def _on_rerouted(self, msg) -> None:
        """A task moved to another station: it no longer takes lines for its old (shelf, station)."""
        task = self.model.info.tasks[msg.payload["task"]]
        key = (task.shelf, msg.payload["closed"])
        if self._open_key.get(key) is task:
            del self._open_key[key]

    def _line_to_task(self, order: Order, line: OrderLine, merge: bool) -> None:
        """Turn ``line`` into a new task, or (``merge``) add it to the open task of its shelf and station."""
        model = self.model
        cfg = model.config
        station = order.station
        self.station_load_s[station] += line.qty * cfg.stations.pick_s_per_item
        key = (line.shelf, station)
        if merge:
            task = self._open_key[key]
            task.lines.append(line)
            task.priority = max(task.priority, line.priority)
            if line.due_s is not None and (task.due_s is None or line.due_s < task.due_s):
                task.due_s = line.due_s
            model.picking.update_task(task)
            return
        self._tasks_made += 1
        self.station_load_s[station] += cfg.stations.pick_setup_s
        tid = len(model.info.tasks)
        revenue = float(self.order_rng.uniform(cfg.orders.revenue_min, cfg.orders.revenue_max))
        shelf_cell = int(model.layout.shelf_cells[line.shelf])
        layout = model.layout
        station_cell = layout.station_cells[station]
        carry = layout.distance(shelf_cell, station_cell, True)
        back = layout.distance(station_cell, shelf_cell, True)
        reserve = cfg.energy.move_pct * min(
            layout.distance(shelf_cell, c, False) for c in layout.charger_cells
        )
        task = Task(
            tid,
            line.shelf,
            station,
            [line],
            revenue,
            model.time_s,
            carry_cells=carry,
            return_cells=back,
            reserve=reserve,
            priority=line.priority,
            due_s=line.due_s,
        )
        task.mark(task.state, model.time_s)
        model.info.tasks[tid] = task
        self._open_key[key] = task
        model.bus.publish(
            Topic.TASK_CREATED,
            self.unique_id,
            model.picking.unique_id,
            task=tid,
            order=order.id,
            shelf=line.shelf,
            station=station,
        )

    def __repr__(self) -> str:
        return (
            f"OrderProcessing(orders={len(self.orders)}, "
            f"tasks={self._tasks_made}/{self.model.config.orders.n_tasks})"
        )
