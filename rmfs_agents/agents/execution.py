"""Execution-layer agents (paper Section 2, layer 3): robots, shelves, charging stations, picking stations.

They have equal status and cooperate through the bus: a robot that is assigned a task drives to
the shelf, lifts it (``SHELF_PICKED_UP`` to the shelf agent), carries it to the picking station
(``ARRIVED_AT_STATION``), is picked (``PICK_DONE`` from the station), carries the shelf back and
sets it down (``SHELF_RETURNED``, ``TASK_COMPLETED``). Below the battery threshold a robot takes no
new task, asks a charging station for a bay (``CHARGE_REQUESTED``), queues, charges and returns to
service (``CHARGING_DONE``).

A robot writes only its own state; it reports that state to the information-management agent's
registry (one row per robot) and tells the environment agent where it wants to go; the environment
agent moves the whole fleet, one cell per robot and tick at most (:mod:`rmfs_agents.traffic`).
"""

from __future__ import annotations

from collections import deque
from enum import IntEnum
from typing import TYPE_CHECKING

from mesa.discrete_space import CellAgent, FixedAgent

from rmfs_agents.bus import Message, Topic
from rmfs_agents.entities import Task, TaskState

if TYPE_CHECKING:
    from rmfs_agents.model import RMFSModel


class RobotState(IntEnum):
    """What a robot is doing (used for colours, KPIs and time-by-state)."""

    IDLE = 0
    TO_SHELF = 1
    LIFTING = 2
    CARRYING = 3
    QUEUEING = 4
    PICKING = 5
    HOLDING = 6
    RETURNING = 7
    SETTING_DOWN = 8
    TO_CHARGER = 9
    CHARGE_QUEUE = 10
    CHARGING = 11
    PARKING = 12
    FAULT = 13


#: States in which a robot may be offered a task (f_i = 1).
FREE_STATES = frozenset({RobotState.IDLE, RobotState.PARKING, RobotState.HOLDING})
#: States counted as productive work for utilisation.
BUSY_STATES = frozenset(
    {
        RobotState.TO_SHELF,
        RobotState.LIFTING,
        RobotState.CARRYING,
        RobotState.QUEUEING,
        RobotState.PICKING,
        RobotState.HOLDING,
        RobotState.RETURNING,
        RobotState.SETTING_DOWN,
    }
)
_MOVING = frozenset(
    {
        RobotState.TO_SHELF,
        RobotState.CARRYING,
        RobotState.RETURNING,
        RobotState.TO_CHARGER,
        RobotState.PARKING,
    }
)
#: States in which a robot may break down (driving or idle; not while it works at a shelf, station or
#: charger).
_BREAKABLE = _MOVING | {RobotState.IDLE}


class RobotAgent(CellAgent):
    """A Kiva-style mobile robot.

    It runs its own state machine (the life of a task, charging, breakdowns) and tells the
    environment agent where it wants to go; the environment agent moves it (:meth:`moved_to`).

    Attributes:
        idx: Row of this robot in the fleet registry (0..I-1).
        c: Current flat cell.
        home: Parking cell it returns to after charging.
        battery: Remaining energy B_i in percent.
        state: A :class:`RobotState`.
        task: The one task it holds (Eq. 2), or ``None``.
        shelf: Shelf id it carries, -1 if none.
        goal: Cell it drives to (-1 while it has none).
        charger: Charger index it is bound for, -1 if none.
    """

    def __init__(self, model: RMFSModel, idx: int, cell: int, battery: float) -> None:
        super().__init__(model)
        self.idx = idx
        self.c = cell
        self.home = cell
        self.battery = float(battery)
        self.state = RobotState.IDLE
        self.task: Task | None = None
        self.shelf = -1
        self.goal = -1
        self.timer = 0
        self.charger = -1
        self.fault_resume: RobotState | None = None
        self.next_fault_tick = model.fault_interval_ticks()
        self.distance = 0
        self.energy_used = 0.0
        self.charging_events = 0
        self.faults = 0
        self.cell = model.cells[cell]
        cfg = model.config
        self._move_pct = cfg.energy.move_pct
        self._move_loaded_pct = cfg.energy.move_loaded_pct
        self._idle_pct = cfg.energy.idle_pct_per_s * cfg.tick_s

    # ----------------------------------------------------------------------------- helpers
    @property
    def loaded(self) -> bool:
        """Whether the robot carries a shelf (loaded robots use aisles only)."""
        return self.shelf >= 0

    @property
    def remaining_cells(self) -> int:
        """Cells left to its current goal (0 when it has none or is there)."""
        if self.state not in _MOVING or self.goal < 0:
            return 0
        return int(self.model.env.planner.distance(self.idx))

    def _set_state(self, state: RobotState) -> None:
        self.state = state
        self.model.info.report_robot(self)

    def _drain(self, pct: float) -> None:
        if pct <= 0:
            return
        if pct > self.battery:
            self.model.invariant_violation(f"robot {self.idx} battery would go below zero")
            pct = self.battery
        self.battery -= pct
        self.energy_used += pct

    def _go(self, goal: int, state: RobotState) -> None:
        """Start a driving leg to ``goal``."""
        self.goal = int(goal)
        self.model.env.go(self, self.goal)
        self._set_state(state)

    def _work(self, state: RobotState, ticks: int = 0) -> None:
        """Stand still and work (lift, set down, wait at a station or charger, charge, be repaired)."""
        self.timer = ticks
        self.model.env.hold(self)
        self._set_state(state)

    def _idle(self) -> None:
        self.goal = self.model.env.park(self)
        self._set_state(RobotState.IDLE)

    def moved_to(self, cell: int) -> None:
        """The environment agent moved this robot one cell.

        It pays the energy, and arrives if that is its goal.
        """
        self.c = cell
        self.cell = self.model.cells[cell]
        self.distance += 1
        self._drain(self._move_loaded_pct if self.shelf >= 0 else self._move_pct)
        self.model.info.pos[self.idx] = cell
        if cell == self.goal and self.state in _MOVING:
            self._arrived()
            self.model.info.report_robot(self)

    # ----------------------------------------------------------------------------- mail
    def _handle(self, msg: Message) -> None:
        topic = msg.topic
        model = self.model
        if topic is Topic.TASK_ASSIGNED:
            task = model.tasks[msg.payload["task"]]
            if self.state is RobotState.HOLDING:  # chain a task on the shelf we hold
                self._publish_completed(handover=True)
                self.task = task
                task.mark(TaskState.CARRYING, model.time_s)
                if task.station == self._station_index_here():
                    self._arrive_station()
                else:
                    self._go(model.layout.station_cells[task.station], RobotState.CARRYING)
                return
            self.task = task
            task.mark(TaskState.TO_SHELF, model.time_s)
            self._go(int(model.layout.shelf_cells[task.shelf]), RobotState.TO_SHELF)
        elif topic is Topic.PICK_DONE:
            self.task.mark(TaskState.PICKED, model.time_s)
            if model.picking.has_open_task_on_shelf(self.shelf):
                self._work(RobotState.HOLDING, 1)  # offered the same-shelf tasks in the next epoch
            else:
                self._return_shelf()
        elif topic is Topic.PICK_STARTED:
            self._set_state(RobotState.PICKING)
        elif topic is Topic.TASK_REROUTED:  # its station closed: carry the shelf to another one
            if self.state in (RobotState.CARRYING, RobotState.QUEUEING):
                if self.task.station == self._station_index_here():
                    self._arrive_station()
                else:
                    self._go(model.layout.station_cells[self.task.station], RobotState.CARRYING)
        elif topic is Topic.CHARGE_GRANTED:
            self._set_state(RobotState.CHARGING)
            charger = model.chargers[self.charger]
            model.bus.publish(Topic.CHARGING_STARTED, self.unique_id, charger.unique_id, robot=self.idx)
        elif topic is Topic.CHARGER_DOWN and self.state in (
            RobotState.TO_CHARGER,
            RobotState.CHARGE_QUEUE,
            RobotState.CHARGING,
        ):  # its charger went out of service: find another one
            self.charger = -1
            if self.battery >= model.config.energy.threshold_pct and self.state is RobotState.CHARGING:
                self._go(model.env.park(self, self.home), RobotState.PARKING)
            else:
                self._request_charge()

    def _station_index_here(self) -> int:
        return self.model.station_at.get(self.c, -1)

    def _publish_completed(self, handover: bool) -> None:
        self.model.bus.publish(
            Topic.TASK_COMPLETED, self.unique_id, task=self.task.id, robot=self.idx, handover=handover
        )

    def _return_shelf(self) -> None:
        self.task.mark(TaskState.RETURNING, self.model.time_s)
        self._go(int(self.model.layout.shelf_cells[self.shelf]), RobotState.RETURNING)

    def _arrive_station(self) -> None:
        self.task.mark(TaskState.AT_STATION, self.model.time_s)
        self._work(RobotState.QUEUEING)
        station = self.model.stations[self.task.station]
        self.model.bus.publish(
            Topic.ARRIVED_AT_STATION, self.unique_id, station.unique_id, task=self.task.id, robot=self.idx
        )

    def _request_charge(self) -> None:
        """Below the threshold: drive to the best charger in service (or wait where it is if none is)."""
        model = self.model
        if self.state is not RobotState.TO_CHARGER and self.state is not RobotState.CHARGE_QUEUE:
            model.bus.publish(Topic.BATTERY_LOW, self.unique_id, battery=round(self.battery, 3))
        self.charger = model.info.choose_charger(self)
        if self.charger < 0:
            self._idle()  # every charger is out of service: wait parked, try again next tick
            return
        self._go(model.layout.charger_cells[self.charger], RobotState.TO_CHARGER)

    # ----------------------------------------------------------------------------- step
    def step(self) -> None:
        """Handle mail, then do one tick of the current activity."""
        model = self.model
        if model.bus.pending(self.unique_id):
            for msg in model.bus.receive(self.unique_id):
                self._handle(msg)
        st = self.state
        if model.steps >= self.next_fault_tick and st in _BREAKABLE:
            self._fault()
            st = self.state
        if st is RobotState.IDLE:
            self._drain(self._idle_pct)
            if self.battery < model.config.energy.threshold_pct:
                self._request_charge()
        elif st in _MOVING:
            if self.c == self.goal:
                self._arrived()
        elif st is RobotState.HOLDING:
            self._drain(self._idle_pct)
            self.timer -= 1
            if self.timer < 0:
                self._return_shelf()
        elif st is RobotState.LIFTING or st is RobotState.SETTING_DOWN or st is RobotState.FAULT:
            self.timer -= 1
            if self.timer <= 0:
                self._timer_done()
        elif st is RobotState.CHARGING:
            e = model.config.energy
            self.battery = min(100.0, self.battery + e.charge_pct_per_s * model.config.tick_s)
            if self.battery >= e.charge_target_pct:
                charger = model.chargers[self.charger]
                model.bus.publish(
                    Topic.CHARGING_DONE, self.unique_id, charger.unique_id, battery=round(self.battery, 3)
                )
                self.charger = -1
                self._go(model.env.park(self, self.home), RobotState.PARKING)
        # QUEUEING at the station, PICKING, CHARGE_QUEUE: the station or charger sends the next message
        model.info.report_robot(self)

    def _arrived(self) -> None:
        st = self.state
        model = self.model
        if st is RobotState.TO_SHELF:
            self._drain(model.config.energy.lift_pct)
            self._work(RobotState.LIFTING, model.ticks(model.config.fleet.lift_s))
            if self.timer <= 0:
                self._timer_done()
        elif st is RobotState.CARRYING:
            self._arrive_station()
        elif st is RobotState.RETURNING:
            self._drain(model.config.energy.lift_pct)
            self._work(RobotState.SETTING_DOWN, model.ticks(model.config.fleet.set_down_s))
            if self.timer <= 0:
                self._timer_done()
        elif st is RobotState.TO_CHARGER:
            self.charging_events += 1
            charger = model.chargers[self.charger]
            self._work(RobotState.CHARGE_QUEUE)
            model.bus.publish(Topic.CHARGE_REQUESTED, self.unique_id, charger.unique_id, robot=self.idx)
        elif st is RobotState.PARKING:
            self._idle()

    def _timer_done(self) -> None:
        st = self.state
        model = self.model
        if st is RobotState.LIFTING:
            self.shelf = self.task.shelf
            model.bus.publish(
                Topic.SHELF_PICKED_UP,
                self.unique_id,
                model.shelves[self.shelf].unique_id,
                task=self.task.id,
                shelf=self.shelf,
            )
            self.task.mark(TaskState.CARRYING, model.time_s)
            self._go(model.layout.station_cells[self.task.station], RobotState.CARRYING)
        elif st is RobotState.SETTING_DOWN:
            shelf = self.shelf
            self.shelf = -1
            model.bus.publish(
                Topic.SHELF_RETURNED,
                self.unique_id,
                model.shelves[shelf].unique_id,
                task=self.task.id,
                shelf=shelf,
            )
            self._publish_completed(handover=False)
            self.task = None
            self._idle()
        elif st is RobotState.FAULT:
            model.bus.publish(Topic.ROBOT_REPAIRED, self.unique_id, robot=self.idx)
            resume = self.fault_resume
            self.fault_resume = None
            self.next_fault_tick = model.steps + model.fault_interval_ticks()
            if resume is None or resume is RobotState.IDLE:
                self._idle()
            else:
                self._go(self.goal, resume)

    def _fault(self) -> None:
        """Break down where it stands.

        A task whose shelf it has not lifted yet goes back to be re-allocated.
        """
        model = self.model
        self.faults += 1
        resume = self.state
        if self.state is RobotState.TO_SHELF:
            model.bus.publish(
                Topic.TASK_RELEASED,
                self.unique_id,
                model.picking.unique_id,
                task=self.task.id,
                robot=self.idx,
            )
            self.task = None
            resume = None
        elif self.state is RobotState.PARKING or self.state is RobotState.IDLE:
            resume = None
        self.fault_resume = resume
        model.bus.publish(Topic.ROBOT_FAULT, self.unique_id, robot=self.idx, state=self.state.name)
        self._work(RobotState.FAULT, model.ticks(model.config.faults.robot_repair_s))
        self.next_fault_tick = float("inf")

    def __repr__(self) -> str:
        task = self.task.id if self.task else None
        return (
            f"Robot({self.idx}, at={self.model.layout.xy(self.c)}, {self.state.name}, "
            f"battery={self.battery:.1f}%, task={task}, shelf={self.shelf})"
        )


class ShelfAgent(CellAgent):
    """A movable shelf with its SKUs. It sits on its storage cell or rides on a robot."""

    def __init__(self, model: RMFSModel, shelf_id: int, cell: int, skus: list[int]) -> None:
        super().__init__(model)
        self.shelf_id = shelf_id
        self.home = cell
        self.skus = skus
        self.carried_by: int | None = None
        self.trips = 0
        self.cell = model.cells[cell]

    def receive(self, msg: Message) -> None:
        """React to ``SHELF_PICKED_UP`` / ``SHELF_RETURNED`` addressed to this shelf (shelves do not step)."""
        if msg.topic is Topic.SHELF_PICKED_UP:
            self.carried_by = msg.sender
            self.trips += 1
        else:
            self.carried_by = None

    @property
    def at_home(self) -> bool:
        """Whether the shelf stands on its storage cell."""
        return self.carried_by is None

    def __repr__(self) -> str:
        where = "home" if self.carried_by is None else f"on robot {self.carried_by}"
        return f"Shelf({self.shelf_id}, {where}, skus={len(self.skus)})"


def _windows(model: RMFSModel, spans: list[tuple[float, float]]) -> list[tuple[int, int]]:
    """Out-of-service windows ``(start_s, duration_s)`` as ``[first tick, end tick)`` pairs."""
    return sorted((model.ticks(s), model.ticks(s + d)) for s, d in spans)


class _Facility(FixedAgent):
    """A station or charger that may be out of service for configured windows (``faults`` in the config)."""

    _down_topic: Topic
    _up_topic: Topic

    def __init__(self, model: RMFSModel, index: int, cell: int, windows: list[tuple[float, float]]) -> None:
        super().__init__(model)
        self.index = index
        self.c = cell
        self.cell = model.cells[cell]
        self._windows = _windows(model, windows)
        self.in_service = True

    def _update_service(self) -> None:
        """Open or close by the configured windows; announce each change on the bus."""
        t = self.model.steps
        up = not any(a <= t < b for a, b in self._windows)
        if up != self.in_service:
            self.in_service = up
            self.model.bus.publish(
                self._up_topic if up else self._down_topic, self.unique_id, index=self.index
            )


class PickingStationAgent(_Facility):
    """A picking station with its picker: robots queue in its lane, are picked one at a time, leave.

    The robot being picked stands on the station cell; the next ones wait in the station's queue lane,
    one per cell, in arrival order. The station times each pick. While the station is closed
    (``faults.station_closures``) it starts no pick; the picking agent moves its tasks elsewhere.
    """

    _down_topic = Topic.STATION_CLOSED
    _up_topic = Topic.STATION_OPENED

    def __init__(self, model: RMFSModel, index: int, cell: int) -> None:
        spans = [
            (w.start_s, w.duration_s) for w in model.config.faults.station_closures if w.station == index
        ]
        super().__init__(model, index, cell, spans)
        self.current: tuple[int, int, int] | None = None  # (robot unique id, ticks left, task id)
        self.queue: deque[tuple[int, int]] = deque()  # (robot unique id, task id) arrived, waiting
        self.busy_ticks = 0
        self.picked_items = 0
        self.picked_tasks = 0

    def step(self) -> None:
        """Start the pick of an arrived robot, or count down the pick in progress."""
        model = self.model
        if self._windows:
            self._update_service()
        for msg in model.bus.receive(self.unique_id):
            if msg.topic is Topic.ARRIVED_AT_STATION:
                self.queue.append((msg.sender, msg.payload["task"]))
        if self.current is None:
            if not self.queue or not self.in_service:
                return
            robot, task_id = self.queue.popleft()
            if model.tasks[task_id].station != self.index:  # rerouted while it waited here
                return
            ticks = model.ticks(model.pick_seconds(model.tasks[task_id]))
            self.current = (robot, max(1, ticks), task_id)
            model.bus.publish(Topic.PICK_STARTED, self.unique_id, robot, task=task_id)
        robot, left, task_id = self.current
        self.busy_ticks += 1
        left -= 1
        if left <= 0:
            task = model.tasks[task_id]
            self.picked_items += task.items
            self.picked_tasks += 1
            self.current = None
            model.bus.publish(Topic.PICK_DONE, self.unique_id, robot, task=task_id, items=task.items)
        else:
            self.current = (robot, left, task_id)

    @property
    def queue_length(self) -> int:
        """Robots assigned to this station's tasks that have not been picked yet.

        The current one is included.
        """
        return int(self.model.info.station_bound[self.index])

    def __repr__(self) -> str:
        return (
            f"PickingStation({self.index}, at={self.model.layout.xy(self.c)}, bound={self.queue_length}, "
            f"waiting={[r for r, _ in self.queue]}, picking={self.current}, open={self.in_service})"
        )


class ChargingStationAgent(_Facility):
    """A charger with one bay and a queue lane in front of it.

    It is out of service in ``faults.charger_outages``.
    """

    _down_topic = Topic.CHARGER_DOWN
    _up_topic = Topic.CHARGER_UP

    def __init__(self, model: RMFSModel, index: int, cell: int) -> None:
        spans = [(w.start_s, w.duration_s) for w in model.config.faults.charger_outages if w.charger == index]
        super().__init__(model, index, cell, spans)
        self.queue: deque[int] = deque()
        self.charging: int | None = None
        self.sessions = 0
        self.busy_ticks = 0

    def step(self) -> None:
        """Grant queued requests, track the bay, count occupancy; on an outage send its robots elsewhere."""
        model = self.model
        bus = model.bus
        if self._windows:
            was = self.in_service
            self._update_service()
            if was and not self.in_service:
                for r in model.robots:
                    if r.charger == self.index:
                        bus.publish(Topic.CHARGER_DOWN, self.unique_id, r.unique_id, index=self.index)
                self.charging = None
                self.queue.clear()
        for msg in bus.receive(self.unique_id):
            if msg.topic is Topic.CHARGE_REQUESTED:
                self.queue.append(msg.sender)
            elif msg.topic is Topic.CHARGING_DONE:
                self.charging = None
                self.sessions += 1
        if self.charging is None and self.queue and self.in_service:
            self.charging = self.queue.popleft()
            bus.publish(Topic.CHARGE_GRANTED, self.unique_id, self.charging, charger=self.index)
        if self.charging is not None:
            self.busy_ticks += 1

    def __repr__(self) -> str:
        return (
            f"ChargingStation({self.index}, charging={self.charging}, queue={list(self.queue)}, "
            f"in_service={self.in_service})"
        )
