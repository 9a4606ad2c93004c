"""The information-management agent (paper Section 2, scheduling layer): the system-wide registry.

It holds the view every other agent queries: the fleet registry (position, state, battery of each robot,
one numpy row each), the task and order records, station queues. It learns task status from the bus.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from mesa import Agent

from rmfs_agents.bus import Message, Topic
from rmfs_agents.entities import FREE_STATES, Order, RobotState, Task, TaskState
from rmfs_agents.fleet import FleetSnapshot, RobotStart, ScenarioView, TaskSnapshot
from rmfs_agents.warehouse.geometry import station_legs, ticks

if TYPE_CHECKING:
    from rmfs_agents.agents.robot import RobotAgent
    from rmfs_agents.world import Warehouse

#: Task states before the pick ends: a same-shelf task may still be chained.
_BEFORE_PICK = frozenset(
    {RobotState.TO_SHELF, RobotState.LIFTING, RobotState.CARRYING, RobotState.QUEUEING, RobotState.PICKING}
)
_COMING_LUT = np.zeros(len(RobotState), dtype=bool)  # state code -> on its way to a station
_COMING_LUT[[int(RobotState.TO_SHELF), int(RobotState.LIFTING), int(RobotState.CARRYING)]] = True
_FREE_LUT = np.zeros(len(RobotState), dtype=bool)  # state code -> f_i
_FREE_LUT[[int(s) for s in FREE_STATES]] = True
_NO_ROWS = np.zeros(0, dtype=np.int64)
_NO_ROWS.flags.writeable = False


class InformationManagementAgent(Agent):
    """The registry of all agents' state (the paper's information-management agent).

    Attributes:
        pos: Flat cell of each robot, shape (I,).
        battery: Battery of each robot in percent, shape (I,).
        state: :class:`RobotState` code of each robot, shape (I,).
        state_time: Seconds each robot spent in each state, shape (I, len(RobotState)).
        tasks: Every task of the cycle by id.
        orders: Every order of the cycle by id.
        station_bound: Tasks per station assigned but not yet picked.
    """

    def __init__(self, model: Warehouse, n_robots: int, n_stations: int) -> None:
        super().__init__(model)
        self.pos = np.zeros(n_robots, dtype=np.int64)
        self.battery = np.zeros(n_robots, dtype=np.float64)
        self.state = np.zeros(n_robots, dtype=np.int8)
        self._state_time = np.zeros((n_robots, len(RobotState)), dtype=np.float64)
        #: Ticks not yet added to the state times (while no robot changes state); with a tick of a power
        #: of two seconds ``k`` ticks added at once give the same sums, bit for bit, as one at a time.
        self._pending = 0
        self._defer = math.frexp(model.config.tick_s)[0] == 0.5
        self.tasks: dict[int, Task] = {}
        self.orders: dict[int, Order] = {}
        self.station_bound = np.zeros(n_stations, dtype=np.int64)
        #: Each robot's state as last reported (Python objects: compared without numpy; read only, a robot
        #: compares its own before it reports), and the rows in a free state (f_i before the battery test).
        self.state_of: list[RobotState] = [RobotState.IDLE] * n_robots
        self._free: set[int] = set(range(n_robots))
        self._row_starts = np.arange(n_robots) * len(RobotState)  # flat index of each robot's row
        self._tick_s = model.config.tick_s
        self._view: ScenarioView | None = None
        self._free_chargers: tuple[int, list[int]] = (-1, [])
        bus = model.bus
        bus.subscribe(Topic.TASK_ASSIGNED, self._on_assigned)
        bus.subscribe(Topic.PICK_DONE, self._on_pick_done)
        bus.subscribe(Topic.TASK_RELEASED, self._on_pick_done)  # a broken robot gave its task back

    def report_robot(self, robot: RobotAgent) -> None:
        """A robot reports its own position, battery and state (its row of the registry)."""
        i = robot.idx
        self.pos[i] = robot.c
        self.battery[i] = robot.battery
        state = robot.state
        if state is not self.state_of[i]:  # the state row and the free ones change only here
            if self._pending:
                self._add_state_time()
            if state in FREE_STATES:
                self._free.add(i)
            else:
                self._free.discard(i)
            self.state_of[i] = state
            self.state[i] = state

    def _on_assigned(self, msg: Message) -> None:
        task = self.tasks[msg.payload["task"]]
        self.station_bound[task.station] += 1

    def _on_pick_done(self, msg: Message) -> None:
        task = self.tasks[msg.payload["task"]]
        self.station_bound[task.station] -= 1

    def count_states(self, states: frozenset[RobotState]) -> int:
        """Robots whose reported state is one of ``states`` (plain Python: KPIs read it every few ticks)."""
        return sum(1 for state in self.state_of if state in states)

    def free_robots(self) -> np.ndarray:
        """Registry rows of robots with f_i = 1 (free and not below the battery threshold)."""
        free = self._free
        if not free:  # most ticks: every robot at work (no numpy call for that)
            return _NO_ROWS
        thr = self.model.config.energy.threshold_pct
        if len(free) <= 32:  # a few: plain Python (numpy's per-call cost is larger), same rows in order
            battery = self.battery
            return np.array([i for i in sorted(free) if battery[i] >= thr], dtype=np.int64)
        mask = _FREE_LUT[self.state] & (self.battery >= thr)
        return np.flatnonzero(mask)

    def choose_charger(self, robot: RobotAgent) -> int:
        """The charger in service where ``robot`` would start charging soonest, among those it can reach.

        The time to the bay is the charge still owed to every robot ahead of it there (charging, called,
        or holding a ticket: ``(charge target - battery) / charge_pct_per_s`` each, the target
        ``charge_target_pct`` or the level a decision ordered) plus the drive;
        a charger farther than the battery reaches (with ``energy.energy_margin``) is not chosen while
        one within reach is. Ties go to the lower index.

        Returns:
            The charger index, -1 if every charger is out of service.
        """
        model = self.model
        cfg = model.config
        e = cfg.energy
        owed = self.charge_owed_s(robot)
        best, best_key = -1, (True, float("inf"))
        for j, ch in enumerate(model.chargers):
            if not ch.in_service:
                continue
            d = model.layout.distance(robot.c, ch.c, robot.loaded)
            far = d * e.move_pct * e.energy_margin > robot.battery
            key = (far, owed[j] + d * cfg.tick_s)
            if key < best_key:
                best, best_key = j, key
        return best

    def charge_owed_s(self, exclude: RobotAgent | None = None) -> np.ndarray:
        """Seconds of charge owed at each charger, shape (C,): the time until its bay is free.

        Each robot charging, called or holding a ticket at a charger (but ``exclude``) owes
        ``(its charge target - battery) / charge_pct_per_s``; its target is ``charge_target_pct`` or the
        level a decision ordered.
        """
        model = self.model
        rate = model.config.energy.charge_pct_per_s
        owed = np.zeros(len(model.chargers))
        for r in model.robots:
            if r.charger >= 0 and r is not exclude:
                owed[r.charger] += max(0.0, r.charge_target - r.battery) / rate
        return owed

    def rescue_need_pct(self, robot: RobotAgent) -> float:
        """Energy (%) ``robot`` needs to reach its nearest charger in service (``energy_margin`` included)."""
        model = self.model
        e = model.config.energy
        dist = [
            model.layout.distance(robot.c, ch.c, robot.loaded) for ch in model.chargers if ch.in_service
        ] or [model.layout.distance(robot.c, ch.c, robot.loaded) for ch in model.chargers]
        return float(min(dist)) * e.move_pct * e.energy_margin

    def free_charger(self, robot: RobotAgent) -> int:
        """The nearest charger in service that nobody charges at, waits for or drives to (-1 if none).

        Opportunistic charging takes only such a bay, so that it never delays a robot below the threshold.
        The free bays are found once per tick; :meth:`take_charger` removes the one a robot takes.
        """
        model = self.model
        if self._free_chargers[0] != model.steps:
            bound = {r.charger for r in model.robots if r.charger >= 0}
            free = [
                j
                for j, ch in enumerate(model.chargers)
                if ch.in_service
                and ch.charging is None
                and not ch.queue
                and not ch.admitted
                and j not in bound
            ]
            self._free_chargers = (model.steps, free)
        free = self._free_chargers[1]
        if not free:
            return -1
        return min(free, key=lambda j: (model.layout.distance(robot.c, model.chargers[j].c, robot.loaded), j))

    def take_charger(self, index: int) -> None:
        """A robot took charger ``index`` by choice: it is no longer free this tick."""
        free = self._free_chargers[1]
        if index in free:
            free.remove(index)

    # ----------------------------------------------------------------------------- what policies read
    def scenario_view(self) -> ScenarioView:
        """The scenario as a policy sees it when the model starts (``policy.reset(view)``).

        Lift and set-down are rounded up to whole ticks, as the robots do them.
        """
        model = self.model
        cfg = model.config
        tick = cfg.tick_s
        return ScenarioView(
            config=cfg,
            layout=model.layout,
            tick_s=tick,
            lift_s=float(ticks(cfg.fleet.lift_s, tick)) * tick,
            set_down_s=float(ticks(cfg.fleet.set_down_s, tick)) * tick,
            station_s=station_legs(model.layout) * tick,
            rng=model.rng,
        )

    def fleet_snapshot(self) -> FleetSnapshot:
        """The plannable robots of the whole fleet and the open tasks, now (read only; built on demand).

        :attr:`DecisionContext.fleet <rmfs_agents.decision.DecisionContext.fleet>` calls this the first
        time a policy reads it in an epoch.
        """
        if self._view is None:
            self._view = self.scenario_view()
        return FleetSnapshot(robots=self._plannable_robots(self._view), tasks=self._open_tasks())

    def station_forecast(self) -> tuple[np.ndarray, np.ndarray]:
        """When each station will have picked everything assigned to it, first come first served.

        The pick in progress ends first; the robots queueing follow in queue order; the robots on their
        way (to the shelf, lifting, carrying) arrive after their remaining legs (traffic-free) and are
        served in order of arrival. Each pick takes whole ticks, as the station times it.

        Returns:
            ``(free_s, backlog_s)``, shape (S,) each: seconds from now until the station is free, and the
            picking seconds assigned to it and not yet picked.
        """
        model = self.model
        tick = model.config.tick_s
        lift = model.ticks(model.config.fleet.lift_s) * tick
        n_s = len(model.stations)
        free = np.zeros(n_s)
        backlog = np.zeros(n_s)
        for s, station in enumerate(model.stations):
            if station.current is not None:
                free[s] = backlog[s] = station.current[1] * tick
            for _, tid in station.queue:
                pick = max(1, model.ticks(model.pick_seconds(model.tasks[tid]))) * tick
                free[s] += pick
                backlog[s] += pick
        coming: list[tuple[float, int, float]] = []
        for row in np.flatnonzero(_COMING_LUT[self.state]):  # registry: only robots on their way
            robot = model.robots[row]
            st, task = robot.state, robot.task
            if task is None:
                continue
            if st is RobotState.TO_SHELF:
                eta = (robot.remaining_cells + task.carry_cells) * tick + lift
            elif st is RobotState.LIFTING:
                eta = robot.timer * tick + task.carry_cells * tick
            elif st is RobotState.CARRYING:
                eta = robot.remaining_cells * tick
            else:
                continue
            coming.append((eta, task.station, max(1, model.ticks(model.pick_seconds(task))) * tick))
        for eta, s, pick in sorted(coming):
            free[s] = max(free[s], eta) + pick
            backlog[s] += pick
        return free, backlog

    def _plannable_robots(self, view: ScenarioView) -> dict[int, RobotStart]:
        """The plannable robots: registry row -> when and where each can start its next planned task.

        Free robots are available now (a robot holding a shelf after a pick: once it is home, unless it
        chains a task of that shelf); busy robots when their task's remaining legs are done; robots
        charging, faulted or about to need a charge are not plannable.

        Args:
            view: The scenario's timing constants (:meth:`scenario_view`).

        Returns:
            One :class:`RobotStart` per plannable robot, in registry order.
        """
        model = self.model
        cfg = model.config
        thr = cfg.energy.threshold_pct
        e = cfg.energy
        tick, lift, down = view.tick_s, view.lift_s, view.set_down_s
        layout = model.layout
        out: dict[int, RobotStart] = {}
        for robot in model.robots:
            st = robot.state
            task = robot.task
            if st in FREE_STATES and st is not RobotState.HOLDING:
                if robot.battery >= thr:
                    out[robot.idx] = RobotStart(0.0, -1, -1, 0.0, int(robot.c))
                continue
            if task is None or st not in (
                _BEFORE_PICK | {RobotState.HOLDING, RobotState.RETURNING, RobotState.SETTING_DOWN}
            ):
                continue
            home = int(layout.shelf_cells[task.shelf])
            back = task.return_cells * tick
            pick = model.pick_seconds(task)
            left = robot.remaining_cells
            path = left * tick
            wait = self.station_wait(robot)
            left_s, loaded_cells, lifts = {
                RobotState.TO_SHELF: (
                    path + lift + task.carry_cells * tick + pick + back + down,
                    task.carry_cells + task.return_cells,
                    2,
                ),
                RobotState.LIFTING: (
                    robot.timer * tick + task.carry_cells * tick + pick + back + down,
                    task.carry_cells + task.return_cells,
                    1,
                ),
                RobotState.CARRYING: (path + pick + back + down, left + task.return_cells, 1),
                RobotState.QUEUEING: (wait + pick + back + down, task.return_cells, 1),
                RobotState.PICKING: (wait + back + down, task.return_cells, 1),
                RobotState.HOLDING: (back + down, task.return_cells, 1),
                RobotState.RETURNING: (path + down, left, 1),
                RobotState.SETTING_DOWN: (robot.timer * tick, 0, 0),
            }[st]
            unloaded = left if st is RobotState.TO_SHELF else 0
            need = unloaded * e.move_pct + loaded_cells * e.move_loaded_pct + lifts * e.lift_pct
            if robot.battery - need < thr:
                continue  # it will go charging after this task
            chainable = st in _BEFORE_PICK or st is RobotState.HOLDING
            station = (
                model.station_at.get(int(robot.c), task.station) if st is RobotState.HOLDING else task.station
            )
            out[robot.idx] = RobotStart(
                float(left_s), task.shelf if chainable else -1, int(station), float(back), home
            )
        return out

    def station_wait(self, robot: RobotAgent) -> float:
        """Seconds until ``robot``'s pick ends at its station (the pick in progress and the queue ahead).

        Args:
            robot: A robot queueing or picking at its task's station.

        Returns:
            The wait in seconds (whole ticks).
        """
        model = self.model
        tick = model.config.tick_s
        station = model.stations[robot.task.station]
        wait = 0.0
        if station.current is not None:
            wait += station.current[1] * tick
            if station.current[0] == robot.unique_id:
                return wait
        for rid, tid in station.queue:
            if rid == robot.unique_id:
                break
            wait += float(max(1.0, ticks(model.pick_seconds(model.tasks[tid]), tick))) * tick
        return wait

    def _open_tasks(self) -> TaskSnapshot:
        """Read the open tasks, the busy shelves and the picking seconds bound to each station.

        Returns:
            The open tasks as arrays (empty arrays when none is open).
        """
        model = self.model
        tasks = list(model.picking.open_tasks.values())
        n_t = len(tasks)
        load = np.zeros(len(model.layout.station_cells))
        for t in self.tasks.values():
            if t.robot >= 0 and t.picked_s is None:
                load[t.station] += model.pick_seconds(t)
        busy_shelves = model.picking.busy_shelves
        return TaskSnapshot(
            ids=np.fromiter((t.id for t in tasks), dtype=np.int64, count=n_t),
            shelf=np.fromiter((t.shelf for t in tasks), dtype=np.int64, count=n_t),
            station=np.fromiter((t.station for t in tasks), dtype=np.int64, count=n_t),
            carry_cells=np.fromiter((t.carry_cells for t in tasks), dtype=np.float64, count=n_t),
            return_cells=np.fromiter((t.return_cells for t in tasks), dtype=np.float64, count=n_t),
            pick_s=np.fromiter((model.pick_seconds(t) for t in tasks), dtype=np.float64, count=n_t),
            busy=np.fromiter((t.shelf in busy_shelves for t in tasks), dtype=bool, count=n_t),
            station_load=load,
        )

    @property
    def state_time(self) -> np.ndarray:
        """Seconds each robot spent in each state, shape (I, len(RobotState))."""
        if self._pending:
            self._add_state_time()
        return self._state_time

    def _add_state_time(self) -> None:
        """Add the pending ticks to each robot's current state (one flat index)."""
        self._state_time.reshape(-1)[self._row_starts + self.state] += self._pending * self._tick_s
        self._pending = 0

    def step(self) -> None:
        """Accumulate time by state (vectorised over the fleet; added when a robot changes state)."""
        self._pending += 1
        if not self._defer:
            self._add_state_time()

    def __repr__(self) -> str:
        counts = np.bincount(self.state, minlength=len(RobotState))
        states = ", ".join(f"{RobotState(i).name.lower()}={n}" for i, n in enumerate(counts) if n)
        open_tasks = sum(1 for t in self.tasks.values() if t.state is not TaskState.DONE)
        return f"InformationManagement(tasks={len(self.tasks)}, open={open_tasks}, robots: {states})"
