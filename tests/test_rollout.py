"""The rollout planner (``policies/rollout.py``): never worse than its base, and a policy like the others."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from policies.base import make_policy, registered_policies
from policies.rollout import RolloutPolicy
from rmfs_agents.decision import Decision
from rmfs_agents.model import RMFSModel

TINY = {"n_robots": 3, "n_tasks": 14, "block_rows": 2, "block_cols": 3, "n_stations": 2}

#: Small scenarios of several kinds; the planner must keep every invariant on each.
CASES = [
    (1, {**TINY}),
    (2, {**TINY, "n_robots": 4, "n_tasks": 20}),
    (3, {**TINY, "faults.robot_rate_per_h": 20.0, "faults.robot_repair_s": 60.0}),
    (4, {**TINY, "orders.arrival": "poisson", "orders.arrival_rate_per_h": 300.0}),
    (
        5,
        {
            **TINY,
            "energy.initial_min_pct": 16.0,
            "energy.initial_max_pct": 25.0,
            "energy.move_pct": 0.1,
            "energy.move_loaded_pct": 0.15,
        },
    ),
]


def _run(policy, seed: int, overrides: dict) -> tuple[dict, RMFSModel]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # few chargers for the drained fleet, by design
        model = RMFSModel(policy=policy, seed=seed, **overrides)
    return model.run(), model


@pytest.mark.parametrize(("seed", "overrides"), CASES)
def test_rollout_is_never_worse_than_its_base_on_the_energy_neutral_makespan(seed, overrides) -> None:
    base, _ = _run("queue_aware", seed, overrides)
    plan, model = _run("rollout", seed, overrides)
    assert base["complete"] and plan["complete"]
    assert model.violations == []
    # the cost improvement property of rollout with an exact copy of the model (module docstring)
    assert plan["energy_neutral_makespan_s"] <= base["energy_neutral_makespan_s"] + 1e-6
    assert model.policy.epochs == plan["decision_epochs"] > 0
    assert model.policy.simulated > 0
    assert plan["decision_ms_per_epoch"] > base["decision_ms_per_epoch"]  # its time is reported


def test_rollout_finds_something_its_base_misses_on_some_seed() -> None:
    gains = []
    for seed in range(4):
        base, _ = _run("queue_aware", seed, {**TINY, "n_robots": 4, "n_tasks": 24})
        plan, _ = _run("rollout", seed, {**TINY, "n_robots": 4, "n_tasks": 24})
        gains.append(base["energy_neutral_makespan_s"] - plan["energy_neutral_makespan_s"])
    assert min(gains) >= -1e-6
    assert max(gains) > 0, gains  # a planner that never deviates would measure no headroom at all


def test_with_no_alternatives_rollout_is_its_base() -> None:
    base, _ = _run("queue_aware", 7, TINY)
    same, _ = _run(RolloutPolicy(alternatives=0), 7, TINY)
    assert same["makespan_s"] == base["makespan_s"]
    assert same["energy_neutral_makespan_s"] == base["energy_neutral_makespan_s"]


def test_a_horizon_gives_a_complete_cycle_that_keeps_the_invariants() -> None:
    plan, model = _run(RolloutPolicy(horizon_s=120.0), 2, {**TINY, "n_robots": 4, "n_tasks": 20})
    assert plan["complete"] and model.violations == []


def test_candidates_start_with_the_base_and_deviate_one_robot_at_a_time(first_epoch) -> None:
    layout = {"block_rows": 3, "block_cols": 4, "n_stations": 3}
    model = RMFSModel(policy="queue_aware", seed=3, n_robots=4, n_tasks=30, **layout)
    first_epoch(model)
    ctx = model.picking.pending
    planner = RolloutPolicy(alternatives=2, max_candidates=6)
    base = planner.base.decide(ctx)
    cands = planner.candidates(ctx, base)
    assert cands[0] == [(int(i), int(k)) for i, k in base.accepts]
    assert 1 < len(cands) <= 6
    base_pairs = dict(cands[0])
    for cand in cands[1:]:
        robots = [i for i, _ in cand]
        tasks = [k for _, k in cand]
        assert len(set(robots)) == len(robots) and len(set(tasks)) == len(tasks)  # Eq. 2-3
        assert all(ctx.feasible[i, k] for i, k in cand)
        moved = [i for i, k in cand if base_pairs.get(i) != k]
        assert len(moved) == 1  # one robot deviates, the others keep theirs or give way
    model.close()


def test_rollout_answers_a_plain_decision_without_a_model() -> None:
    planner = make_policy("rollout")
    ctx_free = type("Ctx", (), {"n_tasks": 2})()  # look_ahead unset: outside a model the planner is its base
    planner.look_ahead = None
    planner.base = type(
        "Fixed", (), {"decide": staticmethod(lambda ctx: Decision([(0, 0)], scores=np.zeros((1, 1))))}
    )()
    planner.candidates = lambda ctx, base: [[(0, 0)], [(0, 1)]]
    assert planner.decide(ctx_free).accepts == [(0, 0)]


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"alternatives": -1}, "alternatives"),
        ({"alternatives": True}, "alternatives"),
        ({"max_candidates": 0}, "max_candidates"),
        ({"horizon_s": 0}, "horizon_s"),
        ({"horizon_s": "60"}, "horizon_s"),
        ({"base": "rollout"}, "base"),
    ],
)
def test_bad_settings_are_refused_by_name(kwargs, field) -> None:
    with pytest.raises(ValueError, match=field):
        RolloutPolicy(**kwargs)


def test_rollout_is_listed_but_left_out_of_the_stress_draws() -> None:
    assert "rollout" in registered_policies()
    assert "rollout" not in registered_policies(planners=False)
