"""Large fleets: the pruned improved-DQN decision (sparse route) and a big model stepped without breaches."""

from __future__ import annotations

import numpy as np
import pytest

from policies.learning.dqn import ImprovedDQNPolicy
from policies.learning.selection import joint_value, sparse_utilitarian_assignment, utilitarian_assignment
from policies.pruned import pair_observation, sparse_pairs
from rmfs_agents.mdp import observation
from rmfs_agents.model import RMFSModel


@pytest.fixture(scope="module")
def epoch(first_epoch) -> tuple[RMFSModel, np.ndarray]:  # noqa: ANN001
    """The first epoch of a 60-robot, 400-task model (every robot free), and the free robots' rows."""
    model = RMFSModel(
        policy="greedy", n_robots=60, n_tasks=400, block_rows=10, block_cols=12, n_stations=8, seed=3
    )
    return model, first_epoch(model)


def _context(epoch: tuple[RMFSModel, np.ndarray], k: int | None):  # noqa: ANN202
    model, rows = epoch
    model.config.max_candidates_per_robot = k
    return model.picking.build_context(rows)


_POLICIES: dict[bool, ImprovedDQNPolicy] = {}


def _policy(sparse: bool) -> ImprovedDQNPolicy:
    """The shipped improved DQN, forced onto the sparse or the dense route whatever the epoch's size."""
    if sparse not in _POLICIES:
        _POLICIES[sparse] = ImprovedDQNPolicy()
    policy = _POLICIES[sparse]
    policy.sparse_min_pairs = 0 if sparse else 10**12
    policy.sparse_max_share = 1.0
    policy._idle.clear()  # every test starts with no robot idle: the idle guard forces nothing
    return policy


def _assert_valid(ctx, accepts: list[tuple[int, int]]) -> None:  # noqa: ANN001
    robots = [i for i, _ in accepts]
    tasks = [k for _, k in accepts]
    assert len(set(robots)) == len(robots), "a robot took two tasks"
    assert len(set(tasks)) == len(tasks), "a task went to two robots"
    assert all(ctx.feasible[i, k] for i, k in accepts), "an infeasible pair was accepted"


@pytest.mark.parametrize("k", [4, 16])
def test_pruned_sparse_decision_is_a_valid_assignment_equal_to_the_dense_one(epoch, k: int) -> None:
    ctx = _context(epoch, k)
    assert (ctx.feasible.sum(axis=1) <= k).all() and ctx.feasible.any()
    sparse = _policy(True).decide(ctx)
    dense = _policy(False).decide(ctx)
    _assert_valid(ctx, sparse.accepts)
    assert sparse.accepts, "the pruned decision assigned nothing"
    adv = dense.info["advantage"]
    # the same optimum (the Q of a pair may differ in the last float32 bit with the batch it is in)
    assert joint_value(adv, sparse.accepts) == pytest.approx(joint_value(adv, dense.accepts), rel=1e-5)
    assert len(sparse.accepts) == len(dense.accepts)
    r, c = np.nonzero(ctx.feasible)
    kept = sparse.info["advantage"]  # a sparse array of the kept pairs only
    assert kept.nnz == len(r) and isinstance(sparse.scores[r[0], c[0]].item(), float)
    np.testing.assert_allclose(kept.toarray()[r, c], adv[r, c], rtol=0, atol=1e-5)
    assert not kept.toarray()[~ctx.feasible].any()


def test_pruning_with_k_at_least_the_task_count_equals_the_full_decision(epoch) -> None:
    full = _context(epoch, None)
    wide = _context(epoch, full.n_tasks)
    np.testing.assert_array_equal(wide.feasible, full.feasible)
    reference = _policy(False).decide(full)
    assert _policy(False).decide(wide).accepts == reference.accepts
    sparse = _policy(True).decide(wide)  # the sparse route on every pair: the same optimum
    _assert_valid(wide, sparse.accepts)
    adv = reference.info["advantage"]
    assert joint_value(adv, sparse.accepts) == pytest.approx(joint_value(adv, reference.accepts), rel=1e-5)


def test_pair_observation_equals_the_dense_observation(epoch) -> None:
    ctx = _context(epoch, 8)
    rows, cols = np.nonzero(ctx.feasible)
    dense = observation(ctx, 2)  # the pair features are those of observation schema 2
    np.testing.assert_array_equal(pair_observation(ctx, rows, cols), dense[rows, cols])


def test_sparse_route_only_on_large_sparse_epochs(epoch) -> None:
    full = _context(epoch, None)
    assert sparse_pairs(full, 0, 0.1) is None  # dense: most pairs feasible
    pruned = _context(epoch, 8)
    assert sparse_pairs(pruned, pruned.n_robots * pruned.n_tasks + 1, 0.1) is None  # too small
    rows, cols = sparse_pairs(pruned, 0, 0.1)
    assert len(rows) == int(pruned.feasible.sum())
    learner = _policy(True)
    learner.sparse_max_share = 0.1
    dec = learner.decide(pruned)
    assert learner._cache is None  # greedy sparse route: no dense observations kept
    _assert_valid(pruned, dec.accepts)


def test_sparse_assignment_matches_the_dense_optimum_on_random_graphs() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        n_r, n_t = int(rng.integers(1, 12)), int(rng.integers(1, 15))
        adv = rng.normal(size=(n_r, n_t))
        feasible = rng.random((n_r, n_t)) < rng.uniform(0.1, 0.9)
        dense = utilitarian_assignment(adv, feasible)
        r, c = np.nonzero(feasible)
        sparse = sparse_utilitarian_assignment(r, c, adv[r, c])
        assert joint_value(adv, sparse) == pytest.approx(joint_value(adv, dense), abs=1e-9)
        assert all(feasible[p] and adv[p] > 0 for p in sparse)
        assert len({i for i, _ in sparse}) == len(sparse) == len({k for _, k in sparse})


def test_sparse_assignment_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="one length"):
        sparse_utilitarian_assignment(np.array([0, 1]), np.array([0]), np.array([1.0, 2.0]))
    with pytest.raises(ValueError, match="finite"):
        sparse_utilitarian_assignment(np.array([0]), np.array([0]), np.array([np.nan]))
    assert sparse_utilitarian_assignment(np.array([0]), np.array([0]), np.array([-1.0])) == []


def test_sparse_route_decisions_execute_in_a_model() -> None:
    """A model whose every epoch takes the sparse route runs, assigns and records sparse scores."""
    model = RMFSModel(
        policy="improved_dqn",
        n_robots=30,
        n_tasks=120,
        block_rows=8,
        block_cols=10,
        n_stations=6,
        max_candidates_per_robot=4,
        seed=5,
    )
    model.policy.sparse_min_pairs = 0
    explained = []
    for _ in range(40):
        n = len(model.decisions)
        model.step()
        if len(model.decisions) > n and model.decisions[-1].assigned:
            explained.append(model.explain())  # reads the sparse scores of the accepted pairs
    assert model.violations == []
    records = [r for r in model.decisions if r.assigned]
    assert records and all(hasattr(r.decision.scores, "toarray") for r in records)
    assert model.picking.completed + sum(len(r.assigned) for r in records) > 0
    assert explained and all("score" in text for text in explained)
    model.close()


def test_five_hundred_robots_step_without_invariant_violations() -> None:
    """500 robots in a unit test; 2,000 run in ``benchmarks/bench_scale.py`` (too slow for here)."""
    model = RMFSModel(
        policy="greedy",
        n_robots=500,
        n_tasks=150,
        block_rows=30,
        block_cols=36,
        n_stations=25,
        n_chargers=25,
        max_candidates_per_robot=16,
        seed=2,
        **{"energy.initial_min_pct": 16.0, "energy.initial_max_pct": 30.0},
    )
    cells = set()
    for _ in range(6):
        model.step()
        pos = model.info.pos
        assert len(np.unique(pos)) == len(pos), "two robots share a cell"
        cells.update(pos.tolist())
    assert model.violations == []
    assert len(model.picking.open_tasks) < 150  # the first epoch assigned tasks
    assert len(cells) > len(model.robots)  # robots moved
    model.close()
