"""Baseline allocation heuristics: ``random``, ``greedy`` and ``hungarian``.

* ``random``: every free robot, in random order, accepts a random feasible task.
* ``greedy``: tasks in creation order (FIFO) each take the nearest free robot that may do them.
* ``hungarian``: the optimal one-task-per-robot matching of each epoch on total task time
  (``scipy.optimize.linear_sum_assignment``): no robot idles while a feasible task is open.

``greedy`` and ``hungarian`` decide a context built from candidate pairs (a large pruned epoch) on the
pairs only, with the same rule, without building a robot x task matrix.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import linear_sum_assignment

from policies.base import BasePolicy, register_policy
from policies.learning.selection import sparse_min_cost_assignment
from rmfs_agents.decision import Decision, DecisionContext

if TYPE_CHECKING:
    from rmfs_agents.fleet import ScenarioView


@register_policy("random")
class RandomPolicy(BasePolicy):
    """A random feasible matching (seeded from the model)."""

    def __init__(self, seed: int | None = None) -> None:
        self._seed = seed
        self.rng = np.random.default_rng(seed)

    def reset(self, scenario: ScenarioView) -> None:
        """Draw this run's stream from the model's seed (unless a seed was given)."""
        if self._seed is None:
            self.rng = np.random.default_rng(int(scenario.rng.integers(2**63)))

    def decide(self, ctx: DecisionContext) -> Decision:
        """Each robot in random order takes a random feasible, untaken task."""
        taken = np.zeros(ctx.n_tasks, dtype=bool)
        accepts = []
        for i in self.rng.permutation(ctx.n_robots):
            options = np.flatnonzero(ctx.feasible[i] & ~taken)
            if len(options):
                k = int(self.rng.choice(options))
                taken[k] = True
                accepts.append((int(i), k))
        return Decision(accepts)


@register_policy("greedy")
class GreedyPolicy(BasePolicy):
    """FIFO tasks, each to the nearest free feasible robot (by travel time to the shelf)."""

    def decide(self, ctx: DecisionContext) -> Decision:
        """Walk tasks oldest first; give each the nearest robot not yet used."""
        if ctx.candidates is not None:  # a large pruned epoch: the same walk over the pairs only
            return self._decide_pairs(ctx)
        cost = np.where(ctx.feasible, ctx.to_shelf_s, np.inf)
        used = np.zeros(ctx.n_robots, dtype=bool)
        accepts = []
        for k in np.flatnonzero(ctx.feasible.any(axis=0)):  # the context lists tasks in creation order
            col = np.where(used, np.inf, cost[:, k])
            i = int(np.argmin(col))
            if np.isfinite(col[i]):
                used[i] = True
                accepts.append((i, int(k)))
                if used.all():
                    break
        return Decision(accepts, scores=-ctx.to_shelf_s)

    def _decide_pairs(self, ctx: DecisionContext) -> Decision:
        rows, cols = ctx.candidates.rows, ctx.candidates.cols
        drive = ctx.at("to_shelf_s", rows, cols)
        order = np.lexsort((rows, drive, cols))  # oldest task first, then nearest robot, then lowest row
        used = np.zeros(ctx.n_robots, dtype=bool)
        accepts, last, n_used = [], -1, 0
        for i, k in zip(rows[order].tolist(), cols[order].tolist(), strict=True):
            if k == last or used[i]:  # the task is given, or the robot is used
                continue
            used[i] = True
            accepts.append((i, k))
            last, n_used = k, n_used + 1
            if n_used == ctx.n_robots:
                break
        accepts.sort(key=lambda p: p[1])  # in task order, as the dense walk appends them
        return Decision(accepts, scores=ctx.candidates.matrix(-drive, ctx.n_robots))


@register_policy("hungarian")
class HungarianPolicy(BasePolicy):
    """Minimum total task time matching of free robots to open tasks in each epoch."""

    def decide(self, ctx: DecisionContext) -> Decision:
        """Solve the rectangular assignment on ``travel_s`` with infeasible pairs forbidden."""
        if ctx.candidates is not None:  # a large pruned epoch: the same assignment on the pairs only
            rows, cols = ctx.candidates.rows, ctx.candidates.cols
            travel = ctx.at("travel_s", rows, cols)
            accepts = sparse_min_cost_assignment(rows, cols, travel, ctx.n_robots)
            return Decision(accepts, scores=ctx.candidates.matrix(-travel, ctx.n_robots))
        big = float(ctx.travel_s.max(initial=0.0)) * 10 + 1e6
        cost = np.where(ctx.feasible, ctx.travel_s, big)
        rows, cols = linear_sum_assignment(cost)
        accepts = [(int(i), int(k)) for i, k in zip(rows, cols, strict=True) if ctx.feasible[i, k]]
        return Decision(accepts, scores=-ctx.travel_s)
