"""Driving distances and shortest paths over a layout's move tables: cached BFS fields and Manhattan.

A *field* is the distance (in cells) from every cell to one goal, for a loaded or an unloaded robot,
along the moves the layout allows (:class:`rmfs_agents.warehouse.layout.Layout` builds the move tables). It is
computed once per goal by a BFS in C (``scipy.sparse.csgraph``) on the reversed move graph and cached:
the fields to stations and chargers eagerly, all others in an LRU bounded by memory. The loaded distance
*from* each station to every shelf (a task's way back) comes from one forward BFS per station, also eager,
so that releasing a task needs no field of its own (at 2,000 robots that was one BFS per shelf). Where the
Manhattan metric is exact (unloaded robots on a wall-free layout whose lanes, stations and chargers all
lie on the outer border, going to an interior floor or shelf cell) no field is needed.

A layout owns one :class:`DistanceFields` as ``layout.fields`` and hands its distance methods on to it.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Protocol

import numpy as np

from rmfs_agents.warehouse.layout_cells import FLOOR, QUEUE, SHELF, WALL

#: The distance to an unreachable cell (large, but far from overflowing ``int32`` when added to).
INF = np.iinfo(np.int32).max // 2


class MoveGrid(Protocol):
    """What :class:`DistanceFields` reads off a grid (:class:`.layout.Layout` has it all).

    Cells are flat indices ``y * width + x``; the ``moves_*`` tables list, for each cell, the cells a robot
    may move to next, the ``through_*`` masks the cells it may drive through (not only start from).
    """

    width: int
    height: int
    n_cells: int
    flat_kinds: np.ndarray
    has_walls: bool
    neighbors: list[list[int]]
    moves_unloaded: list[list[int]]
    moves_loaded: list[list[int]]
    through_unloaded: np.ndarray
    through_loaded: np.ndarray
    queue_next: np.ndarray
    queue_cells: dict[int, list[int]]
    entry: dict[int, int]
    station_cells: list[int]
    charger_cells: list[int]


class DistanceFields:
    """Cached distance fields, distances and shortest paths on one grid.

    Args:
        grid: The grid; its move tables must not change afterwards.
        lru_bytes: Memory budget of the non-eager field cache.

    Attributes:
        reverse: The reversed move graphs ``(unloaded, loaded)`` between through-cells (index with
            ``loaded``), as sparse matrices: an edge ``n -> c`` for every move ``c -> n``.
        manhattan_exact: Whether the Manhattan distance is the exact unloaded distance to every interior
            cell (a wall-free grid whose blocked cells all lie on the border).
    """

    def __init__(self, grid: MoveGrid, lru_bytes: int = 64 * 2**20) -> None:
        self._grid = grid
        self._width = grid.width
        self._kinds = grid.flat_kinds
        self._moves = (grid.moves_unloaded, grid.moves_loaded)
        self._through = (grid.through_unloaded, grid.through_loaded)
        self.reverse = (
            _reverse_graph(grid.n_cells, grid.moves_unloaded, grid.through_unloaded),
            _reverse_graph(grid.n_cells, grid.moves_loaded, grid.through_loaded),
        )
        self._exits = (
            _exit_table(grid, grid.moves_unloaded, grid.through_unloaded),
            _exit_table(grid, grid.moves_loaded, grid.through_loaded),
        )
        border = np.zeros((grid.height, grid.width), dtype=bool)
        border[0, :] = border[-1, :] = border[:, 0] = border[:, -1] = True
        self._interior = ~border.reshape(-1)
        blocked = ~grid.through_unloaded
        self.manhattan_exact = not grid.has_walls and not (blocked & self._interior).any()
        self._lru: OrderedDict[tuple[int, bool], np.ndarray] = OrderedDict()
        self._lru_size = max(64, lru_bytes // (4 * grid.n_cells))
        self._eager: dict[tuple[int, bool], np.ndarray] = {}
        for c in grid.station_cells:
            self._eager[(c, True)] = self._bfs(c, True)
            self._eager[(c, False)] = self._bfs(c, False)
        for c in grid.charger_cells:
            self._eager[(c, False)] = self._bfs(c, False)
        # Cells a loaded robot can only end at, without a queue lane of their own (shelves): the goals of
        # the forward fields, with their through-neighbours (padded with n_cells).
        kinds = grid.flat_kinds
        ends = ~grid.through_loaded & (kinds != WALL) & (kinds != QUEUE)
        ends[list(grid.queue_cells)] = False
        self._ends = np.flatnonzero(ends)
        self._end_nbrs = _padded_table(self._ends, grid.neighbors, grid.through_loaded, grid.n_cells)
        self._forward = self.reverse[True].T.tocsr()  # the loaded move graph itself (edges c -> n)
        self._from = {c: self._forward_bfs(c) for c in grid.station_cells}

    def _bfs(self, goal: int, loaded: bool) -> np.ndarray:
        """Distance (cells) from every cell to ``goal`` along allowed moves, in C via scipy.

        Through-cells come first (a BFS on the reversed move graph from the cells next to the goal's
        entry); cells a robot only starts from (shelves, stations, chargers, other lanes) get one more
        than their best way out.
        """
        from scipy.sparse.csgraph import dijkstra

        grid = self._grid
        through = self._through[loaded]
        dist = np.full(grid.n_cells, INF, dtype=np.int32)
        chain = grid.queue_cells.get(goal, [])
        entry = chain[-1] if chain else goal
        sources = [n for n in grid.neighbors[entry] if through[n]]
        if sources:
            d = dijkstra(self.reverse[loaded], directed=True, indices=sources, unweighted=True, min_only=True)
            finite = np.isfinite(d) & through
            dist[finite] = d[finite].astype(np.int32) + 1 + len(chain)
        cells, exits = self._exits[loaded]  # start-only cells: one more than their best way out
        padded = np.append(dist, INF)
        dist[cells] = np.minimum(padded[exits].min(axis=1) + 1, INF)
        for f, lane in grid.queue_cells.items():  # other lanes lead through their facility
            if f != goal:
                for q in lane:
                    dist[q] = min(INF, int(dist[grid.queue_next[q]]) + 1)
        for j, q in enumerate(chain):
            dist[q] = j + 1
        dist[goal] = 0
        return dist

    def _forward_bfs(self, start: int) -> np.ndarray:
        """Loaded distance (cells) from the start-only cell ``start`` to every shelf-like end cell.

        The same numbers as ``_bfs(goal, True)[start]`` for every goal in ``self._ends`` (tested): leave
        ``start`` by one of its exits, drive through-cells to a through-neighbour of the goal, step onto
        it, i.e. 2 + the forward BFS distance from the exits to the goal's nearest through-neighbour.
        Other cells hold ``INF`` (use :meth:`field` for them).
        """
        from scipy.sparse.csgraph import dijkstra

        through = self._through[True]
        dist = np.full(self._grid.n_cells, INF, dtype=np.int32)
        sources = [n for n in self._moves[True][start] if through[n]]
        if not sources:
            return dist
        d = dijkstra(self._forward, directed=True, indices=sources, unweighted=True, min_only=True)
        reach = np.where(np.isfinite(d) & through, d, INF).astype(np.int64)
        padded = np.append(reach, INF)
        dist[self._ends] = np.minimum(padded[self._end_nbrs].min(axis=1) + 2, INF)
        return dist

    def from_station(self, station: int) -> np.ndarray:
        """Loaded distance (cells) from the station cell ``station`` to every shelf (``INF`` elsewhere)."""
        return self._from[int(station)]

    def field(self, goal: int, loaded: bool) -> np.ndarray:
        """The cached distance field to ``goal`` (cells; ``INF`` where unreachable)."""
        key = (int(goal), bool(loaded))
        f = self._eager.get(key)
        if f is not None:
            return f
        f = self._lru.get(key)
        if f is None:
            f = self._bfs(key[0], key[1])
            self._lru[key] = f
            if len(self._lru) > self._lru_size:
                self._lru.popitem(last=False)
        else:
            self._lru.move_to_end(key)
        return f

    def manhattan(self, a: int | np.ndarray, b: int | np.ndarray) -> np.ndarray:
        """Manhattan distance between flat cells (vectorised)."""
        w = self._width
        return np.abs(np.asarray(a) % w - np.asarray(b) % w) + np.abs(np.asarray(a) // w - np.asarray(b) // w)

    def uses_manhattan(self, goal: int, loaded: bool) -> bool:
        """Whether the Manhattan metric is the exact driving distance to ``goal`` (no field needed)."""
        return (
            not loaded
            and self.manhattan_exact
            and bool(self._interior[goal])
            and self._kinds[goal] in (FLOOR, SHELF)
        )

    def distances_to(self, goal: int, starts: np.ndarray, loaded: bool) -> np.ndarray:
        """Shortest driving distance (cells) from each of ``starts`` to ``goal``."""
        if self.uses_manhattan(goal, loaded):
            return self.manhattan(starts, goal)
        return self.field(goal, loaded)[starts]

    def distance(self, start: int, goal: int, loaded: bool) -> int:
        """Shortest driving distance (cells) from ``start`` to ``goal``."""
        if start == goal:
            return 0
        ahead = self._from.get(start) if loaded else None
        if ahead is not None and ahead[goal] < INF:  # from a station to a shelf: no field of its own
            return int(ahead[goal])
        return int(self.distances_to(goal, np.asarray([start]), loaded)[0])

    def path(self, start: int, goal: int, loaded: bool) -> list[int] | None:
        """A shortest driving path from ``start`` to ``goal`` (the cells after ``start``), or ``None``."""
        start, goal = int(start), int(goal)
        f = self.field(goal, loaded)
        if f[start] >= INF:
            return None
        moves = self._moves[bool(loaded)]
        neighbors = self._grid.neighbors
        entry = self._grid.entry.get(goal, goal)
        path, cur = [], start
        while cur != goal:
            options = list(moves[cur])
            if entry in neighbors[cur] and entry not in options:
                options.append(entry)
            cur = min(options, key=lambda n: (int(f[n]), n))
            path.append(cur)
        return path


def _reverse_graph(n_cells: int, moves: list[list[int]], through: np.ndarray):
    """Sparse graph with an edge n -> c for every move c -> n between through-cells."""
    from scipy.sparse import csr_matrix

    rows, cols = [], []
    through_l = through.tolist()
    for c, nb in enumerate(moves):
        if through_l[c]:
            for n in nb:
                if through_l[n]:
                    rows.append(n)
                    cols.append(c)
    data = np.ones(len(rows), dtype=np.float64)
    return csr_matrix((data, (rows, cols)), shape=(n_cells, n_cells))


def _exit_table(grid: MoveGrid, moves: list[list[int]], through: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start-only cells (shelves, stations, chargers, closed floor) and their exits.

    The exits are padded with ``n_cells``.
    """
    kinds = grid.flat_kinds
    cells = np.flatnonzero(~through & (kinds != WALL) & (kinds != QUEUE))
    return cells.astype(np.int64), _padded_table(cells, moves, through, grid.n_cells)


def _padded_table(cells: np.ndarray, adjacent: list[list[int]], through: np.ndarray, pad: int) -> np.ndarray:
    """Each of ``cells``' ``adjacent`` through-cells, one row per cell, padded with ``pad``."""
    table = np.full((len(cells), 4), pad, dtype=np.int64)
    for row, c in enumerate(cells.tolist()):
        out = [n for n in adjacent[c] if through[n]]
        table[row, : len(out)] = out
    return table
