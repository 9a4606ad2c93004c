"""Market-mechanism baseline ``market``: the four-stage balanced heuristic auction of the paper's ref [14].

Yuan, Li, Wang, He (2021), "Multirobot Task Allocation in e-Commerce Robotic Mobile Fulfillment
Systems", Mathematical Problems in Engineering, 6308950. This module holds the registered policy,
:class:`MarketPolicy`; its parts live one concept per module (``docs/market.md`` gives the rules):

* :mod:`policies.task_costs`: the task time-cost model with task correlation (:func:`follow_costs`);
* :mod:`policies.market.auction`: the allocation book, one auction round, the plain SSI auction;
* :mod:`policies.market.balanced_auction`: the four stages of ref [14] (:func:`balanced_auction`);
* :mod:`policies.market.planner`: the simulation side, shared with :mod:`policies.ssi`
  (:class:`SequencePlanner`, :class:`PlanningInstance`);
* :mod:`rmfs_agents.fleet`: everything the planners read of the fleet, the read-only snapshot
  ``ctx.fleet`` (:class:`~rmfs_agents.fleet.FleetSnapshot`) of the decision context.

The names users imported from here before the split (``follow_costs``, ``sequence_costs``,
``ssi_auction``, ``balanced_auction``, ``PlanningInstance``, ``SequencePlanner``) are re-exported.
"""

from __future__ import annotations

from typing import Any

from policies.base import register_policy
from policies.market.auction import sequence_costs, ssi_auction
from policies.market.balanced_auction import balanced_auction
from policies.market.planner import PlanningInstance, SequencePlanner
from policies.task_costs import follow_costs

__all__ = [
    "MarketPolicy",
    "PlanningInstance",
    "SequencePlanner",
    "balanced_auction",
    "follow_costs",
    "sequence_costs",
    "ssi_auction",
]


@register_policy("market")
class MarketPolicy(SequencePlanner):
    """The four-stage balanced heuristic auction of ref [14], as a sequence planner.

    Args:
        initial: Stage 1 (each robot starts with its nearest task).
        correlation: Stage 2 (append correlated tasks after stage 1).
        chain_after_win: Append strongly correlated tasks after every auction win.
        station_balance: Stage 3 auctions the least-loaded station first.
        balance_moves: Stage 4's maximal number of task moves (0: off).
        balance_candidates: Receivers tried per move in stage 4.
        nearest_by: Stage 1's measure: ``distance`` (the paper: shortest distance) or ``cost``.
        **kwargs: :class:`SequencePlanner` options (``replan_on_idle``, ``chain_overhead_s``,
            ``task_overhead_s``).

    Raises:
        ValueError: ``nearest_by`` is neither ``distance`` nor ``cost``.
    """

    def __init__(
        self,
        initial: bool = True,
        correlation: bool = True,
        chain_after_win: bool = True,
        station_balance: bool = True,
        balance_moves: int = 200,
        balance_candidates: int = 3,
        nearest_by: str = "distance",
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        if nearest_by not in ("distance", "cost"):
            raise ValueError(f"market: nearest_by must be 'distance' or 'cost', got {nearest_by!r}")
        self.options = dict(
            initial=initial,
            correlation=correlation,
            chain_after_win=chain_after_win,
            station_balance=station_balance,
            balance_moves=int(balance_moves),
            balance_candidates=int(balance_candidates),
        )
        self.nearest_by = nearest_by

    def plan(self, inst: PlanningInstance) -> list[list[int]]:
        """Run :func:`balanced_auction` on the instance.

        Args:
            inst: The plannable robots and open tasks with their costs.

        Returns:
            Task indices (into ``inst.task_ids``) in execution order, per robot of ``inst.rows``.
        """
        return balanced_auction(
            inst.avail,
            inst.first,
            inst.follow,
            inst.shelf,
            inst.station,
            inst.pick,
            n_stations=inst.n_stations,
            station_load=inst.station_load,
            first_dist=inst.first_dist if self.nearest_by == "distance" else None,
            **self.options,
        )
