"""Acceptance tests of the motion layer, checked from outside the model.

An *external observer* (:func:`run_observed`) steps a model tick by tick and reads every robot's cell and
battery after each tick, trusting none of the model's own bookkeeping. It demands:

* one robot per cell everywhere (picking stations, chargers and queue lanes included);
* no two robots swap cells between consecutive ticks (they would pass through each other);
* no robot moves more than one cell per tick (Manhattan distance of consecutive positions <= 1);
* every battery within [0, 100] %.

On top of that every run must complete: the cycle is complete, no invariant violation and no livelock is
reported, and every order line is done. The scenarios: random ones by ``hypothesis`` (1-80 robots, 1-12
stations, 2-12 x 2-14 block grids, up to 0.3 robots per free cell, every registered policy, faults on and
off; 12 per policy and fault mode, ``RMFS_TRAFFIC_EXAMPLES=N`` for more, and
``benchmarks/stress_traffic.py`` watches 1,000), the scenarios of the traffic issue as regression tests
(each within 3x its makespan lower bound), a constant robot-fault rate over a long run, and determinism of
the whole position trace.

Shrinking of failing ``hypothesis`` examples is off by default, so that a broken planner fails within the
CI budget; set ``RMFS_TRAFFIC_SHRINK=1`` to get a minimal failing scenario.
"""

from __future__ import annotations

import hashlib
import math
import os
import zlib
from collections import Counter
from typing import Any

import pytest
from hypothesis import HealthCheck, Phase, assume, given, seed, settings
from hypothesis import strategies as st

from policies.base import registered_policies
from rmfs_agents.bus import Message, Topic
from rmfs_agents.config import ConfigError, build_config
from rmfs_agents.model import RMFSModel
from rmfs_agents.warehouse.layout import LayoutError
from rmfs_agents.warehouse.layout_generator import build_layout
from rmfs_agents.warehouse.physics_check import physics_breaches

#: Safety limits: a broken planner fails fast instead of hanging the suite.
MAX_TICKS = 20_000
SAFETY: dict[str, Any] = {"max_ticks": MAX_TICKS, "traffic.stall_s": 3000}

#: Errors of a scenario whose layout cannot be built (the model reports them as ``ConfigError``).
LAYOUT_ERRORS = (ConfigError, LayoutError)

POLICIES = registered_policies(planners=False)
MAX_DENSITY = 0.3  # robots per free cell
MAX_INVALID_SHARE = 0.1  # of generated scenarios whose layout cannot be built

_PHASES = (
    tuple(Phase) if os.environ.get("RMFS_TRAFFIC_SHRINK") else (Phase.explicit, Phase.reuse, Phase.generate)
)
#: Random warehouses per (policy, fault mode); RMFS_TRAFFIC_EXAMPLES=100 for a longer hunt.
PROPERTY_SETTINGS = settings(
    max_examples=int(os.environ.get("RMFS_TRAFFIC_EXAMPLES", "12")),
    deadline=None,
    derandomize=True,
    database=None,
    phases=_PHASES,
    suppress_health_check=[HealthCheck.too_slow],
)


# ------------------------------------------------------------------------------------------ the observer
def _robot_cells(model: RMFSModel) -> list[int]:
    return [int(r.c) for r in model.robots]


def _where(model: RMFSModel, c: int) -> str:
    layout = model.layout
    kind = "station" if c in layout.station_cells else "charger" if c in layout.charger_cells else "cell"
    return f"{kind} {c} {layout.xy(c)}"


def _check_tick(model: RMFSModel, tick: int, prev: list[int] | None, cur: list[int]) -> None:
    """Every breach of the tick, in one message naming the tick, the robots and the cells."""
    robots = model.robots
    problems: list[str] = []
    batteries = [r.battery for r in robots]
    for kind, rows, cells in physics_breaches(prev, cur, batteries, model.layout.width):
        ids = [robots[i].unique_id for i in rows]
        where = [_where(model, c) for c in cells]
        if kind == "shared_cell":
            problems.append(f"robots {', '.join(map(str, ids))} share {where[0]}")
        elif kind == "jump":
            problems.append(f"robot {ids[0]} jumped from {where[0]} to {where[1]}")
        elif kind == "swap":
            problems.append(f"robots {ids[0]} and {ids[1]} swapped {where[0]} and {where[1]}")
        else:
            problems.append(f"robot {ids[0]} battery {batteries[rows[0]]!r} % outside [0, 100] at {where[0]}")
    if problems:
        shown = "; ".join(problems[:10]) + (f"; ... ({len(problems)} in all)" if len(problems) > 10 else "")
        raise AssertionError(f"tick {tick}: {shown}")


def run_observed(
    model: RMFSModel, max_ticks: int | None = None, trace: list[tuple[int, ...]] | None = None
) -> dict[str, Any]:
    """Step ``model`` while it runs (at most ``max_ticks``), checking the physics from outside after every
    tick.

    Args:
        model: A fresh model.
        max_ticks: Tick limit (default ``model.config.max_ticks``).
        trace: If given, every tick's robot cells (the start included) are appended to it.

    Returns:
        ``model.summary()`` at the end.

    Raises:
        AssertionError: two robots in one cell, a swap, a jump, or a battery outside [0, 100].
    """
    limit = max_ticks if max_ticks is not None else model.config.max_ticks
    prev = _robot_cells(model)
    _check_tick(model, model.steps, None, prev)
    if trace is not None:
        trace.append(tuple(prev))
    while model.running and model.steps < limit:
        model.step()
        cur = _robot_cells(model)
        _check_tick(model, model.steps, prev, cur)
        if trace is not None:
            trace.append(tuple(cur))
        prev = cur
    return model.summary()


def assert_complete(summary: dict[str, Any], params: dict[str, Any]) -> None:
    """The run finished its cycle cleanly: complete, no violation, no livelock, every order line done."""
    brief = {
        k: summary.get(k)
        for k in (
            "complete",
            "ticks",
            "open_tasks",
            "open_orders",
            "invariant_violations",
            "livelocks",
            "deadlocks",
            "makespan_s",
            "lower_bound_s",
        )
    }
    where = f"scenario {params}: {brief}"
    assert summary["complete"] is True, f"cycle not complete, {where}"
    assert summary["invariant_violations"] == 0, f"invariant violations, {where}"
    assert summary.get("livelocks", 0) == 0, f"livelocks, {where}"
    assert summary["open_orders"] == 0, f"open orders, {where}"


def _run(params: dict[str, Any]) -> dict[str, Any]:
    model = RMFSModel(**params, **SAFETY)
    try:
        return run_observed(model, MAX_TICKS)
    finally:
        model.close()


# --------------------------------------------------------------------------------- the observer itself
def test_observer_flags_two_robots_in_one_cell() -> None:
    model = RMFSModel(policy="greedy", seed=0, n_tasks=10)
    try:
        model.robots[1].c = model.robots[0].c
        with pytest.raises(AssertionError, match=r"tick 0: robots \d+, \d+ share"):
            run_observed(model, 1)
    finally:
        model.close()


def test_observer_flags_a_jump_a_swap_and_a_bad_battery() -> None:
    model = RMFSModel(policy="greedy", seed=0, n_tasks=10)
    try:
        prev = _robot_cells(model)
        x, _ = model.layout.xy(prev[0])
        jumped = list(prev)
        jumped[0] = prev[0] + 2 if x + 2 < model.layout.width else prev[0] - 2
        with pytest.raises(AssertionError, match=r"tick 5: robot \d+ jumped"):
            _check_tick(model, 5, prev, jumped)
        swapped = list(prev)
        swapped[0], swapped[1] = prev[1], prev[0]
        with pytest.raises(AssertionError, match=r"tick 6: .*swapped"):
            _check_tick(model, 6, prev, swapped)
        robot = model.robots[0]
        for bad in (100.5, -0.1, float("nan")):
            robot.battery = bad
            with pytest.raises(AssertionError, match=rf"tick 7: robot {robot.unique_id} battery .* outside"):
                _check_tick(model, 7, prev, prev)
    finally:
        model.close()


# ------------------------------------------------------------------------------- random scenarios
def _width(block_cols: int) -> int:
    """Width of the generated layout: margin_left + blocks (2 wide) + aisles + margin_right."""
    return 1 + block_cols * 2 + (block_cols - 1) + 4


def _height(block_rows: int) -> int:
    """Height of the generated layout: margin_bottom + blocks (4 deep) + aisles + margin_top."""
    return 1 + block_rows * 4 + (block_rows - 1) + 3


@st.composite
def scenario_params(draw: st.DrawFn, policy: str, faults: bool) -> tuple[dict[str, Any], float]:
    """A random warehouse, order set and fault plan, and the density (robots per free cell) to fill it to.

    The density is drawn first and the grid kept small enough for at most 80 robots to reach it, so that
    dense scenarios (where traffic is hard) are as common as sparse ones.
    """
    density = draw(st.integers(1, round(1000 * MAX_DENSITY))) / 1000
    max_rows = max(r for r in range(2, 13) if r == 2 or density * _width(2) * _height(r) <= 80)
    rows = draw(st.integers(2, max_rows))
    max_cols = max(c for c in range(2, 15) if c == 2 or density * _width(c) * _height(rows) <= 80)
    cols = draw(st.integers(2, max_cols))
    # Stations sit 4 cells apart on the top row from x = 2 up to width - 5.
    fit = max(1, (_width(cols) - 3) // 4)
    n_stations = draw(st.integers(1, min(12, fit)))
    n_chargers = draw(st.integers(1, 3))
    params: dict[str, Any] = {
        "policy": policy,
        "seed": draw(st.integers(0, 2**16)),
        "block_rows": rows,
        "block_cols": cols,
        "n_stations": n_stations,
        "n_chargers": n_chargers,
        "n_tasks": draw(st.integers(5, 30)),
    }
    if faults:
        params["faults.robot_rate_per_h"] = 2.0
        params["faults.robot_repair_s"] = 60.0
        if draw(st.booleans()):
            charger = draw(st.integers(0, n_chargers - 1))
            params["faults.charger_outages"] = [{"charger": charger, "start_s": 100, "duration_s": 300}]
        if draw(st.booleans()):
            station = draw(st.integers(0, n_stations - 1))
            params["faults.station_closures"] = [{"station": station, "start_s": 200, "duration_s": 400}]
        if draw(st.booleans()):
            params["faults.order_bursts"] = [{"start_s": 300, "n_lines": 10}]
    return params, density


def free_cells(params: dict[str, Any]) -> int:
    """Cells a robot may drive on in the scenario's layout (raises a layout error if it cannot be built)."""
    keys = ("block_rows", "block_cols", "n_stations", "n_chargers")
    layout = build_layout(build_config(n_robots=1, **{k: params[k] for k in keys}))
    return int(layout.through_unloaded.sum())


@pytest.mark.parametrize("faults", [False, True], ids=["faults_off", "faults_on"])
@pytest.mark.parametrize("policy", POLICIES)
def test_random_scenarios_complete_under_observation(policy: str, faults: bool) -> None:
    counts: Counter[str] = Counter()

    @seed(zlib.crc32(f"{policy}/{faults}".encode()))  # each policy and fault mode its own scenarios
    @PROPERTY_SETTINGS
    @given(scenario=scenario_params(policy, faults))
    def check(scenario: tuple[dict[str, Any], float]) -> None:
        params, density = scenario
        try:
            free = free_cells(params)
        except LAYOUT_ERRORS:
            counts["invalid"] += 1
            assume(False)
        counts["valid"] += 1
        params = {**params, "n_robots": max(1, min(80, round(density * free)))}
        assert_complete(_run(params), params)

    check()
    total = counts["valid"] + counts["invalid"]
    assert counts["valid"] > 0
    assert counts["invalid"] <= MAX_INVALID_SHARE * total, (
        f"{counts['invalid']} of {total} layouts could not be built"
    )


# ----------------------------------------------------------------------------- the traffic issue
REGRESSIONS = {
    "hungarian_40_robots_300_tasks": {"policy": "hungarian", "seed": 1, "n_robots": 40, "n_tasks": 300},
    "6x6_blocks_3_stations_40_robots": {
        "seed": 21,
        "n_robots": 40,
        "n_tasks": 200,
        "block_rows": 6,
        "block_cols": 6,
        "n_stations": 3,
    },
    "one_station": {"seed": 4, "n_stations": 1},
    "market_livelock_16152s": {"policy": "market", "seed": 101, "n_tasks": 60},  # ~700 s is normal
}


@pytest.mark.parametrize("params", list(REGRESSIONS.values()), ids=list(REGRESSIONS))
def test_traffic_issue_scenarios(params: dict[str, Any]) -> None:
    summary = _run(params)
    assert_complete(summary, params)
    bound = summary["lower_bound_s"]
    assert bound > 0, f"no lower bound for {params}"
    assert summary["makespan_s"] <= 3 * bound, (
        f"makespan {summary['makespan_s']:.0f} s is {summary['makespan_s'] / bound:.1f}x the lower bound "
        f"{bound:.0f} s, scenario {params}"
    )


# ------------------------------------------------------------------------------------ fault rate
def test_robot_faults_arrive_at_a_constant_rate() -> None:
    rate, n_robots, repair_s, hours = 20.0, 30, 5.0, 3
    model = RMFSModel(
        policy="greedy",
        seed=3,
        n_robots=n_robots,
        n_tasks=3000,
        arrival="poisson",
        arrival_rate_per_h=300.0,
        max_ticks=hours * 3600 + 10,
        **{"faults.robot_rate_per_h": rate, "faults.robot_repair_s": repair_s},
    )
    per_hour: Counter[int] = Counter()
    tick_s = model.config.tick_s

    def count(msg: Message) -> None:
        per_hour[int(msg.step * tick_s // 3600)] += 1

    model.bus.subscribe(Topic.ROBOT_FAULT, count)
    ticks = math.ceil(hours * 3600 / tick_s) + 1
    try:
        while model.running and model.steps < ticks:
            model.step()
        assert model.steps >= ticks, f"the run ended at tick {model.steps}, before {hours} h"
    finally:
        model.close()
    # rate faults per robot-hour; the short repair (5 s in 180 s between faults) keeps downtime within noise.
    expected = rate * n_robots
    sigma = math.sqrt(expected)
    first, last = per_hour[0], per_hour[hours - 1]
    counts = [per_hour[h] for h in range(hours)]
    assert last >= 0.5 * first, f"faults per hour fell from {first} to {last} (hourly counts {counts})"
    for h, n in ((0, first), (hours - 1, last)):
        assert abs(n - expected) <= 3 * sigma, (
            f"hour {h + 1}: {n} faults, expected {expected:.0f} +- {3 * sigma:.0f} (hourly counts {counts})"
        )


# ----------------------------------------------------------------------------------- determinism
def test_same_seed_same_position_trace() -> None:
    params = {
        "policy": "random",
        "seed": 11,
        "n_robots": 30,
        "n_tasks": 30,
        "block_rows": 2,
        "block_cols": 3,
        "n_stations": 2,
        "faults.robot_rate_per_h": 2.0,
        "faults.robot_repair_s": 60.0,
    }
    digests, summaries = [], []
    for _ in range(2):
        trace: list[tuple[int, ...]] = []
        model = RMFSModel(**params, **SAFETY)
        try:
            summaries.append(run_observed(model, MAX_TICKS, trace))
        finally:
            model.close()
        assert len(trace) > 1 and len(set(trace)) > 1, "nobody moved"
        digests.append(hashlib.sha256(repr(trace).encode()).hexdigest())
    assert digests[0] == digests[1], "same seed, different position traces"
    assert summaries[0]["makespan_s"] == summaries[1]["makespan_s"]


def test_a_capped_push_chain_still_moves_validly(monkeypatch: pytest.MonkeyPatch) -> None:
    """PIBT's recursion guard: with no pushes allowed at all, every joint move is still valid (checked from
    outside every tick) and robots still deliver; a capped chain waits instead of recursing."""
    from rmfs_agents.warehouse import traffic

    monkeypatch.setenv("RMFS_PIBT", "python")  # the pure-Python planner's guard (pibt.c: the same constant)
    monkeypatch.setattr(traffic, "MAX_PUSH_DEPTH", 0)
    calls = {"deep": 0}
    original = traffic.TrafficPlanner._pibt

    def counting(self, i, pushed, depth=0):  # noqa: ANN001
        calls["deep"] = max(calls["deep"], depth)
        return original(self, i, pushed, depth)

    monkeypatch.setattr(traffic.TrafficPlanner, "_pibt", counting)
    model = RMFSModel(policy="greedy", seed=4, n_robots=30, n_tasks=60)
    summary = run_observed(model, max_ticks=600)
    assert calls["deep"] == 1  # a push was attempted and stopped at the cap
    assert summary["invariant_violations"] == 0
    assert summary["completed_tasks"] > 0
