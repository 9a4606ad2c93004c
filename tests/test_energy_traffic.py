"""Energy and traffic that never jam (issue 23): tickets, hard energy, honest stalls, sized chargers.

Every test builds its own scenario with a fixed seed and checks behaviour from outside the agents where it
can (batteries, cells, counts), not the code path that produced it.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from rmfs_agents.config import ConfigError
from rmfs_agents.entities import RobotState
from rmfs_agents.model import RMFSModel

QUIET = {"traffic.stall_s": 4000}


def _run_watching(model: RMFSModel, check) -> dict:
    while model.running:
        model.step()
        check(model)
    return model.summary()


def test_chargers_never_call_more_robots_than_their_bay_and_lane_hold() -> None:
    """A fleet far below its threshold and one charger: the rest waits parked, never in the lane's way."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # one charger for 24 robots is warned about
        model = RMFSModel(
            policy="greedy",
            seed=2,
            n_robots=24,
            n_tasks=60,
            n_chargers=1,
            **{"energy.initial_min_pct": 5, "energy.initial_max_pct": 20, **QUIET},
        )
    charger = model.chargers[0]
    lane = set(model.layout.queue_cells[charger.c])
    seen = {"waiting": 0}

    def check(m: RMFSModel) -> None:
        assert len(charger.admitted) <= charger.capacity
        coming = [r for r in m.robots if r.state in (RobotState.TO_CHARGER, RobotState.CHARGING)]
        assert len(coming) <= charger.capacity
        in_lane = [r for r in m.robots if r.c in lane]
        assert all(r.charger == 0 for r in in_lane)  # only robots called there stand in the lane
        seen["waiting"] = max(seen["waiting"], sum(r.state is RobotState.CHARGE_QUEUE for r in m.robots))

    summary = _run_watching(model, check)
    assert seen["waiting"] > charger.capacity  # robots did wait for their call
    assert summary["complete"], summary["incomplete_reason"]
    assert summary["invariant_violations"] == 0 and summary["livelocks"] == 0


def test_stations_call_robots_forward_and_every_task_is_picked_once() -> None:
    model = RMFSModel(policy="queue_aware", seed=5, n_robots=30, n_tasks=120, n_stations=2)
    most_called = [0, 0]

    def check(m: RMFSModel) -> None:
        for st in m.stations:
            assert not set(st.admitted) & set(st.waiting)
            most_called[st.index] = max(most_called[st.index], len(st.admitted))

    summary = _run_watching(model, check)
    assert summary["complete"] and summary["invariant_violations"] == 0
    assert all(t.picked_s is not None for t in model.tasks.values())
    assert sum(st.picked_tasks for st in model.stations) == len(model.tasks)  # each task picked once
    assert max(most_called) >= model.stations[0].capacity  # the stations were busy enough to call ahead
    assert all(not st.admitted and not st.waiting for st in model.stations)  # every place given back


def test_a_battery_never_goes_below_zero_and_running_dry_is_counted() -> None:
    """Every charger out for a long time and a heavy standby drain: robots run dry, stop, are rescued."""
    over = {
        "energy.initial_min_pct": 8,
        "energy.initial_max_pct": 25,
        "energy.idle_pct_per_s": 0.02,
        "faults.charger_outages": [
            {"charger": 0, "start_s": 0, "duration_s": 2500},
            {"charger": 1, "start_s": 0, "duration_s": 2500},
        ],
        "faults.robot_repair_s": 60,
    }
    model = RMFSModel(policy="greedy", seed=3, n_tasks=40, **over, **QUIET)
    lows = []
    before = {"down": {}}

    def check(m: RMFSModel) -> None:
        lows.append(float(m.info.battery.min()))
        down = {r.idx: r.c for r in m.robots if r.state is RobotState.FAULT}
        for i, c in down.items():  # a stopped robot stands still until it is repaired
            if i in before["down"]:
                assert c == before["down"][i], f"robot {i} moved while stopped"
        before["down"] = down

    summary = _run_watching(model, check)
    assert min(lows) >= 0.0
    assert summary["energy_stops"] > 0 and summary["rescue_energy_pct"] > 0
    assert summary["fault_robot_h"] > 0
    assert summary["invariant_violations"] == 0
    assert summary["complete"], summary["incomplete_reason"]
    assert summary["breakdowns"] == 0  # no breakdown rate: every fault was an energy stop


def test_an_invariant_violation_makes_the_run_incomplete_with_the_reason() -> None:
    model = RMFSModel(policy="greedy", seed=1, n_tasks=10)
    model.step()
    model.invariant_violation("a test's own breach")
    summary = model.run()
    assert summary["complete"] is False and summary["makespan_s"] is None
    assert "invariant violation" in summary["incomplete_reason"] and "a test's own breach" in summary[
        "incomplete_reason"
    ]


def test_waiting_for_orders_scheduled_later_is_not_a_stall() -> None:
    over = {"faults.order_bursts": [{"start_s": 5000, "n_lines": 10}], "traffic.stall_s": 1500}
    summary = RMFSModel(policy="greedy", seed=4, n_tasks=20, **over).run()
    assert summary["complete"], summary["incomplete_reason"]
    assert summary["makespan_s"] > 5000


@pytest.mark.parametrize(
    ("over", "field"),
    [
        (
            {"faults.order_bursts": [{"start_s": 900, "n_lines": 5}], "max_ticks": 500},
            "order_bursts[0].start_s",
        ),
        (
            {"faults.charger_outages": [{"charger": 0, "start_s": 1e9, "duration_s": 10}], "max_ticks": 1000},
            "charger_outages[0].start_s",
        ),
        ({"energy.initial_min_pct": 0}, "initial_min_pct"),
        ({"energy.initial_min_pct": 0.01, "energy.initial_max_pct": 0.02}, "energy.initial_min_pct"),
        ({"energy.move_loaded_pct": 2.0, "energy.initial_min_pct": 90}, "energy.move_loaded_pct"),
    ],
)
def test_scenarios_that_cannot_run_are_refused_naming_the_field(over: dict, field: str) -> None:
    with pytest.raises(ConfigError) as err:
        RMFSModel(policy="greedy", seed=0, **over)
    assert field in str(err.value)


def test_a_fault_naming_a_charger_the_map_lacks_is_refused() -> None:
    ascii_map = "\n".join(
        [
            "##########",
            "#R..S.S.C#",
            "#.......Q#",
            "#..S.S...#",
            "#P.......#",
            "##########",
        ]
    )
    with pytest.raises(ConfigError, match=r"faults\.charger_outages\[0\]\.charger = 1"):
        RMFSModel(
            policy="greedy",
            seed=0,
            n_robots=1,
            n_tasks=3,
            ascii_map=ascii_map,
            **{"faults.charger_outages": [{"charger": 1, "start_s": 0, "duration_s": 10}]},
        )


def test_the_fleet_rule_sizes_the_chargers_and_too_few_are_warned() -> None:
    assert len(RMFSModel(policy="greedy", seed=0).layout.charger_cells) == 2  # the paper's 10 robots
    big = {"n_robots": 200, "block_rows": 16, "block_cols": 20, "n_stations": 12}
    assert len(RMFSModel(policy="greedy", seed=0, **big).layout.charger_cells) == 25
    with pytest.warns(UserWarning, match="robots will queue for chargers"):
        RMFSModel(policy="greedy", seed=0, n_chargers=2, **big)


def test_the_energy_neutral_makespan_charges_back_what_the_cycle_borrowed() -> None:
    shallow = RMFSModel(policy="queue_aware", seed=900, **{"energy.charge_target_pct": 25}).run()
    full = RMFSModel(policy="queue_aware", seed=900).run()
    for s in (shallow, full):
        assert s["energy_neutral_makespan_s"] >= s["makespan_s"]
        assert s["fleet_energy_start_pct"] - s["fleet_energy_end_pct"] == pytest.approx(
            s["energy_borrowed_pct"] - s["rescue_energy_pct"]
        )
    assert shallow["energy_borrowed_pct"] > full["energy_borrowed_pct"]
    assert shallow["energy_payback_s"] > full["energy_payback_s"]


def test_the_bound_counts_the_chargers_bays() -> None:
    """Robots that must all charge first: one bay bounds the makespan higher than four, and stays valid."""
    over = {"energy.initial_min_pct": 5, "energy.initial_max_pct": 14, "n_robots": 30, "n_tasks": 120}
    bounds, spans = [], []
    for n in (1, 4):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            s = RMFSModel(policy="queue_aware", seed=1, n_chargers=n, **over).run()
        assert s["complete"]
        bounds.append(s["lower_bound_s"])
        spans.append(s["makespan_s"])
    assert bounds[0] > bounds[1]
    assert all(b <= m for b, m in zip(bounds, spans, strict=True))
    assert np.isfinite(bounds).all()


CORRIDOR = "\n".join(  # a walled single corridor with shelves in niches: two loaded robots cannot pass
    [
        "###################",
        "##RSSRSSS.SS.SSSS##",
        "#P...............C#",
        "##.SSRR.SSSRSS..QQ#",
        "###################",
    ]
)
LOOPED = "\n".join(  # the same corridor doubled into a loop: allowed, and it runs
    [
        "###################",
        "##RSSRSSS.SS.SSSS##",
        "#P...............C#",
        "#................Q#",
        "##.SSRR.SSSRSS...Q#",
        "###################",
    ]
)


def test_a_corridor_two_loaded_robots_cannot_pass_in_is_refused_naming_the_cell() -> None:
    pattern = r"at \(\d+, \d+\) the aisle is the only way .* cannot pass each other"
    with pytest.raises(ConfigError, match=pattern):
        RMFSModel(policy="greedy", seed=0, n_robots=2, n_tasks=6, ascii_map=CORRIDOR)


@pytest.mark.parametrize("policy", ["greedy", "queue_aware", "market"])
def test_the_looped_corridor_runs_to_the_end(policy: str) -> None:
    s = RMFSModel(policy=policy, seed=1, n_robots=5, n_tasks=16, ascii_map=LOOPED).run()
    assert s["complete"], s["incomplete_reason"]
    assert s["livelocks"] == 0 and s["invariant_violations"] == 0


def test_parking_claims_stay_one_robot_per_cell_and_one_cell_per_robot() -> None:
    """The environment agent's parking claims are two inverse maps at every tick (a stale claim once let a
    robot that had stopped be sent to park elsewhere, moving it while it was broken down)."""
    over = {"energy.charging": "opportunistic"}
    model = RMFSModel(policy="queue_aware", seed=6, n_robots=40, n_tasks=120, **over)
    env = model.env

    def check(m: RMFSModel) -> None:
        assert all(env._parked_by.get(c) == i for i, c in env._park_of.items())
        assert all(env._park_of.get(i) == c for c, i in env._parked_by.items())
        for r in m.robots:
            if r.state is RobotState.FAULT or env.planner.busy[r.idx]:
                assert r.idx not in env._park_of

    summary = _run_watching(model, check)
    assert summary["complete"]


@pytest.mark.parametrize(
    "over",
    [
        # a threshold of 0: robots never fall below it, and no task fits a battery of 1 %
        {"n_tasks": 20, "energy.threshold_pct": 0, "energy.initial_min_pct": 1, "energy.initial_max_pct": 1},
        # every task needs more than the 35 % the robots start with, well above their threshold
        {
            "n_robots": 3,
            "n_tasks": 5,
            "block_rows": 1,
            "block_cols": 30,
            "energy.move_pct": 0.2,
            "energy.move_loaded_pct": 0.3,
            "energy.lift_pct": 1.0,
            "energy.initial_min_pct": 35,
            "energy.initial_max_pct": 35,
            "energy.threshold_pct": 10,
        },
    ],
)
def test_robots_no_task_fits_go_to_charge_instead_of_idling_for_ever(over: dict) -> None:
    s = RMFSModel(policy="greedy", seed=0, **over).run()
    assert s["complete"], s["incomplete_reason"]
    assert s["charging_events"] > 0
