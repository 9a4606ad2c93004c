"""Layouts: generator, ASCII import/export, cached shortest-path fields, one-way aisles."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from rmfs_agents.config import ScenarioConfig, build_config
from rmfs_agents.layout import INF, LEGEND, QUEUE, Layout, LayoutError, build_layout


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
