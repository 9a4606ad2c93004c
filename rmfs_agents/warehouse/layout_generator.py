"""The block-layout generator: a scenario's warehouse from its config (or its ASCII map).

With the defaults it reproduces the paper's Fig. 4 (a 28 x 38 grid, 7 x 8 blocks of 2 x 4 shelves,
stations on the top row ``y = 37``, the robots' parking column ``x = 26``) and scales by rule to any block
count: one-way aisles for loaded robots, stations spaced along the top row with their queue lanes to the
west, chargers on the right edge with their lanes below, robots in the parking column (then under
shelves). Positions given in the config replace the rules.
"""

from __future__ import annotations

import json
import math
import warnings
from collections import OrderedDict
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from rmfs_agents.warehouse.layout import CHARGER, FLOOR, QUEUE, SHELF, STATION, Layout, LayoutError
from rmfs_agents.warehouse.layout_cells import ANY, EAST, KIND_NAME, NONE, NORTH, SOUTH, WEST

if TYPE_CHECKING:
    from rmfs_agents.config import ScenarioConfig


#: The few most recently built layouts, by their settings.
_LAYOUTS: OrderedDict[str, Layout] = OrderedDict()
#: Where a facility's queue lane goes, in order of preference: (dx, dy) from the facility to the lane.
_STATION_LANE = ((-1, 0), (1, 0), (0, -1), (0, 1))
_CHARGER_LANE = ((0, -1), (0, 1), (-1, 0), (1, 0))


def build_layout(cfg: ScenarioConfig) -> Layout:
    """Build the layout of a scenario: the ASCII map if given, else the block generator plus placement rules.

    Layouts are immutable once built, so models with the same layout settings share one (a training run
    builds hundreds of models of one warehouse); the few most recent are kept.

    Raises:
        LayoutError: a position off the grid, on a shelf or wall, shared by two objects, or counts that do
            not fit.
    """
    key = json.dumps(
        [
            cfg.layout.model_dump(),
            cfg.fleet.n_robots,
            cfg.fleet.positions,
            cfg.stations.n_stations,
            cfg.stations.positions,
            cfg.energy.n_chargers if cfg.energy.n_chargers is not None else chargers_for_fleet(cfg),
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


def chargers_for_fleet(cfg: ScenarioConfig) -> int:
    """The fleet rule for the number of chargers (``energy.n_chargers`` unset): enough bays for the fleet.

    A robot at work drives about one cell per tick, loaded half the time, so it draws about
    ``(move_pct + move_loaded_pct) / 2 / tick_s`` percent per second; a bay gives ``charge_pct_per_s``.
    The rule places the bays that carry the whole fleet's draw in steady operation, at least two:
    ``max(2, ceil(n_robots * draw / charge_pct_per_s))`` (the paper's 10 robots: 2).
    """
    e = cfg.energy
    draw = (e.move_pct + e.move_loaded_pct) / 2 / cfg.tick_s
    return max(2, math.ceil(cfg.fleet.n_robots * draw / e.charge_pct_per_s - 1e-9))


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
        chargers = cfg.energy.charger_positions or _charger_rule(
            _n_chargers(cfg, width, height), width, height, cq
        )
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
        and cfg.energy.n_chargers is not None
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


def _block_grid(cfg: ScenarioConfig) -> np.ndarray:
    """The cell kinds of the block layout: blocks of shelves between aisles and margins of floor."""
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


def _charger_room(width: int, height: int, queue: int) -> int:
    """How many chargers with lanes of ``queue`` cells fit on the right edge."""
    lo, hi = queue, height - 2
    return (hi - lo) // (queue + 1) + 1 if hi >= lo else 0


def _n_chargers(cfg: ScenarioConfig, width: int, height: int) -> int:
    """``energy.n_chargers``, or by :func:`chargers_for_fleet` as many as fit on the right edge (warned)."""
    if cfg.energy.n_chargers is not None:
        return cfg.energy.n_chargers
    want = chargers_for_fleet(cfg)
    room = _charger_room(width, height, cfg.energy.charger_queue_length)
    if want > room:
        warnings.warn(
            f"energy.n_chargers: the fleet rule asks for {want} chargers for {cfg.fleet.n_robots} robots, "
            f"but only {room} fit on the right edge; placed {room} (give energy.charger_positions for more)",
            UserWarning,
            stacklevel=2,
        )
    return max(1, min(want, room))


def _charger_rule(n: int, width: int, height: int, queue: int) -> list[tuple[int, int]]:
    """Chargers on the right edge, evenly spaced in y below the station row, each with its lane below it."""
    x = width - 1
    lo, hi = queue, height - 2
    room = _charger_room(width, height, queue)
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
    """Refuse a cell off the grid, of a kind not ``allowed``, or given twice, naming the config field."""
    height, width = kinds.shape
    seen: dict[tuple[int, int], int] = {}
    for i, (x, y) in enumerate(cells):
        if not (0 <= x < width and 0 <= y < height):
            raise LayoutError(f"{field}[{i}] = ({x}, {y}): off the {width}x{height} grid")
        k = int(kinds[y, x])
        if k not in allowed:
            raise LayoutError(f"{field}[{i}] = ({x}, {y}): the cell is a {KIND_NAME[k]}, not free floor")
        if (x, y) in seen:
            raise LayoutError(f"{field}[{i}] = ({x}, {y}): the same cell as {field}[{seen[(x, y)]}]")
        seen[(x, y)] = i
