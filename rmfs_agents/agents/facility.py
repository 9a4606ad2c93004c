"""What picking stations and charging stations share: a fixed cell, out-of-service windows, tickets.

Tickets are how a facility keeps its queue lane from spilling into the aisles: a robot asks for a place
(a request message), waits where it blocks nobody, and is called forward (a grant message) in the order
it asked, never more robots at once than the facility's own cell and its lane hold.
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

from mesa.discrete_space import FixedAgent

from rmfs_agents.bus import Topic

if TYPE_CHECKING:
    from rmfs_agents.world import Warehouse


def _windows(model: Warehouse, spans: list[tuple[float, float]]) -> list[tuple[int, int]]:
    """Out-of-service windows ``(start_s, duration_s)`` as ``[first tick, end tick)`` pairs."""
    return sorted((model.ticks(s), model.ticks(s + d)) for s, d in spans)


class Facility(FixedAgent):
    """A station or charger: out of service in configured windows (``faults``), handing out tickets.

    Attributes:
        capacity: Robots let come at once: the facility's cell plus the cells of its queue lane.
        waiting: Robots (unique ids) holding a ticket, waiting to be called, in the order they asked.
        admitted: Robots called forward and not yet done here (driving in, in the lane, being served).
    """

    _down_topic: Topic
    _up_topic: Topic
    _grant_topic: Topic

    def __init__(self, model: Warehouse, index: int, cell: int, windows: list[tuple[float, float]]) -> None:
        super().__init__(model)
        self.index = index
        self.c = cell
        self.cell = model.cells[cell]
        self._windows = _windows(model, windows)
        self.in_service = True
        self.capacity = 1 + len(model.layout.queue_cells.get(cell, ()))
        self.waiting: deque[int] = deque()
        #: Called robots in the order they were called -> the seconds they will be served here.
        self.admitted: dict[int, float] = {}
        self._asked: dict[int, tuple[float, float]] = {}  # waiting robot -> (drive s, service s)

    def _update_service(self) -> None:
        """Open or close by the configured windows; announce each change on the bus."""
        t = self.model.steps
        up = not any(a <= t < b for a, b in self._windows)
        if up != self.in_service:
            self.in_service = up
            self.model.bus.publish(
                self._up_topic if up else self._down_topic, self.unique_id, index=self.index
            )

    # ----------------------------------------------------------------------------- tickets
    def _ticket(
        self, robot: int, at_once: bool = False, drive_s: float = 0.0, service_s: float = 0.0
    ) -> None:
        """``robot`` asks for a place; it needs ``drive_s`` to come and ``service_s`` here.

        ``at_once`` admits it now even past capacity: it stands at a station already (a chained task) or
        was sent here by a closure elsewhere, and waiting for a call would keep it in the way.
        """
        if robot in self.waiting:
            return
        if robot in self.admitted:  # it asks again for the place it holds: call it again (idempotent)
            self.model.bus.publish(self._grant_topic, self.unique_id, robot, index=self.index)
            return
        if at_once:
            self.admitted[robot] = service_s
            self.model.bus.publish(self._grant_topic, self.unique_id, robot, index=self.index)
        else:
            self.waiting.append(robot)
            self._asked[robot] = (drive_s, service_s)

    def _done(self, robot: int) -> None:
        """``robot`` has left, or gave up its place or request: the place goes to the next one waiting."""
        self.admitted.pop(robot, None)
        if robot in self.waiting:
            self.waiting.remove(robot)
            del self._asked[robot]

    def _forget_tickets(self) -> None:
        """Out of service: every ticket lapses (the robots are sent elsewhere)."""
        self.waiting.clear()
        self.admitted.clear()
        self._asked.clear()

    def _room_for(self, robot: int) -> bool:
        """Whether the first waiting robot may be called now: while fewer are called than the cells hold."""
        return len(self.admitted) < self.capacity

    def _call_forward(self) -> None:
        """Call waiting robots forward, in order, while there is room and the facility is in service."""
        bus = self.model.bus
        while self.waiting and self.in_service and self._room_for(self.waiting[0]):
            robot = self.waiting.popleft()
            self.admitted[robot] = self._asked.pop(robot)[1]
            bus.publish(self._grant_topic, self.unique_id, robot, index=self.index)
