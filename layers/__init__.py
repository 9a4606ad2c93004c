"""The three layers of the paper's collaborative multi-agent framework (Section 2, Fig. 2).

``Warehouse.step()`` runs them in this order every tick: :class:`ProcessingLayer`,
:class:`SchedulingLayer`, :class:`ExecutionLayer`. Each layer owns (creates and activates) its agents.
"""

from layers.execution import ExecutionLayer
from layers.processing import ProcessingLayer
from layers.scheduling import SchedulingLayer

__all__ = ["ExecutionLayer", "ProcessingLayer", "SchedulingLayer"]
