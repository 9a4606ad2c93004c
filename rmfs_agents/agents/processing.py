"""Processing-layer agent (paper Section 2, layer 1): the order-processing agent.

When an order arrives the order-processing agent batches it to a picking station by a configurable
rule and turns its order lines into picking tasks:

* ``round_robin``: stations in turn;
* ``least_loaded``: the station with the least picking work (seconds) assigned so far;
* ``shelf_affinity``: the station that already has open tasks on the most of the order's shelves
  (so one shelf trip serves several lines), falling back to least loaded.

With ``merge_lines`` an order line whose shelf already has an open (unassigned) task for the same
station joins that task instead of creating a new shelf trip. The whole cycle's orders are drawn at
the start from the model's seed: all at time 0 (``batch``, the paper's allocation cycle) or with
exponential inter-arrival times (``poisson``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from mesa import Agent

from rmfs_agents.bus import Topic
from rmfs_agents.entities import Order, OrderLine, Task

if TYPE_CHECKING:
    from rmfs_agents.model import RMFSModel


class OrderProcessingAgent(Agent):
    """Receives orders, batches them to stations and creates the picking tasks.

    Attributes:
        pending: Orders not yet arrived, in arrival order.
        station_load_s: Picking seconds batched to each station so far.
        sku_shelf: Shelf id storing each SKU.
    """

    def __init__(self, model: RMFSModel) -> None:
        super().__init__(model)
        cfg = model.config
        rng = model.rng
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
        self.pending: list[Order] = self._draw_orders()
        self._next = 0
        self.released = 0
        self._open_key: dict[tuple[int, int], Task] = {}
        model.bus.subscribe(Topic.TASK_REROUTED, self._on_rerouted)

    def _draw_orders(self) -> list[Order]:
        """All orders of the cycle, ``n_tasks`` order lines in total."""
        model = self.model
        oc = model.config.orders
        rng = model.rng
        orders: list[Order] = []
        lines_left = oc.n_tasks
        t = 0.0
        while lines_left > 0:
            n_lines = min(lines_left, int(rng.integers(oc.lines_per_order_min, oc.lines_per_order_max + 1)))
            order = self._order(len(orders), n_lines, t)
            if oc.arrival == "poisson":
                t += float(rng.exponential(3600.0 / oc.arrival_rate_per_h))
                order.arrival_s = t
            orders.append(order)
            lines_left -= n_lines
        return self._draw_bursts(orders)

    def _order(self, oid: int, n_lines: int, arrival_s: float) -> Order:
        """One order of ``n_lines`` random SKUs arriving at ``arrival_s``."""
        oc = self.model.config.orders
        rng = self.model.rng
        skus = rng.choice(self._n_skus, size=n_lines, replace=n_lines > self._n_skus, p=self._sku_p)
        lines = [
            OrderLine(oid, int(s), int(rng.integers(oc.items_per_line_min, oc.items_per_line_max + 1)),
                      int(self.sku_shelf[s]))
            for s in skus
        ]
        return Order(oid, lines, arrival_s)

    def _draw_bursts(self, orders: list[Order]) -> list[Order]:
        """Add the configured order bursts (``faults.order_bursts``) and sort all orders by arrival."""
        oc = self.model.config.orders
        rng = self.model.rng
        for burst in self.model.config.faults.order_bursts:
            left = burst.n_lines
            while left > 0:
                n_lines = min(left, int(rng.integers(oc.lines_per_order_min, oc.lines_per_order_max + 1)))
                orders.append(self._order(len(orders), n_lines, burst.start_s))
                left -= n_lines
        orders.sort(key=lambda o: (o.arrival_s, o.id))
        return orders

    @property
    def all_released(self) -> bool:
        """Whether every order of the cycle has arrived."""
        return self._next >= len(self.pending)

    def step(self) -> None:
        """Release the orders that have arrived by now, batch them and create their tasks."""
        model = self.model
        now = model.time_s
        while self._next < len(self.pending) and self.pending[self._next].arrival_s <= now:
            order = self.pending[self._next]
            self._next += 1
            self.released += 1
            model.info.orders[order.id] = order
            model.bus.publish(Topic.ORDER_ARRIVED, self.unique_id, order=order.id, lines=len(order.lines))
            order.station = self._batch(order)
            for line in order.lines:
                self._line_to_task(order, line)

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

    def _line_to_task(self, order: Order, line: OrderLine) -> None:
        model = self.model
        cfg = model.config
        station = order.station
        self.station_load_s[station] += line.qty * cfg.stations.pick_s_per_item
        key = (line.shelf, station)
        task = self._open_key.get(key)
        if cfg.orders.merge_lines and task is not None and task.id in model.picking.open_tasks:
            task.lines.append(line)
            model.picking.update_task(task)
            return
        self.station_load_s[station] += cfg.stations.pick_setup_s
        tid = len(model.info.tasks)
        revenue = float(model.rng.uniform(cfg.orders.revenue_min, cfg.orders.revenue_max))
        shelf_cell = int(model.layout.shelf_cells[line.shelf])
        layout = model.layout
        station_cell = layout.station_cells[station]
        carry = layout.distance(shelf_cell, station_cell, True)
        back = layout.distance(station_cell, shelf_cell, True)
        reserve = cfg.energy.move_pct * min(layout.distance(shelf_cell, c, False) for c in layout.charger_cells)
        task = Task(tid, line.shelf, station, [line], revenue, model.time_s, carry_cells=carry, return_cells=back,
                    reserve=reserve)
        task.mark(task.state, model.time_s)
        model.info.tasks[tid] = task
        self._open_key[key] = task
        model.bus.publish(Topic.TASK_CREATED, self.unique_id, model.picking.unique_id, task=tid, order=order.id,
                          shelf=line.shelf, station=station)

    def __repr__(self) -> str:
        return f"OrderProcessing(released={self._next}/{len(self.pending)} orders, tasks={len(self.model.info.tasks)})"
