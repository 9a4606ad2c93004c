"""The compiled PIBT core against the pure-Python planner: the same moves, tick for tick.

Both planners are stepped inside whole models over random warehouses from the project's stress sampler and
from the second, independent generator, hand-drawn maps, dense fleets, low batteries and faults; every tick
the robots' cells, the planners' priorities and the robots that waited must be equal, and so must the KPIs.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from scenario_gen2 import draw, hand_drawn  # noqa: E402
from stress_traffic import draw_scenario  # noqa: E402

from policies.base import make_policy  # noqa: E402
from rmfs_agents.config import ConfigError, build_config  # noqa: E402
from rmfs_agents.model import RMFSModel  # noqa: E402
from rmfs_agents.warehouse import traffic_native  # noqa: E402
from rmfs_agents.warehouse.layout import LayoutError  # noqa: E402
from rmfs_agents.warehouse.layout_generator import build_layout  # noqa: E402
from rmfs_agents.warehouse.traffic import TrafficPlanner  # noqa: E402
from rmfs_agents.warehouse.traffic_native import NativeTrafficPlanner  # noqa: E402

TICKS = 700


def _model(monkeypatch: pytest.MonkeyPatch, native: bool, overrides: dict) -> RMFSModel | None:
    monkeypatch.setenv(traffic_native.ENV_VAR, "" if native else "python")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        try:
            model = RMFSModel(**{**overrides, "max_ticks": TICKS})
        except (ConfigError, LayoutError):
            return None
    kind = NativeTrafficPlanner if native else TrafficPlanner
    assert type(model.env.planner) is kind
    return model


def _tick_state(model: RMFSModel) -> tuple:
    p = model.env.planner
    return (
        [int(c) for c in p.pos],
        [float(x) for x in p.priority],
        list(p.waited),
        [int(g) for g in p.goal],
        model.picking.completed,
    )


def _side_by_side(monkeypatch: pytest.MonkeyPatch, overrides: dict) -> int:
    """Step a pure-Python and a compiled model of one scenario together; the ticks compared."""
    py = _model(monkeypatch, False, overrides)
    if py is None:
        return 0
    c = _model(monkeypatch, True, overrides)
    assert c is not None
    ticks = 0
    while py.running:
        py.step()
        c.step()
        ticks += 1
        assert _tick_state(c) == _tick_state(py), f"tick {ticks}"
    assert not c.running
    s_py, s_c = py.summary(), c.summary()
    for key in (
        "makespan_s",
        "completed_tasks",
        "invariant_violations",
        "waits",
        "livelocks",
        "energy_stops",
    ):
        assert s_c[key] == s_py[key], key
    py.close()
    c.close()
    return ticks


def test_the_paper_scenario_moves_the_same(monkeypatch: pytest.MonkeyPatch) -> None:
    assert traffic_native.native_available(), "scripts/setup.sh builds the compiled core (needs cc)"
    assert _side_by_side(monkeypatch, {"policy": "greedy", "seed": 3, "n_tasks": 60}) > 100


def _stress_draw(rng: np.random.Generator) -> dict:
    """A draw of the stress sampler with its own fleet size (its density of robots per free cell)."""
    overrides, density = draw_scenario(rng, ["greedy", "queue_aware", "market"])
    keys = ("block_rows", "block_cols", "n_stations", "n_chargers")
    try:
        free = int(
            build_layout(build_config(n_robots=1, **{k: overrides[k] for k in keys})).through_unloaded.sum()
        )
    except (ConfigError, LayoutError):
        return overrides
    return {**overrides, "n_robots": max(1, min(60, round(density * free)))}


def _gen2_draw(rng: np.random.Generator) -> dict:
    overrides = draw(rng, ["greedy", "queue_aware", "hungarian"])
    return {**overrides, "n_robots": min(int(overrides.get("n_robots", 10)), 60)}


@pytest.mark.parametrize("sampler", [_stress_draw, _gen2_draw], ids=["stress_sampler", "second_generator"])
@pytest.mark.parametrize("k", range(6))
def test_random_warehouses_move_the_same(monkeypatch: pytest.MonkeyPatch, sampler, k: int) -> None:  # noqa: ANN001
    """Draws the validator refuses are skipped over (the next draw of the same stream is taken)."""
    rng = np.random.default_rng(5000 + k)
    for _ in range(20):
        if _side_by_side(monkeypatch, sampler(rng)):
            return
    pytest.fail("20 draws in a row were refused")


@pytest.mark.parametrize("family", ["dead_end_station", "bottleneck"])
def test_hand_drawn_maps_move_the_same(monkeypatch: pytest.MonkeyPatch, family: str) -> None:
    for k in range(2):
        _side_by_side(monkeypatch, hand_drawn(np.random.default_rng(k), family, ["greedy"]))


def test_a_dense_fleet_with_faults_and_low_batteries_moves_the_same(monkeypatch: pytest.MonkeyPatch) -> None:
    overrides = {
        "policy": "queue_aware",
        "seed": 11,
        "n_robots": 60,
        "n_tasks": 150,
        "n_chargers": 1,
        "energy.initial_min_pct": 16,
        "energy.initial_max_pct": 30,
        "faults.robot_rate_per_h": 6,
        "faults.robot_repair_s": 60,
    }
    assert _side_by_side(monkeypatch, overrides) > 100


def test_a_snapshot_copy_of_a_compiled_planner_steps_on_its_own_state(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A copy gets its own arrays and its own C view of them; the original is untouched by it."""
    model = _model(monkeypatch, True, {"policy": "greedy", "seed": 2, "n_tasks": 40, "n_robots": 20})
    for _ in range(120):
        model.step()
    copy = model.snapshot(make_policy("greedy")).restore()
    before = _tick_state(model)
    for _ in range(80):
        copy.step()
    assert _tick_state(model) == before
    for _ in range(80):
        model.step()
    assert _tick_state(copy) == _tick_state(model)  # the same seed and state: the same 80 ticks
    assert copy.env.planner.pos is not model.env.planner.pos
    copy.close()
    model.close()


@pytest.mark.parametrize("seed", range(4))
def test_planners_alone_under_random_goals_in_a_crowd(seed: int) -> None:
    """The planners alone: 150 robots, random goals, loaded or not, in a warehouse that is full."""
    rng = np.random.default_rng(seed)
    layout = build_layout(build_config(n_robots=150, block_rows=6, block_cols=6, n_stations=4))
    floor = np.flatnonzero(layout.through_unloaded)
    start = [int(c) for c in rng.choice(floor, size=150, replace=False)]
    py, c = TrafficPlanner(layout, start), NativeTrafficPlanner(layout, start)
    for tick in range(400):
        for i in rng.choice(150, size=12, replace=False):  # new goals for some, a few hold still
            i = int(i)
            if rng.random() < 0.15:
                py.hold(i), c.hold(i)
            else:
                goal, loaded = int(rng.choice(floor)), bool(rng.random() < 0.4)
                py.set_goal(i, goal, loaded, parking=bool(rng.random() < 0.2))
                c.set_goal(i, goal, loaded, parking=py.parking[i])
        moved = py.step()
        assert c.step() == moved, f"tick {tick}"
        assert c.waited == py.waited and [int(x) for x in c.pos] == py.pos
        assert [float(x) for x in c.priority] == py.priority
    assert py.moves > 1000


def test_without_the_library_a_compiled_planner_steps_in_python(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where the library cannot be loaded any more (``RMFS_PIBT=python`` later): the same moves, in Python."""
    rng = np.random.default_rng(9)
    layout = build_layout(build_config(n_robots=40, block_rows=4, block_cols=4, n_stations=3))
    floor = np.flatnonzero(layout.through_unloaded)
    start = [int(c) for c in rng.choice(floor, size=40, replace=False)]
    py, c = TrafficPlanner(layout, start), NativeTrafficPlanner(layout, start)
    for k in range(40):
        goal = int(rng.choice(floor))
        py.set_goal(k, goal, False), c.set_goal(k, goal, False)
    for _ in range(30):
        assert c.step() == py.step()
    monkeypatch.setenv(traffic_native.ENV_VAR, "python")
    monkeypatch.setattr(traffic_native, "_LIB", {})
    for tick in range(60):
        moved = py.step()
        assert c.step() == moved, f"tick {tick}"
        assert c.waited == py.waited and [int(x) for x in c.pos] == py.pos
    assert all(type(x) is int for m in moved for x in m) and py.moves > 100


def test_the_c_core_uses_the_python_planners_constants() -> None:
    import re

    from rmfs_agents.warehouse import traffic
    from rmfs_agents.warehouse.distance_fields import INF

    source = traffic_native.SOURCE.read_text()
    defines = dict(re.findall(r"^#define (\w+) \(?(-?\d+)\)?", source, flags=re.M))
    assert int(defines["MAX_PUSH_DEPTH"]) == traffic.MAX_PUSH_DEPTH
    assert int(defines["INF_DIST"]) == INF
    assert int(defines["NOBODY"]) == traffic.NOBODY


def test_the_environment_variable_chooses_the_pure_python_planner(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(traffic_native.ENV_VAR, "python")
    assert not traffic_native.native_available()
    monkeypatch.setenv(traffic_native.ENV_VAR, "")
    assert traffic_native.native_available()
    assert traffic_native.build_library() is not None  # built once: found again, not rebuilt
