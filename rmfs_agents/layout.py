"""Warehouse layouts: the block-layout generator, ASCII maps, queue lanes, and cached distance fields.

Coordinates are ``(x, y)`` with ``x`` in ``[0, width)`` and ``y`` in ``[0, height)``; internally a
cell is the flat index ``y * width + x``. The generator reproduces the paper's Fig. 4 with the
defaults (a 28 x 38 grid, 7 x 8 blocks of 2 x 4 shelves, stations on the top row ``y = 37``, the
robots' parking column ``x = 26``) and scales by rule to any block count.

Cell kinds (ASCII):
    ``S`` shelf storage location, ``P`` picking station, ``C`` charger, ``Q`` a cell of a queue lane,
    ``R`` robot start (a parking floor cell that loaded robots do not drive through), ``#`` wall, and
    floor cells drawn by the lane directions a *loaded* robot may leave them in: ``.`` any, ``>`` ``<``
    ``^`` ``v`` one way, ``-`` east-west, ``|`` north-south, ``_`` closed to loaded robots, and
    crossings as the hex digit of the bit mask (east 1, west 2, north 4, south 8; e.g. ``5`` = north
    or east). The first text line is the top row (largest ``y``).

Queue lanes: every station and charger has a lane of ``Q`` cells in front of it, in single file: a
robot bound for that station or charger enters the lane at its tail, moves one cell at a time
towards the head and from the head onto the station or charger; it leaves the station or charger
by any other neighbouring cell. Nobody else drives on a lane. In an ASCII map the lane of a
station or charger is the chain of ``Q`` cells that starts next to it.

Movement rules: an *unloaded* robot may drive under shelves; a *loaded* robot uses aisles only, in
their lane direction. Stations, chargers and lanes are destinations, never driven through. Distances
come from BFS fields, computed once per goal and cached (stations and chargers eagerly, others in a
bounded LRU), and from the Manhattan metric where it is exact (unloaded robots on a wall-free layout
whose lanes, stations and chargers all lie on the outer border).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from rmfs_agents.config import ScenarioConfig

FLOOR, SHELF, STATION, CHARGER, WALL, QUEUE = 0, 1, 2, 3, 4, 5
KIND_CHAR = {FLOOR: ".", SHELF: "S", STATION: "P", CHARGER: "C", WALL: "#", QUEUE: "Q"}
CHAR_KIND = {"S": SHELF, "P": STATION, "C": CHARGER, "#": WALL, "Q": QUEUE, "R": FLOOR, " ": FLOOR}
INF = np.iinfo(np.int32).max // 2
# Lane directions for loaded robots (bit mask): east, west, north (+y), south (-y).
EAST, WEST, NORTH, SOUTH = 1, 2, 4, 8
ANY = EAST | WEST | NORTH | SOUTH
NONE = 0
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


class LayoutError(ValueError):
    """A layout that cannot be built; the message names the field and the value."""


_DIRS = ((1, 0, EAST), (-1, 0, WEST), (0, 1, NORTH), (0, -1, SOUTH))


class Layout:
    """A grid warehouse with its static objects, queue lanes, move tables and cached distance fields.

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
        self._rev = (
            self._reverse_graph(self.moves_unloaded, self.through_unloaded),
            self._reverse_graph(self.moves_loaded, self.through_loaded),
        )
        self._exits = (
            self._exit_table(self.moves_unloaded, self.through_unloaded),
            self._exit_table(self.moves_loaded, self.through_loaded),
        )
        border = np.zeros(self.kinds.shape, dtype=bool)
        border[0, :] = border[-1, :] = border[:, 0] = border[:, -1] = True
        blocked = ~self.through_unloaded
        #: Manhattan distance is the exact unloaded distance to every interior cell.
        self.manhattan_exact = not self.has_walls and not (blocked & ~border.reshape(-1)).any()
        self._interior = ~border.reshape(-1)
        self._lru: OrderedDict[tuple[int, bool], np.ndarray] = OrderedDict()
        self._lru_size = max(64, lru_bytes // (4 * self.n_cells))
        self._eager: dict[tuple[int, bool], np.ndarray] = {}
        for c in self.station_cells:
            self._eager[(c, True)] = self._bfs(c, True)
            self._eager[(c, False)] = self._bfs(c, False)
        for c in self.charger_cells:
            self._eager[(c, False)] = self._bfs(c, False)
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
                for dx, dy, _ in _DIRS:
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
        w = self.width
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
            if thru_l[c]:
                lane = [
                    n
                    for n in both
                    if lanes[c]
                    & (EAST if n == c + 1 else WEST if n == c - 1 else NORTH if n == c + w else SOUTH)
                ]
            else:
                lane = both  # a start-only cell (shelf, station, charger, parking): any way out
            mu.append(u)
            ml.append(lane)
            pl.append(both)
        return mu, ml, pl

    def _reverse_graph(self, moves: list[list[int]], through: np.ndarray):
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
        return csr_matrix((data, (rows, cols)), shape=(self.n_cells, self.n_cells))

    def _exit_table(self, moves: list[list[int]], through: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Start-only cells (shelves, stations, chargers, closed floor) and their exits.

        Both are padded with ``n_cells``.
        """
        kinds = self.flat_kinds
        cells = np.flatnonzero(~through & (kinds != WALL) & (kinds != QUEUE)).tolist()
        exits = np.full((len(cells), 4), self.n_cells, dtype=np.int64)
        for row, c in enumerate(cells):
            out = [n for n in moves[c] if through[n]]
            exits[row, : len(out)] = out
        return np.asarray(cells, dtype=np.int64), exits

    # ----------------------------------------------------------------------------- distances
    def _bfs(self, goal: int, loaded: bool) -> np.ndarray:
        """Distance (cells) from every cell to ``goal`` along allowed moves, in C via scipy.

        Through-cells come first (a BFS on the reversed move graph from the cells next to the goal's
        entry); cells a robot only starts from (shelves, stations, chargers, other lanes) get one more
        than their best way out.
        """
        from scipy.sparse.csgraph import dijkstra

        through = self.through_loaded if loaded else self.through_unloaded
        dist = np.full(self.n_cells, INF, dtype=np.int32)
        chain = self.queue_cells.get(goal, [])
        entry = chain[-1] if chain else goal
        sources = [n for n in self.neighbors[entry] if through[n]]
        if sources:
            d = dijkstra(
                self._rev[1 if loaded else 0], directed=True, indices=sources, unweighted=True, min_only=True
            )
            finite = np.isfinite(d) & through
            dist[finite] = d[finite].astype(np.int32) + 1 + len(chain)
        cells, exits = self._exits[1 if loaded else 0]  # start-only cells: one more than their best way out
        padded = np.append(dist, INF)
        dist[cells] = np.minimum(padded[exits].min(axis=1) + 1, INF)
        for f, lane in self.queue_cells.items():  # other lanes lead through their facility
            if f != goal:
                for q in lane:
                    dist[q] = min(INF, int(dist[self.queue_next[q]]) + 1)
        for j, q in enumerate(chain):
            dist[q] = j + 1
        dist[goal] = 0
        return dist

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
        w = self.width
        return np.abs(np.asarray(a) % w - np.asarray(b) % w) + np.abs(np.asarray(a) // w - np.asarray(b) // w)

    def uses_manhattan(self, goal: int, loaded: bool) -> bool:
        """Whether the Manhattan metric is the exact driving distance to ``goal`` (no field needed)."""
        return (
            not loaded
            and self.manhattan_exact
            and bool(self._interior[goal])
            and self.flat_kinds[goal] in (FLOOR, SHELF)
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
        return int(self.distances_to(goal, np.asarray([start]), loaded)[0])

    # ----------------------------------------------------------------------------- paths
    def path(self, start: int, goal: int, loaded: bool) -> list[int] | None:
        """A shortest driving path from ``start`` to ``goal`` (the cells after ``start``), or ``None``."""
        start, goal = int(start), int(goal)
        f = self.field(goal, loaded)
        if f[start] >= INF:
            return None
        moves = self.moves_loaded if loaded else self.moves_unloaded
        entry = self.entry.get(goal, goal)
        path, cur = [], start
        while cur != goal:
            options = list(moves[cur])
            if entry in self.neighbors[cur] and entry not in options:
                options.append(entry)
            cur = min(options, key=lambda n: (int(f[n]), n))
            path.append(cur)
        return path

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
        self._reach = {}
        for loaded, name in ((True, "a loaded"), (False, "an unloaded")):
            through = self.through_loaded if loaded else self.through_unloaded
            idx = np.flatnonzero(through)
            if len(idx) == 0:
                raise LayoutError(f"layout: there is no aisle {name} robot may drive on")
            rev = self._rev[1 if loaded else 0]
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
            self._reach[loaded] = (from_core, to_core)
        for c in (*self.shelf_cells.tolist(), *self.facility_cells):
            for loaded in (True, False):
                if loaded and c in self.charger_cells:
                    continue
                from_core, to_core = self._reach[loaded]
                through = self.through_loaded if loaded else self.through_unloaded
                moves = self.moves_loaded if loaded else self.moves_unloaded
                entry = self.entry.get(c, c)
                what = _KIND_NAME[self.kind(c)]
                x, y = self.xy(c)
                robot = "a loaded robot" if loaded else "an unloaded robot"
                if not any(through[n] and from_core[n] for n in self.neighbors[entry]):
                    raise LayoutError(f"layout: {robot} cannot reach the {what} at ({x}, {y})")
                if not any(to_core[n] for n in moves[c]):
                    raise LayoutError(
                        f"layout: {robot} cannot leave the {what} at ({x}, {y}) by a free cell beside it"
                    )
        del self._reach
        for c in self.robot_cells:
            if not self.through_unloaded[c]:
                x, y = self.xy(c)
                raise LayoutError(f"layout: the robot start ({x}, {y}) is not a floor or shelf cell")

    # ----------------------------------------------------------------------------- ascii
    def to_ascii(self) -> str:
        """The map as text (first line = top row). Robot starts are drawn as ``R``, lanes as arrows."""
        rows = [
            [
                LANE_CHAR.get(int(lane), ".") if k == FLOOR else KIND_CHAR[int(k)]
                for k, lane in zip(row, lrow, strict=True)
            ]
            for row, lrow in zip(self.kinds, self.lanes, strict=True)
        ]
        for c in self.robot_cells:
            x, y = self.xy(c)
            if self.kinds[y, x] == FLOOR and self.lanes[y, x] == NONE:
                rows[y][x] = "R"
        return "\n".join("".join(r) for r in reversed(rows)) + "\n"

    @classmethod
    def from_ascii(cls, text: str) -> Layout:
        """Parse a hand-drawn map (see the module docstring).

        Stations are indexed left to right, top to bottom.

        Raises:
            LayoutError: an empty map, ragged rows, an unknown character, or a map that breaks a layout rule.
        """
        lines = [ln.rstrip("\n") for ln in text.strip("\n").splitlines()]
        if not lines or not any(ln.strip() for ln in lines):
            raise LayoutError("layout.ascii_map is empty")
        width = max(len(ln) for ln in lines)
        ragged = next(
            (i for i, ln in enumerate(lines) if len(ln.rstrip()) != width and len(ln) != width), None
        )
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
        return cls(kinds, stations, chargers, robots, lanes)

    def __repr__(self) -> str:
        return (
            f"Layout({self.width}x{self.height}, shelves={self.n_shelves}, "
            f"stations={len(self.station_cells)}, "
            f"chargers={len(self.charger_cells)}, robots={len(self.robot_cells)})"
        )


# --------------------------------------------------------------------------------- generator
def _block_grid(cfg: ScenarioConfig) -> np.ndarray:
    lc = cfg.layout
    width, height = lc.grid_size()
    kinds = np.full((height, width), FLOOR, dtype=np.int8)
    for j in range(lc.block_rows):
        y0 = lc.margin_bottom + j * (lc.block_depth + lc.aisle_width)
        for i in range(lc.block_cols):
            x0 = lc.margin_left + i * (lc.block_width + lc.aisle_width)
            kinds[y0 : y0 + lc.block_depth, x0 : x0 + lc.block_width] = SHELF
    return kinds


def _block_lanes(kinds: np.ndarray) -> np.ndarray:
    """One-way aisles for loaded robots, as real RMFS run them (no head-on meetings in 1-wide aisles).

    The outer aisles form a counter-clockwise ring (bottom row west, left column north, the row below
    the stations east, the last aisle column before the parking column south); inner aisle columns
    alternate north/south and inner aisle rows west/east (from the top); crossings allow both. The
    station row itself lets robots leave a station sideways or down. The parking column and the
    charger column are closed to loaded robots. Every cell can reach every other.
    """
    height, width = kinds.shape
    lanes = np.zeros((height, width), dtype=np.uint8)
    has_shelf_col = (kinds == SHELF).any(axis=0)
    has_shelf_row = (kinds == SHELF).any(axis=1)
    x_ring = width - 3
    aisle_cols = [x for x in range(x_ring + 1) if not has_shelf_col[x]]
    aisle_rows = [y for y in range(height) if not has_shelf_row[y]]
    col_dir = {}
    for i, x in enumerate(c for c in aisle_cols if c not in (0, x_ring)):
        col_dir[x] = NORTH if i % 2 == 0 else SOUTH
    col_dir[0], col_dir[x_ring] = NORTH, SOUTH
    row_dir = {}
    top = height - 2
    for j, y in enumerate(r for r in reversed(aisle_rows) if r not in (0, top, height - 1)):
        row_dir[y] = WEST if j % 2 == 0 else EAST
    row_dir[0], row_dir[top], row_dir[height - 1] = WEST, EAST, EAST | WEST | SOUTH
    for y in range(height):
        for x in range(x_ring + 1):
            if kinds[y, x] != FLOOR:
                continue
            lanes[y, x] = row_dir[y] if y == height - 1 else col_dir.get(x, NONE) | row_dir.get(y, NONE)
            if lanes[y, x] == NONE:  # floor inside a wide margin: free movement
                lanes[y, x] = ANY
    return lanes


def _station_rule(n: int, width: int, height: int, margin_right: int, queue: int) -> list[tuple[int, int]]:
    """Stations on the top row: x = 2, 6, 10, ... (the paper's spacing), each with its queue lane to its west.

    A lane of ``queue`` cells needs ``queue + 2`` cells per station (lane, station, a cell to leave by).
    """
    y = height - 1
    last = width - margin_right - 1
    first, spacing = max(2, queue), max(4, queue + 2) if queue else 4
    if first + spacing * (n - 1) <= last:
        xs = [first + spacing * i for i in range(n)]
    else:
        slots = list(range(max(1, queue), last + 1, queue + 2)) if queue else list(range(1, last + 1, 2))
        if n > len(slots):
            raise LayoutError(
                f"stations.n_stations = {n}: at most {len(slots)} stations with queue lanes of "
                f"{queue} cells fit on the station row of a {width}-cell wide layout; add block columns, "
                f"shorten stations.queue_length or give stations.positions"
            )
        xs = [slots[int(round(t))] for t in np.linspace(0, len(slots) - 1, n)]
    return [(x, y) for x in xs]


def _charger_rule(n: int, width: int, height: int, queue: int) -> list[tuple[int, int]]:
    """Chargers on the right edge, evenly spaced in y below the station row, each with its lane below it."""
    x = width - 1
    lo, hi = queue, height - 2
    room = (hi - lo) // (queue + 1) + 1 if hi >= lo else 0
    if n > room:
        raise LayoutError(
            f"energy.n_chargers = {n}: at most {room} chargers with queue lanes of {queue} cells fit on the "
            f"right edge; shorten energy.charger_queue_length or give energy.charger_positions"
        )
    ys = np.round(np.linspace(lo, hi, n + 2))[1:-1].astype(int).tolist() if n > 1 else [(lo + hi) // 2]
    for i in range(1, len(ys)):  # keep the lanes apart
        ys[i] = max(ys[i], ys[i - 1] + queue + 1)
    if ys and ys[-1] > hi:
        ys = [lo + i * (queue + 1) for i in range(n)]
    return [(x, int(y)) for y in ys]


#: Where a facility's queue lane goes, in order of preference: (dx, dy) from the facility to the lane.
_STATION_LANE = ((-1, 0), (1, 0), (0, -1), (0, 1))
_CHARGER_LANE = ((0, -1), (0, 1), (-1, 0), (1, 0))


def _place_queue(
    kinds: np.ndarray, at: tuple[int, int], length: int, prefs: tuple[tuple[int, int], ...], field: str
) -> list[tuple[int, int]]:
    """Mark the queue lane of the facility at ``at`` on ``kinds`` and return its cells, head first."""
    if length == 0:
        return []
    height, width = kinds.shape
    x, y = at
    for dx, dy in prefs:
        cells = [(x + dx * j, y + dy * j) for j in range(1, length + 1)]
        if all(0 <= cx < width and 0 <= cy < height and kinds[cy, cx] == FLOOR for cx, cy in cells):
            for cx, cy in cells:
                kinds[cy, cx] = QUEUE
            return cells
    raise LayoutError(
        f"{field}: no room for a straight queue lane of {length} free floor cells beside ({x}, {y}); "
        "move it or shorten the lane"
    )


def _robot_rule(n: int, kinds: np.ndarray, taken: set[tuple[int, int]]) -> list[tuple[int, int]]:
    """Robots: the parking column x = width - 2 at y = 5, 7, 9, ... (the paper's (26,5) ... (26,23)).

    Larger fleets than the column holds park under shelves, spread evenly, as real RMFS robots idle.
    """
    height, width = kinds.shape
    x = width - 2
    column = [(x, y) for y in range(5, height - 3, 2) if kinds[y, x] == FLOOR and (x, y) not in taken]
    if n <= len(column):
        return column[:n]
    shelves = [
        (int(cx), int(cy))
        for cy, cx in zip(*np.nonzero(kinds == SHELF), strict=True)
        if (int(cx), int(cy)) not in taken
    ]
    floor = [
        (int(cx), int(cy))
        for cy, cx in zip(*np.nonzero(kinds == FLOOR), strict=True)
        if (int(cx), int(cy)) not in taken and int(cy) < height - 1
    ]
    pool = shelves if n <= len(shelves) else shelves + floor
    if n > len(pool):
        raise LayoutError(f"fleet.n_robots = {n}: more robots than free cells ({len(pool)}) in the layout")
    idx = np.round(np.linspace(0, len(pool) - 1, n)).astype(int)
    return [pool[i] for i in idx]


def _check_cells(
    field: str, cells: Sequence[tuple[int, int]], kinds: np.ndarray, allowed: tuple[int, ...]
) -> None:
    height, width = kinds.shape
    seen: dict[tuple[int, int], int] = {}
    for i, (x, y) in enumerate(cells):
        if not (0 <= x < width and 0 <= y < height):
            raise LayoutError(f"{field}[{i}] = ({x}, {y}): off the {width}x{height} grid")
        k = int(kinds[y, x])
        if k not in allowed:
            raise LayoutError(f"{field}[{i}] = ({x}, {y}): the cell is a {_KIND_NAME[k]}, not free floor")
        if (x, y) in seen:
            raise LayoutError(f"{field}[{i}] = ({x}, {y}): the same cell as {field}[{seen[(x, y)]}]")
        seen[(x, y)] = i


_KIND_NAME = {
    FLOOR: "floor cell",
    SHELF: "shelf",
    STATION: "picking station",
    CHARGER: "charger",
    WALL: "wall",
    QUEUE: "queue-lane cell",
}


_LAYOUTS: OrderedDict[str, Layout] = OrderedDict()


def build_layout(cfg: ScenarioConfig) -> Layout:
    """Build the layout of a scenario: the ASCII map if given, else the block generator plus placement rules.

    Layouts are immutable once built, so models with the same layout settings share one (a training run
    builds hundreds of models of one warehouse); the few most recent are kept.

    Raises:
        LayoutError: a position off the grid, on a shelf or wall, shared by two objects, or counts that do
            not fit.
    """
    import json

    key = json.dumps(
        [
            cfg.layout.model_dump(),
            cfg.fleet.n_robots,
            cfg.fleet.positions,
            cfg.stations.n_stations,
            cfg.stations.positions,
            cfg.energy.n_chargers,
            cfg.energy.charger_positions,
            cfg.stations.queue_length,
            cfg.energy.charger_queue_length,
        ]
    )
    layout = _LAYOUTS.get(key)
    if layout is None:
        layout = _build_layout(cfg)
        _LAYOUTS[key] = layout
        if len(_LAYOUTS) > 4:
            _LAYOUTS.popitem(last=False)
    else:
        _LAYOUTS.move_to_end(key)
    return layout


def _build_layout(cfg: ScenarioConfig) -> Layout:
    n_robots = cfg.fleet.n_robots
    if cfg.layout.ascii_map:
        base = Layout.from_ascii(cfg.layout.ascii_map)
        kinds = base.kinds.copy()
        stations = [base.xy(c) for c in base.station_cells]
        chargers = [base.xy(c) for c in base.charger_cells]
        lanes = base.lanes
        queues = {base.xy(f): [base.xy(q) for q in chain] for f, chain in base.queue_cells.items()}
        robots = cfg.fleet.positions or [base.xy(c) for c in base.robot_cells]
        if cfg.fleet.positions is None and len(robots) < n_robots:
            taken = set(robots) | {*stations, *chargers}
            robots = robots + _robot_rule(n_robots - len(robots), kinds, taken)
        if len(robots) != n_robots:
            if cfg.fleet.positions is None and len(robots) > n_robots:
                robots = robots[:n_robots]
            else:
                raise LayoutError(
                    f"fleet.n_robots = {n_robots}: the map and fleet.positions give {len(robots)} robot cells"
                )
    else:
        kinds = _block_grid(cfg)
        height, width = kinds.shape
        sq, cq = cfg.stations.queue_length, cfg.energy.charger_queue_length
        stations = cfg.stations.positions or _station_rule(
            cfg.stations.n_stations, width, height, cfg.layout.margin_right, sq
        )
        _check_cells("stations.positions", stations, kinds, (FLOOR,))
        for x, y in stations:
            kinds[y, x] = STATION
        chargers = cfg.energy.charger_positions or _charger_rule(cfg.energy.n_chargers, width, height, cq)
        _check_cells("energy.charger_positions", chargers, kinds, (FLOOR,))
        for x, y in chargers:
            kinds[y, x] = CHARGER
        queues = {p: _place_queue(kinds, p, sq, _STATION_LANE, "stations.queue_length") for p in stations}
        queues |= {
            p: _place_queue(kinds, p, cq, _CHARGER_LANE, "energy.charger_queue_length") for p in chargers
        }
        robots = cfg.fleet.positions or _robot_rule(n_robots, kinds, set())
        lanes = _block_lanes(kinds)
    if cfg.stations.positions is not None and len(cfg.stations.positions) != cfg.stations.n_stations:
        raise LayoutError(
            f"stations.positions has {len(cfg.stations.positions)} cells but stations.n_stations = "
            f"{cfg.stations.n_stations}"
        )
    if (
        cfg.energy.charger_positions is not None
        and len(cfg.energy.charger_positions) != cfg.energy.n_chargers
    ):
        raise LayoutError(
            f"energy.charger_positions has {len(cfg.energy.charger_positions)} cells but energy.n_chargers = "
            f"{cfg.energy.n_chargers}"
        )
    if cfg.fleet.positions is not None and len(cfg.fleet.positions) != n_robots:
        raise LayoutError(
            f"fleet.positions has {len(cfg.fleet.positions)} cells but fleet.n_robots = {n_robots}"
        )
    allowed_robot = (FLOOR,) if cfg.fleet.positions else (FLOOR, SHELF)
    _check_cells("fleet.positions", robots, kinds, allowed_robot)
    return Layout(kinds, stations, chargers, robots, lanes, queues)
