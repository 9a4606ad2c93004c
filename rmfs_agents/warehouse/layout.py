"""The warehouse grid: cells and their kinds, queue lanes, move tables, and the checks a layout must pass.

Coordinates are ``(x, y)`` with ``x`` in ``[0, width)`` and ``y`` in ``[0, height)``; internally a
cell is the flat index ``y * width + x``. The cell kinds and lane directions are those of
:mod:`rmfs_agents.warehouse.layout_cells`, re-exported here. Related modules:
:mod:`rmfs_agents.warehouse.layout_ascii`
(the ASCII map format, behind :meth:`Layout.from_ascii` and :meth:`Layout.to_ascii`),
:mod:`rmfs_agents.warehouse.distance_fields` (distances and paths, ``layout.fields``) and
:mod:`rmfs_agents.warehouse.layout_generator` (``build_layout``: the paper's block layout, or a map, from a
config).

Queue lanes: every station and charger has a lane of ``QUEUE`` cells in front of it, in single file: a
robot bound for that station or charger enters the lane at its tail, moves one cell at a time
towards the head and from the head onto the station or charger; it leaves the station or charger
by any other neighbouring cell. Nobody else drives on a lane. Unless given, the lane of a station or
charger is the chain of ``QUEUE`` cells that starts next to it.

Movement rules: an *unloaded* robot may drive under shelves; a *loaded* robot uses aisles only, in
their lane direction. Stations, chargers and lanes are destinations, never driven through.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from rmfs_agents.warehouse.distance_fields import INF, DistanceFields
from rmfs_agents.warehouse.layout_ascii import format_ascii, parse_ascii
from rmfs_agents.warehouse.layout_cells import (
    ANY,
    CHARGER,
    DIRS,
    FLOOR,
    KIND_NAME,
    NONE,
    QUEUE,
    SHELF,
    STATION,
    WALL,
    LayoutError,
)

__all__ = [
    "CHARGER",
    "FLOOR",
    "INF",
    "QUEUE",
    "SHELF",
    "STATION",
    "WALL",
    "Layout",
    "LayoutError",
]


class Layout:
    """A grid warehouse with its static objects, queue lanes, move tables and distance fields.

    Args:
        kinds: ``(height, width)`` array of cell kinds; row ``y`` of the array is grid row ``y``.
        stations: Station cells ``(x, y)`` in station-index order.
        chargers: Charger cells ``(x, y)``.
        robots: Robot start cells ``(x, y)``.
        lanes: ``(height, width)`` bit masks of the directions a *loaded* robot may leave each floor cell
            (one-way aisles); ``None`` allows every direction. ``NONE`` closes a floor cell to loaded robots.
        queues: Queue lane of each station and charger cell ``(x, y)``: its cells from the head (next to
            the station or charger) to the tail; ``None`` reads the lanes off the ``QUEUE`` cells.
        lru_bytes: Memory budget of the non-eager distance-field cache.

    Attributes:
        moves_unloaded: For each cell, the cells an unloaded robot may move to next (goal cells aside).
        moves_loaded: The same for a loaded robot, in lane direction.
        push_loaded: The cells a loaded robot may be pushed to (aisles both ways: it may back up).
        queue_next: For a queue cell, the next cell towards its station or charger; -1 elsewhere.
        queue_owner: For a queue cell, its station or charger cell; -1 elsewhere.
        entry: For each station and charger cell, the cell a robot bound for it enters first (the tail
            of its lane, or the cell itself without a lane).
        fields: The cached distance fields over the move tables (stations and chargers computed eagerly);
            :meth:`field`, :meth:`distance`, :meth:`distances_to`, :meth:`path`, :meth:`manhattan` and
            :meth:`uses_manhattan` hand on to it.

    Raises:
        LayoutError: a lane that does not lead to its station or charger, a part of the warehouse that
            a robot cannot reach or leave, or a station or charger without a way out.
    """

    def __init__(
        self,
        kinds: np.ndarray,
        stations: Sequence[tuple[int, int]],
        chargers: Sequence[tuple[int, int]],
        robots: Sequence[tuple[int, int]],
        lanes: np.ndarray | None = None,
        queues: Mapping[tuple[int, int], Sequence[tuple[int, int]]] | None = None,
        lru_bytes: int = 64 * 2**20,
    ) -> None:
        self.kinds = np.asarray(kinds, dtype=np.int8)
        self.height, self.width = self.kinds.shape
        self.n_cells = self.width * self.height
        flat = self.kinds.reshape(-1)
        self.flat_kinds = flat
        self.shelf_cells = np.flatnonzero(flat == SHELF).astype(np.int64)
        self.station_cells = [self.cell(*p) for p in stations]
        self.charger_cells = [self.cell(*p) for p in chargers]
        self.robot_cells = [self.cell(*p) for p in robots]
        self.has_walls = bool((flat == WALL).any())
        self.lanes = (
            np.full(self.kinds.shape, ANY, dtype=np.uint8)
            if lanes is None
            else np.asarray(lanes, dtype=np.uint8)
        )
        flat_lanes = self.lanes.reshape(-1)
        self.through_unloaded = (flat == FLOOR) | (flat == SHELF)
        self.through_loaded = (flat == FLOOR) & (flat_lanes != NONE)
        self._through = (self.through_unloaded.tolist(), self.through_loaded.tolist())
        self.neighbors = self._build_neighbors()
        self.facility_cells = [*self.station_cells, *self.charger_cells]
        self._build_queues(queues)
        self.moves_unloaded, self.moves_loaded, self.push_loaded = self._build_moves(flat_lanes)
        self.fields = DistanceFields(self, lru_bytes)
        self._validate()

    # ----------------------------------------------------------------------------- geometry
    def cell(self, x: int, y: int) -> int:
        """Flat index of ``(x, y)``."""
        return int(y) * self.width + int(x)

    def xy(self, c: int) -> tuple[int, int]:
        """``(x, y)`` of flat cell ``c``."""
        return int(c) % self.width, int(c) // self.width

    def kind(self, c: int) -> int:
        """Kind of flat cell ``c``."""
        return int(self.flat_kinds[c])

    @property
    def n_shelves(self) -> int:
        """Number of shelf storage locations (one shelf each)."""
        return len(self.shelf_cells)

    def _build_neighbors(self) -> list[list[int]]:
        w, h = self.width, self.height
        wall = (self.flat_kinds == WALL).tolist()
        out: list[list[int]] = []
        for c in range(self.n_cells):
            x, y = c % w, c // w
            nb = []
            if not wall[c]:
                for dx, dy, _ in DIRS:
                    nx, ny = x + dx, y + dy
                    if 0 <= nx < w and 0 <= ny < h and not wall[ny * w + nx]:
                        nb.append(ny * w + nx)
            out.append(nb)
        return out

    def _build_queues(self, queues: Mapping[tuple[int, int], Sequence[tuple[int, int]]] | None) -> None:
        """Queue lanes: given, or read off the ``QUEUE`` cells (a chain starting next to each facility)."""
        n = self.n_cells
        self.queue_next = np.full(n, -1, dtype=np.int64)
        self.queue_owner = np.full(n, -1, dtype=np.int64)
        self.queue_cells: dict[int, list[int]] = {}
        is_q = (self.flat_kinds == QUEUE).tolist()
        for f in self.facility_cells:
            if queues is not None:
                chain = [self.cell(*p) for p in queues.get(self.xy(f), ())]
            else:
                chain, prev, cur = [], f, f
                while True:
                    nxt = [
                        m
                        for m in self.neighbors[cur]
                        if is_q[m] and m != prev and self.queue_owner[m] < 0 and m not in chain
                    ]
                    if len(nxt) != 1:
                        if len(nxt) > 1:
                            x, y = self.xy(cur)
                            raise LayoutError(
                                f"layout: the queue lane at ({x}, {y}) forks; a lane is one single file of Q "
                                "cells"
                            )
                        break
                    prev, cur = cur, nxt[0]
                    chain.append(cur)
            prev = f
            for q in chain:
                if not is_q[q] or self.queue_owner[q] >= 0 or prev not in self.neighbors[q]:
                    x, y = self.xy(q)
                    raise LayoutError(
                        f"layout: queue cell ({x}, {y}) does not continue the lane of {self.xy(f)}"
                    )
                self.queue_next[q] = prev
                self.queue_owner[q] = f
                prev = q
            self.queue_cells[f] = chain
        stray = np.flatnonzero((self.flat_kinds == QUEUE) & (self.queue_owner < 0))
        if len(stray):
            x, y = self.xy(int(stray[0]))
            raise LayoutError(f"layout: queue cell ({x}, {y}) belongs to no station or charger lane")
        self.entry = {f: (chain[-1] if chain else f) for f, chain in self.queue_cells.items()}

    def _build_moves(
        self, flat_lanes: np.ndarray
    ) -> tuple[list[list[int]], list[list[int]], list[list[int]]]:
        """Move tables: unloaded, loaded (lane direction) and loaded pushes (aisles both ways).

        From a floor or shelf cell a robot moves to through-cells (a loaded robot along its lane); from a
        station, charger or shelf it may leave to any through-cell beside it; on a lane only forward.
        Entering a goal cell (shelf, station, lane tail) is added by the planner for the one robot bound
        there.
        """
        step_dir = {dx + dy * self.width: d for dx, dy, d in DIRS}  # cell offset -> lane direction
        thru_u, thru_l = self._through
        lanes = flat_lanes.tolist()
        kinds = self.flat_kinds.tolist()
        qnext = self.queue_next.tolist()
        mu, ml, pl = [], [], []
        for c, nb in enumerate(self.neighbors):
            if qnext[c] >= 0:
                mu.append([qnext[c]])
                ml.append([qnext[c]])
                pl.append([qnext[c]])
                continue
            u = [n for n in nb if thru_u[n]] if kinds[c] != WALL else []
            both = [n for n in nb if thru_l[n]] if kinds[c] != WALL else []
            # a start-only cell (shelf, station, charger, parking) may be left any way
            lane = [n for n in both if lanes[c] & step_dir[n - c]] if thru_l[c] else both
            mu.append(u)
            ml.append(lane)
            pl.append(both)
        return mu, ml, pl

    # ----------------------------------------------------------------------------- checks
    def _validate(self) -> None:
        """The conditions the planner relies on (see ``docs/architecture.md``), with the offending cell."""
        from scipy.sparse.csgraph import connected_components, dijkstra

        if self.n_shelves == 0:
            raise LayoutError("layout: the warehouse has no shelf (S)")
        if not self.station_cells:
            raise LayoutError("layout: the warehouse has no picking station (P)")
        if not self.charger_cells:
            raise LayoutError("layout: the warehouse has no charger (C)")
        reach = {}
        for loaded, name in ((True, "a loaded"), (False, "an unloaded")):
            through = self.through_loaded if loaded else self.through_unloaded
            idx = np.flatnonzero(through)
            if len(idx) == 0:
                raise LayoutError(f"layout: there is no aisle {name} robot may drive on")
            rev = self.fields.reverse[loaded]
            _, labels = connected_components(rev[idx][:, idx], directed=True, connection="strong")
            core = idx[labels == np.argmax(np.bincount(labels))]
            to_core = np.isfinite(dijkstra(rev, directed=True, indices=core, unweighted=True, min_only=True))
            from_core = np.isfinite(
                dijkstra(rev.T.tocsr(), directed=True, indices=core, unweighted=True, min_only=True)
            )
            trap = np.flatnonzero(through & ~to_core)
            if len(trap):
                x, y = self.xy(int(trap[0]))
                raise LayoutError(
                    f"layout: {name} robot at ({x}, {y}) cannot drive back to the rest of the warehouse "
                    "(check the one-way lanes and walls)"
                )
            reach[loaded] = (from_core, to_core)
        for c in (*self.shelf_cells.tolist(), *self.facility_cells):
            for loaded in (True, False):
                if loaded and c in self.charger_cells:
                    continue
                from_core, to_core = reach[loaded]
                through = self.through_loaded if loaded else self.through_unloaded
                moves = self.moves_loaded if loaded else self.moves_unloaded
                entry = self.entry.get(c, c)
                what = KIND_NAME[self.kind(c)]
                x, y = self.xy(c)
                robot = "a loaded robot" if loaded else "an unloaded robot"
                if not any(through[n] and from_core[n] for n in self.neighbors[entry]):
                    raise LayoutError(f"layout: {robot} cannot reach the {what} at ({x}, {y})")
                if not any(to_core[n] for n in moves[c]):
                    raise LayoutError(
                        f"layout: {robot} cannot leave the {what} at ({x}, {y}) by a free cell beside it"
                    )
        if len(self.robot_cells) >= 2:
            bridge = self._one_way_between()
            if bridge is not None:
                x, y = self.xy(bridge)
                raise LayoutError(
                    f"layout: at ({x}, {y}) the aisle is the only way between two parts of the warehouse "
                    "that loaded robots drive to (a walled corridor or a dead end): two loaded robots "
                    "meeting there head-on cannot pass each other; widen it, make it a loop, or mark it "
                    "one-way with arrows"
                )
        for c in self.robot_cells:
            if not self.through_unloaded[c]:
                x, y = self.xy(c)
                raise LayoutError(f"layout: the robot start ({x}, {y}) is not a floor or shelf cell")

    def _one_way_between(self) -> int | None:
        """A cell of a two-way aisle that is a bridge between destinations of loaded robots, or ``None``.

        On the graph of the cells loaded robots drive through (aisles, lanes and stations), a two-way edge
        on no cycle with destinations wholly on each side of it (a station; a shelf all of whose ways in
        lie on that side) is a place where two loaded
        robots can meet head-on with no way round: PIBT's guarantee needs every such edge on a cycle. A
        one-way edge (arrows) is exempt: robots on it never meet head-on. Tarjan's bridges, iterative.
        """
        n = self.n_cells
        loaded_ok = self.through_loaded.copy()
        for c in (*self.station_cells, *[q for lane in self.queue_cells.values() for q in lane]):
            loaded_ok[c] = True
        moves = self.moves_loaded
        served = [False] * n  # stations and their lanes: entered and left by other rules than the aisles'
        for c in (*self.station_cells, *[q for lane in self.queue_cells.values() for q in lane]):
            served[c] = True
        edges: set[tuple[int, int]] = set()  # every way a loaded robot may go, one-way or not
        two_way: set[tuple[int, int]] = set()
        for u in np.flatnonzero(loaded_ok).tolist():
            for v in self.neighbors[u]:
                if not loaded_ok[v] or v < u:
                    continue
                if served[u] or served[v] or v in moves[u] or u in moves[v]:
                    edges.add((u, v))
                if served[u] or served[v] or (v in moves[u] and u in moves[v]):
                    two_way.add((u, v))
        adj: list[list[int]] = [[] for _ in range(n)]
        for u, v in edges:
            adj[u].append(v)
            adj[v].append(u)
        # the places loaded robots drive to, each with the aisle cells it is entered from
        items = [[c] for c in self.station_cells]
        items += [[m for m in self.neighbors[c] if loaded_ok[m]] for c in self.shelf_cells.tolist()]
        order = np.full(n, -1, dtype=np.int64)
        low = np.zeros(n, dtype=np.int64)
        size = np.ones(n, dtype=np.int64)
        parent_of = np.full(n, -1, dtype=np.int64)
        counter = 0
        bridges: list[int] = []  # u of each two-way bridge (parent_of[u], u)
        for root in np.flatnonzero(loaded_ok).tolist():
            if order[root] >= 0 or not adj[root]:
                continue
            stack = [(root, iter(adj[root]))]
            order[root] = low[root] = counter
            counter += 1
            while stack:
                u, it = stack[-1]
                for v in it:
                    if v == parent_of[u]:
                        continue
                    if order[v] < 0:
                        parent_of[v] = u
                        order[v] = low[v] = counter
                        counter += 1
                        stack.append((v, iter(adj[v])))
                        break
                    low[u] = min(low[u], order[v])
                else:
                    stack.pop()
                    p = int(parent_of[u])
                    if p >= 0:
                        low[p] = min(low[p], low[u])
                        size[p] += size[u]
                        if low[u] > order[p] and (min(p, u), max(p, u)) in two_way:
                            bridges.append(u)
        if not bridges:
            return None
        spans = [(int(order[e].min()), int(order[e].max())) for e in (np.asarray(i) for i in items) if len(e)]
        for u in bridges:  # the subtree below the bridge is the preorder interval [order[u], + size[u])
            lo, hi = int(order[u]), int(order[u] + size[u])
            inside = any(lo <= a and b < hi for a, b in spans)
            outside = any((b < lo or a >= hi) and a >= 0 for a, b in spans)
            if inside and outside:
                return u
        return None

    # ----------------------------------------------------------------------------- distances
    def field(self, goal: int, loaded: bool) -> np.ndarray:
        """The cached distance field to ``goal`` (cells; ``INF`` where unreachable)."""
        return self.fields.field(goal, loaded)

    def manhattan(self, a: int | np.ndarray, b: int | np.ndarray) -> np.ndarray:
        """Manhattan distance between flat cells (vectorised)."""
        return self.fields.manhattan(a, b)

    def uses_manhattan(self, goal: int, loaded: bool) -> bool:
        """Whether the Manhattan metric is the exact driving distance to ``goal`` (no field needed)."""
        return self.fields.uses_manhattan(goal, loaded)

    def distances_to(self, goal: int, starts: np.ndarray, loaded: bool) -> np.ndarray:
        """Shortest driving distance (cells) from each of ``starts`` to ``goal``."""
        return self.fields.distances_to(goal, starts, loaded)

    def distance(self, start: int, goal: int, loaded: bool) -> int:
        """Shortest driving distance (cells) from ``start`` to ``goal``."""
        return self.fields.distance(start, goal, loaded)

    def path(self, start: int, goal: int, loaded: bool) -> list[int] | None:
        """A shortest driving path from ``start`` to ``goal`` (the cells after ``start``), or ``None``."""
        return self.fields.path(start, goal, loaded)

    # ----------------------------------------------------------------------------- ascii
    def to_ascii(self) -> str:
        """The map as text (first line = top row). Robot starts are drawn as ``R``, lanes as arrows."""
        return format_ascii(self.kinds, self.lanes, [self.xy(c) for c in self.robot_cells])

    @classmethod
    def from_ascii(cls, text: str) -> Layout:
        """Parse a hand-drawn map (the format: :mod:`rmfs_agents.warehouse.layout_ascii`).

        Stations are indexed left to right, top to bottom.

        Raises:
            LayoutError: an empty map, ragged rows, an unknown character, or a map that breaks a layout rule.
        """
        m = parse_ascii(text)
        return cls(m.kinds, m.stations, m.chargers, m.robots, m.lanes)

    def __repr__(self) -> str:
        return (
            f"Layout({self.width}x{self.height}, shelves={self.n_shelves}, "
            f"stations={len(self.station_cells)}, "
            f"chargers={len(self.charger_cells)}, robots={len(self.robot_cells)})"
        )
