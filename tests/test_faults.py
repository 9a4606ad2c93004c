"""Faults: breakdowns give unlifted tasks back, closed stations hand their tasks on, chargers go out,
bursts.
"""

from __future__ import annotations

from collections import Counter

from rmfs_agents.bus import Topic
from rmfs_agents.entities import TaskState
from rmfs_agents.model import RMFSModel


def _complete_and_nothing_lost(model: RMFSModel) -> dict:
    done: Counter[int] = Counter()
    model.bus.subscribe(Topic.TASK_COMPLETED, lambda m: done.update([m.payload["task"]]))
    s = model.run()
    assert s["complete"] and s["invariant_violations"] == 0 and s["livelocks"] == 0
    assert sorted(done) == sorted(model.tasks) and set(done.values()) == {1}  # every task exactly once
    assert all(t.state is TaskState.DONE for t in model.tasks.values())
    assert s["open_orders"] == 0 and all(o.done_s is not None for o in model.info.orders.values())
    return s


def test_a_robot_that_breaks_before_lifting_gives_its_task_back_and_another_robot_does_it() -> None:
    model = RMFSModel(
        policy="greedy",
        seed=3,
        n_tasks=80,
        **{"faults.robot_rate_per_h": 30.0, "faults.robot_repair_s": 200.0},
    )
    released: list[tuple[int, int]] = []
    model.bus.subscribe(
        Topic.TASK_RELEASED, lambda m: released.append((m.payload["task"], m.payload["robot"]))
    )
    _complete_and_nothing_lost(model)
    assert released, "no breakdown hit a robot on its way to a shelf"
    for task_id, _robot in released:
        t = model.tasks[task_id]
        assert t.state is TaskState.DONE
        assert [s for _, s in t.history].count("open") >= 2  # it was open again after the breakdown
    assert model.picking.released == len(released)


def test_a_closed_station_hands_its_tasks_to_open_stations_and_starts_no_pick() -> None:
    closure = {"station": 2, "start_s": 100.0, "duration_s": 100_000.0}
    model = RMFSModel(policy="greedy", seed=1, n_tasks=120, **{"faults.station_closures": [closure]})
    picks_while_closed = []
    station = model.stations[2]
    model.bus.subscribe(
        Topic.PICK_STARTED,
        lambda m: (
            picks_while_closed.append(m.step) if m.sender == station.unique_id and m.step > 100 else None
        ),
    )
    _complete_and_nothing_lost(model)
    assert model.picking.rerouted > 0
    assert not picks_while_closed
    late = [t for t in model.tasks.values() if t.created_s > 100]
    assert all(t.station != 2 for t in late)
    assert model.bus.counts[Topic.STATION_CLOSED] == 1


def test_a_charger_out_of_service_sends_its_robots_to_another_charger() -> None:
    out = {"charger": 0, "start_s": 0.0, "duration_s": 100_000.0}
    model = RMFSModel(
        policy="greedy",
        seed=2,
        n_tasks=100,
        **{"energy.move_pct": 0.2, "energy.move_loaded_pct": 0.2, "faults.charger_outages": [out]},
    )
    s = _complete_and_nothing_lost(model)
    assert s["charging_events"] > 0
    assert model.chargers[0].sessions == 0 and model.chargers[1].sessions > 0
    assert s["min_battery_pct"] >= 0


def test_an_order_burst_adds_its_lines_and_every_one_is_picked() -> None:
    model = RMFSModel(
        policy="greedy", seed=0, n_tasks=30, **{"faults.order_bursts": [{"start_s": 200.0, "n_lines": 25}]}
    )
    s = _complete_and_nothing_lost(model)
    assert s["n_order_lines"] == 55
    assert min(o.arrival_s for o in model.info.orders.values() if o.arrival_s > 0) == 200.0


def test_a_robot_broken_down_while_its_station_closes_gives_its_place_back() -> None:
    """Found by the stress run (benchmarks/stress_traffic.py, seed 0, scenario 320): a robot admitted at
    station 0 broke down carrying its shelf, station 0 closed while it was down, its task went to station 1
    and was picked there; the place it held at station 0 was never given back, so the next time it asked
    station 0 for a place it was never called and the cycle stalled for good."""
    model = RMFSModel(
        policy="queue_aware",
        seed=835414128,
        n_robots=39,
        n_tasks=22,
        block_rows=3,
        block_cols=7,
        n_stations=2,
        n_chargers=3,
        batching="least_loaded",
        arrival="poisson",
        arrival_rate_per_h=600.0,
        max_ticks=20_000,
        **{
            "faults.robot_rate_per_h": 6.0,
            "faults.robot_repair_s": 60.0,
            "faults.station_closures": [{"station": 0, "start_s": 128.0, "duration_s": 400.0}],
            "faults.order_bursts": [{"start_s": 530.0, "n_lines": 27}],
            "traffic.stall_s": 3000,
        },
    )
    rerouted_while_down = []
    model.bus.subscribe(Topic.TASK_REROUTED, lambda m: rerouted_while_down.append(m.recipient))
    s = _complete_and_nothing_lost(model)
    assert s["complete"] and not s["stalled"]
    robots = {r.unique_id: r for r in model.robots}
    assert any(robots[r].faults for r in rerouted_while_down if r in robots)  # the case did happen
    assert all(not st.admitted and not st.waiting for st in model.stations)  # no place left behind
