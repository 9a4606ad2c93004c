"""The seven kinds of Mesa agents of the paper's multi-agent framework (Section 2, Fig. 2)."""

from rmfs_agents.agents.execution import (
    ChargingStationAgent,
    PickingStationAgent,
    RobotAgent,
    RobotState,
    ShelfAgent,
)
from rmfs_agents.agents.processing import OrderProcessingAgent
from rmfs_agents.agents.scheduling import EnvironmentAgent, InformationManagementAgent, PickingAgent

__all__ = [
    "ChargingStationAgent",
    "EnvironmentAgent",
    "InformationManagementAgent",
    "OrderProcessingAgent",
    "PickingAgent",
    "PickingStationAgent",
    "RobotAgent",
    "RobotState",
    "ShelfAgent",
]
