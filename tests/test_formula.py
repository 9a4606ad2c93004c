"""The control "same selection, Q = formula" (``formula``): the improved DQN's selection with no network."""

from __future__ import annotations

import collections

import numpy as np
import torch

from policies.base import make_policy, registered_policies
from policies.learning.dqn import DQNLearner
from policies.learning.formula import FormulaPolicy
from policies.queue_aware import QueueAwarePolicy
from rmfs_agents.model import RMFSModel

torch.set_num_threads(1)

SMALL = {"block_rows": 2, "block_cols": 3, "n_stations": 2, "n_robots": 5, "n_tasks": 40}


def _run(policy, seed: int = 3) -> tuple[RMFSModel, list]:
    model = RMFSModel(policy=policy, seed=seed, **SMALL)
    model.picking.decisions = collections.deque(maxlen=100_000)
    assert model.run()["complete"]
    return model, list(model.picking.decisions)


def test_formula_is_registered_and_decides_deterministically() -> None:
    assert "formula" in registered_policies()
    assert isinstance(make_policy("formula"), FormulaPolicy)
    (m1, r1), (m2, r2) = _run("formula"), _run("formula")
    assert [r.assigned for r in r1] == [r.assigned for r in r2] and m1.time_s == m2.time_s
    assert m1.summary()["energy_neutral_makespan_s"] == m2.summary()["energy_neutral_makespan_s"]


def test_formula_is_the_residual_improved_dqn_with_a_network_that_adds_nothing() -> None:
    model, records = _run("formula")
    learner = DQNLearner(training={"work_conserving": True, "q_residual": True, "hidden": [8]})
    assert learner.utilitarian and learner.obs_version == 3
    with torch.no_grad():  # N(s, .) = 0: Q(accept) is the known part alone
        for p in learner.online.parameters():
            p.zero_()
    learner.reset(model.info.scenario_view())
    formula = FormulaPolicy()
    formula.reset(model.info.scenario_view())
    for record in records:
        ctx = record.context
        got = learner.act(ctx)
        assert got.accepts == record.decision.accepts == formula.decide(ctx).accepts
        np.testing.assert_array_equal(got.info["q_accept"], record.decision.info["q_accept"])


def test_formula_matches_as_many_robots_as_queue_aware_on_the_same_cost() -> None:
    _, records = _run("formula", seed=5)
    qa = QueueAwarePolicy()
    same = 0
    for record in records:
        ctx = record.context
        theirs = qa.decide(ctx).accepts
        assert len(record.decision.accepts) == len(theirs)  # work-conserving: a maximum matching
        cost = qa.costs(ctx)
        ours = sum(cost[i, k] for i, k in record.decision.accepts)
        assert ours <= sum(cost[i, k] for i, k in theirs) + 1e-3 * max(1, len(theirs))  # float32 rounding
        same += record.decision.accepts == theirs
    assert same >= 0.8 * len(records)
