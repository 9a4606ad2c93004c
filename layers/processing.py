"""Processing layer (paper Section 2, layer 1): order arrival, batching to stations, task creation."""

from __future__ import annotations

from typing import TYPE_CHECKING

from layers.base import Layer
from rmfs_agents.agents.order_processing import OrderProcessingAgent

if TYPE_CHECKING:
    from rmfs_agents.world import Warehouse


class ProcessingLayer(Layer):
    """Owns the :class:`~rmfs_agents.agents.OrderProcessingAgent`."""

    name = "processing"

    def __init__(self, model: Warehouse) -> None:
        super().__init__(model)
        self.order_processing = self.add(OrderProcessingAgent(model))
