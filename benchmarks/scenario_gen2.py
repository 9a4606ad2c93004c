"""A second, independent scenario generator for the traffic and energy stress tests (issue 23, item 2).

``benchmarks/stress_traffic.py`` (``draw_scenario``) and the ``hypothesis`` strategy of
``tests/test_traffic.py`` sample one corner of the scenario space: 2+ x 2+ grids of 2 x 4 blocks, the
default queues, energy and batteries, at most 80 robots and 0.3 robots per free cell. This module samples
what they leave out, with its own code (nothing is imported from them):

* :func:`draw`: a block warehouse with block rows or columns of 1, blocks 1-3 wide and 1-6 deep, station and
  charger queues of 1-4 cells, 1-4 chargers, thresholds of 5-60 %, starting batteries of 1-100 % skewed low,
  energy use up to 20x the default, fleets of up to 160 robots, densities up to 0.9 robots per free cell,
  batch and Poisson orders (0.3 to 6,000 orders per hour, few tasks at a low rate), order bursts up to
  9,000 s, faults in about a third, ``max_candidates_per_robot`` now and then.
* :func:`hand_drawn`: ASCII maps of four families that the block generator cannot make: ``corridor`` (a
  walled single corridor with shelves in niches), ``pockets`` (dead-end pockets off one aisle),
  ``dead_end_station`` (a station at the end of a dead end) and ``bottleneck`` (two halves joined by a gap
  of one or two cells), each with 3-12 robots.

Both return the flat or dotted overrides of ``RMFSModel(**overrides)``; the traffic settings are left at
their defaults except ``max_ticks``. A draw that the config or layout validator refuses is a legitimate
outcome (the stress script counts it as refused); the geometry rules below keep most draws valid.
``benchmarks/stress_gen2.py`` runs them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: Defaults of the energy settings (``rmfs config``) that the draws scale.
BASE_ENERGY = {"move_pct": 0.01, "move_loaded_pct": 0.015, "lift_pct": 0.05, "idle_pct_per_s": 0.0005}
#: The hand-drawn families.
FAMILIES = ("corridor", "pockets", "dead_end_station", "bottleneck")
#: Fleets larger than this are not drawn (a tick of 160 robots costs a few ms).
MAX_ROBOTS = 160
#: Grids larger than this are not drawn for the block generator (cells).
MAX_AREA = 9000
#: Robots per free cell at most (the robot placement rule would accept up to 1).
MAX_DENSITY = 0.9


# ------------------------------------------------------------------------------------------ sampling helpers
def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    """A draw uniform in ``log`` between ``lo`` and ``hi``."""
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _pick(rng: np.random.Generator, options: list[Any] | tuple[Any, ...], weights: list[float]) -> Any:
    """One of ``options`` with the given (unnormalised) weights."""
    p = np.asarray(weights, dtype=float)
    return options[int(rng.choice(len(options), p=p / p.sum()))]


def _r(x: float, digits: int = 3) -> float:
    """``x`` rounded, so that overrides print and read back cleanly."""
    return float(round(x, digits))


# ------------------------------------------------------------------------------------------ block geometry
def grid_dims(rows: int, cols: int, bw: int, bd: int) -> tuple[int, int]:
    """``(width, height)`` of a block layout, default aisles (1) and margins (1 left, 1 bottom, 4, 3)."""
    return cols * (bw + 1) + 4, rows * (bd + 1) + 3


def station_room(width: int, queue: int) -> int:
    """How many stations with lanes of ``queue`` cells the top row of a ``width``-wide layout can hold.

    The station row runs from x = 0 to ``width - 5`` (the rest is the parking and charger margin); each
    station needs its lane to the west and one cell to leave by, so slots start at ``max(1, queue)`` and are
    ``queue + 2`` apart.
    """
    first, last = max(1, queue), width - 5
    return 0 if last < first else (last - first) // (queue + 2) + 1


def charger_room(height: int, queue: int) -> int:
    """How many chargers with lanes of ``queue`` cells (running down) the right edge can hold."""
    lo, hi = queue, height - 2
    return 0 if hi < lo else (hi - lo) // (queue + 1) + 1


def _block_shape(rng: np.random.Generator) -> tuple[str, int, int]:
    """The kind of grid (``line_rows``: one block row, ``line_cols``, ``single``, ``grid``), block w x d."""
    kind = _pick(rng, ("line_rows", "line_cols", "single", "grid"), [0.18, 0.15, 0.05, 0.62])
    bw = int(_pick(rng, (1, 2, 3), [0.35, 0.4, 0.25]))
    if bw == 3 and rng.random() < 0.9:  # a middle shelf deeper than the block's second row has no aisle
        bd = int(rng.integers(1, 3))
    else:
        bd = int(_pick(rng, (1, 2, 3, 4, 5, 6), [0.12, 0.18, 0.2, 0.25, 0.13, 0.12]))
    return kind, bw, bd


def _fleet_and_density(rng: np.random.Generator) -> tuple[int, float]:
    """A target fleet size (1-160, a third over 60) and a target density (robots per free cell)."""
    band = _pick(rng, ("small", "medium", "large"), [0.35, 0.33, 0.32])
    if band == "small":
        n = int(rng.integers(1, 13))
    elif band == "medium":
        n = int(rng.integers(13, 61))
    else:
        n = int(rng.integers(61, MAX_ROBOTS + 1))
    dband = _pick(rng, ("sparse", "busy", "packed"), [0.55, 0.3, 0.15])
    if dband == "sparse":
        density = rng.uniform(0.005, 0.15)
    elif dband == "busy":
        density = rng.uniform(0.15, 0.4)
    else:
        density = rng.uniform(0.4, MAX_DENSITY)
    return n, float(density)


def _grid_for(rng: np.random.Generator, kind: str, bw: int, bd: int, cells: float) -> tuple[int, int]:
    """Block rows and columns whose grid has about ``cells`` cells (within the area cap)."""
    cells = min(max(cells, 30.0), MAX_AREA)
    if kind == "single":
        return 1, 1
    if kind == "line_rows":  # one block row, as many columns as the area asks
        _, h = grid_dims(1, 1, bw, bd)
        return 1, int(np.clip(round((cells / h - 4) / (bw + 1)), 1, 60))
    if kind == "line_cols":
        w, _ = grid_dims(1, 1, bw, bd)
        return int(np.clip(round((cells / w - 3) / (bd + 1)), 1, 60)), 1
    aspect = _log_uniform(rng, 0.4, 2.5)
    w_target = math.sqrt(cells * aspect)
    h_target = cells / w_target
    cols = int(np.clip(round((w_target - 4) / (bw + 1)), 2, 40))
    rows = int(np.clip(round((h_target - 3) / (bd + 1)), 2, 40))
    return rows, cols


# ------------------------------------------------------------------------------------------ the random draw
def _energy(rng: np.random.Generator) -> dict[str, Any]:
    """Energy overrides: threshold 5-60 %, low starting batteries, energy use up to 20x, charging rules."""
    out: dict[str, Any] = {}
    threshold = _r(rng.uniform(5.0, 60.0), 1)
    out["energy.threshold_pct"] = threshold
    target = 95.0
    if rng.random() < 0.3:
        target = _r(rng.uniform(max(threshold + 5.0, 70.0), 100.0), 1)
        out["energy.charge_target_pct"] = target
    # starting batteries: the lower end skewed towards 1 %, the spread anything from 0 to the rest
    lo = 1.0 + 99.0 * rng.beta(0.7, 2.6)
    hi = lo + (100.0 - lo) * rng.beta(1.0, 1.6)
    if rng.random() < 0.15:  # the whole fleet at nearly one level
        hi = min(100.0, lo + rng.uniform(0.0, 3.0))
    out["energy.initial_min_pct"] = _r(lo, 1)
    out["energy.initial_max_pct"] = _r(max(hi, _r(lo, 1)), 1)
    if rng.random() < 0.6:  # hungrier robots: one factor for driving and lifting, each jittered
        f = _log_uniform(rng, 1.0, 20.0)
        for key in ("move_pct", "move_loaded_pct", "lift_pct"):
            out[f"energy.{key}"] = _r(BASE_ENERGY[key] * f * rng.uniform(0.8, 1.0), 5)
    if rng.random() < 0.4:
        out["energy.idle_pct_per_s"] = _r(BASE_ENERGY["idle_pct_per_s"] * _log_uniform(rng, 1.0, 20.0), 6)
    if rng.random() < 0.15:
        out["energy.charge_pct_per_s"] = _r(_log_uniform(rng, 0.03, 0.3), 4)
    if rng.random() < 0.2:
        out["energy.charging"] = "opportunistic"
        out["energy.opportunistic_resume_pct"] = _r(rng.uniform(threshold + 1.0, target), 1)
        out["energy.opportunistic_below_pct"] = _r(rng.uniform(threshold + 1.0, 95.0), 1)
        out["energy.opportunistic_idle_s"] = float(rng.choice([0.0, 5.0, 10.0, 60.0]))
    return out


def _orders(rng: np.random.Generator) -> tuple[dict[str, Any], float]:
    """Order overrides and the latest time (s) orders are expected to arrive."""
    n_tasks = int(round(_log_uniform(rng, 5, 150)))
    out: dict[str, Any] = {
        "n_tasks": n_tasks,
        "batching": str(rng.choice(["round_robin", "least_loaded", "shelf_affinity"])),
    }
    horizon = 0.0
    if rng.random() < 0.3:
        rate = _r(_log_uniform(rng, 0.3, 6000.0), 2)
        # at a low rate, few tasks: the orders should all have arrived after about 30,000 s
        n_tasks = min(n_tasks, max(5, int(rate * 30_000 / 3600 * 2)))
        out.update(n_tasks=n_tasks, arrival="poisson", arrival_rate_per_h=rate)
        horizon = (n_tasks / 2.0) / rate * 3600.0  # about two lines per order
    if rng.random() < 0.2:
        bursts = [
            {"start_s": _r(rng.uniform(0.0, 9000.0), 0), "n_lines": int(rng.integers(1, 81))}
            for _ in range(int(rng.integers(1, 4)))
        ]
        out["faults.order_bursts"] = bursts
        horizon = max(horizon, max(b["start_s"] for b in bursts))
    if rng.random() < 0.2:
        lo = int(rng.integers(1, 4))
        out["orders.lines_per_order_min"] = lo
        out["orders.lines_per_order_max"] = int(rng.integers(lo, 8))
    if rng.random() < 0.2:
        out["stations.pick_s_per_item"] = _r(rng.uniform(1.0, 30.0), 1)
    if rng.random() < 0.15:
        out["orders.sku_popularity"] = "zipf"
    return out, horizon


def _faults(rng: np.random.Generator, n_stations: int, n_chargers: int) -> dict[str, Any]:
    """Fault overrides (robot breakdowns, charger outages, station closures), or none."""
    out: dict[str, Any] = {}
    if rng.random() < 0.8:
        out["faults.robot_rate_per_h"] = _r(_log_uniform(rng, 0.2, 8.0), 2)
        out["faults.robot_repair_s"] = _r(rng.uniform(10.0, 600.0), 0)
    if rng.random() < 0.5:
        out["faults.charger_outages"] = [
            {
                "charger": int(rng.integers(n_chargers)),
                "start_s": _r(rng.uniform(0.0, 3000.0), 0),
                "duration_s": _r(rng.uniform(60.0, 1800.0), 0),
            }
            for _ in range(int(rng.integers(1, 3)))
        ]
    if rng.random() < 0.5:
        out["faults.station_closures"] = [
            {
                "station": int(rng.integers(n_stations)),
                "start_s": _r(rng.uniform(0.0, 3000.0), 0),
                "duration_s": _r(rng.uniform(60.0, 1500.0), 0),
            }
            for _ in range(int(rng.integers(1, 3)))
        ]
    if not out:
        out["faults.robot_rate_per_h"] = 1.0
    return out


def _max_ticks(horizon_s: float) -> int:
    """A tick cap that leaves the cycle time to finish after its last expected arrival."""
    return int(min(500_000, max(40_000, 2 * horizon_s + 30_000)))


def draw(rng: np.random.Generator, policies: list[str]) -> dict[str, Any]:
    """One random block-layout scenario, as overrides of ``RMFSModel(**overrides)``.

    Args:
        rng: The generator all choices come from (same state, same scenario).
        policies: The allocation policies to choose from.

    Returns:
        Flat and dotted overrides: policy, seed, fleet, grid, stations and queues, chargers and their
        queues, the energy settings, orders, faults in about a third, ``max_ticks``.
    """
    kind, bw, bd = _block_shape(rng)
    n_target, density = _fleet_and_density(rng)
    rows, cols = _grid_for(rng, kind, bw, bd, n_target / density)
    width, height = grid_dims(rows, cols, bw, bd)
    sq = int(rng.integers(1, 5))
    cq = int(rng.integers(1, 5))
    n_stations = int(_pick(rng, list(range(1, 9)), [0.3, 0.2, 0.15, 0.1, 0.08, 0.07, 0.05, 0.05]))
    n_chargers = int(rng.integers(1, 5))
    if rng.random() < 0.95:  # mostly keep the facilities to what fits; the rest tests the refusals
        while station_room(width, sq) < 1 and sq > 1:
            sq -= 1
        n_stations = max(1, min(n_stations, station_room(width, sq)))
        while charger_room(height, cq) < 1 and cq > 1:
            cq -= 1
        n_chargers = max(1, min(n_chargers, charger_room(height, cq)))
    free = width * height - n_stations * (1 + sq) - n_chargers * (1 + cq)
    spots = width * (height - 1) - n_chargers * (1 + cq)  # where the placement rule may put a robot
    n_robots = int(np.clip(round(density * free), 1, min(MAX_ROBOTS, max(1, int(spots * 0.95)))))
    out: dict[str, Any] = {
        "policy": str(rng.choice(policies)),
        "seed": int(rng.integers(0, 2**31)),
        "n_robots": n_robots,
        "block_rows": rows,
        "block_cols": cols,
        "block_width": bw,
        "block_depth": bd,
        "n_stations": n_stations,
        "stations.queue_length": sq,
        "n_chargers": n_chargers,
        "energy.charger_queue_length": cq,
    }
    out.update(_energy(rng))
    orders, horizon = _orders(rng)
    out.update(orders)
    if rng.random() < 1 / 3:
        out.update(_faults(rng, n_stations, n_chargers))
    if rng.random() < 0.15:
        out["max_candidates_per_robot"] = int(rng.integers(1, 7))
    out["max_ticks"] = _max_ticks(horizon)
    return out


# ------------------------------------------------------------------------------------------ hand-drawn maps
class _Map:
    """A character grid, row 0 at the top, drawn cell by cell and printed as an ASCII map."""

    def __init__(self, width: int, height: int, fill: str = "#") -> None:
        self.w, self.h = width, height
        self.rows = [[fill] * width for _ in range(height)]

    def __getitem__(self, xy: tuple[int, int]) -> str:
        x, row = xy
        return self.rows[row][x]

    def __setitem__(self, xy: tuple[int, int], ch: str) -> None:
        x, row = xy
        self.rows[row][x] = ch

    def box(self, x0: int, r0: int, x1: int, r1: int, ch: str) -> None:
        """Fill the rectangle of columns ``x0..x1`` and rows ``r0..r1`` (inclusive)."""
        for r in range(r0, r1 + 1):
            for x in range(x0, x1 + 1):
                self.rows[r][x] = ch

    def count(self, ch: str) -> int:
        """How many cells hold ``ch``."""
        return sum(row.count(ch) for row in self.rows)

    def text(self) -> str:
        """The map, one line per row, top row first."""
        return "\n".join("".join(row) for row in self.rows) + "\n"


def _shelf_blocks(rng: np.random.Generator, m: _Map, x0: int, r0: int, x1: int, r1: int) -> None:
    """Shelf blocks inside the floor rectangle ``x0..x1`` x ``r0..r1``, a floor ring kept around them.

    Blocks are 1-2 wide (so every shelf has an aisle beside it) and 1-4 deep, one aisle apart.
    """
    bw = int(rng.integers(1, 3))
    bd = int(rng.integers(1, 5))
    for r in range(r0 + 1, r1, bd + 1):
        for x in range(x0 + 1, x1, bw + 1):
            for dr in range(bd):
                for dx in range(bw):
                    if r + dr < r1 and x + dx < x1:
                        m[x + dx, r + dr] = "S"


def _lane(m: _Map, head: tuple[int, int], step: tuple[int, int], length: int) -> None:
    """A queue lane of ``length`` ``Q`` cells from beside ``head`` on, ``step`` (dx, drow) per cell."""
    x, r = head
    for j in range(1, length + 1):
        m[x + step[0] * j, r + step[1] * j] = "Q"


def _niche_parking(rng: np.random.Generator, m: _Map, cells: list[tuple[int, int]], n: int) -> None:
    """Mark up to ``n`` of the wall ``cells`` (each beside the floor) as robot starts ``R``."""
    order = rng.permutation(len(cells))
    for i in order[:n]:
        m[cells[int(i)]] = "R"


def _corridor(rng: np.random.Generator, n_robots: int) -> tuple[_Map, dict[str, Any]]:
    """A walled corridor one cell wide, shelves in niches on both sides, a station and a charger at its ends.

    Rows: wall, niches, the corridor, niches, wall. The station stands at the west end, its lane (0, 2, 3
    or 4 cells) running up and along the upper niche row; the charger at the east end, its lane along
    the lower niche row. Niches hold a shelf, a parking spot ``R``, plain floor (a passing place, in some
    maps only) or wall.
    """
    length = int(rng.integers(8, 26))
    m = _Map(length + 2, 5)
    m.box(1, 2, length, 2, ".")
    passing = float(_pick(rng, (0.0, 0.08, 0.2), [0.5, 0.3, 0.2]))
    walls = []
    for r in (1, 3):
        for x in range(1, length + 1):
            u = rng.random()
            if u < 0.6:
                m[x, r] = "S"
            elif u < 0.6 + passing:
                m[x, r] = "."
            else:
                walls.append((x, r))
    m[1, 2] = "P"
    m[1, 3] = "#"
    sq = int(_pick(rng, (0, 2, 3, 4), [0.3, 0.3, 0.2, 0.2]))
    if sq:
        m[1, 1] = "Q"
        for x in range(2, sq + 1):
            m[x, 1] = "Q"
    else:
        m[1, 1] = "#"
    m[length, 2] = "C"
    m[length, 1] = "#"
    cq = int(_pick(rng, (0, 2, 3), [0.4, 0.4, 0.2]))
    if cq:
        m[length, 3] = "Q"
        for x in range(length - 1, length - cq, -1):
            m[x, 3] = "Q"
    else:
        m[length, 3] = "#"
    walls = [(x, r) for x, r in walls if m[x, r] == "#" and m[x, 2] == "."]
    _niche_parking(rng, m, walls, int(rng.integers(0, n_robots + 1)))
    if rng.random() < 0.25:  # a second station in a niche
        free = [
            (x, r)
            for r in (1, 3)
            for x in range(3, length - 2)
            if m[x, r] in "S#" and m[x, 2] == "." and "Q" not in (m[x - 1, r], m[x + 1, r])
        ]
        if free:
            m[free[int(rng.integers(len(free)))]] = "P"
    return m, {}


def _pockets(rng: np.random.Generator, n_robots: int) -> tuple[_Map, dict[str, Any]]:
    """Dead-end pockets one cell wide off a main aisle, shelves along their sides and at their ends.

    Rows: wall, pocket ends, pocket sides (``depth`` rows), the main aisle (1 or 2 rows), the facility row
    (stations with lanes to their west, chargers, parking spots in the wall), wall.
    """
    n_pockets = int(rng.integers(2, 7))
    depth = int(rng.integers(2, 6))
    aisle_rows = int(_pick(rng, (1, 2), [0.6, 0.4]))
    gap = int(_pick(rng, (0, 1), [0.5, 0.5]))  # a wall column between two pockets
    unit = 3 + gap
    width = 2 + n_pockets * unit - gap + 2
    r_aisle = 1 + depth
    r_fac = r_aisle + aisle_rows
    m = _Map(width, r_fac + 2)
    m.box(1, r_aisle, width - 2, r_fac - 1, ".")
    for k in range(n_pockets):
        c = 2 + k * unit
        m[c, 1] = "S" if rng.random() < 0.7 else "."
        for r in range(2, r_aisle):
            m[c, r] = "."
            for side in (c - 1, c + 1):
                if rng.random() < 0.8:
                    m[side, r] = "S"
    # facilities on the row below the aisle: stations (lane to the west) from the left, chargers from the
    # right, parking in what is left
    x = 1
    n_st = int(_pick(rng, (1, 2), [0.7, 0.3]))
    for _ in range(n_st):
        sq = int(rng.integers(0, 4))
        if x + sq + 1 > width - 4:
            break
        m[x + sq, r_fac] = "P"
        _lane(m, (x + sq, r_fac), (-1, 0), sq)
        x += sq + 2
    xr = width - 2
    for _ in range(int(_pick(rng, (1, 2), [0.7, 0.3]))):
        cq = int(rng.integers(0, 3))
        if xr - cq <= x:
            break
        m[xr - cq, r_fac] = "C"
        _lane(m, (xr - cq, r_fac), (1, 0), cq)
        xr -= cq + 2
    if m.count("C") == 0:  # no room left on the row: the charger at the aisle's east end
        m[width - 1, r_aisle] = "C"
    walls = [(xx, r_fac) for xx in range(x, xr + 1) if m[xx, r_fac] == "#"]
    _niche_parking(rng, m, walls, int(rng.integers(0, n_robots + 1)))
    return m, {}


def _dead_end_station(rng: np.random.Generator, n_robots: int) -> tuple[_Map, dict[str, Any]]:
    """A room of shelf blocks with its station at the end of a one-cell dead end through the top wall.

    The spur is 2-6 cells long and, in some maps, bends. Either it is plain floor (no queue lane: robots
    wait in the spur itself), or a queue lane runs beside it and the spur is the only way out of the
    station. Chargers and parking spots sit in the bottom wall.
    """
    rw = int(rng.integers(8, 17))
    rh = int(rng.integers(6, 12))
    spur = int(rng.integers(2, 7))
    bend = int(rng.integers(1, 4)) if rng.random() < 0.3 else 0
    with_lane = rng.random() < 0.5
    top = spur + 1  # the room's first row below the spur
    width = rw + 2 + bend + 2
    m = _Map(width, top + rh + 1)
    m.box(1, top, rw, top + rh - 1, ".")
    _shelf_blocks(rng, m, 1, top, rw, top + rh - 1)
    xs = int(rng.integers(2, rw - 1 - (1 if with_lane else 0)))
    for r in range(1, top):
        m[xs, r] = "."
    end = (xs, 1)
    if bend:
        for x in range(xs + 1, xs + bend + 1):
            m[x, 1] = "."
        end = (xs + bend, 1)
    m[xs, top] = "."  # the spur opens onto floor
    if with_lane and not bend:
        m[end] = "P"
        m[xs + 1, 1] = "Q"
        for r in range(2, top):
            m[xs + 1, r] = "Q"
        m[xs + 1, top] = "."  # the lane's tail opens onto floor
    else:
        m[end] = "P"
    bottom = top + rh
    for x in range(1, rw + 1):
        m[x, bottom - 1] = "." if m[x, bottom - 1] == "S" else m[x, bottom - 1]
    n_ch = int(_pick(rng, (1, 2), [0.7, 0.3]))
    xs_ch = sorted(rng.choice(np.arange(1, rw - 2), size=n_ch, replace=False).tolist())
    for xc in xs_ch:
        cq = int(rng.integers(0, 3))
        if m[xc, bottom] == "#" and all(m[xc + j, bottom] == "#" for j in range(1, cq + 1)):
            m[xc, bottom] = "C"
            _lane(m, (xc, bottom), (1, 0), cq)
    if m.count("C") == 0:
        m[1, bottom] = "C"
    walls = [(x, bottom) for x in range(1, rw + 1) if m[x, bottom] == "#"]
    _niche_parking(rng, m, walls, int(rng.integers(0, n_robots + 1)))
    return m, {}


def _bottleneck(rng: np.random.Generator, n_robots: int) -> tuple[_Map, dict[str, Any]]:
    """Two rooms of shelf blocks joined by a gap of one or two cells through a wall 1-3 cells thick.

    The stations stand in the top wall of one room (lanes along the wall), the chargers and parking spots
    in the bottom wall of the other, so that most trips cross the gap.
    """
    w1, w2 = int(rng.integers(6, 13)), int(rng.integers(6, 13))
    rh = int(rng.integers(6, 13))
    thick = int(rng.integers(1, 4))
    gap = int(_pick(rng, (1, 2), [0.6, 0.4]))
    width = 1 + w1 + thick + w2 + 1
    m = _Map(width, rh + 2)
    x2 = 1 + w1 + thick
    m.box(1, 1, w1, rh, ".")
    m.box(x2, 1, x2 + w2 - 1, rh, ".")
    r_gap = int(rng.integers(1, rh - gap + 2))
    m.box(w1 + 1, r_gap, x2 - 1, r_gap + gap - 1, ".")
    _shelf_blocks(rng, m, 1, 1, w1, rh)
    _shelf_blocks(rng, m, x2, 1, x2 + w2 - 1, rh)
    # keep the cells at both mouths of the gap floor
    for r in range(r_gap, r_gap + gap):
        m[w1, r] = "."
        m[x2, r] = "."
    left_stations = rng.random() < 0.5
    sx0, sx1 = (1, w1) if left_stations else (x2, x2 + w2 - 1)
    cx0, cx1 = (x2, x2 + w2 - 1) if left_stations else (1, w1)
    for r, (a, b) in ((1, (sx0, sx1)), (rh, (cx0, cx1))):  # the wall's neighbour row stays floor
        for x in range(a, b + 1):
            if m[x, r] == "S":
                m[x, r] = "."
    x = sx0
    for _ in range(int(_pick(rng, (1, 2, 3), [0.5, 0.3, 0.2]))):
        sq = int(rng.integers(0, 4))
        if x + sq > sx1:
            break
        m[x + sq, 0] = "P"
        _lane(m, (x + sq, 0), (-1, 0), sq)
        x += sq + 2
    x = cx1
    for _ in range(int(_pick(rng, (1, 2), [0.6, 0.4]))):
        cq = int(rng.integers(0, 3))
        if x - cq < cx0:
            break
        m[x - cq, rh + 1] = "C"
        _lane(m, (x - cq, rh + 1), (1, 0), cq)
        x -= cq + 2
    walls = [(xx, rh + 1) for xx in range(cx0, x + 1) if m[xx, rh + 1] == "#"]
    _niche_parking(rng, m, walls, int(rng.integers(0, n_robots + 1)))
    return m, {}


_DRAWERS = {
    "corridor": _corridor,
    "pockets": _pockets,
    "dead_end_station": _dead_end_station,
    "bottleneck": _bottleneck,
}


def hand_drawn(rng: np.random.Generator, family: str, policies: list[str] | None = None) -> dict[str, Any]:
    """One hand-drawn-style map of ``family`` with 3-12 robots, as overrides of ``RMFSModel(**overrides)``.

    Robots beyond the map's ``R`` cells are placed by the model's rule (under shelves). In about a third of
    the draws the fleet starts low (5-40 %) with a threshold of 20-45 %, so that it queues for the chargers.

    Args:
        rng: The generator all choices come from.
        family: One of :data:`FAMILIES`.
        policies: Policies to choose from; ``None``: ``greedy``.

    Returns:
        ``ascii_map``, ``n_robots``, ``n_stations`` and ``n_chargers`` (those the map holds), ``n_tasks``,
        policy, seed, ``max_ticks`` and, sometimes, energy overrides.

    Raises:
        ValueError: an unknown family.
    """
    if family not in _DRAWERS:
        raise ValueError(f"family {family!r}: one of {', '.join(FAMILIES)}")
    n_robots = int(rng.integers(3, 13))
    m, extra = _DRAWERS[family](rng, n_robots)
    out: dict[str, Any] = {
        "policy": str(rng.choice(policies)) if policies else "greedy",
        "seed": int(rng.integers(0, 2**31)),
        "ascii_map": m.text(),
        "n_robots": n_robots,
        "n_stations": max(1, m.count("P")),
        "n_chargers": max(1, m.count("C")),
        "n_tasks": int(rng.integers(5, 41)),
        **extra,
    }
    if rng.random() < 1 / 3:
        out["energy.initial_min_pct"] = _r(rng.uniform(5.0, 20.0), 1)
        out["energy.initial_max_pct"] = _r(rng.uniform(20.0, 40.0), 1)
        out["energy.threshold_pct"] = _r(rng.uniform(20.0, 45.0), 1)
    out["max_ticks"] = _max_ticks(0.0)
    return out
