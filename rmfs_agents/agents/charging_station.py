"""The charging-station agent (paper Section 2, execution layer): a charger, its bay, its lane and tickets.

A charger hands out places the way real RMFS charging managers do: a robot below the threshold asks for
one (``CHARGE_REQUESTED``) and waits parked off the aisles; the charger calls robots forward
(``CHARGE_GRANTED``) in the order they asked, never more than its bay and its queue lane can hold, so
a robot drives to the charger only when there is a cell for it there. Robots never stand in the aisle
waiting for a charger.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from rmfs_agents.agents.facility import Facility
from rmfs_agents.bus import Topic

if TYPE_CHECKING:
    from rmfs_agents.world import Warehouse


class ChargingStationAgent(Facility):
    """A charger with one bay and a queue lane in front of it, handing out tickets.

    It is out of service in ``faults.charger_outages``: then it sends its robots elsewhere and forgets
    every ticket.

    Attributes:
        queue: The robots holding a ticket and waiting to be called (:attr:`Facility.waiting`).
        charging: The robot on the bay, charging (``None`` if the bay is free).
        sessions: Charging sessions completed.
        busy_ticks: Ticks a robot was charging on the bay.
    """

    _down_topic = Topic.CHARGER_DOWN
    _up_topic = Topic.CHARGER_UP
    _grant_topic = Topic.CHARGE_GRANTED

    def __init__(self, model: Warehouse, index: int, cell: int) -> None:
        spans = [(w.start_s, w.duration_s) for w in model.config.faults.charger_outages if w.charger == index]
        super().__init__(model, index, cell, spans)
        self.queue = self.waiting
        self.charging: int | None = None
        self.sessions = 0
        self.busy_ticks = 0

    def step(self) -> None:
        """Take requests and departures, call waiting robots forward while there is room, count the bay."""
        model = self.model
        bus = model.bus
        if self._windows:
            was = self.in_service
            self._update_service()
            if was and not self.in_service:
                for r in model.robots:
                    if r.charger == self.index:
                        bus.publish(Topic.CHARGER_DOWN, self.unique_id, r.unique_id, index=self.index)
                self.charging = None
                self._forget_tickets()
        for msg in bus.receive(self.unique_id) if bus.mailboxes.get(self.unique_id) else ():
            if msg.topic is Topic.CHARGE_REQUESTED:
                if self.in_service:
                    self._ticket(msg.sender)
            elif msg.topic is Topic.CHARGING_STARTED:
                self.charging = msg.sender
            elif msg.topic is Topic.CHARGING_DONE:
                if self.charging == msg.sender:
                    self.charging = None
                self._done(msg.sender)
                self.sessions += 1
        if self.waiting:
            self._call_forward()
        if self.charging is not None:
            self.busy_ticks += 1

    def __repr__(self) -> str:
        return (
            f"ChargingStation({self.index}, charging={self.charging}, admitted={sorted(self.admitted)}, "
            f"queue={list(self.queue)}, in_service={self.in_service})"
        )
