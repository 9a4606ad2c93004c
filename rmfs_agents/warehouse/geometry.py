"""Driving geometry shared by the lower bound, the planners and the fleet snapshot: ticks and legs.

Distances come from the layout's cached BFS fields (Manhattan where that is exact); everything is
vectorised over shelves, stations or start cells. Unreachable distances are clipped to :data:`BIG`
so sums stay finite.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from rmfs_agents.warehouse.layout import Layout

BIG = 10**9  # unreachable distances (the layout's INF) are clipped to this, so sums stay finite


def ticks(seconds: float | np.ndarray, tick_s: float) -> np.ndarray:
    """Whole ticks that ``seconds`` take (rounded up): the simulation's one rule, vectorised.

    A duration within 1e-9 ticks above a whole number counts as that number (float noise of ``s / tick``).
    ``RMFSModel.ticks`` is this rule for one duration.
    """
    return np.ceil(np.asarray(seconds, dtype=np.float64) / tick_s - 1e-9)


def cells_xy(cells: np.ndarray, width: int) -> np.ndarray:
    """``(x, y)`` of flat cells, shape (N, 2): ``np.stack([cells % width, cells // width], axis=1)``.

    The same array, in two ufunc calls instead of ``np.stack``'s Python-level work (decision epochs build
    three of them).
    """
    cells = np.asarray(cells)
    out = np.empty((len(cells), 2), dtype=cells.dtype)
    np.remainder(cells, width, out=out[:, 0])
    np.floor_divide(cells, width, out=out[:, 1])
    return out


def loaded_legs(layout: Layout, shelves: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Loaded driving distances between shelf homes and stations.

    Args:
        layout: The warehouse.
        shelves: Shelf ids, shape (U,).

    Returns:
        ``(out, back)`` in cells, shape (U, S) each: ``out[u, s]`` shelf home -> station ``s``,
        ``back[u, s]`` station ``s`` -> shelf home (the layout's fields to and from each station: no
        BFS per shelf).
    """
    cells = layout.shelf_cells[np.asarray(shelves, dtype=np.int64)]
    st_cells = np.asarray(layout.station_cells, dtype=np.int64)
    if len(cells) == 0:
        return np.zeros((0, len(st_cells))), np.zeros((0, len(st_cells)))
    out = np.stack([layout.field(int(c), True)[cells] for c in st_cells], axis=1)
    back = np.stack([layout.fields.from_station(int(c))[cells] for c in st_cells], axis=1)
    return np.minimum(out, BIG).astype(np.float64), np.minimum(back, BIG).astype(np.float64)


def station_legs(layout: Layout) -> np.ndarray:
    """Loaded distances station ``a`` -> station ``b`` in cells, shape (S, S), zero on the diagonal."""
    st_cells = np.asarray(layout.station_cells, dtype=np.int64)
    d = np.stack([layout.field(int(c), True)[st_cells] for c in st_cells], axis=1).astype(np.float64)
    np.fill_diagonal(d, 0.0)
    return np.minimum(d, BIG)


def unloaded_distances(layout: Layout, starts: np.ndarray, shelves: np.ndarray) -> np.ndarray:
    """Unloaded driving distances from cells ``starts`` (N,) to shelf homes ``shelves`` (U,), shape (N, U)."""
    starts = np.asarray(starts, dtype=np.int64)
    cells = layout.shelf_cells[np.asarray(shelves, dtype=np.int64)]
    if not layout.has_walls:
        return layout.manhattan(starts[:, None], cells[None, :]).astype(np.float64)
    if len(cells) == 0:
        return np.zeros((len(starts), 0))
    d = np.stack([layout.field(int(c), False)[starts] for c in cells], axis=1)
    return np.minimum(d, BIG).astype(np.float64)
