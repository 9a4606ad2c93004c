"""The vocabulary of a warehouse grid: cell kinds, lane directions, their names, and the layout error.

Every other layout module speaks in these terms: :mod:`rmfs_agents.warehouse.layout` (the grid),
:mod:`rmfs_agents.warehouse.distance_fields` (distances over it), :mod:`rmfs_agents.warehouse.layout_ascii`
(its text form)
and :mod:`rmfs_agents.warehouse.layout_generator` (the block layout). :mod:`rmfs_agents.warehouse.layout`
re-exports the
kinds and :class:`LayoutError`, so most code imports them from there.

Cell kinds: ``FLOOR`` (an aisle cell), ``SHELF`` (a shelf storage location), ``STATION`` (a picking
station), ``CHARGER``, ``WALL`` and ``QUEUE`` (a cell of a station's or charger's queue lane).

Lane directions: the bit mask of the directions a *loaded* robot may leave a floor cell in, east ``1``,
west ``2``, north (``+y``) ``4``, south (``-y``) ``8``; ``ANY`` allows all four, ``NONE`` closes the cell
to loaded robots.
"""

from __future__ import annotations

FLOOR, SHELF, STATION, CHARGER, WALL, QUEUE = 0, 1, 2, 3, 4, 5
#: What an error message calls a cell of each kind.
KIND_NAME = {
    FLOOR: "floor cell",
    SHELF: "shelf",
    STATION: "picking station",
    CHARGER: "charger",
    WALL: "wall",
    QUEUE: "queue-lane cell",
}

EAST, WEST, NORTH, SOUTH = 1, 2, 4, 8
ANY = EAST | WEST | NORTH | SOUTH
NONE = 0
#: The four steps from a cell, ``(dx, dy, lane direction)``.
DIRS = ((1, 0, EAST), (-1, 0, WEST), (0, 1, NORTH), (0, -1, SOUTH))


class LayoutError(ValueError):
    """A layout that cannot be built; the message names the field and the value."""
