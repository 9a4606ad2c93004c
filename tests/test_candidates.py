"""Candidate pairs of a pruned epoch: built without matrices, they are the dense rule's pairs and numbers."""

from __future__ import annotations

import numpy as np
import pytest

from policies.learning.dqn import ImprovedDQNPolicy
from rmfs_agents.decision import PAIR_MATRICES
from rmfs_agents.model import RMFSModel
from rmfs_agents.warehouse.candidates import nearest_mask, nearest_pairs


@pytest.mark.parametrize("case", range(40))
def test_nearest_pairs_match_the_dense_rule(case: int) -> None:
    """Random robots and shelves (many tasks per shelf: ties), random fits, k from 1 to 20."""
    rng = np.random.default_rng(case)
    width = int(rng.integers(3, 40))
    n_r, n_shelves = int(rng.integers(1, 60)), int(rng.integers(1, 80))
    n_t = int(rng.integers(1, 300))
    robot_xy = rng.integers(0, width, (n_r, 2))
    task_xy = rng.integers(0, width, (n_shelves, 2))[rng.integers(0, n_shelves, n_t)]
    eligible = np.flatnonzero(rng.random(n_t) < rng.uniform(0.3, 1.0))
    k = int(rng.integers(1, 21))
    drive = np.abs(robot_xy[:, None, :] - task_xy[None, :, :]).sum(axis=2)
    if case % 2:  # fits by a per-robot drive budget (low batteries: many robots need far rows)
        budget = rng.integers(0, 2 * width, n_r)
        allowed = drive <= budget[:, None]
    else:
        allowed = rng.random((n_r, n_t)) < rng.uniform(0.2, 1.0)
    fits_dense = allowed & np.isin(np.arange(n_t), eligible)[None, :]
    calls = []

    def fits(r: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
        assert np.array_equal(d, drive[r, c])
        calls.append(len(r))
        return allowed[r, c]

    rows, cols, got_drive = nearest_pairs(robot_xy, task_xy, eligible, k, fits)
    want = nearest_mask(drive.astype(np.float64), fits_dense, min(k, n_t)) if n_t > k else fits_dense
    assert np.array_equal(np.flatnonzero(want), rows * n_t + cols), "pairs differ or are out of order"
    assert np.array_equal(got_drive, drive[rows, cols])
    assert (np.bincount(rows, minlength=n_r) <= k).all()
    if n_t > k and len(eligible):
        # the rule itself: no fitting pair left out is nearer (or as near with a lower column) than a kept one
        key = np.where(fits_dense, drive * n_t + np.arange(n_t), np.inf)
        kept_max = np.where(want, key, -np.inf).max(axis=1)
        left_min = np.where(fits_dense & ~want, key, np.inf).min(axis=1)
        full = want.sum(axis=1) == k
        assert (left_min[full] > kept_max[full]).all()
        assert (want.sum(axis=1)[~full] == fits_dense.sum(axis=1)[~full]).all()


#: A small pruned warehouse with long orders (tasks chain on one shelf: robots holding it get offers).
_BASE = {
    "policy": "greedy",
    "block_rows": 3,
    "block_cols": 6,
    "n_stations": 3,
    "max_candidates_per_robot": 3,
    "orders.lines_per_order_max": 8,
}


class _Twin:
    """Builds each epoch both ways, checks they agree, and hands the policy the one built from pairs."""

    def __init__(self, model: RMFSModel) -> None:
        self.picking = model.picking
        self.build = model.picking.build_context
        self.epochs = self.holders = 0
        model.picking.build_context = self

    def __call__(self, rows: np.ndarray):  # noqa: ANN204
        picking = self.picking
        picking.sparse_min_pairs = 10**12
        dense = self.build(rows)
        picking.sparse_min_pairs = 0
        ctx = self.build(rows)
        if dense is None:
            assert ctx is None
            return None
        assert ctx.candidates is not None and dense.candidates is None
        assert np.array_equal(ctx.feasible, dense.feasible)
        r, c = np.nonzero(dense.feasible)
        assert np.array_equal(ctx.candidates.rows, r) and np.array_equal(ctx.candidates.cols, c)
        for name in PAIR_MATRICES:
            assert np.array_equal(ctx.at(name, r, c), getattr(dense, name)[r, c]), name
        self.epochs += 1
        self.holders += int((ctx.robot_shelf >= 0).any())
        if self.epochs % 5 == 1:  # the matrices built on demand are the dense build's, bit for bit
            for name in PAIR_MATRICES:
                assert np.array_equal(getattr(ctx, name), getattr(dense, name)), name
        return ctx


@pytest.mark.parametrize("case", range(8))
def test_contexts_from_pairs_equal_dense_ones_on_random_warehouses(case: int) -> None:
    """Every epoch of a run (busy shelves, robots holding a shelf, low batteries, dense fleets)."""
    rng = np.random.default_rng(500 + case)
    block_rows, block_cols = int(rng.integers(2, 6)), int(rng.integers(3, 7))
    model = RMFSModel(
        policy=str(rng.choice(["greedy", "queue_aware", "market"])),
        n_robots=int(rng.integers(4, 30)),
        n_tasks=int(rng.integers(40, 160)),
        block_rows=block_rows,
        block_cols=block_cols,
        n_stations=int(rng.integers(1, (3 * block_cols - 3) // 4 + 2)),
        max_candidates_per_robot=int(rng.integers(1, 12)),
        seed=int(rng.integers(0, 10_000)),
        **{"orders.lines_per_order_max": 6, "energy.initial_min_pct": 12.0, "energy.move_pct": 0.1},
    )
    assert not model.layout.has_walls
    twin = _Twin(model)
    for _ in range(400):
        model.step()
    assert model.violations == []
    assert twin.epochs > 5
    model.close()


def test_some_random_run_has_robots_holding_a_shelf() -> None:
    """The equality above covers the chained-task rows: robots at a station holding a shelf get offers."""
    model = RMFSModel(**{**_BASE, "n_robots": 12, "n_tasks": 150, "n_stations": 2, "block_cols": 4}, seed=7)
    twin = _Twin(model)
    for _ in range(600):
        model.step()
    assert twin.holders > 0 and model.violations == []
    model.close()


def _run(params: dict, sparse: bool) -> dict:
    model = RMFSModel(**params)
    model.picking.sparse_min_pairs = 0 if sparse else 10**12
    if hasattr(model.policy, "sparse_min_pairs"):
        model.policy.sparse_min_pairs = 0  # the improved DQN's sparse route on both builds
    summary = model.run()
    model.close()
    return {k: v for k, v in summary.items() if k not in ("wall_s", "decision_ms_per_epoch")}


@pytest.mark.parametrize("policy", ["greedy", "hungarian", "queue_aware", "improved_dqn"])
def test_a_run_on_contexts_from_pairs_is_the_dense_run(policy: str) -> None:
    params = {**_BASE, "policy": policy, "n_robots": 16, "n_tasks": 60, "block_cols": 5, "seed": 11}
    sparse, dense = _run(params, True), _run(params, False)
    assert sparse["complete"] and sparse == dense


def _first_epoch(first_epoch) -> tuple[RMFSModel, np.ndarray]:  # noqa: ANN001
    """A 40-robot model paused at its first epoch, built from candidate pairs, and the free robots' rows."""
    model = RMFSModel(**{**_BASE, "n_robots": 40, "n_tasks": 200, "block_rows": 6, "block_cols": 8}, seed=3)
    model.picking.sparse_min_pairs = 0
    return model, first_epoch(model)


def test_the_sparse_route_reads_no_matrix_of_a_context_from_pairs(first_epoch) -> None:  # noqa: ANN001
    model, rows = _first_epoch(first_epoch)
    ctx = model.picking.build_context(rows)
    policy = ImprovedDQNPolicy()
    policy.reset(model.info.scenario_view())
    policy.sparse_min_pairs = 0
    decision = policy.decide(ctx)
    assert decision.accepts
    assert not set(PAIR_MATRICES) & set(vars(ctx)), "a policy on the sparse route built a dense matrix"
    record = model.picking.execute(ctx, decision, 0.0)
    assert record.assigned and not set(PAIR_MATRICES) & set(vars(ctx))
    assert ctx.travel_s.shape == (ctx.n_robots, ctx.n_tasks)  # built on first read
    model.close()


def test_a_context_without_matrices_needs_a_builder(first_epoch) -> None:  # noqa: ANN001
    model, rows = _first_epoch(first_epoch)
    ctx = model.picking.build_context(rows)
    spec = ctx.__dataclass_fields__
    fields = {name: getattr(ctx, name) for name, f in spec.items() if f.init and name != "matrices"}
    fields.update(dict.fromkeys(PAIR_MATRICES))
    with pytest.raises(ValueError, match="to_shelf_s, to_station_s, travel_s, energy, reward are None"):
        type(ctx)(**fields)
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        _ = ctx.nothing
    model.close()


@pytest.mark.parametrize("name", ["queue_aware", "hungarian", "greedy"])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_heuristics_on_pairs_decide_as_on_matrices(name: str, seed: int, first_epoch) -> None:  # noqa: ANN001
    """On the pairs: greedy's very accepts; the matchings as many robots at the same total cost."""
    from dataclasses import replace

    from policies.base import make_policy

    model = RMFSModel(
        **{**_BASE, "n_robots": 40, "n_tasks": 200, "block_rows": 6, "block_cols": 8}, seed=seed
    )
    model.picking.sparse_min_pairs = 0
    ctx = model.picking.build_context(first_epoch(model))
    policy = make_policy(name, **({"wait_weight": 1.5} if name == "queue_aware" else {}))
    sparse = policy.decide(ctx)
    assert not set(PAIR_MATRICES) & set(vars(ctx)), "the pairs route built a matrix"
    dense = policy.decide(replace(ctx, candidates=None))  # the same epoch, every matrix built
    for accepts in (sparse.accepts, dense.accepts):
        robots, tasks = zip(*accepts, strict=True)
        assert len(set(robots)) == len(robots) and len(set(tasks)) == len(tasks)
        assert all(ctx.feasible[p] for p in accepts)
    assert len(sparse.accepts) == len(dense.accepts) > 0
    if name == "greedy":
        assert sparse.accepts == dense.accepts
    else:
        cost = policy.costs(ctx) if name == "queue_aware" else ctx.travel_s
        total = [sum(cost[p] for p in d.accepts) for d in (sparse, dense)]
        assert total[0] == pytest.approx(total[1], rel=1e-9)
    r, c = np.nonzero(ctx.feasible)
    assert np.array_equal(sparse.scores[r, c], np.asarray(dense.scores)[r, c])
    model.close()
