"""The market mechanism (four-stage balanced heuristic auction) and the sequential single-item auction."""

from __future__ import annotations

import numpy as np
import pytest

from policies.base import make_policy
from policies.market.auction import sequence_costs, ssi_auction
from policies.market.balanced_auction import _balance, balanced_auction
from policies.task_costs import follow_costs
from rmfs_agents.entities import TaskState
from rmfs_agents.model import RMFSModel

SMALL = {"n_robots": 3, "n_tasks": 20, "block_rows": 2, "block_cols": 3, "n_stations": 2}


def _costs(prev_shelf, prev_station, prev_back):
    # tasks: 0 = shelf 7 at station 0, 1 = shelf 7 at station 1, 2 = shelf 9 at station 0
    shelf = np.array([7, 7, 9])
    station = np.array([0, 1, 0])
    out = np.array([10.0, 12.0, 20.0])
    back = np.array([11.0, 13.0, 21.0])
    pick = np.array([5.0, 6.0, 7.0])
    unloaded = np.full((len(prev_shelf), 3), 4.0)
    legs = np.array([[0.0, 3.0], [3.0, 0.0]])
    return follow_costs(
        np.array(prev_shelf),
        np.array(prev_station),
        np.array(prev_back),
        shelf,
        station,
        out,
        back,
        pick,
        unloaded,
        legs,
        lift_s=2.0,
        set_down_s=2.0,
        chain_s=1.0,
    )


def test_correlation_discount_same_shelf_same_station_costs_only_the_pick():
    c = _costs([7], [0], [11.0])  # previous task: shelf 7 at station 0, its return (11 s) already counted
    assert c[0, 0] == pytest.approx(5.0 + 1.0)  # strong correlation: pick + the chain tick
    # weak correlation: station 0 -> 1 (3 s), pick, the new return instead of the old one
    assert c[0, 1] == pytest.approx(3.0 + 1.0 + 6.0 + 13.0 - 11.0)
    # uncorrelated: drive, lift, carry, pick, return, set down
    assert c[0, 2] == pytest.approx(4.0 + 2.0 + 20.0 + 7.0 + 21.0 + 2.0)


def test_no_previous_shelf_means_full_cost():
    c = _costs([-1], [0], [0.0])
    np.testing.assert_allclose(
        c[0], [4 + 2 + 10 + 5 + 11 + 2, 4 + 2 + 12 + 6 + 13 + 2, 4 + 2 + 20 + 7 + 21 + 2]
    )
    assert (c[0] > _costs([7], [0], [11.0])[0]).sum() == 2  # the correlation discount is real


def test_balanced_auction_hand_instance():
    # Stage 1: robot 0 takes its nearest task 0, robot 1 its nearest free task 1 (finish 1 and 2).
    # Stage 3: station 1 has picked nothing yet, so its task 2 is auctioned: bids 1 + 4 = 5 and 2 + 2 = 4,
    # robot 1 wins. Stage 4: no move lowers the makespan 4.
    first = np.array([[1.0, 5.0, 9.0], [6.0, 2.0, 9.0]])
    follow = np.array([[np.inf, 10.0, 4.0], [10.0, np.inf, 2.0], [10.0, 10.0, np.inf]])
    seqs = balanced_auction(
        np.zeros(2), first, follow, shelf=[0, 1, 2], station=[0, 0, 1], pick=[1.0, 1.0, 1.0]
    )
    assert seqs == [[0], [1, 2]]
    np.testing.assert_allclose(sequence_costs(np.zeros(2), first, follow, seqs), [1.0, 4.0])


def test_station_balance_auctions_the_least_loaded_station_first():
    # Two tasks, one per station; station 0 already has 100 s of picking bound: station 1's task goes first
    # and takes the only robot's first slot.
    first = np.array([[5.0, 6.0]])
    follow = np.array([[np.inf, 6.0], [5.0, np.inf]])

    def auction(load: list[float]) -> list[list[int]]:
        return balanced_auction(
            np.zeros(1),
            first,
            follow,
            shelf=[0, 1],
            station=[0, 1],
            pick=[1.0, 1.0],
            station_load=np.array(load),
            initial=False,
        )

    assert auction([100.0, 0.0]) == [[1, 0]]
    assert auction([0.0, 100.0]) == [[0, 1]]


def test_initial_stage_appends_correlated_tasks():
    # Task 1 is on the shelf of robot 0's nearest task 0: stage 2 chains it right behind.
    first = np.array([[1.0, 8.0, 8.0], [9.0, 9.0, 2.0]])
    follow = np.array([[np.inf, 1.0, 9.0], [9.0, np.inf, 9.0], [9.0, 9.0, np.inf]])
    seqs = balanced_auction(
        np.zeros(2), first, follow, shelf=[3, 3, 4], station=[0, 0, 1], pick=[1.0] * 3, balance_moves=0
    )
    assert seqs == [[0, 1], [2]]


def test_balancing_moves_a_task_to_the_least_loaded_robot():
    first = np.array([[1.0, 1.5, 1.0], [2.0, 2.0, 1.5]])
    follow = np.array([[np.inf, 1.0, 3.0], [1.0, np.inf, 1.0], [1.0, 1.0, np.inf]])
    seqs = [[0, 1, 2], []]
    assert _balance(np.zeros(2), first, follow, seqs, moves=10, candidates=1) == 1
    assert seqs == [[0, 1], [2]]


def test_ssi_rules_hand_instance():
    first = np.array([[1.0, 1.0, 1.0], [3.0, 3.0, 2.5]])
    follow = np.ones((3, 3)) + np.diag([np.inf] * 3)
    assert ssi_auction(np.zeros(2), first, follow, "minisum") == [[0, 1, 2], []]
    assert ssi_auction(np.zeros(2), first, follow, "minimax") == [[0, 1], [2]]
    with pytest.raises(ValueError, match="minisum"):
        ssi_auction(np.zeros(2), first, follow, "median")


def _check_run(policy: str, seed: int, **kwargs) -> RMFSModel:
    m = RMFSModel(policy=policy, seed=seed, **SMALL, policy_kwargs=kwargs)
    s = m.run()
    assert s["complete"] and s["invariant_violations"] == 0, s
    assert s["completed_tasks"] == s["n_tasks"]
    assert all(t.state is TaskState.DONE for t in m.tasks.values())
    seen: set[int] = set()
    for rec in m.decisions:  # Eq. 2: one task per robot and epoch; Eq. 3: every task exactly once
        robots = [i for i, _ in rec.assigned]
        assert len(robots) == len(set(robots))
        ids = [int(rec.context.task_ids[k]) for _, k in rec.assigned]
        assert not seen & set(ids)
        seen.update(ids)
    assert seen == set(m.tasks)
    return m


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_market_respects_eq_2_to_4_and_finishes(seed):
    m = _check_run("market", seed)
    assert m.picking.conflicts == 0 and m.policy.replans >= 1


@pytest.mark.parametrize("rule", ["minisum", "minimax"])
def test_ssi_finishes(rule):
    _check_run("ssi", 4, rule=rule)


def test_market_replan_on_idle_and_options():
    _check_run("market", 5, replan_on_idle=True, balance_moves=0, station_balance=False, nearest_by="cost")
    with pytest.raises(ValueError, match="nearest_by"):
        make_policy("market", nearest_by="far")
    with pytest.raises(ValueError, match="rule"):
        make_policy("ssi", rule="far")


def test_market_is_deterministic():
    a = RMFSModel(policy="market", seed=7, **SMALL).run()
    b = RMFSModel(policy="market", seed=7, **SMALL).run()
    assert a["makespan_s"] == b["makespan_s"] and a["total_revenue"] == b["total_revenue"]


def test_a_robot_whose_planned_task_is_not_feasible_now_gets_a_new_plan_not_a_wait_for_ever() -> None:
    """Found by the second generator (benchmarks/stress_gen2.py, seed 7, draw 487): one robot, one
    candidate task per robot (max_candidates_per_robot = 1), starting below its charge threshold. Its
    plan's next task was not among its candidates, the plan was never redone, and the robot refused its
    one feasible task every tick until the cycle stalled."""
    model = RMFSModel(
        policy="market",
        seed=1750767348,
        n_robots=1,
        block_rows=1,
        block_cols=1,
        block_width=3,
        block_depth=2,
        n_stations=1,
        n_chargers=1,
        n_tasks=67,
        batching="round_robin",
        max_candidates_per_robot=1,
        max_ticks=40_000,
        **{
            "stations.queue_length": 2,
            "energy.charger_queue_length": 2,
            "energy.threshold_pct": 57.2,
            "energy.initial_min_pct": 37.0,
            "energy.initial_max_pct": 39.5,
            "energy.move_pct": 0.04522,
            "energy.move_loaded_pct": 0.08159,
            "energy.lift_pct": 0.25822,
            "energy.charge_pct_per_s": 0.0885,
        },
    )
    s = model.run()
    assert s["complete"] and not s["stalled"], s.get("incomplete_reason")
    assert model.policy.replans > 0
