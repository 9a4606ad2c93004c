"""The environment agent (paper Section 2, scheduling layer): roads, locations, motion and congestion.

It owns the one-robot-per-cell occupancy, the motion of the whole fleet (the PIBT planner of
:mod:`rmfs_agents.warehouse.traffic`), waits, congestion (published as ``CONGESTION_UPDATE`` when the hot
spots
change) and the livelock watchdog.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from mesa import Agent

from rmfs_agents.bus import Topic
from rmfs_agents.warehouse.layout import FLOOR, SHELF
from rmfs_agents.warehouse.traffic import Watchdog
from rmfs_agents.warehouse.traffic_native import make_planner

if TYPE_CHECKING:
    from rmfs_agents.agents.robot import RobotAgent
    from rmfs_agents.world import Warehouse


class EnvironmentAgent(Agent):
    """Roads, congestion and locations (the paper's environment agent).

    It owns the one-robot-per-cell occupancy and moves the whole fleet once per tick with the PIBT
    planner (:mod:`rmfs_agents.warehouse.traffic`): robots tell it where they want to go (:meth:`go`), that
    they
    work where they stand (:meth:`hold`) or that they are idle (:meth:`park`), and it moves them one
    cell at a time, never two robots into one cell, never through each other. It publishes
    congestion (``CONGESTION_UPDATE``) when the hot spots change and runs the livelock watchdog.

    Attributes:
        planner: The PIBT planner (positions, goals, priorities).
        watchdog: The livelock watchdog.
        waits: Robot-ticks spent wanting to move but standing still.
        livelocks: Robots the watchdog found making no progress without a reason (must stay 0).
        hot_spots: Cells with the most waits in the last congestion window.
        wait_heat: Waits per cell over the whole run.
    """

    def __init__(self, model: Warehouse, congestion_window: int = 60, hot_spots: int = 5) -> None:
        super().__init__(model)
        layout = model.layout
        self.planner = make_planner(layout, list(layout.robot_cells))  # compiled PIBT where it builds
        self.watchdog = Watchdog(self.planner, model.ticks(model.config.traffic.watchdog_s))
        self.waits = 0
        self.livelocks = 0
        #: The last tick's moves, ``(robot, from_cell, to_cell)`` (the model's invariant check reads them).
        self.last_moves: list[tuple[int, int, int]] = []
        self._window = congestion_window
        self._n_hot = hot_spots
        self._window_waits: dict[int, int] = {}
        self.hot_spots: list[tuple[tuple[int, int], int]] = []
        self.wait_heat = np.zeros(layout.n_cells, dtype=np.int64)
        flat_lanes = layout.lanes.reshape(-1)
        parkable = (layout.flat_kinds == SHELF) | ((layout.flat_kinds == FLOOR) & (flat_lanes == 0))
        if not parkable.any():  # a map with no parking place off the aisles: any floor will do
            parkable = layout.flat_kinds == FLOOR
        self._parkable = parkable.tolist()
        self._park_of: dict[int, int] = {}  # robot row -> claimed parking cell
        self._parked_by: dict[int, int] = {}  # parking cell -> robot row

    @property
    def occupant(self) -> list[int]:
        """Registry row of the robot on each flat cell, -1 if none."""
        return self.planner.occupant

    # ----------------------------------------------------------------------------- robots' wishes
    def go(self, robot: RobotAgent, goal: int) -> None:
        """``robot`` drives to ``goal`` (loaded or not, as it is now)."""
        self._unpark(robot.idx)
        self.planner.set_goal(robot.idx, goal, robot.loaded)

    def hold(self, robot: RobotAgent) -> None:
        """``robot`` works where it stands (lifting, picking, charging, broken down): it does not move.

        A robot at work holds no parking claim, so that no idle robot's parking can send it elsewhere.
        """
        self._unpark(robot.idx)
        self.planner.hold(robot.idx)

    def park(self, robot: RobotAgent, cell: int | None = None) -> int:
        """``robot`` is idle: claim a parking cell for it and send it there. Returns the cell.

        The cell is ``cell`` if given, else the robot's own cell if it is a parking place (under a shelf
        or off the aisles), else the nearest free one. A robot standing on a cell another idle robot
        had claimed takes it over, and the other one is given a new place.
        """
        i = robot.idx
        c = robot.c if cell is None else int(cell)
        if cell is None and not self._parkable[c]:
            c = self._nearest_free_park(c, i)
        other = self._parked_by.get(c)
        if other is not None and other != i:
            self._unpark(other)
            self._claim(i, c)
            o = self.model.robots[other]
            self._claim(other, self._nearest_free_park(o.c, other))
            self.planner.set_goal(other, self._park_of[other], False, parking=True)
        else:
            self._unpark(i)
            self._claim(i, c)
        self.planner.set_goal(i, c, robot.loaded, parking=True)
        return c

    def _claim(self, i: int, c: int) -> None:
        """Robot ``i`` claims parking cell ``c`` (and gives up any cell it claimed before)."""
        self._unpark(i)
        self._park_of[i] = c
        self._parked_by[c] = i

    def _unpark(self, i: int) -> None:
        c = self._park_of.pop(i, None)
        if c is not None and self._parked_by.get(c) == i:
            del self._parked_by[c]

    def _nearest_free_park(self, start: int, i: int) -> int:
        """Breadth-first from ``start`` over unloaded moves to the nearest parking place nobody claimed."""
        moves = self.model.layout.moves_unloaded
        parkable, claimed = self._parkable, self._parked_by
        seen = {start}
        frontier = [start]
        while frontier:
            nxt = []
            for c in frontier:
                if parkable[c] and claimed.get(c, i) == i:
                    return c
                for n in moves[c]:
                    if n not in seen:
                        seen.add(n)
                        nxt.append(n)
            frontier = nxt
        return start  # pragma: no cover - every layout has a parking place

    # ----------------------------------------------------------------------------- one tick
    def step(self) -> None:
        """Publish congestion when the hot spots change (the fleet moves later, in :meth:`move_fleet`)."""
        model = self.model
        if model.steps % self._window == 0 and self._window_waits:
            for c, n in self._window_waits.items():
                self.wait_heat[c] += n
            top = sorted(self._window_waits.items(), key=lambda kv: (-kv[1], kv[0]))[: self._n_hot]
            hot = [(model.layout.xy(c), n) for c, n in top]
            if [h[0] for h in hot] != [h[0] for h in self.hot_spots]:
                model.bus.publish(Topic.CONGESTION_UPDATE, self.unique_id, hot_spots=hot)
            self.hot_spots = hot
            self._window_waits = {}

    def move_fleet(self) -> None:
        """Move the fleet one tick (PIBT) and run the watchdog.

        The execution layer calls this once per tick after every robot has said what it wants, so a
        robot starts driving in the tick it is given a goal and arrives in the tick it reaches it.
        """
        model = self.model
        robots = model.robots
        planner = self.planner
        empty = model.grid.empty_flat()
        self.last_moves = moves = planner.step()
        for i, _c, v in moves:
            if planner.parking[i] and v != planner.goal[i] and self._parkable[v] and v not in self._parked_by:
                self._unpark(i)  # an idle robot pushed onto a free parking place stays there
                self._claim(i, v)
                planner.set_goal(i, v, False, parking=True)
            robots[i].moved_to(v, empty)
        waited = self.planner.waited
        if waited:
            self.waits += len(waited)
            ww = self._window_waits
            for c in waited:
                ww[c] = ww.get(c, 0) + 1
        for report in self.watchdog.check(model.steps, self._queued_for_goal):
            self.livelocks += 1
            self.planner.priority[report.robot] += 1e9  # resolved: it becomes the robot everyone yields to
            model.bus.publish(
                Topic.LIVELOCK,
                self.unique_id,
                robots=[robots[r].idx for r, _ in report.chain],
                cells=[model.layout.xy(c) for _, c in report.chain],
                goal=model.layout.xy(report.goal),
                since_step=report.since_tick,
            )

    def _queued_for_goal(self, i: int) -> bool:
        """Whether robot ``i`` stands in the queue lane of its own goal (waiting its turn there)."""
        return int(self.model.layout.queue_owner[self.planner.pos[i]]) == self.planner.goal[i]

    def __repr__(self) -> str:
        return f"Environment(waits={self.waits}, livelocks={self.livelocks}, hot={self.hot_spots})"
