"""Execution layer (paper Section 2, layer 3): picking stations, charging stations, shelves, robots.

Stations step first (they finish picks and grant charger bays), then robots in id order; then the
environment agent moves the whole fleet one tick (PIBT, :mod:`rmfs_agents.warehouse.traffic`). Shelves react
to
bus messages and need no step of their own.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mesa.agent import AgentSet

from layers.base import Layer
from rmfs_agents.agents.charging_station import ChargingStationAgent
from rmfs_agents.agents.picking_station import PickingStationAgent
from rmfs_agents.agents.robot import RobotAgent
from rmfs_agents.agents.shelf import ShelfAgent
from rmfs_agents.bus import Topic

if TYPE_CHECKING:
    from rmfs_agents.bus import Message
    from rmfs_agents.world import Warehouse


class ExecutionLayer(Layer):
    """Owns robots, shelves, charging stations and picking stations."""

    name = "execution"

    def __init__(self, model: Warehouse) -> None:
        super().__init__(model)
        layout = model.layout
        cfg = model.config
        self.stations = [
            self.add(PickingStationAgent(model, i, c)) for i, c in enumerate(layout.station_cells)
        ]
        self.chargers = [
            self.add(ChargingStationAgent(model, i, c)) for i, c in enumerate(layout.charger_cells)
        ]
        self.shelves = [ShelfAgent(model, s, int(c), []) for s, c in enumerate(layout.shelf_cells)]
        self.robots: list[RobotAgent] = []
        e = cfg.energy
        batteries = model.rng.uniform(e.initial_min_pct, e.initial_max_pct, size=cfg.fleet.n_robots)
        for i, c in enumerate(layout.robot_cells):
            self.robots.append(self.add(RobotAgent(model, i, c, batteries[i])))
        self._shelf_by_id = {sh.unique_id: sh for sh in self.shelves}
        model.bus.subscribe(Topic.SHELF_PICKED_UP, self._to_shelf)
        model.bus.subscribe(Topic.SHELF_RETURNED, self._to_shelf)
        self._fixed = AgentSet([*self.stations, *self.chargers], random=model.random)
        self._robots = AgentSet(self.robots, random=model.random)
        self._fixed_order = [*self.stations, *self.chargers]

    def _to_shelf(self, msg: Message) -> None:
        """One subscription routes shelf messages to the addressed shelf (a method: a model can be copied)."""
        self._shelf_by_id[msg.recipient].receive(msg)

    def _step(self) -> None:
        for agent in self._fixed_order:  # the AgentSets' order, stepped without their weak references
            agent.step()
        for robot in self.robots:
            robot.step()
        self.model.env.move_fleet()  # the environment agent moves everyone at once (one cell at most)
