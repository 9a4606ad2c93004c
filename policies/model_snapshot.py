"""What the sequence planners (``market``, ``ssi``) read from the simulation model, in one place.

A policy only sees the free robots of a decision context, but a planner plans for the whole fleet, so it
reads the model directly (read only). Every such read is here, nowhere else in the planners:

* :func:`planner_setup`: the layout and the timing constants (tick, lift, set-down, station legs);
* :func:`fleet_snapshot`: the plannable robots and when and where each becomes available;
* :func:`task_snapshot`: the open tasks as arrays, which shelves are busy, and the picking seconds
  already bound to each station.

:class:`policies.planner.SequencePlanner` turns these into cost arrays. The rules for a robot's
available time are in ``docs/market.md`` ("In the simulation").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from rmfs_agents.agents.execution import FREE_STATES, RobotState
from rmfs_agents.bound import station_legs, ticks

if TYPE_CHECKING:
    from rmfs_agents.layout import Layout

#: Task states before the pick ends: a same-shelf task may still be chained.
_BEFORE_PICK = frozenset(
    {RobotState.TO_SHELF, RobotState.LIFTING, RobotState.CARRYING, RobotState.QUEUEING, RobotState.PICKING}
)


@dataclass(frozen=True)
class PlannerSetup:
    """The static part of what a planner reads: the layout and the timing constants.

    Attributes:
        layout: The warehouse layout.
        tick_s: Seconds per tick.
        lift_s: Seconds to lift a shelf (whole ticks).
        set_down_s: Seconds to set a shelf down (whole ticks).
        station_s: Loaded seconds station -> station, shape (S, S).
    """

    layout: Layout
    tick_s: float
    lift_s: float
    set_down_s: float
    station_s: np.ndarray


class RobotStart(NamedTuple):
    """When and where a plannable robot can start its next planned task.

    Attributes:
        avail_s: Seconds from now until the robot is available.
        shelf: Shelf it may chain a task of (its current task's shelf), -1 for none.
        station: Station of its current task (where it is, when holding a shelf), -1 for none.
        back_s: Return seconds (station -> shelf home) already counted in its current task.
        cell: Flat cell where it is available (its cell, or the current task's shelf home).
    """

    avail_s: float
    shelf: int
    station: int
    back_s: float
    cell: int


@dataclass(frozen=True)
class TaskSnapshot:
    """The open tasks, as arrays in the order of ``model.picking.open_tasks``.

    Attributes:
        ids: Task ids, shape (T,).
        shelf: Shelf of each task, shape (T,).
        station: Station of each task, shape (T,).
        carry_cells: Loaded cells shelf home -> station, shape (T,) (float).
        return_cells: Loaded cells station -> shelf home, shape (T,) (float).
        pick_s: Picking seconds of each task (``model.pick_seconds``), shape (T,).
        busy: Whether each task's shelf is busy (carried or reserved), shape (T,).
        station_load: Picking seconds of tasks assigned but not yet picked, per station, shape (S,).
    """

    ids: np.ndarray
    shelf: np.ndarray
    station: np.ndarray
    carry_cells: np.ndarray
    return_cells: np.ndarray
    pick_s: np.ndarray
    busy: np.ndarray
    station_load: np.ndarray


def planner_setup(model: Any) -> PlannerSetup:
    """Read the layout and the timing constants a planner needs.

    Args:
        model: The model (read only).

    Returns:
        The setup; lift and set-down are rounded up to whole ticks, as the robots do them.
    """
    cfg = model.config
    tick = cfg.tick_s
    return PlannerSetup(
        layout=model.layout,
        tick_s=tick,
        lift_s=float(ticks(cfg.fleet.lift_s, tick)) * tick,
        set_down_s=float(ticks(cfg.fleet.set_down_s, tick)) * tick,
        station_s=station_legs(model.layout) * tick,
    )


def fleet_snapshot(model: Any, setup: PlannerSetup) -> dict[int, RobotStart]:
    """The plannable robots: registry row -> when and where each can start its next planned task.

    Free robots are available now (a robot holding a shelf after a pick: once it is home, unless it
    chains a task of that shelf); busy robots when their task's remaining legs are done; robots
    charging, faulted or about to need a charge are not plannable.

    Args:
        model: The model (read only).
        setup: Its :func:`planner_setup`.

    Returns:
        One :class:`RobotStart` per plannable robot, in registry order.
    """
    cfg = model.config
    thr = cfg.energy.threshold_pct
    e = cfg.energy
    tick, lift, down = setup.tick_s, setup.lift_s, setup.set_down_s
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
        wait = station_wait(model, robot, tick)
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


def station_wait(model: Any, robot: Any, tick: float) -> float:
    """Seconds until ``robot``'s pick ends at its station (the pick in progress and the queue ahead).

    Args:
        model: The model (read only).
        robot: A robot queueing or picking at its task's station.
        tick: Seconds per tick.

    Returns:
        The wait in seconds (whole ticks).
    """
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


def task_snapshot(model: Any) -> TaskSnapshot:
    """Read the open tasks, the busy shelves and the picking seconds bound to each station.

    Args:
        model: The model (read only).

    Returns:
        The open tasks as arrays (empty arrays when none is open).
    """
    tasks = list(model.picking.open_tasks.values())
    n_t = len(tasks)
    load = np.zeros(len(model.layout.station_cells))
    for t in model.info.tasks.values():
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
