"""The colours of the RMFS pictures: cell kinds, shelves away, robot states, battery levels.

One palette for every picture of the model: the grid renderer (:mod:`rmfs_agents.viz.render`), the GIF
exporter's fixed palette (:mod:`rmfs_agents.viz.animate`) and the legends. Robot states are shown by display
category (:data:`STATE_CATEGORY`), not one colour per :class:`~rmfs_agents.entities.RobotState`.
"""

from __future__ import annotations

import numpy as np
from matplotlib.colors import LinearSegmentedColormap, to_rgb

from rmfs_agents.entities import RobotState
from rmfs_agents.warehouse.layout import CHARGER, FLOOR, QUEUE, SHELF, STATION, WALL

#: Colours of the cell kinds of the background image.
KIND_COLOURS: dict[int, str] = {
    FLOOR: "#f4f4f0",  # aisle / floor
    SHELF: "#c8a165",  # storage location holding its shelf
    STATION: "#3b6fd1",  # picking station
    CHARGER: "#2e9e4f",  # charging station
    WALL: "#3a3a3a",
    QUEUE: "#b9cdf0",  # queue lane of a station or charger (single file)
}
#: Colour of a storage location whose shelf is away on a robot.
EMPTY_SHELF_COLOUR = "#ece3d2"
#: Colour of a parking place: a floor cell off the aisles (no lane direction), where idle robots wait.
PARKING_COLOUR = "#e2e2da"

#: Display categories of the robot states, in legend order, with their colours.
CATEGORY_COLOURS: dict[str, str] = {
    "idle": "#9e9e9e",
    "to shelf": "#1f77b4",
    "carrying": "#ff7f0e",
    "queueing": "#e6c300",
    "picking": "#9467bd",
    "returning": "#17becf",
    "charging": "#2ca02c",
    "fault": "#d62728",
}

#: Which display category each :class:`RobotState` falls in.
STATE_CATEGORY: dict[RobotState, str] = {
    RobotState.IDLE: "idle",
    RobotState.PARKING: "idle",
    RobotState.TO_SHELF: "to shelf",
    RobotState.LIFTING: "to shelf",
    RobotState.CARRYING: "carrying",
    RobotState.QUEUEING: "queueing",
    RobotState.STATION_WAIT: "queueing",
    RobotState.PICKING: "picking",
    RobotState.HOLDING: "picking",
    RobotState.RETURNING: "returning",
    RobotState.SETTING_DOWN: "returning",
    RobotState.TO_CHARGER: "charging",
    RobotState.CHARGE_QUEUE: "charging",
    RobotState.CHARGING: "charging",
    RobotState.FAULT: "fault",
}

#: Ring colour of a robot by battery level (0 % red, 50 % yellow, 100 % green).
BATTERY_CMAP = LinearSegmentedColormap.from_list("rmfs_battery", ["#b2182b", "#f5d000", "#1a9850"])

#: RGB (floats in [0, 1]) of every :class:`RobotState`, indexed by its integer code.
STATE_RGB = np.array(
    [to_rgb(CATEGORY_COLOURS[STATE_CATEGORY[s]]) for s in sorted(RobotState, key=int)], dtype=np.float64
)


def state_colour(state: RobotState | int) -> tuple[float, float, float]:
    """Return the RGB colour (floats in [0, 1]) the renderer gives a robot in ``state``.

    Args:
        state: A :class:`RobotState` or its integer code.

    Returns:
        The colour of the state's display category.
    """
    return tuple(float(v) for v in STATE_RGB[int(state)])  # type: ignore[return-value]
