"""The shelf agent (paper Section 2, execution layer): a movable shelf with its SKUs."""

from __future__ import annotations

from typing import TYPE_CHECKING

from mesa.discrete_space import CellAgent

from rmfs_agents.bus import Message, Topic

if TYPE_CHECKING:
    from rmfs_agents.world import Warehouse


class ShelfAgent(CellAgent):
    """A movable shelf with its SKUs. It sits on its storage cell or rides on a robot."""

    def __init__(self, model: Warehouse, shelf_id: int, cell: int, skus: list[int]) -> None:
        super().__init__(model)
        self.shelf_id = shelf_id
        self.home = cell
        self.skus = skus
        self.carried_by: int | None = None
        self.trips = 0
        self.cell = model.cells[cell]

    def receive(self, msg: Message) -> None:
        """React to ``SHELF_PICKED_UP`` / ``SHELF_RETURNED`` addressed to this shelf (shelves do not step)."""
        if msg.topic is Topic.SHELF_PICKED_UP:
            self.carried_by = msg.sender
            self.trips += 1
        else:
            self.carried_by = None

    @property
    def at_home(self) -> bool:
        """Whether the shelf stands on its storage cell."""
        return self.carried_by is None

    def __repr__(self) -> str:
        where = "home" if self.carried_by is None else f"on robot {self.carried_by}"
        return f"Shelf({self.shelf_id}, {where}, skus={len(self.skus)}, trips={self.trips})"
