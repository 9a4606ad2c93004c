"""What a policy may read beyond its decision context: the scenario, and a read-only fleet snapshot.

Policies sit beside the agents in the import graph, not above them (``docs/architecture.md``): they never
see the model. When a model starts, a policy's ``reset`` gets a :class:`ScenarioView` (the layout, the
timing constants, the seeded generator). In a decision epoch, :attr:`DecisionContext.fleet
<rmfs_agents.decision.DecisionContext.fleet>` gives a :class:`FleetSnapshot`: every plannable robot of the
fleet (not only the free ones) with when and where it becomes available, and every open task with its
legs and the picking seconds bound to each station. The information-management agent builds both
(:meth:`~rmfs_agents.agents.information_management.InformationManagementAgent.fleet_snapshot`), only
when a policy asks. The rules for a robot's available time are in ``docs/market.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:
    import numpy as np

    from rmfs_agents.config import ScenarioConfig
    from rmfs_agents.warehouse.layout import Layout


@dataclass(frozen=True)
class ScenarioView:
    """The static part of a scenario, as a policy sees it when a model starts (``policy.reset(view)``).

    Attributes:
        config: The validated scenario (read only).
        layout: The warehouse layout with its cached distance fields.
        tick_s: Seconds per tick.
        lift_s: Seconds to lift a shelf (whole ticks).
        set_down_s: Seconds to set a shelf down (whole ticks).
        station_s: Loaded seconds station -> station, shape (S, S).
        rng: The model's generator (all randomness flows from the one seed); a policy that draws from it
            draws from the model's stream.
    """

    config: ScenarioConfig
    layout: Layout
    tick_s: float
    lift_s: float
    set_down_s: float
    station_s: np.ndarray
    rng: np.random.Generator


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
    """The open tasks, as arrays in the order the tasks were created.

    Attributes:
        ids: Task ids, shape (T,).
        shelf: Shelf of each task, shape (T,).
        station: Station of each task, shape (T,).
        carry_cells: Loaded cells shelf home -> station, shape (T,) (float).
        return_cells: Loaded cells station -> shelf home, shape (T,) (float).
        pick_s: Picking seconds of each task , shape (T,).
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


@dataclass(frozen=True)
class FleetSnapshot:
    """The whole fleet and the open tasks at one decision epoch (read only).

    Attributes:
        robots: Registry row -> :class:`RobotStart` of every plannable robot (free robots now; busy ones
            when their task is done; robots charging, faulted or about to need a charge are left out).
        tasks: The open tasks.
    """

    robots: dict[int, RobotStart]
    tasks: TaskSnapshot
