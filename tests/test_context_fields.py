"""The typed decision-context fields for time-aware allocation: tasks near each shelf, battery vs work."""

from __future__ import annotations

import numpy as np
import pytest

from rmfs_agents.model import RMFSModel

SMALL = {"block_rows": 2, "block_cols": 3, "n_stations": 2, "n_robots": 6, "n_tasks": 40}


def _contexts(model: RMFSModel, limit: int = 300):
    seen = []
    decide = model.policy.decide

    def spy(ctx):
        seen.append(ctx)
        return decide(ctx)

    model.policy.decide = spy
    while model.running and model.steps < limit:
        model.step()
    return seen


@pytest.mark.parametrize(("seed", "policy"), [(0, "greedy"), (1, "queue_aware"), (2, "market")])
def test_open_tasks_near_matches_a_recount_from_the_task_records(seed: int, policy: str) -> None:
    model = RMFSModel(policy=policy, seed=seed, **SMALL)
    contexts = _contexts(model)
    assert contexts
    w = model.layout.width
    for ctx in contexts[:20]:
        cells = [model.layout.shelf_cells[model.info.tasks[int(t)].shelf] for t in ctx.task_ids]
        xy = [(int(c) % w, int(c) // w) for c in cells]
        for radius in (0, 3, 8):
            want = [sum(abs(a - c) + abs(b - d) <= radius for c, d in xy) for a, b in xy]
            assert ctx.open_tasks_near(radius).tolist() == want
        # radius 0 counts the tasks on the same shelf, the task itself included
        same = [int(np.sum(ctx.task_shelf == s)) for s in ctx.task_shelf]
        assert ctx.open_tasks_near(0).tolist() == same


def test_tasks_on_battery_is_spare_battery_over_the_median_task_energy() -> None:
    model = RMFSModel(policy="greedy", seed=3, **SMALL)
    contexts = _contexts(model)
    assert contexts
    thr = model.config.energy.threshold_pct
    for ctx in contexts[:20]:
        assert ctx.battery_threshold_pct == thr
        assert ctx.fleet_size == len(model.robots)
        got = ctx.tasks_on_battery
        for i in range(ctx.n_robots):
            row = ctx.energy[i][ctx.feasible[i]] if ctx.feasible[i].any() else ctx.energy[i]
            want = max(0.0, ctx.robot_battery[i] - thr) / max(float(np.median(row)), 1e-9)
            assert got[i] == pytest.approx(want)
        assert ctx.open_tasks_per_robot == pytest.approx(ctx.n_tasks / len(model.robots))


def test_a_hand_made_context_without_positions_says_so() -> None:
    model = RMFSModel(policy="greedy", seed=0, **SMALL)
    ctx = _contexts(model, limit=5)[0]
    ctx.task_pos = None
    with pytest.raises(RuntimeError, match="task_pos"):
        ctx.open_tasks_near()


def test_candidate_pruning_keeps_each_robots_nearest_tasks_by_empty_drive() -> None:
    full = _contexts(RMFSModel(policy="greedy", seed=4, **SMALL), limit=3)[0]
    k = 3
    pruned = _contexts(RMFSModel(policy="greedy", seed=4, max_candidates_per_robot=k, **SMALL), limit=3)[0]
    assert np.array_equal(full.task_ids, pruned.task_ids) and np.array_equal(full.robot_ids, pruned.robot_ids)
    assert (pruned.feasible <= full.feasible).all()
    assert (full.feasible.sum(axis=1) > k).any()
    for i in range(full.n_robots):
        allowed = np.sort(full.to_shelf_s[i][full.feasible[i]])
        kept = pruned.to_shelf_s[i][pruned.feasible[i]]
        assert len(kept) == min(k, len(allowed))
        if len(allowed) > k:  # nothing kept is farther than the k-th nearest feasible task
            assert kept.max() <= allowed[k - 1]
