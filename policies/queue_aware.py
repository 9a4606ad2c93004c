"""``queue_aware``: a per-epoch matching that pays for the empty drive and the predicted station wait.

The time a policy controls in an allocation is mostly the robot's empty drive to the shelf and the time
the robot will stand in the station's queue. This baseline forecasts each station's queue first come
first served (the pick in progress, the robots queueing, the robots on their way; see
:attr:`DecisionContext.station_free_s <rmfs_agents.decision.DecisionContext.station_free_s>`) and, in every
decision epoch, matches free robots to open tasks minimising::

    cost(i, k) = to_shelf_s(i, k) + wait_weight * wait_s(i, k)

with ``wait_s(i, k) = max(0, station_free_s[station_k] - to_station_s(i, k))`` (``ctx.wait_s``), by one
linear assignment over the feasible pairs (Eq. 2-4 hold: one task per robot, one robot per task).

With order due times (``orders.due_s``, ``orders.priority_classes``) the option ``due_weight`` (0, off, by
default) adds an earliest-due-first pull weighted by priority::

    cost(i, k) += due_weight * slack_k / w_k,   slack_k = min(max(0, due_k - t), H)

``w_k`` is ``ctx.task_priority``, ``due_k`` is ``ctx.task_due_s`` and ``H`` the largest finite slack of the
epoch (a task without a due time counts as ``H``, the least urgent; a late task as 0, the most urgent).

The option ``energy_weight`` (0, off, by default) prices the task's energy ``G_k`` at what charging it back
costs the energy-neutral makespan (:func:`rmfs_agents.mdp.energy_price_s`, robot-seconds)::

    cost(i, k) += energy_weight * G_ik * robots / (charge_pct_per_s * chargers)

On a context built from candidate pairs (a large pruned epoch, ``ctx.candidates``) the same matching is
solved on the pairs only, as a sparse assignment (as many robots matched as possible, then the least
total cost: the dense assignment's optimum), without building any robot x task matrix.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from policies.base import BasePolicy, register_policy
from policies.learning.selection import sparse_min_cost_assignment
from rmfs_agents.decision import Decision, DecisionContext
from rmfs_agents.mdp import energy_price_s


@register_policy("queue_aware")
class QueueAwarePolicy(BasePolicy):
    """Match free robots to open tasks on empty drive plus predicted station wait (one assignment per epoch).

    Args:
        wait_weight: Weight of the predicted station wait against the empty drive (1: seconds are
            seconds; 0: nearest-shelf matching).
        due_weight: Seconds of cost per second of a task's priority-weighted slack to its due time
            (0: due times and priority ignored, the default).

    Raises:
        ValueError: ``wait_weight`` or ``due_weight`` is negative or not a number.
    """

    def __init__(self, wait_weight: float = 1.0, due_weight: float = 0.0, energy_weight: float = 0.0) -> None:
        for name, value in (
            ("wait_weight", wait_weight),
            ("due_weight", due_weight),
            ("energy_weight", energy_weight),
        ):
            if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0:
                raise ValueError(f"queue_aware: {name} must be a number >= 0, got {value!r}")
        self.wait_weight = float(wait_weight)
        self.due_weight = float(due_weight)
        self.energy_weight = float(energy_weight)

    def costs(self, ctx: DecisionContext) -> np.ndarray:
        """The cost of each pair in seconds, shape (R, T); infinite where the pair is infeasible."""
        cost = ctx.to_shelf_s + self.wait_weight * ctx.wait_s
        if self.due_weight:  # earliest due first, weighted by priority (module docstring)
            cost = cost + self._due_cost(ctx)[None, :]
        if self.energy_weight:  # the charger time the task's energy costs (module docstring)
            cost = cost + self.energy_weight * energy_price_s(ctx)
        return np.where(ctx.feasible, cost, np.inf)

    def _due_cost(self, ctx: DecisionContext) -> np.ndarray:
        """``due_weight * slack_k / w_k`` of each task, shape (T,) (module docstring)."""
        slack = np.maximum(0.0, ctx.task_due_s - ctx.time_s)
        finite = np.isfinite(slack)
        horizon = float(slack[finite].max(initial=0.0))
        slack = np.where(finite, np.minimum(slack, horizon), horizon)
        return self.due_weight * (slack / ctx.task_priority)

    def pair_costs(self, ctx: DecisionContext, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """:meth:`costs` at the pairs ``(rows[j], cols[j])`` only, shape (P,), without any matrix."""
        free = ctx.station_free_s[ctx.task_station[cols]]
        wait = np.maximum(0.0, free - ctx.at("to_station_s", rows, cols))  # ctx.wait_s at the pairs
        cost = ctx.at("to_shelf_s", rows, cols) + self.wait_weight * wait
        if self.due_weight:
            cost = cost + self._due_cost(ctx)[cols]
        if self.energy_weight:
            cost = cost + self.energy_weight * energy_price_s(ctx, ctx.at("energy", rows, cols))
        return cost

    def decide(self, ctx: DecisionContext) -> Decision:
        """Solve the rectangular assignment on :meth:`costs`; every matched feasible pair is accepted."""
        if ctx.candidates is not None:  # a large pruned epoch: the pairs only
            return self._decide_pairs(ctx)
        cost = self.costs(ctx)
        finite = np.isfinite(cost)
        big = float(cost[finite].max(initial=0.0)) * 10 + 1e6
        rows, cols = linear_sum_assignment(np.where(finite, cost, big))
        accepts = [(int(i), int(k)) for i, k in zip(rows, cols, strict=True) if finite[i, k]]
        return Decision(accepts, scores=np.where(finite, -cost, -big))

    def _decide_pairs(self, ctx: DecisionContext) -> Decision:
        """The assignment of :meth:`decide` on the candidate pairs, as a sparse matching."""
        rows, cols = ctx.candidates.rows, ctx.candidates.cols
        cost = self.pair_costs(ctx, rows, cols)
        accepts = sparse_min_cost_assignment(rows, cols, cost, ctx.n_robots)
        return Decision(accepts, scores=ctx.candidates.matrix(-cost, ctx.n_robots))
