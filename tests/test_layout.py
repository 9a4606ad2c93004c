"""Layouts: generator, ASCII import/export, cached shortest-path fields, one-way aisles."""

from __future__ import annotations

from collections import deque

import numpy as np

from rmfs_agents.config import ScenarioConfig, build_config
from rmfs_agents.layout import INF, Layout, build_layout


def _reference_distance(layout: Layout, start: int, goal: int, loaded: bool) -> int:
    """Plain BFS over allowed moves (through-cells only in between) as an independent reference."""
    nbrs = layout.neighbors_loaded if loaded else layout.neighbors
    through = layout.through_loaded if loaded else layout.through_unloaded
    seen = {start: 0}
    q = deque([start])
    while q:
        c = q.popleft()
        if c == goal:
            return seen[c]
        if c != start and not through[c]:
            continue
        for n in nbrs[c]:
            if n not in seen and (through[n] or n == goal):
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
                assert c in (layout.neighbors_loaded if loaded else layout.neighbors)[prev]
                prev = c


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
    text = "\n".join([
        "..P..P..",
        "........",
        ".SS..SS.",
        ".SS..SS.",
        "R......C",
        "R.......",
    ])
    cfg = build_config(ascii_map=text, n_robots=2, n_tasks=12, n_stations=2, n_chargers=1)
    from rmfs_agents.model import RMFSModel

    s = RMFSModel(cfg, policy="hungarian").run()
    assert s["complete"] and s["invariant_violations"] == 0
