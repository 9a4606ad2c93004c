"""The seven kinds of Mesa agents of the paper's multi-agent framework (Section 2, Fig. 2), one file each.

Processing layer: :class:`OrderProcessingAgent`. Scheduling layer: :class:`InformationManagementAgent`,
:class:`EnvironmentAgent`, :class:`PickingAgent`. Execution layer: :class:`RobotAgent`,
:class:`ShelfAgent`, :class:`PickingStationAgent`, :class:`ChargingStationAgent` (the last two share
:class:`~rmfs_agents.agents.facility.Facility`). The layers in :mod:`layers` create and activate them.
"""

from rmfs_agents.agents.charging_station import ChargingStationAgent
from rmfs_agents.agents.environment import EnvironmentAgent
from rmfs_agents.agents.information_management import InformationManagementAgent
from rmfs_agents.agents.order_processing import OrderProcessingAgent
from rmfs_agents.agents.picking import PickingAgent
from rmfs_agents.agents.picking_station import PickingStationAgent
from rmfs_agents.agents.robot import RobotAgent
from rmfs_agents.agents.shelf import ShelfAgent

__all__ = [
    "ChargingStationAgent",
    "EnvironmentAgent",
    "InformationManagementAgent",
    "OrderProcessingAgent",
    "PickingAgent",
    "PickingStationAgent",
    "RobotAgent",
    "ShelfAgent",
]
