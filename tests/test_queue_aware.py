"""The station forecast, the predicted wait in the decision context, and the ``queue_aware`` policy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from policies.base import make_policy
from policies.queue_aware import QueueAwarePolicy
from rmfs_agents.entities import RobotState
from rmfs_agents.model import RMFSModel

SMALL = {"block_rows": 2, "block_cols": 3, "n_stations": 2, "n_robots": 6, "n_tasks": 24}


def _contexts(model: RMFSModel, limit: int = 400):
    """The decision contexts of a run, as the policy saw them."""
    seen = []
    policy = model.policy
    decide = policy.decide

    def spy(ctx):
        seen.append(ctx)
        return decide(ctx)

    policy.decide = spy
    while model.running and model.steps < limit:
        model.step()
    return seen


@pytest.mark.parametrize("seed", range(4))
def test_forecast_is_never_below_the_backlog_and_waits_are_consistent(seed: int) -> None:
    model = RMFSModel(policy="queue_aware", seed=seed, **SMALL)
    contexts = _contexts(model)
    assert contexts
    for ctx in contexts:
        assert (ctx.station_free_s >= ctx.station_backlog_s - 1e-9).all()
        assert (ctx.station_backlog_s >= 0).all()
        wait = ctx.wait_s
        assert wait.shape == (ctx.n_robots, ctx.n_tasks) and (wait >= 0).all()
        free = ctx.station_free_s[ctx.task_station]
        assert np.allclose(wait, np.maximum(0, free[None, :] - ctx.to_station_s))
        assert (ctx.to_station_s >= ctx.to_shelf_s).all()


def test_forecast_of_one_carrying_robot_is_its_drive_plus_its_pick() -> None:
    """With a single robot bound to a station and carrying, the station is free after drive + pick."""
    model = RMFSModel(policy="greedy", seed=2, **{**SMALL, "n_robots": 1})
    checked = 0
    while model.running and model.steps < 2000:
        model.step()
        robot = model.robots[0]
        if robot.state is RobotState.CARRYING and robot.task is not None:
            free, backlog = model.info.station_forecast()
            tick = model.config.tick_s
            pick = max(1, model.ticks(model.pick_seconds(robot.task))) * tick
            s = robot.task.station
            assert free[s] == pytest.approx(robot.remaining_cells * tick + pick)
            assert backlog[s] == pytest.approx(pick)
            assert free[1 - s] == 0.0
            checked += 1
    assert checked > 10


def test_zero_wait_weight_is_a_nearest_shelf_matching() -> None:
    model = RMFSModel(policy=QueueAwarePolicy(wait_weight=0.0), seed=1, **SMALL)
    for ctx in _contexts(model, limit=200):
        cost = np.where(ctx.feasible, ctx.to_shelf_s, 1e9)
        rows, cols = linear_sum_assignment(cost)
        best = sum(cost[i, k] for i, k in zip(rows, cols, strict=True) if ctx.feasible[i, k])
        got = QueueAwarePolicy(wait_weight=0.0).decide(ctx)
        assert sum(ctx.to_shelf_s[i, k] for i, k in got.accepts) == pytest.approx(best)


def test_accepts_are_a_feasible_matching() -> None:
    model = RMFSModel(policy="queue_aware", seed=3, **SMALL)
    for ctx in _contexts(model, limit=300):
        d = QueueAwarePolicy().decide(ctx)
        robots = [i for i, _ in d.accepts]
        tasks = [k for _, k in d.accepts]
        assert len(set(robots)) == len(robots) and len(set(tasks)) == len(tasks)
        assert all(ctx.feasible[i, k] for i, k in d.accepts)
        # as many pairs as a maximum matching of the feasible pairs allows
        rows, cols = linear_sum_assignment(np.where(ctx.feasible, 0.0, 1.0))
        assert len(d.accepts) == int(ctx.feasible[rows, cols].sum())


def test_queue_aware_completes_with_zero_violations_on_several_scenarios() -> None:
    for seed, extra in [(0, {}), (1, {"n_robots": 12}), (2, {"block_rows": 3, "n_stations": 1})]:
        model = RMFSModel(policy="queue_aware", seed=seed, **{**SMALL, **extra})
        summary = model.run()
        assert summary["complete"] and model.violations == []


@pytest.mark.parametrize("bad", [-1.0, "x", True, float("nan")])
def test_bad_wait_weight_is_refused_naming_it(bad) -> None:
    with pytest.raises(ValueError, match="wait_weight"):
        make_policy("queue_aware", wait_weight=bad)
