"""ASCII maps of a warehouse: the characters, the legend, parsing and printing.

A map is text, one line per grid row, the first line the top row (largest ``y``):
    ``S`` shelf storage location, ``P`` picking station, ``C`` charger, ``Q`` a cell of a queue lane,
    ``R`` robot start (a parking floor cell that loaded robots do not drive through), ``#`` wall, and
    floor cells drawn by the lane directions a *loaded* robot may leave them in: ``.`` any, ``>`` ``<``
    ``^`` ``v`` one way, ``-`` east-west, ``|`` north-south, ``_`` closed to loaded robots, and
    crossings as the hex digit of the bit mask (east 1, west 2, north 4, south 8; e.g. ``5`` = north
    or east). A space is plain floor, like ``.``.

The queue lane of a station or charger is the chain of ``Q`` cells that starts next to it (read off by
:class:`rmfs_agents.warehouse.layout.Layout`). This module works on arrays only: :meth:`Layout.from_ascii` and
:meth:`Layout.to_ascii` call :func:`parse_ascii` and :func:`format_ascii`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from rmfs_agents.warehouse.layout_cells import (
    ANY,
    CHARGER,
    EAST,
    FLOOR,
    NONE,
    NORTH,
    QUEUE,
    SHELF,
    SOUTH,
    STATION,
    WALL,
    WEST,
    LayoutError,
)

KIND_CHAR = {FLOOR: ".", SHELF: "S", STATION: "P", CHARGER: "C", WALL: "#", QUEUE: "Q"}
CHAR_KIND = {"S": SHELF, "P": STATION, "C": CHARGER, "#": WALL, "Q": QUEUE, "R": FLOOR, " ": FLOOR}
LANE_CHAR = {
    EAST: ">",
    WEST: "<",
    NORTH: "^",
    SOUTH: "v",
    ANY: ".",
    EAST | WEST: "-",
    NORTH | SOUTH: "|",
    NONE: "_",
}
LANE_CHAR.update({m: format(m, "x") for m in range(16) if m not in LANE_CHAR})  # crossings: hex bit mask
CHAR_LANE = {ch: m for m, ch in LANE_CHAR.items()} | {"R": NONE}
#: The legend of an ASCII map, one line per character (printed by ``rmfs layout``).
LEGEND = (
    "S shelf   P picking station   C charger   Q queue lane (single file, towards its P or C)   "
    "R robot start   # wall\n"
    "floor, by the directions a loaded robot may leave it: . any  > < ^ v one way  - east-west  "
    "| north-south  _ closed to loaded robots  0-f crossing (bit mask: east 1, west 2, north 4, south 8)"
)


class AsciiMap(NamedTuple):
    """A parsed map, in the order :class:`rmfs_agents.warehouse.layout.Layout` takes its arguments.

    Attributes:
        kinds: ``(height, width)`` cell kinds; row ``y`` of the array is grid row ``y``.
        stations: Station cells ``(x, y)``, left to right, top to bottom.
        chargers: Charger cells ``(x, y)``, in reading order (top row first).
        robots: Robot start cells ``(x, y)``, bottom to top, left to right.
        lanes: ``(height, width)`` lane bit masks (``NONE`` on every cell that is not plain floor).
    """

    kinds: np.ndarray
    stations: list[tuple[int, int]]
    chargers: list[tuple[int, int]]
    robots: list[tuple[int, int]]
    lanes: np.ndarray


def parse_ascii(text: str) -> AsciiMap:
    """Parse a hand-drawn map (see the module docstring) into its arrays and cell lists.

    Args:
        text: The map; trailing spaces of a row may be left out.

    Returns:
        The kinds, lanes and the station, charger and robot cells; queue lanes are read off later.

    Raises:
        LayoutError: an empty map, ragged rows or an unknown character.
    """
    lines = [ln.rstrip("\n") for ln in text.strip("\n").splitlines()]
    if not lines or not any(ln.strip() for ln in lines):
        raise LayoutError("layout.ascii_map is empty")
    width = max(len(ln) for ln in lines)
    ragged = next((i for i, ln in enumerate(lines) if len(ln.rstrip()) != width and len(ln) != width), None)
    if ragged is not None:
        raise LayoutError(
            f"layout.ascii_map: line {ragged + 1} has {len(lines[ragged])} characters, the widest has "
            f"{width}; "
            "every row must be equally long"
        )
    height = len(lines)
    kinds = np.zeros((height, width), dtype=np.int8)
    lanes = np.full((height, width), ANY, dtype=np.uint8)
    stations, chargers, robots = [], [], []
    for row, line in enumerate(lines):
        y = height - 1 - row
        for x, ch in enumerate(line.ljust(width)):
            if ch not in CHAR_KIND and ch not in CHAR_LANE:
                raise LayoutError(
                    f"layout.ascii_map: unknown character {ch!r} at line {row + 1}, column {x + 1} "
                    f"(allowed: S P C Q R # and floor . > < ^ v - | _ or a hex lane mask)"
                )
            kinds[y, x] = CHAR_KIND.get(ch, FLOOR)
            lanes[y, x] = CHAR_LANE.get(ch, ANY) if ch not in CHAR_KIND or ch == " " else NONE
            if ch == "P":
                stations.append((x, y))
            elif ch == "C":
                chargers.append((x, y))
            elif ch == "R":
                robots.append((x, y))
    stations.sort(key=lambda p: (-p[1], p[0]))
    robots.sort(key=lambda p: (p[1], p[0]))
    return AsciiMap(kinds, stations, chargers, robots, lanes)


def format_ascii(kinds: np.ndarray, lanes: np.ndarray, robots: Sequence[tuple[int, int]]) -> str:
    """The map as text (first line = top row), the inverse of :func:`parse_ascii`.

    Args:
        kinds: ``(height, width)`` cell kinds.
        lanes: ``(height, width)`` lane bit masks, drawn as arrows on floor cells.
        robots: Robot start cells ``(x, y)``; those on floor closed to loaded robots are drawn as ``R``.

    Returns:
        One line per row, each ending in a newline.
    """
    rows = [
        [
            LANE_CHAR.get(int(lane), ".") if k == FLOOR else KIND_CHAR[int(k)]
            for k, lane in zip(row, lrow, strict=True)
        ]
        for row, lrow in zip(kinds, lanes, strict=True)
    ]
    for x, y in robots:
        if kinds[y, x] == FLOOR and lanes[y, x] == NONE:
            rows[y][x] = "R"
    return "\n".join("".join(r) for r in reversed(rows)) + "\n"
