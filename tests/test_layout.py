"""Layouts: the grid, the generator, ASCII import/export, cached shortest-path fields, one-way aisles."""

from __future__ import annotations

import ast
from collections import deque
from pathlib import Path

import numpy as np
import pytest

from rmfs_agents.config import ScenarioConfig, build_config
from rmfs_agents.warehouse.distance_fields import DistanceFields
from rmfs_agents.warehouse.layout import FLOOR, INF, QUEUE, Layout, LayoutError
from rmfs_agents.warehouse.layout_ascii import LEGEND, format_ascii, parse_ascii
from rmfs_agents.warehouse.layout_generator import build_layout


def _reference_distance(layout: Layout, start: int, goal: int, loaded: bool) -> int:
    """Plain BFS over the move rules, as an independent reference for the scipy fields.

    From a cell: its moves into through-cells; into the goal's entry (a lane tail, or the goal) from any
    side; along a lane only forward.
    """
    if start == goal:
        return 0
    moves = layout.moves_loaded if loaded else layout.moves_unloaded
    through = layout.through_loaded if loaded else layout.through_unloaded
    entry = layout.entry.get(goal, goal)
    lane = len(layout.queue_cells.get(goal, []))
    seen = {start: 0}
    q = deque([start])
    while q:
        c = q.popleft()
        if c == entry:
            return seen[c] + (lane if entry != goal else 0)
        nxt = [n for n in moves[c] if through[n] or layout.queue_next[c] == n]
        if entry in layout.neighbors[c]:
            nxt.append(entry)
        for n in nxt:
            if n not in seen:
                seen[n] = seen[c] + 1
                q.append(n)
    return INF


def test_fields_are_shortest_paths_and_paths_follow_them() -> None:
    layout = build_layout(build_config(block_rows=3, block_cols=4, n_stations=3))
    rng = np.random.default_rng(0)
    cells = np.flatnonzero(layout.through_unloaded)
    for _ in range(60):
        start, goal = (int(c) for c in rng.choice(cells, 2, replace=False))
        for loaded in (False, True):
            if loaded and not layout.through_loaded[goal]:
                goal_l = int(layout.shelf_cells[rng.integers(layout.n_shelves)])
            else:
                goal_l = goal
            ref = _reference_distance(layout, start, goal_l, loaded)
            assert layout.distance(start, goal_l, loaded) == ref
            path = layout.path(start, goal_l, loaded)
            if ref >= INF:
                assert path is None
                continue
            assert len(path) == ref and (not path or path[-1] == goal_l)
            prev = start
            for c in path:  # each step is an allowed move
                assert c in layout.neighbors[prev]
                assert (
                    c in (layout.moves_loaded if loaded else layout.moves_unloaded)[prev]
                    or c == layout.entry.get(goal_l, goal_l)
                    or layout.queue_next[prev] == c
                )
                prev = c


def test_every_station_and_charger_has_a_queue_lane_of_real_cells() -> None:
    layout = build_layout(ScenarioConfig())
    assert len(layout.facility_cells) == 8
    for f in layout.facility_cells:
        lane = layout.queue_cells[f]
        assert len(lane) == 2 and layout.queue_next[lane[0]] == f and layout.queue_next[lane[1]] == lane[0]
        assert all(layout.kind(q) == QUEUE for q in lane)
        # a robot bound for it enters at the tail and walks the lane; nobody drives through it
        assert layout.field(f, False)[lane[1]] == 2 and not layout.through_unloaded[lane].any()
    assert "Q" in layout.to_ascii() and "Q queue lane" in LEGEND
    longer = build_layout(
        build_config(n_stations=5, **{"stations.queue_length": 3, "energy.charger_queue_length": 4})
    )
    assert {len(longer.queue_cells[f]) for f in longer.station_cells} == {3}
    assert {len(longer.queue_cells[f]) for f in longer.charger_cells} == {4}


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("..P.\n....\n.SS.\nR..", "line 4 has 3 characters"),
        (".P....\n......\n..S...\n....Q.\nR....C", "queue cell (4, 1) belongs to no station or charger lane"),
        ("..P...\n......\n######\n..S...\n......\nR...C.", "cannot drive back"),
        ("..P...\n......\n..#...\n.#S#..\n..#...\nR...C.", "an unloaded robot at (2, 2) cannot drive back"),
        ("   \n   ", "empty"),
    ],
)
def test_bad_maps_are_refused_with_the_cell(text: str, needle: str) -> None:
    with pytest.raises(LayoutError, match=needle.replace("(", r"\(").replace(")", r"\)")):
        Layout.from_ascii(text)


def test_loaded_robots_stay_in_aisles_and_one_way_lanes_connect_everything() -> None:
    layout = build_layout(ScenarioConfig())
    for station in layout.station_cells:
        f = layout.field(station, True)
        assert (f[layout.shelf_cells] < INF).all()  # every shelf reaches every station loaded
        for shelf in layout.shelf_cells[::37]:
            back = layout.path(station, int(shelf), True)
            assert back is not None
            assert all(layout.through_loaded[c] for c in back[:-1])  # never under another shelf


def test_ascii_round_trip_is_lossless(tmp_path) -> None:
    layout = build_layout(ScenarioConfig())
    text = layout.to_ascii()
    again = Layout.from_ascii(text)
    assert again.to_ascii() == text
    assert (again.kinds == layout.kinds).all() and (again.lanes == layout.lanes).all()
    assert again.station_cells == layout.station_cells and again.robot_cells == layout.robot_cells
    cfg = build_config(ascii_map=text)
    assert build_layout(cfg).to_ascii() == text


def test_hand_drawn_map_runs() -> None:
    text = "\n".join(
        [
            "..P..P..",
            "........",
            ".SS..SS.",
            ".SS..SS.",
            "R......C",
            "R.......",
        ]
    )
    cfg = build_config(ascii_map=text, n_robots=2, n_tasks=12, n_stations=2, n_chargers=1)
    from rmfs_agents.model import RMFSModel

    s = RMFSModel(cfg, policy="hungarian").run()
    assert s["complete"] and s["invariant_violations"] == 0


#: Walls and one-way aisles: no Manhattan shortcut.
_WALLED_MAP = "\n".join(
    [
        ".QP.....<<.",
        ".#..SS.SS..",
        ".#..SS.SS..",
        "....#......",
        ".SS.#..SS..",
        ".....>>>>..",
        "R.........C",
    ]
)


def test_distance_fields_alone_match_plain_bfs_on_a_hand_drawn_grid() -> None:
    # walls and one-way aisles: no Manhattan shortcut; more goals than the LRU holds, so fields are evicted
    layout = Layout.from_ascii(_WALLED_MAP)
    assert not layout.fields.manhattan_exact
    fields = DistanceFields(layout, lru_bytes=0)
    goals = [*np.flatnonzero(layout.through_unloaded).tolist(), *layout.facility_cells]
    assert 2 * len(goals) > 64  # the smallest LRU
    for _ in range(2):  # the second round recomputes evicted fields
        for goal in goals:
            for loaded in (False, True):
                f = fields.field(goal, loaded)
                for start in np.flatnonzero(layout.through_loaded if loaded else layout.through_unloaded):
                    assert f[start] == _reference_distance(layout, int(start), goal, loaded), (start, goal)
    assert len(fields._lru) <= 64


@pytest.mark.parametrize("seed", range(6))
def test_ascii_round_trip_of_random_generated_layouts(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cfg = build_config(
        block_rows=int(rng.integers(1, 5)),
        block_cols=int(rng.integers(2, 6)),
        n_stations=int(rng.integers(1, 4)),
        n_robots=int(rng.integers(1, 12)),
        **{
            "stations.queue_length": int(rng.integers(0, 3)),
            "energy.charger_queue_length": int(rng.integers(0, 3)),
        },
    )
    layout = build_layout(cfg)
    text = layout.to_ascii()
    m = parse_ascii(text)
    assert format_ascii(m.kinds, m.lanes, m.robots) == text
    again = Layout.from_ascii(text)
    assert (again.kinds == layout.kinds).all() and (again.lanes == layout.lanes).all()
    assert again.station_cells == layout.station_cells  # chargers: read top to bottom, generated bottom up
    assert (
        sorted(again.charger_cells) == sorted(layout.charger_cells)
        and again.queue_cells == layout.queue_cells
    )
    on_floor = {c for c in layout.robot_cells if layout.kind(c) == FLOOR}  # under a shelf: not drawn
    assert set(again.robot_cells) == on_floor


def test_layout_modules_import_only_numpy_scipy_config_and_each_other_without_a_cycle() -> None:
    package = Path(__file__).resolve().parents[1] / "rmfs_agents" / "warehouse"
    modules = ["layout_cells", "layout_ascii", "distance_fields", "layout", "layout_generator"]
    graph: dict[str, set[str]] = {}
    for name in modules:
        deps = set()
        for node in ast.walk(ast.parse((package / f"{name}.py").read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for mod in names:
                top = mod.split(".")[0]
                if top == "rmfs_agents":
                    deps.add(mod.removeprefix("rmfs_agents.").removeprefix("warehouse."))
                else:
                    allowed = {"numpy", "scipy", "collections", "typing", "json", "math", "warnings"}
                    allowed.add("__future__")
                    assert top in allowed, (
                        name,
                        mod,
                    )
        assert deps <= {*modules, "config"}, (name, deps)
        graph[name] = deps - {"config"}
    done: list[str] = []
    while len(done) < len(graph):  # topological order exists <=> no cycle
        ready = [n for n in graph if n not in done and graph[n] <= set(done)]
        assert ready, f"import cycle among {set(graph) - set(done)}"
        done.extend(ready)


@pytest.mark.parametrize("case", range(8))
def test_the_way_back_from_each_station_matches_the_shelfs_own_field(case: int) -> None:
    """The forward field from a station gives, for every shelf, exactly the loaded field-to-shelf distance.

    Generated layouts of random sizes and queue lengths, and a hand-drawn map with walls and one-way
    aisles; every station, every cell a loaded robot can only end at (shelves).
    """
    if case == 0:
        layout = Layout.from_ascii(_WALLED_MAP)
    else:
        rng = np.random.default_rng(case)
        layout = build_layout(
            build_config(
                block_rows=int(rng.integers(1, 5)),
                block_cols=int(rng.integers(2, 6)),
                n_stations=int(rng.integers(1, 4)),
                **{
                    "layout.aisle_width": int(rng.integers(1, 3)),
                    "stations.queue_length": int(rng.integers(0, 3)),
                },
            )
        )
    fields = DistanceFields(layout, lru_bytes=0)
    ends = fields._ends.tolist()
    assert set(layout.shelf_cells.tolist()) <= set(ends)
    for station in layout.station_cells:
        ahead = fields.from_station(station)
        for goal in ends:
            own = int(fields._bfs(goal, True)[station])
            assert int(ahead[goal]) == own, (station, goal)
            assert fields.distance(station, goal, True) == own
