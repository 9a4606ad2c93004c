"""Warehouse layouts: the block-layout generator, ASCII maps, and cached shortest-path fields.

Coordinates are ``(x, y)`` with ``x`` in ``[0, width)`` and ``y`` in ``[0, height)``; internally a
cell is the flat index ``y * width + x``. The generator reproduces the paper's Fig. 4 with the
defaults (a 28 x 38 grid, 7 x 8 blocks of 2 x 4 shelves, stations on the top row ``y = 37``, the
robots' parking column ``x = 26``) and scales by rule to any block count.

Cell kinds (ASCII):
    ``S`` shelf storage location, ``P`` picking station, ``C`` charger, ``R`` robot start (a parking
    floor cell that loaded robots do not drive through), ``#`` wall, and floor cells drawn by the lane
    directions a *loaded* robot may leave them in: ``.`` any, ``>`` ``<`` ``^`` ``v`` one way,
    ``-`` east-west, ``|`` north-south, ``_`` closed to loaded robots, and crossings as the hex digit of
    the bit mask (east 1, west 2, north 4, south 8; e.g. ``5`` = north or east). The first text line is
    the top row (largest ``y``).

Movement rules: an *unloaded* robot may drive under shelves; a *loaded* robot uses aisles only.
Stations and chargers are destinations, never driven through. Distances come from BFS fields that
are computed once per goal and cached (stations and chargers eagerly, others in a bounded LRU), and
from the Manhattan metric where it is exact (unloaded robots on a wall-free layout).
"""

from __future__ import annotations

import heapq
from collections import OrderedDict
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from rmfs_agents.config import ScenarioConfig

FLOOR, SHELF, STATION, CHARGER, WALL = 0, 1, 2, 3, 4
KIND_CHAR = {FLOOR: ".", SHELF: "S", STATION: "P", CHARGER: "C", WALL: "#"}
CHAR_KIND = {"S": SHELF, "P": STATION, "C": CHARGER, "#": WALL, "R": FLOOR, " ": FLOOR}
INF = np.iinfo(np.int32).max // 2
# Lane directions for loaded robots (bit mask): east, west, north (+y), south (-y).
EAST, WEST, NORTH, SOUTH = 1, 2, 4, 8
ANY = EAST | WEST | NORTH | SOUTH
NONE = 0
LANE_CHAR = {EAST: ">", WEST: "<", NORTH: "^", SOUTH: "v", ANY: ".", EAST | WEST: "-", NORTH | SOUTH: "|",
             NONE: "_"}
LANE_CHAR.update({m: format(m, "x") for m in range(16) if m not in LANE_CHAR})  # crossings: hex bit mask
CHAR_LANE = {ch: m for m, ch in LANE_CHAR.items()} | {"R": NONE}


class LayoutError(ValueError):
    """A layout that cannot be built; the message names the field and the value."""


class Layout:
    """A grid warehouse with its static objects and cached distance fields.

    Args:
        kinds: ``(height, width)`` array of cell kinds; row ``y`` of the array is grid row ``y``.
        stations: Station cells ``(x, y)`` in station-index order.
        chargers: Charger cells ``(x, y)``.
        robots: Robot start cells ``(x, y)``.
        lanes: ``(height, width)`` bit masks of the directions a *loaded* robot may leave each floor cell
            (one-way aisles); ``None`` allows every direction. ``NONE`` closes a floor cell to loaded robots.
        lru_bytes: Memory budget of the non-eager distance-field cache.
    """

    def __init__(
        self,
        kinds: np.ndarray,
        stations: Sequence[tuple[int, int]],
        chargers: Sequence[tuple[int, int]],
        robots: Sequence[tuple[int, int]],
        lanes: np.ndarray | None = None,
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
        # Cells a robot may drive *through* (besides its own start and goal).
        self.lanes = (
            np.full(self.kinds.shape, ANY, dtype=np.uint8) if lanes is None else np.asarray(lanes, dtype=np.uint8)
        )
        flat_lanes = self.lanes.reshape(-1)
        self.through_unloaded = (flat == FLOOR) | (flat == SHELF)
        self.through_loaded = (flat == FLOOR) & (flat_lanes != NONE)
        self._through = (self.through_unloaded.tolist(), self.through_loaded.tolist())
        self.neighbors = self._build_neighbors()
        self.neighbors_loaded = self._build_loaded_neighbors(flat_lanes)
        self._rev = (self._reverse_graph(self.neighbors, self.through_unloaded),
                     self._reverse_graph(self.neighbors_loaded, self.through_loaded))
        self._lru: OrderedDict[tuple[int, bool], np.ndarray] = OrderedDict()
        self._lru_size = max(64, lru_bytes // (4 * self.n_cells))
        self._eager: dict[tuple[int, bool], np.ndarray] = {}
        for c in self.station_cells:
            self._eager[(c, True)] = self._bfs(c, True)
            self._eager[(c, False)] = self._bfs(c, False)
        for c in self.charger_cells:
            self._eager[(c, False)] = self._bfs(c, False)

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
            if wall[c]:
                out.append(nb)
                continue
            for nx, ny in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)):
                if 0 <= nx < w and 0 <= ny < h and not wall[ny * w + nx]:
                    nb.append(ny * w + nx)
            out.append(nb)
        return out

    def _build_loaded_neighbors(self, flat_lanes: np.ndarray) -> list[list[int]]:
        """Moves a loaded robot may make.

        Along its lane's directions from a floor cell; any way out of a start-only cell (shelf,
        station, charger); into a destination cell from any side.
        """
        w = self.width
        through = self.through_loaded
        lanes = flat_lanes.tolist()
        out = []
        for c, nb in enumerate(self.neighbors):
            if not through[c]:
                out.append(list(nb))
                continue
            allowed = []
            for n in nb:
                d = EAST if n == c + 1 else WEST if n == c - 1 else NORTH if n == c + w else SOUTH
                if (lanes[c] & d) or not through[n]:
                    allowed.append(n)
            out.append(allowed)
        return out

    def _reverse_graph(self, nbrs: list[list[int]], through: np.ndarray):
        """Sparse graph with an edge n -> c for every allowed move c -> n that continues through n."""
        from scipy.sparse import csr_matrix

        rows, cols = [], []
        through_l = through.tolist()
        for c, nb in enumerate(nbrs):
            for n in nb:
                if through_l[n]:
                    rows.append(n)
                    cols.append(c)
        data = np.ones(len(rows), dtype=np.float64)
        graph = csr_matrix((data, (rows, cols)), shape=(self.n_cells, self.n_cells))
        preds: list[list[int]] = [[] for _ in range(self.n_cells)]
        for c, nb in enumerate(nbrs):
            for n in nb:
                preds[n].append(c)
        return graph, preds

    # ----------------------------------------------------------------------------- distances
    def _bfs(self, goal: int, loaded: bool) -> np.ndarray:
        """Distance (cells) from every cell to ``goal`` along allowed moves, through-cells in between.

        A breadth-first search on the reversed move graph, in C via scipy.
        """
        from scipy.sparse.csgraph import dijkstra

        graph, preds = self._rev[1 if loaded else 0]
        dist = np.full(self.n_cells, INF, dtype=np.int32)
        sources = preds[goal]
        if sources:
            d = dijkstra(graph, directed=True, indices=sources, unweighted=True, min_only=True)
            finite = np.isfinite(d)
            dist[finite] = d[finite].astype(np.int32) + 1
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

    def distances_to(self, goal: int, starts: np.ndarray, loaded: bool) -> np.ndarray:
        """Shortest driving distance (cells) from each of ``starts`` to ``goal``."""
        if not loaded and not self.has_walls:
            return self.manhattan(starts, goal)  # exact: nothing blocks an unloaded robot
        return self.field(goal, loaded)[starts]

    def distance(self, start: int, goal: int, loaded: bool) -> int:
        """Shortest driving distance (cells) from ``start`` to ``goal``."""
        if start == goal:
            return 0
        if (goal, loaded) in self._eager:
            return int(self._eager[(goal, loaded)][start])
        if not loaded and (start, loaded) in self._eager:  # unloaded moves are symmetric
            return int(self._eager[(start, loaded)][goal])
        return int(self.distances_to(goal, np.asarray([start]), loaded)[0])

    # ----------------------------------------------------------------------------- paths
    def _descend(self, f: np.ndarray, start: int, loaded: bool) -> list[int] | None:
        """Follow the field ``f`` downhill from ``start``; the cells after ``start`` up to the goal."""
        cur = int(start)
        d = int(f[cur])
        if d >= INF:
            return None
        path = []
        nbrs = self.neighbors_loaded if loaded else self.neighbors
        through = self._through[1 if loaded else 0]
        while d > 0:
            for n in nbrs[cur]:
                if f[n] == d - 1 and (d == 1 or through[n]):
                    cur = n
                    break
            else:  # pragma: no cover - a BFS field always has a downhill neighbour
                return None
            path.append(cur)
            d -= 1
        return path

    def _manhattan_path(self, start: int, goal: int, loaded: bool) -> list[int] | None:
        through = self._through[1 if loaded else 0]
        w = self.width
        (sx, sy), (gx, gy) = self.xy(start), self.xy(goal)
        for x_first in (True, False):
            path = []
            x, y = sx, sy
            ok = True
            legs = (("x", gx), ("y", gy)) if x_first else (("y", gy), ("x", gx))
            for axis, target in legs:
                while (x if axis == "x" else y) != target:
                    if axis == "x":
                        x += 1 if target > x else -1
                    else:
                        y += 1 if target > y else -1
                    c = y * w + x
                    if c != goal and not through[c]:
                        ok = False
                        break
                    path.append(c)
                if not ok:
                    break
            if ok:
                return path
        return None

    def path(self, start: int, goal: int, loaded: bool) -> list[int] | None:
        """A shortest driving path from ``start`` to ``goal`` (cells after ``start``), or ``None``."""
        start, goal = int(start), int(goal)
        if start == goal:
            return []
        f = self._eager.get((goal, loaded))
        if f is not None:
            return self._descend(f, start, loaded)
        if not loaded:
            f = self._eager.get((start, loaded))
            if f is not None:  # unloaded moves are undirected: walk from the goal to the start and reverse
                back = self._descend(f, goal, loaded)
                if back is None:
                    return None
                return [*back[-2::-1], goal]
            if not self.has_walls:
                p = self._manhattan_path(start, goal, loaded)
                if p is not None:
                    return p
        return self._descend(self.field(goal, loaded), start, loaded)

    def detour(
        self,
        start: int,
        goal: int,
        loaded: bool,
        occupant: Sequence[int],
        avoid: set[int] | frozenset[int] = frozenset(),
        max_expansions: int | None = None,
    ) -> list[int] | None:
        """A* path from ``start`` to ``goal`` around occupied cells (``occupant[c] >= 0``) and ``avoid``.

        The goal itself may be occupied (the robot will wait at its door instead of giving up).
        """
        through = self._through[1 if loaded else 0]
        w = self.width
        gx, gy = goal % w, goal // w
        limit = max_expansions or (20 * int(self.manhattan(start, goal)) + 500)
        g = {start: 0}
        parent: dict[int, int] = {}
        heap = [(abs(start % w - gx) + abs(start // w - gy), 0, start)]
        expansions = 0
        nbrs = self.neighbors_loaded if loaded else self.neighbors
        while heap and expansions < limit:
            _, gc, c = heapq.heappop(heap)
            if c == goal:
                path = [c]
                while path[-1] != start:
                    path.append(parent[path[-1]])
                path.pop()
                return path[::-1]
            if gc > g[c]:
                continue
            expansions += 1
            if c != start and not through[c]:
                continue
            for n in nbrs[c]:
                if n != goal and (occupant[n] >= 0 or n in avoid):
                    continue
                ng = gc + 1
                if ng < g.get(n, INF):
                    g[n] = ng
                    parent[n] = c
                    heapq.heappush(heap, (ng + abs(n % w - gx) + abs(n // w - gy), ng, n))
        return None

    # ----------------------------------------------------------------------------- ascii
    def to_ascii(self) -> str:
        """The map as text (first line = top row). Robot starts are drawn as ``R``, lanes as arrows."""
        rows = [
            [LANE_CHAR.get(int(lane), ".") if k == FLOOR else KIND_CHAR[int(k)] for k, lane in zip(row, lrow, strict=True)]
            for row, lrow in zip(self.kinds, self.lanes, strict=True)
        ]
        for c in self.robot_cells:
            x, y = self.xy(c)
            if self.kinds[y, x] == FLOOR and self.lanes[y, x] == NONE:
                rows[y][x] = "R"
        return "\n".join("".join(r) for r in reversed(rows)) + "\n"

    @classmethod
    def from_ascii(cls, text: str) -> Layout:
        """Parse a hand-drawn map (see the module docstring). Stations are indexed left to right, top to bottom."""
        lines = [ln.rstrip("\n") for ln in text.strip("\n").splitlines()]
        if not lines:
            raise LayoutError("layout.ascii_map is empty")
        width = max(len(ln) for ln in lines)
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
                        f"(allowed: S P C R # and floor . > < ^ v - | _ or a hex lane mask)"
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
            f"Layout({self.width}x{self.height}, shelves={self.n_shelves}, stations={len(self.station_cells)}, "
            f"chargers={len(self.charger_cells)}, robots={len(self.robot_cells)})"
        )


# --------------------------------------------------------------------------------- generator
def _block_grid(cfg: ScenarioConfig) -> np.ndarray:
    lc = cfg.layout
    width = lc.margin_left + lc.block_cols * lc.block_width + (lc.block_cols - 1) * lc.aisle_width + lc.margin_right
    height = lc.margin_bottom + lc.block_rows * lc.block_depth + (lc.block_rows - 1) * lc.aisle_width + lc.margin_top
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


def _station_rule(n: int, width: int, height: int, margin_right: int) -> list[tuple[int, int]]:
    """Stations on the top row: x = 2, 6, 10, ... (the paper's spacing), squeezed evenly if needed."""
    y = height - 1
    last = width - margin_right - 1
    if 2 + 4 * (n - 1) <= last:
        xs = [2 + 4 * i for i in range(n)]
    else:
        slots = list(range(1, last + 1, 2))
        if n > len(slots):
            raise LayoutError(
                f"stations.n_stations = {n}: at most {len(slots)} stations fit on the station row of a "
                f"{width}-cell wide layout; add block columns or give stations.positions"
            )
        xs = [slots[int(round(t))] for t in np.linspace(0, len(slots) - 1, n)]
    return [(x, y) for x in xs]


def _charger_rule(n: int, width: int, height: int) -> list[tuple[int, int]]:
    """Chargers on the right edge, evenly spaced in y (below the station row)."""
    x = width - 1
    slots = height - 2
    if n > slots:
        raise LayoutError(f"energy.n_chargers = {n}: at most {slots} chargers fit on the right edge")
    ys = np.round(np.linspace(0, height - 2, n + 2))[1:-1].astype(int)
    ys = sorted(set(int(y) for y in ys))
    y = 0
    while len(ys) < n:  # rounding collided: fill the free slots bottom-up
        if y not in ys:
            ys.append(y)
        y += 1
    return [(x, int(y)) for y in sorted(ys)]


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
        (int(cx), int(cy)) for cy, cx in zip(*np.nonzero(kinds == SHELF), strict=True) if (int(cx), int(cy)) not in taken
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


_KIND_NAME = {FLOOR: "floor cell", SHELF: "shelf", STATION: "picking station", CHARGER: "charger", WALL: "wall"}


_LAYOUTS: OrderedDict[str, Layout] = OrderedDict()


def build_layout(cfg: ScenarioConfig) -> Layout:
    """Build the layout of a scenario: the ASCII map if given, else the block generator plus placement rules.

    Layouts are immutable once built, so models with the same layout settings share one (a training run
    builds hundreds of models of one warehouse); the few most recent are kept.

    Raises:
        LayoutError: a position off the grid, on a shelf or wall, shared by two objects, or counts that do not fit.
    """
    import json

    key = json.dumps(
        [cfg.layout.model_dump(), cfg.fleet.n_robots, cfg.fleet.positions, cfg.stations.n_stations,
         cfg.stations.positions, cfg.energy.n_chargers, cfg.energy.charger_positions]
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
        robots = cfg.fleet.positions or [base.xy(c) for c in base.robot_cells]
        if cfg.fleet.positions is None and len(robots) < n_robots:
            taken = set(robots) | {*stations, *chargers}
            robots = robots + _robot_rule(n_robots - len(robots), kinds, taken)
        if not stations:
            raise LayoutError("layout.ascii_map: the map has no picking station (P)")
        if not chargers:
            raise LayoutError("layout.ascii_map: the map has no charger (C)")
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
        stations = cfg.stations.positions or _station_rule(
            cfg.stations.n_stations, width, height, cfg.layout.margin_right
        )
        _check_cells("stations.positions", stations, kinds, (FLOOR,))
        for x, y in stations:
            kinds[y, x] = STATION
        chargers = cfg.energy.charger_positions or _charger_rule(cfg.energy.n_chargers, width, height)
        _check_cells("energy.charger_positions", chargers, kinds, (FLOOR,))
        for x, y in chargers:
            kinds[y, x] = CHARGER
        robots = cfg.fleet.positions or _robot_rule(n_robots, kinds, set())
        lanes = _block_lanes(kinds)
    if cfg.stations.positions is not None and len(cfg.stations.positions) != cfg.stations.n_stations:
        raise LayoutError(
            f"stations.positions has {len(cfg.stations.positions)} cells but stations.n_stations = {cfg.stations.n_stations}"
        )
    if cfg.energy.charger_positions is not None and len(cfg.energy.charger_positions) != cfg.energy.n_chargers:
        raise LayoutError(
            f"energy.charger_positions has {len(cfg.energy.charger_positions)} cells but energy.n_chargers = "
            f"{cfg.energy.n_chargers}"
        )
    if cfg.fleet.positions is not None and len(cfg.fleet.positions) != n_robots:
        raise LayoutError(f"fleet.positions has {len(cfg.fleet.positions)} cells but fleet.n_robots = {n_robots}")
    allowed_robot = (FLOOR,) if cfg.fleet.positions else (FLOOR, SHELF)
    _check_cells("fleet.positions", robots, kinds, allowed_robot)
    return Layout(kinds, stations, chargers, robots, lanes)
