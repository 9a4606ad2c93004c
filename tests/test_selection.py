"""Tests for the shared utilitarian selection (Eq. 10-12) and the independent DQN choice."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from policies.learning.selection import (
    independent_argmax,
    joint_value,
    sparse_utilitarian_assignment,
    utilitarian_assignment,
    work_conserving_scores,
)


def brute_force_value(advantage: np.ndarray, feasible: np.ndarray) -> float:
    """Best sum of A over all partial matchings of feasible pairs (Eq. 2-3), by enumeration."""
    n_rows, n_cols = advantage.shape

    def best(row: int, used: frozenset[int]) -> float:
        if row == n_rows:
            return 0.0
        value = best(row + 1, used)  # robot `row` refuses everything
        for col in range(n_cols):
            if col not in used and feasible[row, col]:
                value = max(value, advantage[row, col] + best(row + 1, used | {col}))
        return value

    return best(0, frozenset())


def assert_valid(pairs: list[tuple[int, int]], advantage: np.ndarray, feasible: np.ndarray) -> None:
    rows = [i for i, _ in pairs]
    cols = [k for _, k in pairs]
    assert len(set(rows)) == len(rows), "Eq. 2: a robot takes at most one task"
    assert len(set(cols)) == len(cols), "Eq. 3: a task goes to at most one robot"
    assert rows == sorted(rows)
    for i, k in pairs:
        assert isinstance(i, int) and isinstance(k, int)
        assert feasible[i, k] and advantage[i, k] > 0


def test_utilitarian_equals_brute_force_on_random_instances():
    rng = np.random.default_rng(2023)
    for trial in range(600):
        shape = (int(rng.integers(0, 5)), int(rng.integers(0, 6)))
        advantage = rng.normal(size=shape) * 3
        if trial % 3 == 0:  # integer values: many exact ties
            advantage = np.round(advantage)
        feasible = rng.random(shape) < rng.uniform(0.3, 1.0)
        pairs = utilitarian_assignment(advantage, feasible)
        assert_valid(pairs, advantage, feasible)
        assert joint_value(advantage, pairs) == pytest.approx(
            brute_force_value(advantage, feasible), abs=1e-9
        )


@settings(derandomize=True, max_examples=300, deadline=None)
@given(
    arrays(
        np.float64,
        st.tuples(st.integers(1, 4), st.integers(1, 5)),
        elements=st.floats(-50, 50, allow_nan=False, width=32),
    ),
    st.data(),
)
def test_utilitarian_property(advantage, data):
    feasible = data.draw(arrays(np.bool_, advantage.shape))
    pairs = utilitarian_assignment(advantage, feasible)
    assert_valid(pairs, advantage, feasible)
    assert joint_value(advantage, pairs) == pytest.approx(brute_force_value(advantage, feasible), abs=1e-6)


def test_solving_on_raw_advantage_then_dropping_negatives_is_worse():
    from scipy.optimize import linear_sum_assignment

    advantage = np.array([[10.0, 1.0], [-1.0, -100.0]])
    feasible = np.ones_like(advantage, dtype=bool)
    # the wrong method: a full assignment on raw A avoids -100 by giving up the pair worth 10
    rows, cols = linear_sum_assignment(advantage, maximize=True)
    wrong = [(int(i), int(k)) for i, k in zip(rows, cols, strict=True) if advantage[i, k] > 0]
    assert wrong == [(0, 1)] and joint_value(advantage, wrong) == 1.0
    pairs = utilitarian_assignment(advantage, feasible)
    assert pairs == [(0, 0)] and joint_value(advantage, pairs) == 10.0


def test_utilitarian_hand_examples():
    advantage = np.array([[5.0, 4.0, -1.0], [4.0, 1.0, 2.0]])
    assert utilitarian_assignment(advantage) == [(0, 1), (1, 0)]  # 8 beats 5 + 2
    feasible = np.array([[True, False, True], [True, True, True]])
    assert utilitarian_assignment(advantage, feasible) == [(0, 0), (1, 2)]
    assert utilitarian_assignment(-np.ones((3, 2))) == []
    assert utilitarian_assignment(np.ones((3, 2)), np.zeros((3, 2), dtype=bool)) == []
    assert utilitarian_assignment(np.zeros((0, 4))) == []
    assert utilitarian_assignment(np.zeros((4, 0))) == []
    assert utilitarian_assignment(np.zeros((2, 2))) == []  # A = 0 is indifferent: refuse


def test_utilitarian_infeasible_entries_may_hold_anything():
    advantage = np.array([[np.inf, 1.0], [np.nan, 2.0]])
    feasible = np.array([[False, True], [False, True]])
    assert utilitarian_assignment(advantage, feasible) == [(1, 1)]
    with pytest.raises(ValueError):
        utilitarian_assignment(advantage)
    with pytest.raises(ValueError):
        utilitarian_assignment(np.ones((2, 2)), np.ones((2, 3), dtype=bool))


def test_independent_argmax_produces_conflicts():
    q_refuse = np.zeros((3, 2))
    q_accept = np.array([[3.0, 1.0], [2.0, 1.5], [-1.0, -2.0]])
    pairs = independent_argmax(q_accept, q_refuse)
    assert pairs == [(0, 0), (1, 0)]  # both robots accept task 0; robot 2 refuses
    assert len({k for _, k in pairs}) < len(pairs)
    assert utilitarian_assignment(q_accept - q_refuse) == [(0, 0), (1, 1)]


def test_independent_argmax_uses_advantage_and_feasibility():
    q_accept = np.array([[10.0, 2.0], [1.0, 1.0]])
    q_refuse = np.array([[9.5, 0.0], [2.0, 1.0]])  # robot 0: A = [0.5, 2]; robot 1: A = [-1, 0]
    assert independent_argmax(q_accept, q_refuse) == [(0, 1)]
    feasible = np.array([[True, False], [True, True]])
    assert independent_argmax(q_accept, q_refuse, feasible) == [(0, 0)]
    assert independent_argmax(q_accept, q_refuse, np.zeros((2, 2), dtype=bool)) == []
    assert independent_argmax(np.zeros((0, 3)), np.zeros((0, 3))) == []
    assert independent_argmax(np.zeros((2, 0)), np.zeros((2, 0))) == []


def test_independent_never_beats_utilitarian_when_conflict_free():
    rng = np.random.default_rng(1)
    for _ in range(200):
        advantage = rng.normal(size=(4, 5))
        feasible = rng.random((4, 5)) < 0.7
        indep = independent_argmax(advantage, np.zeros_like(advantage), feasible)
        util = utilitarian_assignment(advantage, feasible)
        if len({k for _, k in indep}) == len(indep):  # a valid joint action too, so it cannot be better
            assert joint_value(advantage, indep) <= joint_value(advantage, util) + 1e-12


def test_joint_value():
    advantage = np.array([[1.0, 2.0], [3.0, 4.0]])
    assert joint_value(advantage, []) == 0.0
    assert joint_value(advantage, [(0, 1), (1, 0)]) == 5.0


def brute_force_work_conserving(values: np.ndarray, feasible: np.ndarray) -> tuple[int, float]:
    """(largest matching size, best sum of values among matchings of that size), by enumeration."""
    n_rows, n_cols = values.shape

    def best(row: int, used: frozenset[int]) -> tuple[int, float]:
        if row == n_rows:
            return 0, 0.0
        out = best(row + 1, used)
        for col in range(n_cols):
            if col not in used and feasible[row, col]:
                size, value = best(row + 1, used | {col})
                out = max(out, (size + 1, value + values[row, col]))
        return out

    return best(0, frozenset())


def test_work_conserving_scores_give_the_largest_matching_then_the_best_q():
    rng = np.random.default_rng(7)
    for trial in range(500):
        shape = (int(rng.integers(1, 5)), int(rng.integers(1, 6)))
        q = rng.normal(size=shape) * (100 if trial % 2 else 0.01) - 3.0  # all negative Q(accept) too
        feasible = rng.random(shape) < rng.uniform(0.3, 1.0)
        scores = work_conserving_scores(q, feasible)
        assert np.all(scores[feasible] > 0) and np.all(scores[~feasible] == 0)
        pairs = utilitarian_assignment(scores, feasible)
        assert_valid(pairs, scores, feasible)
        size, value = brute_force_work_conserving(q, feasible)
        assert len(pairs) == size  # nobody refuses a task it could get
        assert sum(q[p] for p in pairs) == pytest.approx(value, abs=1e-6)
        # the sparse solver on the candidate pairs' scores makes the same choice's value
        rows, cols = np.nonzero(feasible)
        sparse = sparse_utilitarian_assignment(rows, cols, work_conserving_scores(q[rows, cols]))
        assert len(sparse) == size and sum(q[p] for p in sparse) == pytest.approx(value, abs=1e-6)


def test_work_conserving_argmax_takes_each_robots_best_task():
    q = np.array([[-5.0, -1.0, -3.0], [-2.0, -9.0, -4.0], [-1.0, -1.0, -1.0]])
    feasible = np.array([[True, False, True], [True, True, True], [False, False, False]])
    pairs = independent_argmax(work_conserving_scores(q, feasible), np.zeros(q.shape), feasible)
    assert pairs == [(0, 2), (1, 0)]  # robot 0 cannot take task 1; robot 2 has nothing feasible
    with pytest.raises(ValueError, match="finite"):
        work_conserving_scores(np.array([[np.nan]]), np.array([[True]]))
