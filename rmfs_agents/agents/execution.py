"""Execution-layer agents (paper Section 2, layer 3): robots, shelves, charging stations, picking stations.

They have equal status and cooperate through the bus: a robot that is assigned a task drives to
the shelf, lifts it (``SHELF_PICKED_UP`` to the shelf agent), carries it to the picking station
(``ARRIVED_AT_STATION``), is picked (``PICK_DONE`` from the station), carries the shelf back and
sets it down (``SHELF_RETURNED``, ``TASK_COMPLETED``). Below the battery threshold a robot takes no
new task, asks a charging station for a bay (``CHARGE_REQUESTED``), queues, charges and returns to
service (``CHARGING_DONE``).

A robot writes only its own state; it reports that state to the information-management agent's
registry (one row per robot) and asks the environment agent for each move (one robot per cell).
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
    {RobotState.TO_SHELF, RobotState.CARRYING, RobotState.RETURNING, RobotState.TO_CHARGER, RobotState.PARKING}
)


class RobotAgent(CellAgent):
    """A Kiva-style mobile robot.

    Attributes:
        idx: Row of this robot in the fleet registry (0..I-1).
        c: Current flat cell.
        home: Parking cell it returns to after charging.
        battery: Remaining energy B_i in percent.
        state: A :class:`RobotState`.
        task: The one task it holds (Eq. 2), or ``None``.
        shelf: Shelf id it carries, -1 if none.
        path: Remaining cells of the current leg, *reversed* (next cell last).
        wait: Consecutive ticks it could not move.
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
        self.path: list[int] = []
        self.goal = -1
        self.wait = 0
        self.timer = 0
        self.charger = -1
        self.fault_resume: RobotState | None = None
        self.next_fault_tick = model.fault_ticks_sample()
        self.distance = 0
        self.energy_used = 0.0
        self.charging_events = 0
        self._stepped_aside = False
        self.hold = 0
        self.cell = model.cells[cell]
        cfg = model.config
        self._move_pct = cfg.energy.move_pct
        self._move_loaded_pct = cfg.energy.move_loaded_pct
        self._idle_pct = cfg.energy.idle_pct_per_s * cfg.tick_s
        self._patience = cfg.fleet.wait_patience

    # ----------------------------------------------------------------------------- helpers
    @property
    def priority(self) -> tuple[bool, int]:
        """Right of way in a conflict (higher wins): loaded robots first, then the lower id."""
        return (self.shelf >= 0, -self.idx)

    def can_step_aside(self) -> bool:
        """Whether a free neighbouring cell exists that this robot may enter."""
        layout = self.model.layout
        through = layout.through_loaded if self.loaded else layout.through_unloaded
        occ = self.model.env.occupant
        return any(through[n] and occ[n] < 0 for n in layout.neighbors[self.c])

    @property
    def loaded(self) -> bool:
        """Whether the robot carries a shelf (loaded robots use aisles only)."""
        return self.shelf >= 0

    def _set_state(self, state: RobotState) -> None:
        self.state = state
        self.model.info.report_robot(self)

    def _drain(self, pct: float) -> None:
        if pct <= 0:
            return
        if pct > self.battery:
            self.model.invariant_violation(f"robot {self.unique_id} battery would go below zero")
            pct = self.battery
        self.battery -= pct
        self.energy_used += pct

    def _go(self, goal: int, state: RobotState) -> None:
        """Start a driving leg to ``goal``."""
        self.goal = goal
        path = self.model.layout.path(self.c, goal, self.loaded)
        if path is None:
            path = self.model.layout.detour(self.c, goal, self.loaded, self.model.env.occupant) or []
            if not path and self.c != goal:
                self.model.invariant_violation(f"robot {self.unique_id}: no path from {self.c} to {goal}")
        path.reverse()
        self.path = path
        self.wait = 0
        self._set_state(state)

    def _advance(self) -> bool:
        """Drive one cell along the path. Returns True when the leg's goal is reached."""
        if not self.path:
            return True
        nxt = self.path[-1]
        env = self.model.env
        if env.try_move(self, nxt):
            self.path.pop()
            self.c = nxt
            self.cell = self.model.cells[nxt]
            self.distance += 1
            self._drain(self._move_loaded_pct if self.shelf >= 0 else self._move_pct)
            if self.wait:
                self.wait = 0
                env.clear_wait(self)
            return not self.path
        self.wait += 1
        env.note_wait(self, nxt)
        if self.wait % self._patience == 0:
            self._replan()
        return False

    def _replan(self) -> None:
        """Blocked for ``wait_patience`` ticks: resolve the conflict with the robot in the way.

        * A robot standing still (idle, picking, charging) is driven around; an idle one is asked to
          make way.
        * Two moving robots in each other's way: the one with right of way (:attr:`priority`: loaded
          before unloaded, then lower id) waits; the other plans a detour that avoids the winner's
          next cells, or backs off and waits.
        """
        env = self.model.env
        blocker = env.blocker(self.path[-1])
        avoid: frozenset[int] | set[int] = frozenset()
        if blocker >= 0:
            other = self.model.robots[blocker]
            if not other.path:
                if other.state in (RobotState.IDLE, RobotState.HOLDING):
                    self.model.bus.publish(Topic.MAKE_WAY, self.unique_id, other.unique_id, cell=self.path[-1])
            elif self.priority < other.priority:
                avoid = {other.c, *other.path[-8:]}
            else:
                return  # right of way: the other robot yields
        detour = self.model.layout.detour(self.c, self.goal, self.loaded, env.occupant, avoid)
        if detour:
            detour.reverse()
            self.path = detour
            env.replans += 1
        elif avoid:
            self.back_off(avoid)

    def back_off(self, avoid: set[int] | frozenset[int] = frozenset()) -> bool:
        """Step to a free neighbouring cell off ``avoid`` and hold there for a while (yielding)."""
        if self.sidestep(avoid):
            self.hold = self._patience
            return True
        return False

    def sidestep(self, avoid: set[int] | frozenset[int] = frozenset()) -> bool:
        """Move to a free neighbouring cell this robot may enter (deadlock resolution, making way)."""
        layout = self.model.layout
        through = layout.through_loaded if self.loaded else layout.through_unloaded
        options = [n for n in layout.neighbors[self.c] if through[n] and n not in avoid]
        for n in options:
            if self.model.env.try_move(self, n):
                self.c = n
                self.cell = self.model.cells[n]
                self.distance += 1
                self._drain(self._move_loaded_pct if self.loaded else self._move_pct)
                self.wait = 0
                self.model.env.clear_wait(self)
                self._stepped_aside = True  # no second move in this tick
                if self.goal >= 0 and self.state in _MOVING:
                    self._go(self.goal, self.state)
                return True
        return False

    # ----------------------------------------------------------------------------- mail
    def _handle(self, msg: Message) -> None:
        if msg.topic is Topic.TASK_ASSIGNED:
            task = self.model.tasks[msg.payload["task"]]
            if self.state is RobotState.HOLDING:  # chain a task on the shelf we hold
                self._publish_completed(handover=True)
                self.task = task
                task.mark(TaskState.CARRYING, self.model.time_s)
                if task.station == self._station_index_here():
                    self._arrive_station()
                else:
                    self._go(self.model.layout.station_cells[task.station], RobotState.CARRYING)
                return
            self.task = task
            task.mark(TaskState.TO_SHELF, self.model.time_s)
            self._go(int(self.model.layout.shelf_cells[task.shelf]), RobotState.TO_SHELF)
        elif msg.topic is Topic.PICK_DONE:
            self.task.mark(TaskState.PICKED, self.model.time_s)
            if self.model.picking.has_open_task_on_shelf(self.shelf):
                self.timer = 1  # offered the same-shelf tasks in the next epoch, then returns the shelf
                self._set_state(RobotState.HOLDING)
            else:
                self._return_shelf()
        elif msg.topic is Topic.MAKE_WAY:
            if msg.payload.get("force"):
                self.back_off()
            elif self.state in (RobotState.IDLE, RobotState.HOLDING) and not self.path:
                self.sidestep()
        elif msg.topic is Topic.PICK_STARTED:
            self._set_state(RobotState.PICKING)
        elif msg.topic is Topic.CHARGE_GRANTED:
            self._set_state(RobotState.CHARGING)
            charger = self.model.chargers[self.charger]
            self.model.bus.publish(Topic.CHARGING_STARTED, self.unique_id, charger.unique_id, robot=self.unique_id)

    def _station_index_here(self) -> int:
        return self.model.station_at.get(self.c, -1)

    def _publish_completed(self, handover: bool) -> None:
        self.model.bus.publish(
            Topic.TASK_COMPLETED, self.unique_id, task=self.task.id, robot=self.unique_id, handover=handover
        )

    def _return_shelf(self) -> None:
        self.task.mark(TaskState.RETURNING, self.model.time_s)
        self._go(int(self.model.layout.shelf_cells[self.shelf]), RobotState.RETURNING)

    def _arrive_station(self) -> None:
        self.task.mark(TaskState.AT_STATION, self.model.time_s)
        self._set_state(RobotState.QUEUEING)
        station = self.model.stations[self.task.station]
        self.model.bus.publish(
            Topic.ARRIVED_AT_STATION, self.unique_id, station.unique_id, task=self.task.id, robot=self.unique_id
        )

    def _request_charge(self) -> None:
        model = self.model
        model.bus.publish(Topic.BATTERY_LOW, self.unique_id, battery=round(self.battery, 3))
        self.charger = model.info.choose_charger(self)
        self._go(model.layout.charger_cells[self.charger], RobotState.TO_CHARGER)

    # ----------------------------------------------------------------------------- step
    def step(self) -> None:
        """Handle mail, then do one tick of the current activity."""
        model = self.model
        if model.bus.pending(self.unique_id):
            for msg in model.bus.receive(self.unique_id):
                self._handle(msg)
            if self._stepped_aside:
                self._stepped_aside = False
                model.info.report_robot(self)
                return
        if model.steps >= self.next_fault_tick and self.state is not RobotState.FAULT:
            self._fault()
        st = self.state
        if st is RobotState.IDLE or st is RobotState.HOLDING:
            self._drain(self._idle_pct)
            if st is RobotState.IDLE and self.battery < model.config.energy.threshold_pct:
                self._request_charge()
            elif st is RobotState.HOLDING:
                self.timer -= 1
                if self.timer < 0:
                    self._return_shelf()
        elif st in _MOVING:
            if self.hold > 0:
                self.hold -= 1
            elif self._advance():
                self._arrived()
        elif st is RobotState.LIFTING or st is RobotState.SETTING_DOWN or st is RobotState.FAULT:
            self.timer -= 1
            if self.timer <= 0:
                self._timer_done()
        elif st is RobotState.CHARGING:
            self.battery = min(100.0, self.battery + model.config.energy.charge_pct_per_s * model.config.tick_s)
            if self.battery >= model.config.energy.charge_target_pct:
                charger = model.chargers[self.charger]
                model.bus.publish(
                    Topic.CHARGING_DONE, self.unique_id, charger.unique_id, battery=round(self.battery, 3)
                )
                self.charger = -1
                self._go(self.home, RobotState.PARKING)
        # PICKING: the station agent times the pick and sends PICK_DONE
        model.info.report_robot(self)

    def _arrived(self) -> None:
        st = self.state
        model = self.model
        ticks = model.ticks
        if st is RobotState.TO_SHELF:
            self.timer = ticks(model.config.fleet.lift_s)
            self._drain(model.config.energy.lift_pct)
            self._set_state(RobotState.LIFTING)
            if self.timer <= 0:
                self._timer_done()
        elif st is RobotState.CARRYING:
            self._arrive_station()
        elif st is RobotState.RETURNING:
            self.timer = ticks(model.config.fleet.set_down_s)
            self._drain(model.config.energy.lift_pct)
            self._set_state(RobotState.SETTING_DOWN)
            if self.timer <= 0:
                self._timer_done()
        elif st is RobotState.TO_CHARGER:
            self.charging_events += 1
            charger = model.chargers[self.charger]
            model.bus.publish(Topic.CHARGE_REQUESTED, self.unique_id, charger.unique_id, robot=self.unique_id)
            self._set_state(RobotState.CHARGE_QUEUE)
        elif st is RobotState.PARKING:
            self._set_state(RobotState.IDLE)

    def _timer_done(self) -> None:
        st = self.state
        model = self.model
        if st is RobotState.LIFTING:
            self.shelf = self.task.shelf
            model.bus.publish(
                Topic.SHELF_PICKED_UP, self.unique_id, model.shelves[self.shelf].unique_id,
                task=self.task.id, shelf=self.shelf,
            )
            self.task.mark(TaskState.CARRYING, model.time_s)
            self._go(model.layout.station_cells[self.task.station], RobotState.CARRYING)
        elif st is RobotState.SETTING_DOWN:
            shelf = self.shelf
            self.shelf = -1
            model.bus.publish(
                Topic.SHELF_RETURNED, self.unique_id, model.shelves[shelf].unique_id, task=self.task.id, shelf=shelf
            )
            self._publish_completed(handover=False)
            self.task = None
            self._set_state(RobotState.IDLE)
        elif st is RobotState.FAULT:
            model.bus.publish(Topic.ROBOT_REPAIRED, self.unique_id, robot=self.unique_id)
            resume = self.fault_resume or RobotState.IDLE
            self.fault_resume = None
            self.next_fault_tick = model.steps + model.fault_ticks_sample()
            self._set_state(resume)

    def _fault(self) -> None:
        self.fault_resume = self.state
        self.timer = self.model.ticks(self.model.config.fleet.repair_s)
        self.model.bus.publish(Topic.ROBOT_FAULT, self.unique_id, robot=self.unique_id, state=self.state.name)
        self._set_state(RobotState.FAULT)

    def __repr__(self) -> str:
        task = self.task.id if self.task else None
        return (
            f"Robot({self.unique_id}, at={self.model.layout.xy(self.c)}, {self.state.name}, "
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


class PickingStationAgent(FixedAgent):
    """A picking station with its picker: robots arrive, are picked one at a time, leave.

    The station cell stands for the station's queue lane: up to ``stations.buffer`` robots wait
    there in arrival order (FIFO) and are picked one at a time; a robot that finds the lane full
    waits at its door. The station times each pick.
    """

    def __init__(self, model: RMFSModel, index: int, cell: int) -> None:
        super().__init__(model)
        self.index = index
        self.c = cell
        self.cell = model.cells[cell]
        self.current: tuple[int, int, int] | None = None  # (robot unique id, ticks left, task id)
        self.queue: deque[tuple[int, int]] = deque()  # (robot unique id, task id) waiting in the lane
        self.busy_ticks = 0
        self.picked_items = 0
        self.picked_tasks = 0

    def step(self) -> None:
        """Start the pick of an arrived robot, or count down the pick in progress."""
        model = self.model
        for msg in model.bus.receive(self.unique_id):
            if msg.topic is Topic.ARRIVED_AT_STATION:
                self.queue.append((msg.sender, msg.payload["task"]))
        if self.current is None:
            if not self.queue:
                return
            robot, task_id = self.queue.popleft()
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
        """Robots assigned to this station's tasks that have not been picked yet (the current one included)."""
        return int(self.model.info.station_bound[self.index])

    def __repr__(self) -> str:
        return (
            f"PickingStation({self.index}, at={self.model.layout.xy(self.c)}, bound={self.queue_length}, "
            f"waiting={[r for r, _ in self.queue]}, picking={self.current})"
        )


class ChargingStationAgent(FixedAgent):
    """A charger with one bay; its cell stands for a queue lane of ``energy.charger_buffer`` robots (FIFO)."""

    def __init__(self, model: RMFSModel, index: int, cell: int) -> None:
        super().__init__(model)
        self.index = index
        self.c = cell
        self.cell = model.cells[cell]
        self.queue: deque[int] = deque()
        self.charging: int | None = None
        self.sessions = 0
        self.busy_ticks = 0

    def step(self) -> None:
        """Grant queued requests, track the bay, count occupancy."""
        bus = self.model.bus
        for msg in bus.receive(self.unique_id):
            if msg.topic is Topic.CHARGE_REQUESTED:
                self.queue.append(msg.sender)
            elif msg.topic is Topic.CHARGING_DONE:
                self.charging = None
                self.sessions += 1
        if self.charging is None and self.queue:
            self.charging = self.queue.popleft()
            bus.publish(Topic.CHARGE_GRANTED, self.unique_id, self.charging, charger=self.index)
        if self.charging is not None:
            self.busy_ticks += 1

    def __repr__(self) -> str:
        return f"ChargingStation({self.index}, charging={self.charging}, queue={list(self.queue)})"
