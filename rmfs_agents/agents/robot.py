"""The robot agent (paper Section 2, execution layer): a Kiva-style mobile robot and its state machine.

A robot that is assigned a task drives to
the shelf, lifts it (``SHELF_PICKED_UP`` to the shelf agent), carries it to the picking station
(``ARRIVED_AT_STATION``), is picked (``PICK_DONE`` from the station), carries the shelf back and
sets it down (``SHELF_RETURNED``, ``TASK_COMPLETED``). Below the battery threshold a robot takes no
new task, asks a charger for a ticket (``CHARGE_REQUESTED``) and waits parked off the aisles until the
charger calls it forward (``CHARGE_GRANTED``), drives in, charges (``CHARGING_STARTED``) and returns to
service (``CHARGING_DONE``).

Energy is a hard invariant: a robot that would need more energy than it has for a move, a lift or a
second of standing stops where it is with an empty battery (an *energy stop*: ``ROBOT_FAULT`` with
``reason="energy"``), is recovered after ``faults.robot_repair_s`` with the battery a technician gives it
(up to the threshold, counted as rescue energy) and carries on; its battery never goes below zero.

A robot writes only its own state; it reports that state to the information-management agent's
registry (one row per robot) and tells the environment agent where it wants to go; the environment
agent moves the whole fleet, one cell per robot and tick at most (:mod:`rmfs_agents.warehouse.traffic`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mesa.discrete_space import CellAgent

from rmfs_agents.bus import Message, Topic
from rmfs_agents.entities import RobotState, Task, TaskState

if TYPE_CHECKING:
    import numpy as np

    from rmfs_agents.world import Warehouse

_MOVING = frozenset(
    {
        RobotState.TO_SHELF,
        RobotState.CARRYING,
        RobotState.RETURNING,
        RobotState.TO_CHARGER,
        RobotState.PARKING,
    }
)
#: States in which the environment agent may move a robot this tick (driving, or parked and pushable).
_MAY_MOVE = _MOVING | {RobotState.IDLE, RobotState.CHARGE_QUEUE, RobotState.STATION_WAIT}
_IDLE, _HOLDING, _CHARGING = RobotState.IDLE, RobotState.HOLDING, RobotState.CHARGING
_LIFTING, _SETTING_DOWN, _FAULT = RobotState.LIFTING, RobotState.SETTING_DOWN, RobotState.FAULT
#: States in which a tick without mail changes nothing: no energy is used, no timer runs, the robot
#: cannot break down or be moved, and the station sends the next message (queued at it, being picked).
_PASSIVE = frozenset({RobotState.QUEUEING, RobotState.PICKING})
#: States in which a robot may break down (driving or idle; not while it works at a shelf, station or
#: charger).
_BREAKABLE = _MOVING | {RobotState.IDLE}

#: Events that are not messages: the environment agent moved the robot onto its goal cell; the work in
#: progress (lift, set-down, hold, charge, repair) is done; the battery fell below the threshold while
#: idle; the robot breaks down; (opportunistic charging) it has been idle long enough to charge by choice.
ARRIVED, WORK_DONE, LOW_BATTERY, BREAKDOWN = "arrived", "work_done", "low_battery", "breakdown"
CHARGE_AHEAD = "charge_ahead"
#: Idle for ``traffic.watchdog_s`` while tasks wait, with a battery below the charge target: no task fits
#: its battery (Eq. 4), so it charges rather than wait for ever above the threshold.
STARVED = "starved"

_S = RobotState
#: The robot's whole state machine: (state, event) -> the method that takes the transition. What a
#: robot does within a state each tick (drain, count down, charge) is in :meth:`RobotAgent.step`.
TRANSITIONS: dict[tuple[RobotState, Topic | str], str] = {
    # the life of a task
    (_S.IDLE, Topic.TASK_ASSIGNED): "_start_task",
    (_S.PARKING, Topic.TASK_ASSIGNED): "_start_task",
    (_S.HOLDING, Topic.TASK_ASSIGNED): "_chain_task",
    (_S.TO_SHELF, ARRIVED): "_at_shelf",
    (_S.LIFTING, WORK_DONE): "_lifted",
    (_S.TO_SHELF, Topic.STATION_GRANTED): "_station_granted",
    (_S.LIFTING, Topic.STATION_GRANTED): "_station_granted",
    (_S.STATION_WAIT, Topic.STATION_GRANTED): "_station_granted",
    (_S.FAULT, Topic.STATION_GRANTED): "_station_granted",
    (_S.TO_SHELF, Topic.TASK_REROUTED): "_ask_again",
    (_S.STATION_WAIT, Topic.TASK_REROUTED): "_ask_again",
    (_S.FAULT, Topic.TASK_REROUTED): "_rerouted_while_down",
    (_S.CARRYING, ARRIVED): "_arrive_station",
    (_S.CARRYING, Topic.TASK_REROUTED): "_carry_to_station",
    (_S.QUEUEING, Topic.TASK_REROUTED): "_carry_to_station",
    (_S.QUEUEING, Topic.PICK_STARTED): "_pick_started",
    (_S.PICKING, Topic.PICK_DONE): "_picked",
    (_S.HOLDING, WORK_DONE): "_return_shelf",
    (_S.RETURNING, ARRIVED): "_set_down",
    (_S.SETTING_DOWN, WORK_DONE): "_shelf_home",
    # energy
    (_S.IDLE, LOW_BATTERY): "_request_charge",
    (_S.IDLE, CHARGE_AHEAD): "_charge_by_choice",
    (_S.IDLE, STARVED): "_request_charge",
    (_S.IDLE, Topic.CHARGE_ORDERED): "_charge_ordered",
    (_S.PARKING, Topic.CHARGE_ORDERED): "_charge_ordered",
    (_S.CHARGE_QUEUE, Topic.CHARGE_GRANTED): "_called_to_charger",
    (_S.FAULT, Topic.CHARGE_GRANTED): "_called_while_down",
    (_S.TO_CHARGER, ARRIVED): "_start_charging",
    (_S.CHARGING, WORK_DONE): "_charged",
    (_S.TO_CHARGER, Topic.CHARGER_DOWN): "_charger_down",
    (_S.FAULT, Topic.CHARGER_DOWN): "_charger_down_while_down",
    (_S.CHARGE_QUEUE, Topic.CHARGER_DOWN): "_charger_down",
    (_S.CHARGING, Topic.CHARGER_DOWN): "_charger_down",
    (_S.PARKING, ARRIVED): "_parked",
    # faults (breakable states: driving or idle)
    **{(s, BREAKDOWN): "_fault" for s in sorted(_BREAKABLE)},
    (_S.FAULT, WORK_DONE): "_repaired",
}
#: Messages that every state that can receive them must handle (a missing transition is a bug).
_MUST_HANDLE = frozenset({Topic.TASK_ASSIGNED, Topic.PICK_STARTED, Topic.PICK_DONE, Topic.CHARGE_GRANTED})


class RobotAgent(CellAgent):
    """A Kiva-style mobile robot.

    It runs its own state machine (the life of a task, charging, breakdowns), written down whole in
    :data:`TRANSITIONS` and taken by :meth:`on`, and tells the environment agent where it wants to go;
    the environment agent moves it (:meth:`moved_to`).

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

    def __init__(self, model: Warehouse, idx: int, cell: int, battery: float) -> None:
        super().__init__(model)
        self.idx = idx
        self.c = cell
        self.home = cell
        self.battery = float(battery)
        #: Battery at the start of the cycle (the lower bound's charging term needs it).
        self.start_battery = float(battery)
        self.state = RobotState.IDLE
        self.task: Task | None = None
        self.shelf = -1
        self.goal = -1
        self.timer = 0
        self.charger = -1
        #: Whether the current charging trip is opportunistic (may end early when work waits).
        self.by_choice = False
        #: The level at which the current (or next) charge ends: ``energy.charge_target_pct`` unless a
        #: scheduling decision ordered "charge now to T" (``energy.charge_options_pct``).
        self.charge_target = float(model.config.energy.charge_target_pct)
        #: The station whose place this robot holds for its task (-1: none yet), and the one it asked.
        self.place = -1
        self.place_asked = -1
        #: Tick at which the robot last became idle (opportunistic charging waits for a long idle).
        self.idle_since = 0
        self.fault_resume: RobotState | None = None
        self.next_fault_tick = model.fault_interval_ticks()
        self.distance = 0
        self.energy_used = 0.0
        self.charging_events = 0
        self.faults = 0
        #: Energy stops: times the battery ran dry (each also counts as a fault).
        self.energy_stops = 0
        #: Energy (%) given by technicians after energy stops (it was not charged at a charger).
        self.rescue_pct = 0.0
        #: Ticks spent broken down or stopped without energy.
        self.fault_ticks = 0
        self._dry = False
        self._rescue = False
        self.cell = model.cells[cell]
        cfg = model.config
        self._move_pct = cfg.energy.move_pct
        self._move_loaded_pct = cfg.energy.move_loaded_pct
        self._idle_pct = cfg.energy.idle_pct_per_s * cfg.tick_s
        e = cfg.energy
        self._opportunistic = e.charging == "opportunistic"
        self._ahead_ticks = e.opportunistic_idle_s / cfg.tick_s
        self._starve_ticks = cfg.traffic.watchdog_s / cfg.tick_s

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

    def _drain(self, pct: float) -> bool:
        """Pay ``pct`` of energy; False (and an energy stop at the end of the tick) if the battery cannot."""
        if pct <= 0:
            return True
        if pct > self.battery + 1e-12:
            self.energy_used += self.battery
            self.battery = 0.0
            self._dry = True
            return False
        self.battery = max(0.0, self.battery - pct)
        self.energy_used += pct
        return True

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
        self.idle_since = self.model.steps
        self._set_state(RobotState.IDLE)

    def moved_to(self, cell: int, empty: np.ndarray | None = None) -> None:
        """The environment agent moved this robot one cell.

        It pays the energy, and arrives if that is its goal.

        Args:
            cell: The cell it is on now.
            empty: The grid's ``empty`` layer, flat (:meth:`WarehouseGrid.empty_flat`; the environment
                agent fetches it once per tick for the whole fleet); looked up if not given.
        """
        model = self.model
        if empty is None:
            empty = model.grid.empty_flat()
        # Mesa's ``CellAgent.cell = ...`` inlined (remove from the old cell, add to the new, keep the
        # grid's ``empty`` layer): the same grid afterwards, without its property calls and list copies
        old = self._mesa_cell
        old._agents.remove(self)
        if not old._agents:  # the layer changes only when a cell empties or fills
            empty[model.empty_index[self.c]] = True
        self.c = cell
        new = model.cells[cell]
        self._mesa_cell = new
        if not new._agents:
            empty[model.empty_index[cell]] = False
        new._agents.append(self)
        self.distance += 1
        pct = self._move_loaded_pct if self.shelf >= 0 else self._move_pct
        if 0 < pct <= self.battery + 1e-12:  # :meth:`_drain`'s usual case, inlined (the same arithmetic)
            left = self.battery - pct
            self.battery = left if left > 0.0 else 0.0  # max(0.0, left), without the call
            self.energy_used += pct
        else:
            self._drain(pct)
        model.info.pos[self.idx] = cell
        if cell == self.goal and self.state in _MOVING:
            self.on(ARRIVED)
            model.info.report_robot(self)

    # ----------------------------------------------------------------------------- step
    def step(self) -> None:
        """Handle mail, then do one tick of the current activity (the events it raises go to :meth:`on`)."""
        model = self.model
        if self._dry:  # the battery ran dry in the last move or second of standing: stop, before anything
            self._energy_stop()
        if model.bus.mailboxes.get(self.unique_id):  # most ticks bring no mail
            for msg in model.bus.receive(self.unique_id):
                self.on(msg.topic, msg)
        elif self.state in _PASSIVE:  # waiting at a station without mail: nothing changes this tick
            return
        if model.steps >= self.next_fault_tick and self.state in _BREAKABLE:
            self.on(BREAKDOWN)
        st = self.state
        if st in _MOVING:  # the common case first (arrival itself is taken in :meth:`moved_to`)
            if self.c == self.goal:
                self.on(ARRIVED)
        elif st is _IDLE:
            self._drain(self._idle_pct)
            if self.battery < model.config.energy.threshold_pct:
                self.on(LOW_BATTERY)
            elif self._opportunistic and self._wants_charge():
                self.on(CHARGE_AHEAD)
            elif (
                model.steps - self.idle_since >= self._starve_ticks
                and model.picking.open_tasks
                and self.battery < model.config.energy.charge_target_pct
            ):
                self.on(STARVED)
        elif st is _HOLDING:
            self._drain(self._idle_pct)
            self.timer -= 1
            if self.timer < 0:
                self.on(WORK_DONE)
        elif st is _LIFTING or st is _SETTING_DOWN or st is _FAULT:
            self.timer -= 1
            if self.timer <= 0:
                self.on(WORK_DONE)
        elif st is _CHARGING:
            e = model.config.energy
            self.battery = min(100.0, self.battery + e.charge_pct_per_s * model.config.tick_s)
            if self.battery >= self.charge_target or (
                self.by_choice and self.battery >= e.opportunistic_resume_pct and self._work_waits()
            ):
                self.on(WORK_DONE)
        # QUEUEING at the station, PICKING, CHARGE_QUEUE: the station or charger sends the next message
        st = self.state
        if st is _FAULT:
            self.fault_ticks += 1
        elif st in _MAY_MOVE and self.battery < (
            self._move_loaded_pct if self.shelf >= 0 else self._move_pct
        ):  # not enough for one more cell: stop before the fleet moves
            self._energy_stop()
        info = model.info  # ``info.report_robot(self)``, inlined: the cell is reported by every move
        info.battery[self.idx] = self.battery
        if self.state is not info.state_of[self.idx]:
            info.report_robot(self)

    # ----------------------------------------------------------------------------- the state machine
    def on(self, event: Topic | str, msg: Message | None = None) -> None:
        """Take the transition of :data:`TRANSITIONS` for the current state and ``event``.

        Args:
            event: A message topic from the mailbox, or one of :data:`ARRIVED`, :data:`WORK_DONE`,
                :data:`LOW_BATTERY`, :data:`BREAKDOWN`.
            msg: The message, for a topic.

        A message the current state has no transition for is ignored, except the ones that must never be
        lost (:data:`_MUST_HANDLE`): those are recorded as an invariant violation.
        """
        name = TRANSITIONS.get((self.state, event))
        if name is None:
            if event in _MUST_HANDLE:
                self.model.invariant_violation(f"robot {self.idx} in state {self.state.name} got {event}")
            return
        getattr(self, name)(msg)

    # task: assigned -> to shelf -> lift -> carry -> queue -> pick -> (hold ->) return -> set down
    def _start_task(self, msg: Message) -> None:
        model = self.model
        self.task = task = model.tasks[msg.payload["task"]]
        task.mark(TaskState.TO_SHELF, model.time_s)
        self._go(int(model.layout.shelf_cells[task.shelf]), RobotState.TO_SHELF)

    def _at_shelf(self, msg: None = None) -> None:
        """Under the task's shelf: lift it if the station has called, else wait here (pushable, unloaded)."""
        if self.place == self.task.station:
            self._lift()
        else:
            self._wait_for_station()

    def _chain_task(self, msg: Message) -> None:
        """Holding a shelf after a pick: take the next task on the same shelf straight to its station."""
        model = self.model
        self._publish_completed(handover=True)
        self.task = task = model.tasks[msg.payload["task"]]
        task.mark(TaskState.CARRYING, model.time_s)
        self._carry_to_station()

    def _lift(self, msg: None = None) -> None:
        self._shelf_work(RobotState.LIFTING, self.model.config.fleet.lift_s)

    def _shelf_work(self, state: RobotState, seconds: float) -> None:
        """Lift or set down a shelf: the lift energy, then ``seconds`` of work (done at once if zero)."""
        model = self.model
        if model.config.energy.lift_pct > self.battery:  # not enough to lift or set down: stop here
            self._dry = True
            self._energy_stop()
            return
        self._drain(model.config.energy.lift_pct)
        self._work(state, model.ticks(seconds))
        if self.timer <= 0:
            self.on(WORK_DONE)

    def _lifted(self, msg: None = None) -> None:
        model = self.model
        self.shelf = self.task.shelf
        model.bus.publish(
            Topic.SHELF_PICKED_UP,
            self.unique_id,
            model.shelves[self.shelf].unique_id,
            task=self.task.id,
            shelf=self.shelf,
        )
        self.task.mark(TaskState.CARRYING, model.time_s)
        self._carry_to_station()

    def _ask_station(self, at_once: bool = False) -> None:
        """Ask the task's station for a place (``at_once``: admitted now, see :meth:`Facility._ticket`).

        The request says how long the robot needs from its shelf to the station (lift and loaded drive)
        and how long its pick takes, so that the station can call it just in time.
        """
        model = self.model
        task = self.task
        station = model.stations[task.station]
        self.place_asked = task.station
        drive_s = (
            model.ticks(model.config.fleet.lift_s) * model.config.tick_s
            + model.layout.distance(int(model.layout.shelf_cells[task.shelf]), station.c, True)
            * model.config.tick_s
        )
        model.bus.publish(
            Topic.STATION_REQUESTED,
            self.unique_id,
            station.unique_id,
            robot=self.idx,
            at_once=at_once,
            drive_s=float(drive_s),
            pick_s=float(model.pick_seconds(task)),
        )

    def _wait_for_station(self, msg: Message | None = None) -> None:
        """Wait under the task's shelf, unloaded and parked (others may push it), for the station's call.

        Waiting unloaded keeps the robot movable: a robot standing still for long under a shelf would
        block the way of the robots driving under the shelves.
        """
        if self.place_asked != self.task.station:
            self._ask_station()
        self.goal = self.model.env.park(self, int(self.model.layout.shelf_cells[self.task.shelf]))
        self._set_state(RobotState.STATION_WAIT)

    def _return_place(self) -> None:
        """Give back the place (or the request) at the task's station: the task goes back unassigned."""
        if self.place_asked >= 0:
            station = self.model.stations[self.place_asked]
            self.model.bus.publish(Topic.PLACE_RETURNED, self.unique_id, station.unique_id, robot=self.idx)
        self.place = self.place_asked = -1

    def _ask_again(self, msg: Message) -> None:
        """The task was rerouted (its station closed) before the lift: ask the new station instead."""
        self._return_place()
        self._ask_station()

    def _station_granted(self, msg: Message) -> None:
        """A station has a place for this robot: take it if it is the task's station, else give it back."""
        index = msg.payload["index"]
        if self.task is None or index != self.task.station or self.place_asked != index:
            self.model.bus.publish(Topic.PLACE_RETURNED, self.unique_id, msg.sender, robot=self.idx)
            return
        self.place = index
        home = int(self.model.layout.shelf_cells[self.task.shelf])
        if self.state is RobotState.STATION_WAIT:
            if self.c == home:
                self._lift()
            else:  # pushed away while it waited: back under the shelf first
                self._go(home, RobotState.TO_SHELF)
        elif self.state is RobotState.FAULT and self.fault_resume is RobotState.STATION_WAIT:
            self.goal = home
            self.fault_resume = RobotState.TO_SHELF

    def _carry_to_station(self, msg: Message | None = None) -> None:
        """Carry the shelf to the task's station (already there: join its queue).

        A chained task or one rerouted by a closure takes its place at once: its robot is at a station or
        on its way already, and waiting for a call would keep it in the way.
        """
        if self.place != self.task.station:
            self._return_place()  # a place at the station it was rerouted from
            self._ask_station(at_once=True)
            self.place = self.task.station
        if self.task.station == self.model.station_at.get(self.c, -1):
            self._arrive_station()
        else:
            self._go(self.model.layout.station_cells[self.task.station], RobotState.CARRYING)

    def _arrive_station(self, msg: None = None) -> None:
        self.task.mark(TaskState.AT_STATION, self.model.time_s)
        self._work(RobotState.QUEUEING)
        station = self.model.stations[self.task.station]
        self.model.bus.publish(
            Topic.ARRIVED_AT_STATION, self.unique_id, station.unique_id, task=self.task.id, robot=self.idx
        )

    def _pick_started(self, msg: Message) -> None:
        self._set_state(RobotState.PICKING)

    def _picked(self, msg: Message) -> None:
        """Picked: hold the shelf one epoch if another task needs it, else take it home.

        The station took its place back with the pick.
        """
        self.place = self.place_asked = -1
        self.task.mark(TaskState.PICKED, self.model.time_s)
        if self.model.picking.has_open_task_on_shelf(self.shelf):
            self._work(RobotState.HOLDING, 1)  # offered the same-shelf tasks in the next epoch
        else:
            self._return_shelf()

    def _return_shelf(self, msg: None = None) -> None:
        self.task.mark(TaskState.RETURNING, self.model.time_s)
        self._go(int(self.model.layout.shelf_cells[self.shelf]), RobotState.RETURNING)

    def _set_down(self, msg: None = None) -> None:
        self._shelf_work(RobotState.SETTING_DOWN, self.model.config.fleet.set_down_s)

    def _shelf_home(self, msg: None = None) -> None:
        model = self.model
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

    def _publish_completed(self, handover: bool) -> None:
        self.model.bus.publish(
            Topic.TASK_COMPLETED, self.unique_id, task=self.task.id, robot=self.idx, handover=handover
        )

    # energy: low -> ticket (parked, off the aisles) -> called -> to charger -> charging -> parking -> idle
    def _request_charge(self, msg: Message | None = None) -> None:
        """Below the threshold: ask the best charger in service for a ticket and wait parked for its call.

        With every charger out of service it waits parked and asks again next tick.
        """
        model = self.model
        if self.state is not RobotState.TO_CHARGER and self.state is not RobotState.CHARGE_QUEUE:
            model.bus.publish(Topic.BATTERY_LOW, self.unique_id, battery=round(self.battery, 3))
        self.charger = model.info.choose_charger(self)
        if self.charger < 0:
            self._idle()  # every charger is out of service: wait parked, try again next tick
            return
        self._wait_for_charger()

    def _wait_for_charger(self) -> None:
        """Send the ticket request to :attr:`charger` and wait parked where the robot blocks nobody."""
        model = self.model
        charger = model.chargers[self.charger]
        model.bus.publish(Topic.CHARGE_REQUESTED, self.unique_id, charger.unique_id, robot=self.idx)
        self.goal = model.env.park(self)
        self._set_state(RobotState.CHARGE_QUEUE)

    def _called_to_charger(self, msg: Message) -> None:
        """The charger has room for this robot now: drive in (through its queue lane to the bay)."""
        self._go(self.model.layout.charger_cells[self.charger], RobotState.TO_CHARGER)

    def _called_while_down(self, msg: Message) -> None:
        """Called by the charger while broken down: drive in once repaired."""
        self.goal = int(self.model.layout.charger_cells[self.charger])
        self.fault_resume = RobotState.TO_CHARGER

    def _wants_charge(self) -> bool:
        """Opportunistic charging: idle long enough, below the level, and a charger bay is free now."""
        e = self.model.config.energy
        return (
            self.battery < e.opportunistic_below_pct
            and self.model.steps - self.idle_since >= self._ahead_ticks
            and self.model.info.free_charger(self) >= 0
        )

    def _charge_by_choice(self, msg: None = None) -> None:
        """Idle with no task: charge now, at a charger nobody waits for, rather than later mid-cycle."""
        self.charger = self.model.info.free_charger(self)
        self.model.info.take_charger(self.charger)
        self.by_choice = True
        self.model.bus.publish(
            Topic.BATTERY_LOW, self.unique_id, battery=round(self.battery, 3), by_choice=True
        )
        self._wait_for_charger()

    def _charge_ordered(self, msg: Message) -> None:
        """The scheduling layer decided "charge now to ``msg.target``" (charging as a decision).

        The robot takes a ticket at the best charger like a robot below its threshold, but its charge
        ends at the ordered level. With every charger out of service the order lapses (it stays free).
        """
        charger = self.model.info.choose_charger(self)
        if charger < 0:
            return
        self.charger = charger
        self.charge_target = float(msg.payload["target"])
        self._wait_for_charger()

    def _work_waits(self) -> bool:
        """Whether a robot charging by choice is needed: tasks wait for robots, or a robot for its bay."""
        model = self.model
        if model.chargers[self.charger].queue:
            return True
        return len(model.picking.open_tasks) > len(model.info.free_robots())

    def _start_charging(self, msg: None = None) -> None:
        """On the bay (the lane lets one robot at a time onto it): charge."""
        self._dry = False  # it reached the bay: an empty battery is charged, not a stop
        self.charging_events += 1
        self._work(RobotState.CHARGING)
        charger = self.model.chargers[self.charger]
        self.model.bus.publish(Topic.CHARGING_STARTED, self.unique_id, charger.unique_id, robot=self.idx)

    def _charged(self, msg: None = None) -> None:
        model = self.model
        charger = model.chargers[self.charger]
        model.bus.publish(
            Topic.CHARGING_DONE, self.unique_id, charger.unique_id, battery=round(self.battery, 3)
        )
        self.charger = -1
        self.by_choice = False
        self.charge_target = float(model.config.energy.charge_target_pct)
        self._go(model.env.park(self, self.home), RobotState.PARKING)

    def _charger_down(self, msg: Message) -> None:
        """Its charger went out of service: find another one (or, charged enough, go back to work)."""
        self.charger = -1
        if self.battery >= self.model.config.energy.threshold_pct and self.state is RobotState.CHARGING:
            self.by_choice = False
            self.charge_target = float(self.model.config.energy.charge_target_pct)
            self._go(self.model.env.park(self, self.home), RobotState.PARKING)
        else:
            self._request_charge()

    def _parked(self, msg: None = None) -> None:
        self._idle()

    # faults: breakdown -> fault -> repaired -> resume
    def _fault(self, msg: None = None) -> None:
        """Break down where it stands.

        A task whose shelf it has not lifted yet goes back to be re-allocated.
        """
        model = self.model
        self.faults += 1
        resume: RobotState | None = self.state
        if self.state is RobotState.TO_SHELF:
            self._give_task_back()
            resume = None
        elif self.state is RobotState.PARKING or self.state is RobotState.IDLE:
            resume = None
        self.fault_resume = resume
        model.bus.publish(Topic.ROBOT_FAULT, self.unique_id, robot=self.idx, state=self.state.name)
        self._work(RobotState.FAULT, model.ticks(model.config.faults.robot_repair_s))
        self.next_fault_tick = float("inf")

    def _give_task_back(self) -> None:
        """Stopped before lifting the task's shelf: the task goes back to be allocated again."""
        model = self.model
        self._return_place()
        model.bus.publish(
            Topic.TASK_RELEASED, self.unique_id, model.picking.unique_id, task=self.task.id, robot=self.idx
        )
        self.task = None

    def _energy_stop(self) -> None:
        """The battery ran dry: stop where it stands (a fault with ``reason="energy"``), never below 0 %.

        The task goes on after the rescue (as after a breakdown); a robot that had not lifted its shelf
        yet gives its task back.
        """
        model = self.model
        self._dry = False
        self._rescue = True
        self.energy_stops += 1
        state = self.state
        resume: RobotState | None = state
        if state is RobotState.TO_SHELF:
            self._give_task_back()
            resume = None
        elif state in (RobotState.PARKING, RobotState.IDLE, RobotState.HOLDING):
            resume = RobotState.HOLDING if state is RobotState.HOLDING else None
        elif state is RobotState.CHARGE_QUEUE or state is RobotState.STATION_WAIT:
            resume = state
        self.faults += 1
        self.fault_resume = resume
        model.bus.publish(
            Topic.ROBOT_FAULT, self.unique_id, robot=self.idx, state=state.name, reason="energy"
        )
        self._work(RobotState.FAULT, model.ticks(model.config.faults.robot_repair_s))

    def _rerouted_while_down(self, msg: Message) -> None:
        """Its task's station closed while this robot is broken down: give that place back now.

        Carrying the shelf, it takes a place at the new station at once and heads there once repaired;
        waiting at its shelf (an energy stop), it asks the new station when repaired. A place kept at the
        closed station would never be given back (the robot is picked elsewhere).
        """
        self._return_place()
        if self.fault_resume is RobotState.CARRYING:
            self._ask_station(at_once=True)
            self.place = self.task.station
            self.goal = int(self.model.layout.station_cells[self.task.station])

    def _charger_down_while_down(self, msg: Message) -> None:
        """Its charger went out of service while this robot is broken down: ask again once repaired."""
        self.charger = -1
        if self.fault_resume in (RobotState.TO_CHARGER, RobotState.CHARGE_QUEUE):
            self.fault_resume = None  # idle below the threshold: it asks for a charger again

    def _repaired(self, msg: None = None) -> None:
        model = self.model
        model.bus.publish(Topic.ROBOT_REPAIRED, self.unique_id, robot=self.idx)
        resume = self.fault_resume
        self.fault_resume = None
        self.next_fault_tick = model.steps + model.fault_interval_ticks()
        if self._rescue:  # an energy stop: the technician leaves it at the threshold
            self._rescue = False
            given = min(100.0, max(model.config.energy.threshold_pct, model.info.rescue_need_pct(self)))
            self.rescue_pct += max(0.0, given - self.battery)
            self.battery = max(self.battery, given)
        if resume is None or resume is RobotState.IDLE:
            self._idle()
        elif resume is RobotState.HOLDING:
            self._work(RobotState.HOLDING, 1)
        elif resume is RobotState.CHARGE_QUEUE:
            self.goal = model.env.park(self)
            self._set_state(RobotState.CHARGE_QUEUE)
        elif resume is RobotState.STATION_WAIT:
            self._wait_for_station()
        else:
            self._go(self.goal, resume)

    def __repr__(self) -> str:
        task = self.task.id if self.task else None
        return (
            f"Robot({self.idx}, at={self.model.layout.xy(self.c)}, {self.state.name}, "
            f"battery={self.battery:.1f}%, task={task}, shelf={self.shelf})"
        )
