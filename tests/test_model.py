"""The model end to end: a hand-computed optimum, one task's message flow, determinism, inspection,
batch_run.
"""

from __future__ import annotations

import pytest
from mesa import batch_run

from policies.base import BasePolicy
from rmfs_agents.bus import Topic
from rmfs_agents.config import build_config
from rmfs_agents.decision import Decision
from rmfs_agents.model import RMFSModel

# Two robots, two shelves, one order of two lines for station 0 (y grows upwards; first line is the top row).
HAND_MAP = "\n".join(
    [
        ".P....P.",
        "........",
        "........",
        ".S....S.",
        "R..C...R",
    ]
)
HAND = {
    "ascii_map": HAND_MAP,
    "n_robots": 2,
    "n_stations": 2,
    "n_chargers": 1,
    "n_tasks": 2,
    "orders.lines_per_order_min": 2,
    "orders.lines_per_order_max": 2,
    "orders.skus_per_shelf": 1,
    "orders.items_per_line_min": 1,
    "orders.items_per_line_max": 1,
    "energy.initial_min_pct": 100.0,
    "energy.initial_max_pct": 100.0,
    "seed": 3,
}


def test_hungarian_reaches_the_hand_computed_optimal_makespan() -> None:
    # Timeline in ticks of 1 s: a robot moves in the tick it gets its goal, a lift takes 3 ticks of which the
    # last one is also the first move of the carry, the station starts a pick the tick after the robot
    # arrives and picks 2 + 10 * 1 = 12 s, the robot drives off in the tick the pick ends, sets down in 3.
    # Robot (0,0) -> shelf (1,1): d=2, lift, c=3 -> at the station at t=7, picked 8..19, leaves at 19.
    # Robot (7,0) -> shelf (6,1): d=2, then it waits under its shelf: the station (no lane: room for one)
    # calls it just in time, when what is left of the first robot's pick no longer exceeds its 11 s drive
    # (lift 3, carry c=8): called at 8, it lifts 8..10, carries to beside the station by 18 and moves onto
    # it at 19 as the first robot leaves, picked 20..31, drives back r=8 by 39, sets down: done at 41.
    # Picking the second robot first ends at 42 at best; swapping the robots (d=7 each) later still.
    best = RMFSModel(policy="hungarian", **HAND).run()
    assert best["complete"] and best["n_tasks"] == 2
    assert best["makespan_s"] == 41.0

    class Swapped(BasePolicy):
        name = "swapped"

        def decide(self, ctx):
            # the *worse* robot for each task: maximum travel matching
            from scipy.optimize import linear_sum_assignment

            rows, cols = linear_sum_assignment(-ctx.travel_s)
            return Decision(list(zip(rows.tolist(), cols.tolist(), strict=True)))

    worst = RMFSModel(policy=Swapped(), **HAND).run()
    assert worst["complete"] and worst["makespan_s"] > best["makespan_s"]


def test_one_tasks_message_flow_end_to_end() -> None:
    model = RMFSModel(policy="hungarian", **HAND)
    model.run()
    task = min(model.tasks.values(), key=lambda t: t.done_s)
    robot = next(r for r in model.robots if r.unique_id == task.robot)
    flow = [m.topic for m in model.bus.history(task=task.id)]
    expected = [
        Topic.TASK_CREATED,
        Topic.TASK_ACCEPTED,
        Topic.TASK_ASSIGNED,
        Topic.SHELF_PICKED_UP,
        Topic.ARRIVED_AT_STATION,
        Topic.PICK_STARTED,
        Topic.PICK_DONE,
        Topic.SHELF_RETURNED,
        Topic.TASK_COMPLETED,
    ]
    assert flow == expected
    assert model.bus.history(topic=Topic.ORDER_ARRIVED)
    offered = model.bus.history(topic=Topic.TASK_OFFERED, agent=robot.unique_id)
    assert offered and task.id in offered[0].payload["tasks"]
    # the direct messages went to the right mailboxes
    assigned = model.bus.history(topic=Topic.TASK_ASSIGNED, task=task.id)[0]
    assert assigned.recipient == robot.unique_id
    picked_up = model.bus.history(topic=Topic.SHELF_PICKED_UP, task=task.id)[0]
    assert picked_up.recipient == model.shelves[task.shelf].unique_id
    assert [s for s, _ in task.history] == sorted(s for s, _ in task.history)


def _comparable(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in ("wall_s", "decision_ms_per_epoch")}


@pytest.mark.parametrize("policy", ["greedy", "hungarian", "random"])
def test_same_seed_same_results_different_seed_differs(policy: str, small: dict) -> None:
    a = _comparable(RMFSModel(policy=policy, seed=11, **small).run())
    b = _comparable(RMFSModel(policy=policy, seed=11, **small).run())
    c = _comparable(RMFSModel(policy=policy, seed=12, **small).run())
    assert a == b
    assert a != c


def test_step_by_step_inspection(small: dict) -> None:
    model = RMFSModel(policy="greedy", seed=1, **small)
    model.step()
    text = model.explain()
    assert "processing layer" in text and "scheduling layer" in text and "execution layer" in text
    assert "ACCEPTS task" in text
    rec = model.decisions[-1]
    assert rec.context.step == model.steps and rec.assigned
    assert "DecisionRecord(" in repr(rec) and "RMFSModel(" in repr(model)
    assert model.bus.history(step=1, topic="task_assigned")
    assert all(m.step == 1 for m in model.bus.history(step=(1, 1)))
    robot = model.robots[0]
    assert "Robot(" in repr(robot) and "battery" in repr(robot)
    assert repr(model.info).startswith("InformationManagement(")
    assert model.running


def test_policy_enforcement_counts_conflicts(small: dict) -> None:
    class Everyone(BasePolicy):
        """Every robot accepts task 0 (the independent-DQN failure mode)."""

        def decide(self, ctx):
            return Decision([(i, 0) for i in range(ctx.n_robots)] + [(0, 99_999)])

    model = RMFSModel(policy=Everyone(), seed=2, **small)
    model.step()
    rec = model.decisions[-1]
    assert len(rec.assigned) == 1 and rec.conflicts == rec.context.n_robots - 1 and rec.infeasible == 1
    s = model.run()
    assert s["complete"] and s["conflicts"] > 0 and s["invariant_violations"] == 0


def test_batch_run_on_override_names() -> None:
    params = {
        "policy": ["greedy", "hungarian"],
        "n_tasks": [12],
        "seed": [1, 2],
        "n_robots": 3,
        "block_rows": 2,
        "block_cols": 3,
        "n_stations": 2,
    }
    rows = batch_run(
        RMFSModel,
        parameters=params,
        iterations=1,
        max_steps=10_000,
        number_processes=1,
        display_progress=False,
    )
    assert len(rows) == 4
    for row in rows:
        direct = RMFSModel(
            policy=row["policy"],
            seed=row["seed"],
            n_tasks=12,
            n_robots=3,
            block_rows=2,
            block_cols=3,
            n_stations=2,
        ).run()
        assert row["complete"] and row["makespan_s"] == direct["makespan_s"]
        assert row["completed_tasks"] == direct["completed_tasks"]


def test_poisson_arrivals_and_batching_rules() -> None:
    base = {"n_robots": 4, "n_tasks": 40, "block_rows": 3, "block_cols": 4, "n_stations": 3, "seed": 4}
    s = RMFSModel(policy="greedy", **base, arrival="poisson", arrival_rate_per_h=400).run()
    assert s["complete"] and s["makespan_s"] > 3600 * 0.5 * (s["n_orders"] / 400)
    loads = {}
    for rule in ("round_robin", "least_loaded", "shelf_affinity"):
        m = RMFSModel(policy="greedy", **base, batching=rule)
        m.run()
        loads[rule] = [o.station for o in m.info.orders.values()]
    assert loads["round_robin"][:6] == [0, 1, 2, 0, 1, 2]
    assert loads["round_robin"] != loads["least_loaded"]


def test_an_unfinished_cycle_reports_its_open_orders(small: dict) -> None:
    model = RMFSModel(policy="greedy", seed=1, **small)
    s = model.run(max_ticks=50)
    assert not s["complete"] and s["open_tasks"] > 0 and 0 < s["open_orders"] <= s["n_orders"]
    assert s["completed_tasks"] + s["open_tasks"] == s["n_tasks"]


def test_shelf_affinity_merges_lines_into_fewer_trips() -> None:
    cfg = build_config(
        policy="greedy", n_tasks=120, batching="shelf_affinity", seed=3, **{"orders.sku_popularity": "zipf"}
    )
    m = RMFSModel(cfg)
    s = m.run()
    assert s["complete"] and s["n_tasks"] < s["n_order_lines"]
    assert any(len(t.lines) > 1 for t in m.tasks.values())


def test_every_policy_gets_the_same_orders_for_a_seed() -> None:
    # Paired comparisons: the orders come from their own stream of the seed, whatever a policy draws.
    def orders(policy: str) -> list[tuple[int, int, int]]:
        m = RMFSModel(policy=policy, seed=7, n_tasks=40)
        m.run()
        assert m.summary()["n_tasks"] == 40
        return [(t.shelf, t.station, t.items) for t in m.tasks.values()]

    assert orders("random") == orders("greedy") == orders("market")
