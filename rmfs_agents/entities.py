"""Plain records that flow between agents: orders, order lines and picking tasks.

These are data, not agents: the order-processing agent creates them, the picking agent allocates
tasks, the robots execute them, the information-management agent keeps their status.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum, StrEnum


class TaskState(StrEnum):
    """Life of a picking task (one shelf trip to one station)."""

    OPEN = "open"
    ASSIGNED = "assigned"
    TO_SHELF = "to_shelf"
    CARRYING = "carrying"
    AT_STATION = "at_station"
    PICKED = "picked"
    RETURNING = "returning"
    DONE = "done"


@dataclass(slots=True)
class OrderLine:
    """One SKU of an order.

    Attributes:
        order: Order id.
        sku: Stock-keeping unit.
        qty: Items to pick.
        shelf: Shelf that stores the SKU.
        priority: Priority weight w of its order's class (1 without ``orders.priority_classes``).
        due_s: When it is due, absolute simulated seconds (order arrival + slack); ``None``: no due time.
    """

    order: int
    sku: int
    qty: int
    shelf: int
    priority: float = 1.0
    due_s: float | None = None


@dataclass(slots=True)
class Order:
    """A customer order.

    Attributes:
        id: Order id.
        lines: Its order lines.
        arrival_s: When it arrives.
        station: Picking station it was batched to (-1 until batched).
        done_lines: Lines picked so far.
        done_s: When its last line was picked (``None`` while open).
        priority_class: Name of its priority class (``""`` without ``orders.priority_classes``).
        priority: Priority weight w of its class (1 without classes).
        due_s: When its lines are due, absolute simulated seconds; ``None``: no due time.
    """

    id: int
    lines: list[OrderLine]
    arrival_s: float
    station: int = -1
    done_lines: int = 0
    done_s: float | None = None
    priority_class: str = ""
    priority: float = 1.0
    due_s: float | None = None


@dataclass(slots=True)
class Task:
    """A picking task: carry ``shelf`` to ``station``, pick ``items``, return the shelf.

    Attributes:
        id: Task id k.
        shelf: Shelf id.
        station: Picking-station index.
        lines: Order lines served by this shelf visit.
        revenue: Execution revenue omega_k.
        created_s: Creation time.
        carry_cells: Loaded distance shelf home -> station (static, cached at creation).
        return_cells: Loaded distance station -> shelf home (one-way aisles make it differ).
        reserve: Battery needed to reach the nearest charger from the shelf home afterwards.
        state: Current state.
        robot: Robot unique id once assigned (-1 before).
        assigned_s: Assignment time.
        picked_s: Pick completion time.
        done_s: Completion time (shelf returned or handed to the next task).
        reward: Eq. 7 reward earned at assignment.
        energy: G_k estimated at assignment.
        priority: Priority weight w_k: the largest weight of its lines (1 without priority classes).
        due_s: When it is due: the earliest due time of its lines, absolute seconds; ``None``: none.
    """

    id: int
    shelf: int
    station: int
    lines: list[OrderLine]
    revenue: float
    created_s: float
    carry_cells: int = 0
    return_cells: int = 0
    reserve: float = 0.0
    state: TaskState = TaskState.OPEN
    robot: int = -1
    assigned_s: float | None = None
    picked_s: float | None = None
    done_s: float | None = None
    reward: float = 0.0
    energy: float = 0.0
    priority: float = 1.0
    due_s: float | None = None
    history: list[tuple[float, str]] = field(default_factory=list)

    @property
    def items(self) -> int:
        """Items to pick at the station."""
        return sum(line.qty for line in self.lines)

    def mark(self, state: TaskState, time_s: float) -> None:
        """Move to ``state`` and remember when."""
        self.state = state
        self.history.append((time_s, state.value))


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
    CHARGE_QUEUE = 10  # holds a charger's ticket, parked off the aisles until the charger calls it
    CHARGING = 11
    PARKING = 12
    FAULT = 13
    STATION_WAIT = 14  # waits under its task's shelf (unloaded, parked) until the station calls it forward


#: States in which a robot may be offered a task (f_i = 1).
FREE_STATES = frozenset({RobotState.IDLE, RobotState.PARKING, RobotState.HOLDING})
#: States counted as productive work for utilisation.
BUSY_STATES = frozenset(
    {
        RobotState.TO_SHELF,
        RobotState.LIFTING,
        RobotState.CARRYING,
        RobotState.QUEUEING,
        RobotState.STATION_WAIT,
        RobotState.PICKING,
        RobotState.HOLDING,
        RobotState.RETURNING,
        RobotState.SETTING_DOWN,
    }
)
