"""Joint action selection from per-pair Q-values: the shared utilitarian mechanism and the independent one.

For every free robot ``i`` and open task ``k`` the shared Q-network gives ``Q(s_ik, accept)`` and
``Q(s_ik, refuse)``. All functions here work on matrices of shape ``[n_robots, n_tasks]``:

* :func:`utilitarian_assignment` is the improved DQN's shared utilitarian selection (Eq. 10-12): the joint
  accept/refuse action that maximises the sum of all agents' Q-values under the constraints that a robot
  takes at most one task (Eq. 2) and a task goes to at most one robot (Eq. 3);
* :func:`sparse_utilitarian_assignment` is the same selection on a list of candidate pairs (a pruned epoch:
  each robot offered its k nearest tasks), solved as a sparse bipartite matching without the dense matrix;
* :func:`independent_argmax` is the original DQN's choice, where each robot decides on its own (Eq. 8) and
  two robots can accept the same task - the "inconsistent information" problem of section 4.1;
* :func:`work_conserving_scores` turns ``Q(accept)`` into scores under which either selection is
  *work-conserving* (beyond the paper, ``training.work_conserving``): a robot with a feasible task it can
  get never refuses, and ``Q(accept)`` only ranks the tasks.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import min_weight_full_bipartite_matching

__all__ = [
    "independent_argmax",
    "joint_value",
    "sparse_utilitarian_assignment",
    "utilitarian_assignment",
    "work_conserving_scores",
]


def _feasibility(shape: tuple[int, ...], feasible: np.ndarray | None) -> np.ndarray:
    if feasible is None:
        return np.ones(shape, dtype=bool)
    feasible = np.asarray(feasible, dtype=bool)
    if feasible.shape != shape:
        raise ValueError(f"selection: feasible has shape {feasible.shape}, expected {shape}")
    return feasible


def work_conserving_scores(values: np.ndarray, feasible: np.ndarray | None = None) -> np.ndarray:
    """Scores of the feasible pairs that make a matching on them work-conserving, ranked by ``values``.

    Every feasible pair gets ``values - min + 1 + M`` with ``M = span * m`` (``span = max - min + 1``, ``m``
    at least the size of the largest matching): positive, so no feasible pair is refused for its own sake,
    and a matching with one pair more always outscores one with fewer, so the maximum-weight matching is a
    maximum-cardinality one, and among those the one with the largest sum of ``values``. Fed to
    :func:`independent_argmax` (with zero ``Q(refuse)``) each robot takes its best feasible task.

    Args:
        values: ``Q(accept)`` per pair: a ``[n_robots, n_tasks]`` matrix, or the 1-D values of candidate
            pairs (then ``m`` is their number).
        feasible: Bool mask of the same shape; None means all feasible. Infeasible pairs score 0.

    Returns:
        The scores, float64, same shape as ``values``.

    Raises:
        ValueError: The shapes disagree, or a feasible value is not finite.
    """
    values = np.asarray(values, dtype=np.float64)
    feasible = _feasibility(values.shape, feasible)
    out = np.zeros(values.shape)
    v = values[feasible]
    if v.size == 0:
        return out
    if not np.all(np.isfinite(v)):
        raise ValueError("selection: Q(accept) of feasible pairs must be finite")
    m = min(values.shape) if values.ndim == 2 else v.size
    lo = float(v.min())
    span = float(v.max()) - lo + 1.0
    out[feasible] = v - lo + 1.0 + span * m
    return out


def utilitarian_assignment(
    advantage: np.ndarray, feasible: np.ndarray | None = None
) -> list[tuple[int, int]]:
    """Shared utilitarian selection (Eq. 11-12) as a linear assignment on the advantage matrix.

    Every robot refusing every task is the baseline; switching pair ``(i, k)`` to accept changes the sum of
    all agents' Q (Eq. 10) by ``A[i, k] = Q(accept) - Q(refuse)``. Maximising that sum under Eq. 2-3 is a
    maximum-weight *partial* matching that may only use feasible pairs (Eq. 4, the energy budget) with
    ``A > 0``. It is solved as a full assignment on ``max(A, 0)`` with infeasible pairs set to 0, keeping
    only the chosen pairs with ``A > 0``: a zero-weight pair is the same as leaving robot and task
    unmatched. Solving on the raw ``A`` and dropping the negative pairs afterwards is wrong, because a full
    assignment must match ``min(n_robots, n_tasks)`` pairs and so may give up a good pair to avoid a very
    negative one that would have been dropped anyway.

    Args:
        advantage: ``A[i, k] = Q_i(s_ik, accept) - Q_i(s_ik, refuse)``, shape ``[n_robots, n_tasks]``.
        feasible: Bool mask of the same shape (e.g. battery covers the task); None means all feasible.

    Returns:
        The accepted ``(robot, task)`` pairs, sorted by robot; every other pair is refused.

    Raises:
        ValueError: Shapes disagree, or a feasible advantage is not finite.
    """
    advantage = np.asarray(advantage, dtype=np.float64)
    if advantage.ndim != 2:
        raise ValueError(f"selection: advantage must be 2-D, got shape {advantage.shape}")
    feasible = _feasibility(advantage.shape, feasible)
    if advantage.size == 0:
        return []
    gain = np.where(feasible, advantage, 0.0)
    if not np.all(np.isfinite(gain)):
        raise ValueError("selection: advantages of feasible pairs must be finite")
    gain = np.maximum(gain, 0.0)  # Eq. 12: refusing (gain 0) is always allowed
    rows, cols = linear_sum_assignment(gain, maximize=True)
    keep = gain[rows, cols] > 0  # implies feasible and A > 0
    return [(int(i), int(k)) for i, k in zip(rows[keep], cols[keep], strict=True)]


def sparse_utilitarian_assignment(
    rows: np.ndarray, cols: np.ndarray, advantage: np.ndarray
) -> list[tuple[int, int]]:
    """:func:`utilitarian_assignment` on candidate pairs only: a maximum-weight partial matching, sparse.

    The pairs ``(rows[j], cols[j])`` are the feasible ones (every other pair is refused), ``advantage[j]``
    their ``A``. Only pairs with ``A > 0`` enter the graph; each robot also gets a "refuse" column of its
    own, so a full matching of the robots always exists, and minimising ``sum(M - A)`` over it (``M`` above
    every ``A``; a refusal costs ``M``) maximises the sum of the accepted ``A``: the same optimum as the
    dense solver (a different pair set only where two assignments tie exactly). It costs about the number
    of candidate pairs, not ``n_robots x n_tasks``.

    Args:
        rows: Robot index of each candidate pair, shape (P,).
        cols: Task index of each candidate pair, shape (P,); each (row, col) at most once.
        advantage: ``A`` of each pair, shape (P,).

    Returns:
        The accepted ``(robot, task)`` pairs, sorted by robot.

    Raises:
        ValueError: The arrays disagree in length, or an advantage is not finite.
    """
    rows = np.asarray(rows, dtype=np.int64)
    cols = np.asarray(cols, dtype=np.int64)
    advantage = np.asarray(advantage, dtype=np.float64)
    if not (rows.shape == cols.shape == advantage.shape) or rows.ndim != 1:
        raise ValueError(
            f"selection: rows, cols and advantage must be 1-D of one length, got shapes {rows.shape}, "
            f"{cols.shape}, {advantage.shape}"
        )
    if not np.all(np.isfinite(advantage)):
        raise ValueError("selection: advantages of feasible pairs must be finite")
    keep = advantage > 0  # Eq. 12: refusing (gain 0) is always allowed
    rows, cols, gain = rows[keep], cols[keep], advantage[keep]
    if len(gain) == 0:
        return []
    robots, r = np.unique(rows, return_inverse=True)
    tasks, c = np.unique(cols, return_inverse=True)
    n_r, n_t = len(robots), len(tasks)
    big = float(gain.max()) * 2.0 + 1.0  # every cost M - A > 0: no explicit zero leaves the graph
    cost = np.concatenate([big - gain, np.full(n_r, big)])
    graph = csr_matrix(
        (cost, (np.concatenate([r, np.arange(n_r)]), np.concatenate([c, n_t + np.arange(n_r)]))),
        shape=(n_r, n_t + n_r),
    )
    match_r, match_c = min_weight_full_bipartite_matching(graph)
    real = match_c < n_t  # the rest took their refuse column
    pairs = zip(robots[match_r[real]], tasks[match_c[real]], strict=True)
    return sorted((int(i), int(k)) for i, k in pairs)


def sparse_min_cost_assignment(
    rows: np.ndarray, cols: np.ndarray, cost: np.ndarray, n_robots: int
) -> list[tuple[int, int]]:
    """The rectangular assignment on candidate pairs: as many robots matched as possible, then least cost.

    What ``scipy.optimize.linear_sum_assignment`` gives on the dense cost matrix with a prohibitive cost
    for every other pair, solved on the pairs only: a gain ``C - cost`` with ``C`` above the cost of any
    whole assignment makes :func:`sparse_utilitarian_assignment`'s maximum-gain matching match as many
    robots as it can first, then minimise the total cost.

    Args:
        rows: Robot index of each candidate pair, shape (P,).
        cols: Task index of each candidate pair, shape (P,); each (row, col) at most once.
        cost: Finite cost of each pair, shape (P,).
        n_robots: Robots of the epoch (bounds the number matched).

    Returns:
        The matched ``(robot, task)`` pairs, sorted by robot.
    """
    cost = np.asarray(cost, dtype=np.float64)
    big = (float(np.abs(cost).max(initial=0.0)) + 1.0) * (n_robots + 1) * 2.0
    return sparse_utilitarian_assignment(rows, cols, big - cost)


def independent_argmax(
    q_accept: np.ndarray, q_refuse: np.ndarray, feasible: np.ndarray | None = None
) -> list[tuple[int, int]]:
    """Choose like the original DQN: each robot decides on its own (Eq. 8), without coordination.

    Robot ``i`` accepts the feasible task ``k`` with the largest advantage ``Q(accept) - Q(refuse)`` -
    the choice that maximises its own sum of Q over its pairs - provided that ``Q(accept) > Q(refuse)``
    there; otherwise it refuses everything. Several robots may accept the same task; resolving those
    conflicts is the caller's business (and the reason for :func:`utilitarian_assignment`).

    Args:
        q_accept: ``Q_i(s_ik, accept)``, shape ``[n_robots, n_tasks]``.
        q_refuse: ``Q_i(s_ik, refuse)``, same shape.
        feasible: Bool mask of the same shape; None means all feasible.

    Returns:
        ``(robot, task)`` pairs, at most one per robot, sorted by robot; tasks may repeat.
    """
    advantage = np.asarray(q_accept, dtype=np.float64) - np.asarray(q_refuse, dtype=np.float64)
    if advantage.ndim != 2:
        raise ValueError(f"selection: Q matrices must be 2-D, got shape {advantage.shape}")
    feasible = _feasibility(advantage.shape, feasible)
    if advantage.size == 0:
        return []
    masked = np.where(feasible, advantage, -np.inf)
    best = np.argmax(masked, axis=1)
    rows = np.arange(advantage.shape[0])
    accept = masked[rows, best] > 0  # Eq. 8: argmax_a Q, accept only if it beats refuse
    return [(int(i), int(k)) for i, k in zip(rows[accept], best[accept], strict=True)]


def joint_value(advantage: np.ndarray, pairs: list[tuple[int, int]]) -> float:
    """Sum of ``A`` over ``pairs``: the gain of the joint action over all-refuse (Eq. 10)."""
    if not pairs:
        return 0.0
    rows, cols = np.asarray(pairs, dtype=np.int64).T
    return float(np.asarray(advantage, dtype=np.float64)[rows, cols].sum())
