"""``formula``: the control "same selection, Q = formula" of the learning tables.

The improved DQN with ``training.q_residual`` values an accept as ``Q(accept) = -cost(i, k) / tau_s +
N(s_ik)``: the time cost the accept pays at once (:func:`rmfs_agents.mdp.known_accept_q`; the empty drive
plus the predicted station wait, with the lateness and energy terms when ``reward.priority_weight`` /
``reward.energy_weight`` are set) plus what the network learns. This policy is that selection with the
network taken out (``N = 0``): every decision epoch it solves the improved DQN's work-conserving
utilitarian matching (Eq. 10-12 on :func:`~policies.learning.selection.work_conserving_scores`, the same
calls as :meth:`policies.learning.acting.QPolicy.act` acting greedily) on ``Q(accept) = -cost / tau_s``.

Beside a trained learner in a comparison table it shows what the network adds to the formula; beside
``queue_aware`` (the same cost, solved as a min-cost assignment) how far the selection code alone is from
the heuristic (they differ only where the float32 values tie or round differently). It needs no torch and
no checkpoint, and it is deterministic.
"""

from __future__ import annotations

import numpy as np

from policies.base import BasePolicy, register_policy
from policies.learning.selection import utilitarian_assignment, work_conserving_scores
from rmfs_agents.decision import Decision, DecisionContext
from rmfs_agents.fleet import ScenarioView
from rmfs_agents.mdp import known_accept_q

__all__ = ["FormulaPolicy"]


@register_policy("formula")
class FormulaPolicy(BasePolicy):
    """The improved DQN's work-conserving utilitarian selection on ``Q(accept) = -cost / tau_s``, no network.

    The cost's weights and ``tau_s`` are the scenario's ``reward`` settings (taken in :meth:`reset`), as a
    residual learner trained on the scenario would use them.
    """

    name = "formula"

    def __init__(self) -> None:
        self.tau_s = 100.0
        self.priority_weight = 0.0
        self.energy_weight = 0.0

    def reset(self, scenario: ScenarioView) -> None:
        """Take the reward's ``tau_s``, ``priority_weight`` and ``energy_weight`` from the scenario."""
        reward = scenario.config.reward
        self.tau_s = float(reward.tau_s)
        self.priority_weight = float(reward.priority_weight)
        self.energy_weight = float(reward.energy_weight)

    def decide(self, ctx: DecisionContext) -> Decision:
        """Match on ``Q(accept)``, the known part alone: as many robots as can get a task, then the best sum.

        Returns:
            The decision; ``scores`` and ``info["q_accept"]`` are ``Q(accept)`` (float64 and float32).
        """
        q_accept = known_accept_q(ctx, self.tau_s, self.priority_weight, self.energy_weight)
        values = np.asarray(q_accept, dtype=np.float64)  # as QPolicy.selection_values, work-conserving
        feas = ctx.feasible
        accepts = utilitarian_assignment(work_conserving_scores(values, feas), feas)
        return Decision(accepts=accepts, scores=values, info={"q_accept": q_accept})
