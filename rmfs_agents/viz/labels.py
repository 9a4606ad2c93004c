"""What the teaching app writes on and beside the warehouse: names, queue counts, the legend, robot details.

Pure functions of a model (no drawing, no Solara), so that the grid renderer
(:mod:`rmfs_agents.viz.render`), the app's panels (:mod:`rmfs_agents.viz.app`) and the tests share them.
Every agent is named as in the rest of the project (:class:`rmfs_agents.measures.explain.AgentNames`, the
bus messages, ``model.explain()``): robots ``R0`` ... by registry row ``robot.idx``, picking stations
``P<index>``, chargers ``C<index>``, shelves ``S<shelf_id>``.

* :func:`facility_labels`: the name and cell of every station and charger;
* :func:`station_queues`: per station, the robots *actually* standing in its queue lane and on the station
  cell (not the robots bound for it, which ``station.queue_length`` counts);
* :func:`legend_entries`: every colour of the picture with what it means;
* :func:`robot_details`: a robot's state, battery, task and plan in words.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from rmfs_agents.entities import RobotState
from rmfs_agents.measures.explain import robot_label
from rmfs_agents.viz.palette import (
    BATTERY_CMAP,
    CATEGORY_COLOURS,
    EMPTY_SHELF_COLOUR,
    KIND_COLOURS,
    PARKING_COLOUR,
    STATE_CATEGORY,
)
from rmfs_agents.warehouse.layout import CHARGER, FLOOR, QUEUE, SHELF, STATION, WALL

if TYPE_CHECKING:
    from rmfs_agents.model import RMFSModel

__all__ = [
    "LegendEntry",
    "StationQueue",
    "charger_label",
    "facility_labels",
    "legend_entries",
    "robot_details",
    "station_label",
    "station_queues",
]


def station_label(index: int) -> str:
    """The display name of picking station ``index``: ``P<index>`` (as on the bus)."""
    return f"P{int(index)}"


def charger_label(index: int) -> str:
    """The display name of charger ``index``: ``C<index>`` (as on the bus)."""
    return f"C{int(index)}"


def facility_labels(model: RMFSModel) -> list[tuple[str, int]]:
    """Return ``(name, flat cell)`` of every picking station (``P0`` ...) and charger (``C0`` ...).

    Args:
        model: The model.

    Returns:
        Stations first, in index order, then the chargers.
    """
    out = [(station_label(s.index), int(s.c)) for s in model.stations]
    out += [(charger_label(c.index), int(c.c)) for c in model.chargers]
    return out


@dataclass(frozen=True)
class StationQueue:
    """Who is at one picking station right now.

    Attributes:
        name: ``P<index>``.
        cell: The station's flat cell.
        in_lane: Robots standing on the cells of its queue lane.
        at_station: Robots on the station cell itself (0 or 1: the one being picked, or about to be).
        bound: Robots with an unpicked task for this station (``station.queue_length``), wherever they are.
    """

    name: str
    cell: int
    in_lane: int
    at_station: int
    bound: int

    @property
    def queued(self) -> int:
        """Robots in the lane plus on the station: the number the warehouse picture writes above it."""
        return self.in_lane + self.at_station


def station_queues(model: RMFSModel) -> list[StationQueue]:
    """Count the robots actually queueing at each picking station: in its lane and on its cell.

    Args:
        model: The model.

    Returns:
        One :class:`StationQueue` per station, in index order.
    """
    layout = model.layout
    occupied: dict[int, int] = {}
    for robot in model.robots:
        occupied[int(robot.c)] = occupied.get(int(robot.c), 0) + 1
    out = []
    for station in model.stations:
        lane = layout.queue_cells.get(int(station.c), [])
        out.append(
            StationQueue(
                name=station_label(station.index),
                cell=int(station.c),
                in_lane=sum(occupied.get(int(c), 0) for c in lane),
                at_station=occupied.get(int(station.c), 0),
                bound=int(station.queue_length),
            )
        )
    return out


@dataclass(frozen=True)
class LegendEntry:
    """One key of the legend.

    Attributes:
        label: What it is, in words.
        colour: Its colour (a matplotlib colour string).
        kind: ``"cell"`` (a square of the floor), ``"robot"`` (a disc's fill), ``"ring"`` (a disc's ring)
            or ``"text"`` (a label written on the picture).
    """

    label: str
    colour: str
    kind: str


#: What the robot-state categories mean (legend labels), in :data:`CATEGORY_COLOURS` order.
_CATEGORY_TEXT: dict[str, str] = {
    "idle": "robot idle / parking",
    "to shelf": "robot to its shelf (lifting)",
    "carrying": "robot carrying a shelf to a station",
    "queueing": "robot queueing for a station",
    "picking": "robot being picked at a station",
    "returning": "robot returning a shelf",
    "charging": "robot to / queueing at / on a charger",
    "fault": "robot fault",
}


def legend_entries() -> list[LegendEntry]:
    """Every colour and label of the warehouse picture with what it means.

    Returns:
        The floor (aisle, parking, shelf, shelf away, picking station, queue lane, charger, wall), the robot
        states, the battery ring, and the labels written on the picture.
    """
    floor = [
        LegendEntry("aisle", KIND_COLOURS[FLOOR], "cell"),
        LegendEntry(
            "parking (floor off the aisles; idle robots also park under shelves)", PARKING_COLOUR, "cell"
        ),
        LegendEntry("shelf at its storage place", KIND_COLOURS[SHELF], "cell"),
        LegendEntry("storage place, shelf away on a robot", EMPTY_SHELF_COLOUR, "cell"),
        LegendEntry("picking station P0, P1, ... (top row)", KIND_COLOURS[STATION], "cell"),
        LegendEntry("queue lane of a station or charger (single file)", KIND_COLOURS[QUEUE], "cell"),
        LegendEntry("charger C0, C1, ... (right edge)", KIND_COLOURS[CHARGER], "cell"),
        LegendEntry("wall", KIND_COLOURS[WALL], "cell"),
    ]
    robots = [LegendEntry(_CATEGORY_TEXT[name], col, "robot") for name, col in CATEGORY_COLOURS.items()]
    ring = [
        LegendEntry("ring: battery full", _hex(BATTERY_CMAP(1.0)), "ring"),
        LegendEntry("ring: battery half", _hex(BATTERY_CMAP(0.5)), "ring"),
        LegendEntry("ring: battery empty", _hex(BATTERY_CMAP(0.0)), "ring"),
    ]
    text = [
        LegendEntry("R3: robot 3 (as in the decision table and the bus)", "#000000", "text"),
        LegendEntry("2 queued: robots in the station's lane and on the station", "#14306b", "text"),
    ]
    return floor + robots + ring + text


def _hex(rgba: tuple[float, ...]) -> str:
    return "#" + "".join(f"{round(255 * float(v)):02x}" for v in rgba[:3])


def _cell_name(model: RMFSModel, cell: int) -> str:
    """What stands at ``cell``: a station, charger, shelf place, lane or floor, with its coordinates."""
    layout = model.layout
    x, y = layout.xy(cell)
    for name, c in facility_labels(model):
        if c == cell:
            return f"{name} ({x}, {y})"
    kind = layout.kind(cell)
    if kind == SHELF:
        shelf = next((s.shelf_id for s in model.shelves if s.home == cell), None)
        return f"shelf place S{shelf} ({x}, {y})" if shelf is not None else f"shelf place ({x}, {y})"
    if kind == QUEUE:
        return f"queue lane ({x}, {y})"
    return f"({x}, {y})"


#: What a robot in each state is doing, in words (``{shelf}``, ``{station}``, ``{charger}`` filled in).
_DOING: dict[RobotState, str] = {
    RobotState.IDLE: "idle, waiting for a task",
    RobotState.PARKING: "idle, driving to a parking place",
    RobotState.TO_SHELF: "driving to shelf {shelf}",
    RobotState.LIFTING: "lifting shelf {shelf}",
    RobotState.CARRYING: "carrying shelf {shelf} to station {station}",
    RobotState.QUEUEING: "queueing for station {station} with shelf {shelf}",
    RobotState.STATION_WAIT: "waiting under shelf {shelf} until station {station} calls it",
    RobotState.PICKING: "being picked at station {station}",
    RobotState.HOLDING: "holding shelf {shelf} at the station (offered the next task on it)",
    RobotState.RETURNING: "returning shelf {shelf} to its place",
    RobotState.SETTING_DOWN: "setting shelf {shelf} down",
    RobotState.TO_CHARGER: "driving to charger {charger}",
    RobotState.CHARGE_QUEUE: "waiting parked for charger {charger} to call it",
    RobotState.CHARGING: "charging at {charger}",
    RobotState.FAULT: "stopped by a fault, waiting for repair",
}


def robot_details(model: RMFSModel, idx: int) -> dict[str, str]:
    """A robot's state, battery, task and plan in words, for the app's robot panel.

    Args:
        model: The model.
        idx: The robot's registry row (``R<idx>``).

    Returns:
        Ordered ``{field: text}``: ``robot``, ``state``, ``doing``, ``battery``, ``at``, ``task``, ``plan``.

    Raises:
        IndexError: no robot ``idx``.
    """
    robot = model.robots[int(idx)]
    task = robot.task
    shelf = f"S{robot.shelf}" if robot.shelf >= 0 else (f"S{task.shelf}" if task is not None else "-")
    station = station_label(task.station) if task is not None else "-"
    charger = charger_label(robot.charger) if robot.charger >= 0 else "-"
    doing = _DOING.get(robot.state, robot.state.name.lower()).format(
        shelf=shelf, station=station, charger=charger
    )
    if task is not None:
        task_text = (
            f"task {task.id}: shelf S{task.shelf} to {station_label(task.station)}, "
            f"{task.items} items, {task.state.value}"
        )
    else:
        task_text = "none"
    if robot.goal >= 0 and robot.goal != robot.c:
        left = robot.remaining_cells
        plan = f"to {_cell_name(model, int(robot.goal))}" + (f", {left} cells left" if left else "")
        if robot.state in (RobotState.TO_SHELF, RobotState.LIFTING) and task is not None:
            plan += f"; then carry S{task.shelf} to {station_label(task.station)} and back"
        elif robot.state is RobotState.CARRYING and task is not None:
            plan += f"; then queue, be picked, return S{task.shelf}"
    else:
        plan = "stays at " + _cell_name(model, int(robot.c))
    return {
        "robot": robot_label(robot.idx),
        "state": f"{robot.state.name.lower()} ({STATE_CATEGORY[robot.state]})",
        "doing": doing,
        "battery": f"{robot.battery:.1f} %",
        "at": _cell_name(model, int(robot.c)),
        "task": task_text,
        "plan": plan,
    }
