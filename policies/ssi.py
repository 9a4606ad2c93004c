"""Sequential single-item auction ``ssi``: a plain market baseline, as a sequence planner.

Every round, every robot bids on every unallocated task and the lowest bid wins that one task, which
is appended to the winner's sequence (Koenig, Tovey, Lagoudakis et al., "The power of sequential
single-item auctions for agent coordination", AAAI 2006). Two bid rules:

* ``minisum``: bid = the added time cost of the task after the robot's sequence (minimises total work);
* ``minimax``: bid = the robot's finish time with the task (minimises the makespan).

Costs come from the same correlated time-cost model as ``market``
(:func:`policies.market.market.follow_costs`),
so the two differ only in the mechanism; re-planning works as in
:class:`policies.market.market.SequencePlanner`.
"""

from __future__ import annotations

from typing import Any

from policies.base import register_policy
from policies.market.auction import ssi_auction
from policies.market.planner import PlanningInstance, SequencePlanner


@register_policy("ssi")
class SSIPolicy(SequencePlanner):
    """Sequential single-item auction over all open tasks.

    Args:
        rule: ``minisum`` or ``minimax``.
        **kwargs: :class:`~policies.market.market.SequencePlanner` options (``replan_on_idle``,
            ``chain_overhead_s``, ``task_overhead_s``).
    """

    def __init__(self, rule: str = "minisum", **kwargs: Any) -> None:
        if rule not in ("minisum", "minimax"):
            raise ValueError(f"ssi: rule must be 'minisum' or 'minimax', got {rule!r}")
        super().__init__(**kwargs)
        self.rule = rule

    def plan(self, inst: PlanningInstance) -> list[list[int]]:
        """Run :func:`policies.market.market.ssi_auction` on the instance."""
        return ssi_auction(inst.avail, inst.first, inst.follow, self.rule)
