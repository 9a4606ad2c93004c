"""The market mechanism of the paper's ref. [14]: auctions over a robot's marginal cost.

:class:`MarketPolicy` (:mod:`.market`) combines the auction rules (:mod:`.auction`, :mod:`.balanced_auction`)
and the planner (:mod:`.planner`); the cost model is shared with ``ssi`` (:mod:`policies.task_costs`).
"""

from __future__ import annotations

from policies.market.market import MarketPolicy

__all__ = ["MarketPolicy"]
