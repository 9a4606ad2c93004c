"""Copies of a running model (``RMFSModel.snapshot``): each continues exactly as the model does."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from scenario_gen2 import draw, hand_drawn  # noqa: E402

from policies.base import make_policy  # noqa: E402
from rmfs_agents.bus import Topic  # noqa: E402
from rmfs_agents.config import ConfigError  # noqa: E402
from rmfs_agents.model import RMFSModel  # noqa: E402

SMALL = {"n_robots": 5, "n_tasks": 40, "block_rows": 3, "block_cols": 4, "n_stations": 3}

#: Scenarios of every kind a planner meets: faults, Poisson orders, low batteries, charger queues.
CASES = {
    "small": {**SMALL},
    "faults": {
        **SMALL,
        "faults.robot_rate_per_h": 20.0,
        "faults.robot_repair_s": 120.0,
        "faults.charger_outages": [{"charger": 0, "start_s": 100.0, "duration_s": 300.0}],
    },
    "poisson": {**SMALL, "orders.arrival": "poisson", "orders.arrival_rate_per_h": 400.0},
    "low_battery": {
        **SMALL,
        "energy.initial_min_pct": 16.0,
        "energy.initial_max_pct": 30.0,
        "energy.move_pct": 0.1,
        "energy.move_loaded_pct": 0.15,
        "n_chargers": 1,
    },
}


def _trace(model: RMFSModel) -> list[tuple]:
    """Every robot's cell, state and battery after every tick to the end, then the KPIs that matter."""
    out = []
    while model.running:
        model.step()
        out.append(tuple((r.c, int(r.state), round(r.battery, 9)) for r in model.robots))
    s = model.summary()
    out.append((s["complete"], s["makespan_s"], s["energy_neutral_makespan_s"], s["completed_tasks"]))
    return out


def _paused(model: RMFSModel, epoch: int) -> None:
    """Step ``model`` into its ``epoch``-th decision epoch and leave it paused there (``picking.pending``).

    The earlier epochs are answered by the model's own policy; the pause is the external-policy one.
    """
    policy = model.picking.policy
    hold = type("Hold", (), {"name": "hold", "external": True, "learning": False})()
    model.picking.policy = hold
    for _ in range(epoch - 1):
        while model.picking.pending is None:
            model.step()
        model.resume(policy.decide(model.picking.pending))
    while model.picking.pending is None:
        model.step()
    model.picking.policy = policy


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("at_tick", [1, 150, 600])
def test_a_copy_continues_exactly_like_the_model(case: str, at_tick: int) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # one charger for the low-battery fleet, by design
        model = RMFSModel(policy="queue_aware", seed=11, **CASES[case])
    for _ in range(at_tick):
        if model.running:
            model.step()
    copy_a = model.snapshot(model.policy).restore()
    copy_b = model.snapshot(model.policy).restore()
    expected = _trace(model)
    assert expected[-1][0], f"{case}: the cycle should complete"
    assert _trace(copy_a) == expected
    assert _trace(copy_b) == expected


def test_copies_paused_at_an_epoch_answer_it_and_go_on_under_the_given_policy() -> None:
    model = RMFSModel(policy="queue_aware", seed=5, **SMALL)
    _paused(model, 3)
    ctx = model.picking.pending
    assert ctx is not None
    snap = model.snapshot(make_policy("greedy"))
    sim = snap.restore()
    assert sim.picking.pending is not None and sim.picking.pending is not ctx
    assert sim.picking.policy.name == "greedy" and sim.policy is sim.picking.policy
    sim.resume(model.policy.decide(sim.picking.pending))
    twin = snap.restore()
    twin.resume(model.policy.decide(twin.picking.pending))
    assert _trace(sim) == _trace(twin)
    assert model.picking.pending is ctx  # the model itself is untouched by its copies
    assert model.steps == ctx.step


def test_taking_snapshots_changes_nothing_in_the_model() -> None:
    plain = _trace(RMFSModel(policy="queue_aware", seed=8, **CASES["faults"]))
    model = RMFSModel(policy="queue_aware", seed=8, **CASES["faults"])
    watched = []
    while model.running:
        model.step()
        if model.steps % 97 == 0:
            model.snapshot(model.policy).restore().step()  # a copy that moves on its own
        watched.append(tuple((r.c, int(r.state), round(r.battery, 9)) for r in model.robots))
    s = model.summary()
    watched.append((s["complete"], s["makespan_s"], s["energy_neutral_makespan_s"], s["completed_tasks"]))
    assert watched == plain


def test_copies_share_the_layout_and_config_but_not_the_fleet() -> None:
    model = RMFSModel(policy="queue_aware", seed=2, **SMALL)
    for _ in range(50):
        model.step()
    sim = model.snapshot(model.policy).restore()
    assert sim.layout is model.layout and sim.config is model.config
    assert sim.robots[0] is not model.robots[0] and sim.info is not model.info
    assert sim.rng is not model.rng and sim.bus is not model.bus
    assert len(sim.bus) == 0 and len(sim.decisions) == 0  # inspection histories start empty
    sim.step()
    assert model.steps == 50 and sim.steps == 51


def test_a_closure_over_mutable_state_is_refused_by_name() -> None:
    model = RMFSModel(policy="queue_aware", seed=2, **SMALL)
    seen: list = []

    def remember(msg):  # noqa: ANN001, ANN202 - a closure over a list: a copy would write into this one
        seen.append(msg)

    model.bus.subscribe(Topic.TASK_ASSIGNED, remember)
    with pytest.raises(TypeError, match="remember"):
        model.snapshot(model.policy)


def _accepted_draw(k: int) -> RMFSModel:
    """The first scenario of the second generator's stream ``k`` that the validator accepts."""
    rng = np.random.default_rng(4200 + k)
    for _ in range(30):
        overrides = hand_drawn(rng, "bottleneck") if k == 5 else draw(rng, ["queue_aware", "greedy"])
        try:
            return RMFSModel(**{**overrides, "max_ticks": 1500})
        except ConfigError:
            continue  # refusals are the subject of test_second_generator
    raise AssertionError(f"stream {k}: 30 draws in a row refused")


@pytest.mark.parametrize("k", range(6))
def test_copies_of_second_generator_scenarios_continue_exactly(k: int) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # too few chargers are warned about, by design
        model = _accepted_draw(k)
        for _ in range(40):
            if model.running:
                model.step()
        sim = model.snapshot(model.policy).restore()
        assert _trace(sim) == _trace(model)
