"""Scheduling layer (paper Section 2, layer 2): information management, environment, picking (allocation).

Activation order each tick: the information-management agent (time by state), the environment
agent (deadlocks, congestion), then the picking agent, which calls the policy.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from layers.base import Layer
from rmfs_agents.agents.environment import EnvironmentAgent
from rmfs_agents.agents.information_management import InformationManagementAgent
from rmfs_agents.agents.picking import PickingAgent

if TYPE_CHECKING:
    from rmfs_agents.world import Warehouse


class SchedulingLayer(Layer):
    """Owns the information-management, environment and picking agents."""

    name = "scheduling"

    def __init__(self, model: Warehouse, policy) -> None:
        super().__init__(model)
        cfg = model.config
        self.info = self.add(
            InformationManagementAgent(model, cfg.fleet.n_robots, len(model.layout.station_cells))
        )
        self.env = self.add(EnvironmentAgent(model))
        self.picking = self.add(PickingAgent(model, policy))
