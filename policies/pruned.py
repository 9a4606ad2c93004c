"""Greedy acting on a large pruned epoch: Q of the candidate pairs only, and a sparse joint assignment.

With ``max_candidates_per_robot = k`` the picking agent offers each free robot only its ``k`` nearest open
tasks, but the context's matrices stay dense ``(R, T)``. For 1,000 robots x 5,000 tasks a dense forward
pass would push 5 million observations through the Q-network and the dense assignment would solve a
1,000 x 5,000 problem; here only the ``R * k`` feasible pairs are gathered into one flat float32 batch
(:func:`pair_observation`), and the improved DQN's utilitarian selection is solved as a sparse matching
(:func:`policies.learning.selection.sparse_utilitarian_assignment`). ``QPolicy.act`` takes this route when
it
acts greedily on an epoch with at least ``sparse_min_pairs`` pairs of which at most ``sparse_max_share``
are feasible; ``Decision.scores`` and the Q matrices in ``Decision.info`` are then sparse arrays holding the
feasible pairs only (every choice is among those).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.sparse import csr_array

from policies.learning.selection import (
    independent_argmax,
    sparse_utilitarian_assignment,
    work_conserving_scores,
)
from rmfs_agents.decision import DecisionContext
from rmfs_agents.mdp import OBS_FEATURES_V2

__all__ = ["PAIR_FEATURES", "pair_observation", "sparse_decision", "sparse_pairs"]

#: The feature order :func:`pair_observation` writes (observation schema version 2); the sparse route is off
#: if ``OBS_FEATURES_V2`` differs.
PAIR_FEATURES: tuple[str, ...] = (
    "f_i",
    "B_i",
    "to_shelf",
    "travel",
    "G_k",
    "omega_k",
    "station_queue",
    "age",
    "holds_shelf",
    "margin",
    "wait",
    "station_free",
)


def pair_observation(ctx: DecisionContext, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """:func:`rmfs_agents.mdp.observation` of the pairs ``(rows[j], cols[j])`` only, shape (P, D), float32.

    Equal to ``observation(ctx)[rows, cols]`` without building the dense ``(R, T, D)`` array.
    """
    scale = float(ctx.info.get("time_scale_s", 100.0))
    revenue_max = float(ctx.info.get("revenue_max", max(1.0, float(ctx.task_revenue.max(initial=1.0)))))
    energy_scale = float(ctx.info.get("energy_scale", 1.0))
    energy = ctx.at("energy", rows, cols)
    battery = ctx.robot_battery[rows]
    free = ctx.station_free_s[ctx.task_station[cols]]
    obs = np.empty((len(rows), len(PAIR_FEATURES)), dtype=np.float32)
    obs[:, 0] = ctx.robot_free[rows]
    obs[:, 1] = battery / 100.0
    obs[:, 2] = ctx.at("to_shelf_s", rows, cols) / scale
    obs[:, 3] = ctx.at("travel_s", rows, cols) / scale
    obs[:, 4] = energy / energy_scale
    obs[:, 5] = ctx.task_revenue[cols] / revenue_max
    obs[:, 6] = ctx.station_queue[cols] / 10.0
    obs[:, 7] = ctx.task_age_s[cols] / scale
    obs[:, 8] = ctx.robot_shelf[rows] == ctx.task_shelf[cols]
    obs[:, 9] = (battery - energy) / 100.0
    obs[:, 10] = np.maximum(0.0, free - ctx.at("to_station_s", rows, cols)) / scale
    obs[:, 11] = free / scale
    return obs


def sparse_pairs(
    ctx: DecisionContext, min_pairs: int, max_share: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """The feasible pairs ``(rows, cols)`` if the epoch is large and sparse enough for the sparse route.

    Args:
        ctx: The decision epoch.
        min_pairs: Least ``n_robots * n_tasks`` for the sparse route.
        max_share: Largest share of feasible pairs for it.

    Returns:
        ``(rows, cols)`` of the feasible pairs, row-major, or None: act densely.
    """
    size = ctx.n_robots * ctx.n_tasks
    if size == 0 or size < min_pairs or tuple(OBS_FEATURES_V2) != PAIR_FEATURES:
        return None
    cand = ctx.candidates  # a context built from its candidate pairs: they are the feasible pairs
    if (len(cand) if cand is not None else np.count_nonzero(ctx.feasible)) > max_share * size:
        return None
    if cand is not None:
        return cand.rows, cand.cols
    return np.divmod(np.flatnonzero(ctx.feasible), ctx.n_tasks)


def sparse_decision(
    q_values: Callable[[np.ndarray], np.ndarray],
    ctx: DecisionContext,
    rows: np.ndarray,
    cols: np.ndarray,
    utilitarian: bool,
    work_conserving: bool = False,
    accept_known: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[tuple[int, int]]]:
    """Q of the feasible pairs as one flat batch, and the greedy joint action.

    Args:
        q_values: The network's forward pass, ``(P, D)`` observations to ``(P, 2)`` Q (refuse, accept).
        ctx: The decision epoch.
        rows: Robot index of each feasible pair, ordered by row, then column (as :func:`sparse_pairs`).
        cols: Task index of each feasible pair.
        utilitarian: Improved DQN (sparse utilitarian matching) or DQN (independent argmax per robot).
        work_conserving: Select on :func:`~policies.learning.selection.work_conserving_scores` of
        ``Q(accept)``
            instead of the advantage (``training.work_conserving``).
        accept_known: The known part of each pair's ``Q(accept)`` (``training.q_residual``), added to the
            network's; None: none.

    Returns:
        ``Q(refuse)``, ``Q(accept)`` (float32) and the advantage (float64) as sparse ``(R, T)`` arrays
        (``scipy.sparse.csr_array``: ``m[i, k]`` reads a pair, 0 where it is not feasible; ``.toarray()``
        gives the dense matrix, which for 1,000 x 5,000 alone costs more than the whole decision), and the
        accepted pairs.
    """
    q = q_values(pair_observation(ctx, rows, cols))
    if accept_known is not None:
        q = q.copy()
        q[:, 1] += accept_known
    pair_adv = (q[:, 1] - q[:, 0]).astype(np.float64)  # as the dense route rounds it
    shape = (ctx.n_robots, ctx.n_tasks)
    indptr = np.searchsorted(rows, np.arange(ctx.n_robots + 1))  # the pairs are row-major already

    def sparse(values: np.ndarray) -> csr_array:
        return csr_array((values, cols, indptr), shape=shape)

    q_refuse, q_accept, adv = sparse(q[:, 0]), sparse(q[:, 1]), sparse(pair_adv)
    pair_sel = work_conserving_scores(q[:, 1]) if work_conserving else pair_adv
    if utilitarian:
        accepts = sparse_utilitarian_assignment(rows, cols, pair_sel)
    elif work_conserving:
        accepts = independent_argmax(sparse(pair_sel).toarray(), np.zeros(shape), ctx.feasible)
    else:
        accepts = independent_argmax(q_accept.toarray(), q_refuse.toarray(), ctx.feasible)
    return q_refuse, q_accept, adv, accepts
