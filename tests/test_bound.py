"""The makespan lower bound: tick-exact where nothing can be saved, and never above any policy's makespan."""

from __future__ import annotations

import numpy as np
import pytest

from policies.base import registered_policies
from rmfs_agents.measures.bound import bound_reporter
from rmfs_agents.model import RMFSModel, makespan_lower_bound

LAYOUT = {"block_rows": 2, "block_cols": 3, "n_stations": 2}


@pytest.mark.parametrize("seed", range(4))
def test_single_task_bound_is_exact(seed):
    m = RMFSModel(policy="greedy", seed=seed, n_robots=1, n_tasks=1, **LAYOUT)
    s = m.run()
    b = makespan_lower_bound(m)
    assert b["bound"] == pytest.approx(s["makespan_s"])
    assert b["longest_task_s"] <= b["bound"]


def _scenarios(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield (
            int(rng.integers(1000)),
            {
                "n_robots": int(rng.integers(2, 7)),
                "n_tasks": int(rng.integers(10, 41)),
                "block_rows": int(rng.integers(2, 4)),
                "block_cols": int(rng.integers(3, 5)),
                "n_stations": int(rng.integers(1, 3)),
            },
        )


@pytest.mark.parametrize("policy", registered_policies())
def test_bound_below_makespan_for_every_policy(policy):
    checked = 0
    for seed, kw in _scenarios(6):
        m = RMFSModel(policy=policy, seed=seed, **kw)
        s = m.run()
        b = makespan_lower_bound(m)
        assert set(b) >= {"robot_work_s", "station_s", "longest_task_s", "shelf_s", "bound"}
        assert b["bound"] == max(b["robot_work_s"], b["station_s"], b["longest_task_s"], b["shelf_s"])
        if s["complete"]:
            assert b["bound"] <= s["makespan_s"] + 1e-9, (policy, seed, kw, b, s["makespan_s"])
            checked += 1
        m.close()
    assert checked >= 3


def test_bound_from_config_equals_bound_from_model():
    kw = {"n_robots": 3, "n_tasks": 25, **LAYOUT}
    m = RMFSModel(policy="hungarian", seed=3, **kw)
    m.run()
    from_model = makespan_lower_bound(m)
    from_config = makespan_lower_bound(None, seed=3, **kw)
    assert from_model == from_config
    assert bound_reporter(m) == pytest.approx(from_model["bound"])


def test_paper_scenario_terms():
    b = makespan_lower_bound(None, seed=1)
    assert b["n_robots"] == 10 and b["n_tasks"] > 0
    assert b["total_work_s"] / 10 <= b["robot_work_s"] + 1e-9 or b["robot_work_s"] > 0
    assert 0 < b["longest_task_s"] <= b["shelf_s"] <= b["bound"]


def test_poisson_config_needs_the_model():
    with pytest.raises(ValueError, match="poisson"):
        makespan_lower_bound(None, arrival="poisson", n_tasks=10, **LAYOUT)
