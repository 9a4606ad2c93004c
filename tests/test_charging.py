"""Charging rules (threshold, opportunistic) and the lower bound's energy and empty-travel terms."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import rmfs_agents.measures.bound as bound
from rmfs_agents.bus import Topic
from rmfs_agents.config import ConfigError, build_config
from rmfs_agents.entities import RobotState
from rmfs_agents.model import RMFSModel, makespan_lower_bound

LAYOUT = {"layout.block_rows": 2, "layout.block_cols": 3, "stations.n_stations": 2}
#: Low batteries and a long cycle: every robot must charge at least once.
LOW = {
    **LAYOUT,
    "fleet.n_robots": 4,
    "orders.n_tasks": 90,
    "energy.initial_min_pct": 16,
    "energy.initial_max_pct": 22,
    "energy.move_pct": 0.05,
    "energy.move_loaded_pct": 0.08,
    "energy.charge_pct_per_s": 0.5,
}
#: Orders trickle in: robots idle between tasks, so opportunistic charging has time to act.
TRICKLE = {
    **LAYOUT,
    "fleet.n_robots": 4,
    "orders.n_tasks": 40,
    "orders.arrival": "poisson",
    "orders.arrival_rate_per_h": 60,
    "energy.initial_min_pct": 20,
    "energy.initial_max_pct": 50,
}


def _run(over: dict, policy: str, seed: int) -> RMFSModel:
    m = RMFSModel(build_config(None, **over), policy=policy, seed=seed)
    m.run()
    return m


def _by_choice(m: RMFSModel) -> list:
    return [msg for msg in m.bus.history(topic=Topic.BATTERY_LOW) if msg.payload.get("by_choice")]


def test_opportunistic_resume_level_is_validated_with_field_and_value() -> None:
    with pytest.raises(ConfigError, match=r"opportunistic_resume_pct \(10"):
        build_config(None, **{"energy.charging": "opportunistic", "energy.opportunistic_resume_pct": 10})
    with pytest.raises(ConfigError, match="charging"):
        build_config(None, **{"energy.charging": "sometimes"})


@pytest.mark.parametrize("seed", range(3))
def test_opportunistic_robots_charge_when_idle_and_everything_still_gets_done(seed: int) -> None:
    over = {**TRICKLE, "energy.charging": "opportunistic"}
    m = _run(over, "queue_aware", seed)
    s = m.summary()
    assert s["complete"] and s["invariant_violations"] == 0
    assert s["min_battery_pct"] >= 0
    chosen = _by_choice(m)
    assert chosen, "robots idle for long below the level should have charged by choice"
    e = m.config.energy
    for msg in chosen:  # charged by choice only below the level and above the threshold
        assert e.threshold_pct <= msg.payload["battery"] < e.opportunistic_below_pct
    # the threshold rule never charges by choice on the same scenario and seed
    assert not _by_choice(_run({**TRICKLE, "energy.charging": "threshold"}, "queue_aware", seed))


def test_opportunistic_is_deterministic() -> None:
    over = {**TRICKLE, "energy.charging": "opportunistic"}
    a, b = _run(over, "greedy", 4).summary(), _run(over, "greedy", 4).summary()
    for key in ("makespan_s", "charging_events", "distance_cells", "energy_used_pct"):
        assert a[key] == b[key]


def test_a_robot_charging_by_choice_never_takes_a_busy_bay() -> None:
    """When a robot decides to charge, its charger had nobody charging, queued or driving to it."""
    over = {**TRICKLE, "energy.charging": "opportunistic", "fleet.n_robots": 6, "energy.n_chargers": 1}
    m = RMFSModel(build_config(None, **over), policy="greedy", seed=1)
    seen = 0
    while m.running:
        before = {r.idx: (r.state, r.charger) for r in m.robots}
        busy = {j for j, ch in enumerate(m.chargers) if ch.charging is not None or ch.queue}
        bound_to = {r.charger for r in m.robots if r.charger >= 0}
        m.step()
        for r in m.robots:
            state, charger = before[r.idx]
            if state is RobotState.IDLE and r.by_choice and r.charger >= 0 and charger < 0:
                assert r.charger not in busy | bound_to
                seen += 1
    assert seen > 0


@pytest.mark.parametrize(
    ("mode", "policy"),
    [("threshold", "greedy"), ("threshold", "queue_aware"), ("opportunistic", "queue_aware")],
)
def test_energy_term_is_valid_and_tighter_when_robots_must_charge(mode: str, policy: str) -> None:
    for seed in range(2):
        m = _run({**LOW, "energy.charging": mode}, policy, seed)
        s = m.summary()
        assert s["complete"] and s["charging_events"] >= len(m.robots)
        b = makespan_lower_bound(m)
        assert b["bound"] <= s["makespan_s"] + 1e-9
        assert b["charging_s"] > 0
        without = bound.bound_from_tasks(m.layout, m.config, *bound.task_arrays(m))
        assert without["charging_s"] == 0
        assert b["robot_work_s"] > without["robot_work_s"]


def test_the_threshold_rule_charges_at_least_as_long_as_opportunistic_in_the_bound() -> None:
    m = _run(LOW, "greedy", 0)
    arrays, batt = bound.task_arrays(m), bound.start_batteries(m)
    thr = bound.bound_from_tasks(m.layout, m.config, *arrays, robot_battery=batt)
    cfg = build_config(m.config, **{"energy.charging": "opportunistic"})
    opp = bound.bound_from_tasks(m.layout, cfg, *arrays, robot_battery=batt)
    assert thr["charging_s"] >= opp["charging_s"] > 0


def test_full_batteries_and_a_short_cycle_need_no_charging_term() -> None:
    m = _run(
        {**LAYOUT, "fleet.n_robots": 3, "orders.n_tasks": 20, "energy.initial_min_pct": 100}, "greedy", 0
    )
    b = makespan_lower_bound(m)
    assert b["charging_s"] == 0


def test_empty_travel_assignment_matches_brute_force() -> None:
    rng = np.random.default_rng(7)
    for _ in range(20):
        n_u, n_r = int(rng.integers(2, 5)), int(rng.integers(1, 3))
        between = rng.integers(1, 20, (n_u, n_u)).astype(float)
        np.fill_diagonal(between, np.inf)
        reach = rng.integers(1, 30, (n_r, n_u)).astype(float)
        first = rng.integers(0, 10, n_u).astype(float)
        preds = [("s", v) for v in range(n_u)] + [("r", r) for r in range(n_r)]
        best = np.inf
        for choice in itertools.permutations(preds, n_u):  # shelf u is preceded by choice[u]
            cost = 0.0
            for u, (kind, v) in enumerate(choice):
                cost += between[v, u] if kind == "s" else max(first[u], reach[v, u])
            best = min(best, cost)
        assert bound._empty_travel(between, reach, first) == pytest.approx(best)


def test_assignment_is_at_least_the_nearest_predecessor_relaxation(monkeypatch) -> None:
    m = RMFSModel(
        build_config(None, **{**LAYOUT, "fleet.n_robots": 3, "orders.n_tasks": 30}), policy="greedy", seed=2
    )
    m.step()
    arrays = bound.task_arrays(m)
    tight = bound.bound_from_tasks(m.layout, m.config, *arrays)
    monkeypatch.setattr(bound, "MAX_ASSIGNMENT_CELLS", 0)
    loose = bound.bound_from_tasks(m.layout, m.config, *arrays)
    assert tight["empty_travel_s"] >= loose["empty_travel_s"]
    assert tight["robot_work_s"] >= loose["robot_work_s"]
    m.close()
