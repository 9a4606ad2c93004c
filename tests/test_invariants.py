"""Property-style tests: the paper's constraints (Eq. 2-4) and the physics hold on many random scenarios."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from rmfs_agents.bus import Topic
from rmfs_agents.entities import RobotState, TaskState
from rmfs_agents.model import RMFSModel


def _random_scenario(rng: np.random.Generator) -> dict:
    block_cols = int(rng.integers(2, 6))
    return {
        "n_robots": int(rng.integers(1, 9)),
        "n_tasks": int(rng.integers(5, 60)),
        "block_rows": int(rng.integers(1, 5)),
        "block_cols": block_cols,
        "n_stations": int(
            rng.integers(1, (3 * block_cols - 3) // 4 + 2)
        ),  # what fits beside 2-cell queue lanes
        "n_chargers": int(rng.integers(1, 3)),
        "batching": str(rng.choice(["round_robin", "least_loaded", "shelf_affinity"])),
        "seed": int(rng.integers(0, 10_000)),
        "policy": str(rng.choice(["greedy", "hungarian", "random"])),
        "energy.initial_min_pct": 15.0,
        "energy.move_pct": float(rng.choice([0.01, 0.1])),  # 0.1: robots must charge mid-cycle
    }


def _check_tick(model: RMFSModel, holders: dict[int, int]) -> None:
    cells = [r.c for r in model.robots]
    assert len(cells) == len(set(cells)), "two robots in one cell"
    for r in model.robots:
        assert r.battery >= 0.0, "energy below zero"
        assert model.env.occupant[r.c] == r.idx
    # Eq. 2: a robot holds at most one task; Eq. 3: a task is held by at most one robot.
    held = [r.task.id for r in model.robots if r.task is not None]
    assert len(held) == len(set(held))
    for r in model.robots:
        if r.task is not None:
            assert model.tasks[r.task.id].robot == r.unique_id
            holders.setdefault(r.task.id, r.unique_id)
            assert holders[r.task.id] == r.unique_id, "a task moved between robots"


@pytest.mark.parametrize("case", range(24))
def test_random_scenarios_keep_every_invariant(case: int) -> None:
    params = _random_scenario(np.random.default_rng(1000 + case))
    model = RMFSModel(**params)
    holders: dict[int, int] = {}
    while model.running and model.steps < 20_000:
        model.step()
        _check_tick(model, holders)
    s = model.summary()
    assert model.violations == []
    assert s["complete"], f"cycle not complete: {s['open_tasks']} open tasks, params {params}"
    # Eq. 3: every task executed exactly once.
    completed_msgs = model.bus.history(topic=Topic.TASK_COMPLETED)
    completed = Counter(m.payload["task"] for m in completed_msgs)
    assert sorted(completed) == sorted(model.tasks)
    assert set(completed.values()) == {1}
    assert all(t.state is TaskState.DONE for t in model.tasks.values())
    # Nothing lost: every order line of the cycle is in exactly one task, every order completed.
    lines = [id(line) for t in model.tasks.values() for line in t.lines]
    assert len(lines) == len(set(lines)) == s["n_order_lines"] >= params["n_tasks"]
    assert s["n_tasks"] == len(model.tasks) == params["n_tasks"]  # n_tasks means tasks, exactly
    assert all(o.done_s is not None for o in model.info.orders.values())
    assert s["open_orders"] == 0 and s["n_orders"] == len(model.info.orders)
    # The stations' own counts agree: each task picked once, every item of it.
    assert sum(st.picked_tasks for st in model.stations) == len(model.tasks)
    assert sum(st.picked_items for st in model.stations) == sum(t.items for t in model.tasks.values())
    # One lift per shelf trip; a chained task rides on the trip of the one before it.
    chained = sum(1 for m in completed_msgs if m.payload["handover"])
    assert sum(sh.trips for sh in model.shelves) == len(model.tasks) - chained
    # Shelves are home again, nobody carries one.
    assert all(sh.at_home for sh in model.shelves)
    assert all(r.shelf == -1 for r in model.robots)


def test_low_batteries_charge_and_never_take_a_task_below_threshold() -> None:
    model = RMFSModel(
        policy="greedy",
        n_robots=4,
        n_tasks=40,
        block_rows=3,
        block_cols=4,
        n_stations=2,
        seed=5,
        **{"energy.move_pct": 0.3, "energy.move_loaded_pct": 0.3, "energy.initial_max_pct": 40.0},
    )
    thr = model.config.energy.threshold_pct
    while model.running and model.steps < 50_000:
        model.step()
        for rec in list(model.decisions)[-1:]:
            if rec.context.step == model.steps:
                for i, _ in rec.assigned:
                    assert rec.context.robot_battery[i] >= thr
    s = model.summary()
    assert s["complete"] and s["invariant_violations"] == 0
    assert s["charging_events"] > 0
    assert model.bus.history(topic=Topic.CHARGING_DONE)
    assert s["min_battery_pct"] >= 0


def test_faults_stop_robots_and_they_resume() -> None:
    model = RMFSModel(
        policy="greedy",
        seed=2,
        n_tasks=60,
        **{"faults.robot_rate_per_h": 20.0, "faults.robot_repair_s": 30.0},
    )
    seen_fault = False
    while model.running and model.steps < 20_000:
        model.step()
        seen_fault |= any(r.state is RobotState.FAULT for r in model.robots)
    s = model.summary()
    assert seen_fault and model.bus.history(topic=Topic.ROBOT_REPAIRED)
    assert s["complete"] and s["invariant_violations"] == 0


def _free_neighbour(model: RMFSModel, c: int, skip: set[int]) -> int:
    taken = set(model.info.pos.tolist()) | skip
    return next(n for n in model.layout.neighbors[c] if n not in taken)


@pytest.fixture
def four_robots():  # noqa: ANN201 - a model 5 ticks in, no violation yet
    model = RMFSModel(policy="greedy", seed=0, n_tasks=20, n_robots=4)
    for _ in range(5):
        model.step()
    assert model.violations == []
    yield model
    model.close()


@pytest.mark.parametrize("breach", ["shared", "jump", "swap", "battery"])
def test_the_models_own_check_catches_each_breach(four_robots: RMFSModel, breach: str) -> None:
    """``check_invariants`` names each kind of breach once (forced into the registry behind its back)."""
    model = four_robots
    pos = model.info.pos
    a, b = int(pos[0]), int(pos[1])
    if breach in ("shared", "swap"):  # as if robot 1 had stood next to robot 0 at the last tick
        pos[1] = b = _free_neighbour(model, a, set())
        model._prev_pos = pos.tolist()
    if breach == "shared":
        pos[1] = a
        expected = "two robots on one cell"
    elif breach == "jump":
        one = _free_neighbour(model, a, set())
        pos[0] = _free_neighbour(model, one, {a})
        expected = "robot 0 moved more than one cell"
    elif breach == "swap":
        pos[0], pos[1] = b, a
        expected = "swapped cells"
    else:
        model.info.battery[2] = -0.5
        expected = "battery below zero"
    model.check_invariants()
    assert len(model.violations) == 1, model.violations
    assert expected in model.violations[0]


@pytest.mark.parametrize("breach", ["shared", "jump", "swap"])
def test_the_per_tick_check_of_the_moves_catches_each_breach(four_robots: RMFSModel, breach: str) -> None:
    """``_check_moves`` (O(moves), every tick between full checks) names each breach in a tick's moves."""
    model = four_robots
    pos = model.info.pos
    a = int(pos[0])
    b = _free_neighbour(model, a, set())
    pos[1] = b  # as if robot 1 had stood next to robot 0 at the last check
    model._prev_pos = pos.tolist()
    model._checked_at = {c: i for i, c in enumerate(model._prev_pos)}
    if breach == "shared":  # robot 1 moves onto robot 0, who stays
        moves, expected = [(1, b, a)], "two robots on one cell"
    elif breach == "jump":
        moves, expected = [(0, a, _free_neighbour(model, b, {a}))], "robot 0 moved more than one cell"
    else:
        moves, expected = [(0, a, b), (1, b, a)], "robots 0 and 1 swapped cells"
    model._check_moves(moves)
    assert len(model.violations) == 1, model.violations
    assert expected in model.violations[0]


def test_a_cell_changed_behind_the_moves_back_is_found_by_the_next_full_check() -> None:
    """A registry row written by no move (a robot standing still) is compared at the next full check."""
    from rmfs_agents.model import FULL_CHECK_TICKS

    model = RMFSModel(policy="greedy", seed=0, n_tasks=20, n_robots=4)
    try:
        planner = model.env.planner
        while (model.steps + 1) % FULL_CHECK_TICKS or not any(planner.busy):  # the next tick checks all
            model.step()
        i = next(i for i in range(4) if planner.busy[i])  # it stands still this tick
        a = int(model.info.pos[i])
        one = _free_neighbour(model, a, set())
        model.info.pos[i] = _free_neighbour(model, one, {a})  # as if a bug wrote the row
        assert model.violations == []
        model.step()
        assert any(f"robot {i} moved more than one cell" in v for v in model.violations), model.violations
    finally:
        model.close()
