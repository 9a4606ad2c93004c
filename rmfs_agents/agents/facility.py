"""What picking stations and charging stations share: a fixed cell and out-of-service windows."""

from __future__ import annotations

from typing import TYPE_CHECKING

from mesa.discrete_space import FixedAgent

from rmfs_agents.bus import Topic

if TYPE_CHECKING:
    from rmfs_agents.world import Warehouse


def _windows(model: Warehouse, spans: list[tuple[float, float]]) -> list[tuple[int, int]]:
    """Out-of-service windows ``(start_s, duration_s)`` as ``[first tick, end tick)`` pairs."""
    return sorted((model.ticks(s), model.ticks(s + d)) for s, d in spans)


class Facility(FixedAgent):
    """A station or charger that may be out of service for configured windows (``faults`` in the config)."""

    _down_topic: Topic
    _up_topic: Topic

    def __init__(self, model: Warehouse, index: int, cell: int, windows: list[tuple[float, float]]) -> None:
        super().__init__(model)
        self.index = index
        self.c = cell
        self.cell = model.cells[cell]
        self._windows = _windows(model, windows)
        self.in_service = True

    def _update_service(self) -> None:
        """Open or close by the configured windows; announce each change on the bus."""
        t = self.model.steps
        up = not any(a <= t < b for a, b in self._windows)
        if up != self.in_service:
            self.in_service = up
            self.model.bus.publish(
                self._up_topic if up else self._down_topic, self.unique_id, index=self.index
            )
