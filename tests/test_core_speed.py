"""The shortcuts of the faster core give what the plain formulas give, tick by tick (issue 22)."""

from __future__ import annotations

import numpy as np
import pytest

from rmfs_agents.agents.information_management import _FREE_LUT
from rmfs_agents.measures.bound import _distance_minima, _pair_min
from rmfs_agents.model import RMFSModel
from rmfs_agents.warehouse.geometry import unloaded_distances


@pytest.mark.parametrize("n_robots", [10, 40])  # the plain-Python rows (<= 32 free) and numpy's
def test_free_robots_are_the_registry_formula_every_tick(n_robots: int) -> None:
    model = RMFSModel(
        policy="greedy", seed=5, n_robots=n_robots, n_tasks=60, block_rows=6, block_cols=6, n_stations=3
    )
    info = model.info
    thr = model.config.energy.threshold_pct
    seen_free = 0
    for _ in range(400):
        if not model.running:
            break
        want = np.flatnonzero(_FREE_LUT[info.state] & (info.battery >= thr))
        got = info.free_robots()
        assert got.dtype == want.dtype and got.tolist() == want.tolist()
        seen_free += len(got)
        model.step()
    assert seen_free > 0
    model.close()


@pytest.mark.parametrize("tick_s", [0.5, 0.3])  # added k ticks at once (a power of two), and per tick
def test_state_time_equals_one_tick_at_a_time(tick_s: float) -> None:
    model = RMFSModel(policy="greedy", seed=2, n_tasks=30, tick_s=tick_s)
    info = model.info
    ref = np.zeros_like(info.state_time)
    rows = np.arange(len(model.robots))
    for _ in range(300):
        if not model.running:
            break
        before = info.state.astype(np.int64)  # the states the tick's time is counted in
        model.step()
        ref[rows, before] += tick_s
        if model.steps % 37 == 0:
            assert np.array_equal(info.state_time, ref)
    assert np.array_equal(info.state_time, ref)
    assert ref.sum() > 0
    model.close()


def _assert_grid_matches(model: RMFSModel) -> None:
    for cell in model.cells:
        assert bool(cell.empty) == (len(cell.agents) == 0)
    for robot in model.robots:
        assert robot.cell is model.cells[robot.c] and robot in robot.cell.agents


def test_mesa_grid_matches_the_robots_after_inlined_moves() -> None:
    """Moves write Mesa's ``empty`` layer through a flat view; on a snapshot copy too (its own view).

    On a copy every cell reads ``cell.empty`` again (Mesa 3.3's unpickling left the descriptors on one cell).
    """
    from policies.base import make_policy

    model = RMFSModel(policy="greedy", seed=4, n_robots=20, n_tasks=40)
    for t in range(300):
        model.step()
        if t % 10 == 0:
            _assert_grid_matches(model)
        if t == 150:  # a copy made mid-run moves on its own grid, and the original's is untouched
            copy = model.snapshot(make_policy("greedy")).restore()
            before = model.grid._mesa_property_layers["empty"].data.copy()
            for _ in range(60):
                copy.step()
            _assert_grid_matches(copy)
            assert len({type(c) for c in copy.cells}) == 1  # one cell class, as in the original
            assert type(copy.cells[0]) is not type(model.cells[0])  # its own: its own layer descriptors
            again = copy.snapshot(make_policy("greedy")).restore()  # a copy of a copy pickles too
            for _ in range(20):
                again.step()
            _assert_grid_matches(again)
            again.close()
            assert copy.grid.empty_flat() is not model.grid.empty_flat()
            assert np.array_equal(model.grid._mesa_property_layers["empty"].data, before)
            assert copy.info.pos.tolist() != model.info.pos.tolist()  # the copy's robots did move
            copy.close()
    model.close()


def test_bound_minima_by_blocks_equal_the_whole_matrices() -> None:
    model = RMFSModel(policy="greedy", seed=1, n_robots=30, n_tasks=200, n_stations=6)
    layout = model.layout
    rng = np.random.default_rng(0)
    shelves = np.sort(rng.choice(len(layout.shelf_cells), size=120, replace=False))
    robots = np.asarray(layout.robot_cells, dtype=np.int64)
    whole = unloaded_distances(layout, robots, shelves)
    col, row = _distance_minima(layout, robots, shelves, chunk=70)  # blocks of 2 shelves
    assert np.array_equal(col, whole.min(axis=0)) and np.array_equal(row, whole.min(axis=1))
    between = unloaded_distances(layout, layout.shelf_cells[shelves], shelves)
    np.fill_diagonal(between, np.inf)
    col, _ = _distance_minima(layout, layout.shelf_cells[shelves], shelves, itself=True, chunk=500)
    assert np.array_equal(col, between.min(axis=0))
    n_s = 6
    uses = rng.random((120, n_s)) < 0.3
    m_u = uses.sum(axis=1)
    dss = rng.integers(1, 50, size=(n_s, n_s)).astype(np.float64)
    off = ~np.eye(n_s, dtype=bool)[None]
    full = np.where(uses[:, :, None] & uses[:, None, :] & off, dss[None], np.inf).reshape(120, -1).min(axis=1)
    assert np.array_equal(_pair_min(uses, m_u, dss, chunk=40), full)
    assert np.isfinite(full).any() and np.isinf(full).any()
    model.close()


def test_the_warehouse_grid_builds_mesas_cell_links_on_request_the_same_as_mesa() -> None:
    from mesa.discrete_space import OrthogonalVonNeumannGrid

    from policies.base import make_policy

    model = RMFSModel(policy="greedy", seed=1, n_tasks=10)
    grid = model.grid
    assert all(not cell.connections for cell in grid.all_cells)  # not built at construction
    for _ in range(30):
        model.step()  # robots move without them
    assert model.summary()["invariant_violations"] == 0
    grid.connect_neighbors()
    mesa_grid = OrthogonalVonNeumannGrid(grid.dimensions, torus=False)

    def links(g) -> dict:
        return {c.coordinate: sorted(n.coordinate for n in c.connections.values()) for c in g.all_cells}

    assert links(grid) == links(mesa_grid)
    # a copy of the model (the rollout's snapshot: one pickle; Mesa relinks cells on unpickling)
    linked = model.snapshot(make_policy("greedy")).restore()
    assert links(linked.grid) == links(mesa_grid)  # a linked grid stays linked
    fresh = RMFSModel(policy="greedy", seed=1, n_tasks=10)
    copy = fresh.snapshot(make_policy("greedy")).restore()
    assert all(not cell.connections for cell in copy.grid.all_cells)
    for m in (linked, copy, fresh):
        m.close()


def test_the_models_ticks_are_the_vectorised_rule_number_for_number() -> None:
    """``RMFSModel.ticks`` (plain Python, one duration) against ``geometry.ticks`` (numpy, the rule)."""
    from rmfs_agents.warehouse.geometry import ticks

    rng = np.random.default_rng(0)
    seconds = np.concatenate([rng.uniform(0, 500, 3000), np.arange(0, 60, 0.1), [0.3 * 3, 1e-10, 7.0]])
    for tick_s in (1.0, 0.5, 0.25, 0.1, 2.0, 0.3):
        model = RMFSModel(policy="greedy", seed=0, n_tasks=5, tick_s=tick_s)
        want = ticks(seconds, tick_s).astype(int).tolist()
        assert [model.ticks(float(s)) for s in seconds] == want
        assert all(type(model.ticks(s)) is int for s in seconds[:5])
        model.close()


def test_cells_xy_is_np_stack_of_the_remainder_and_the_quotient() -> None:
    from rmfs_agents.warehouse.geometry import cells_xy

    rng = np.random.default_rng(1)
    for dtype in (np.int64, np.int32):
        cells = rng.integers(0, 5000, size=37).astype(dtype)
        want = np.stack([cells % 71, cells // 71], axis=1)
        got = cells_xy(cells, 71)
        assert got.dtype == want.dtype and np.array_equal(got, want)
    assert cells_xy(np.zeros(0, dtype=np.int64), 5).shape == (0, 2)
