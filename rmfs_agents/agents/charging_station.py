"""The charging-station agent (paper Section 2, execution layer): a charger with its bay and queue lane."""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

from rmfs_agents.agents.facility import Facility
from rmfs_agents.bus import Topic

if TYPE_CHECKING:
    from rmfs_agents.world import Warehouse


class ChargingStationAgent(Facility):
    """A charger with one bay and a queue lane in front of it.

    It is out of service in ``faults.charger_outages``.
    """

    _down_topic = Topic.CHARGER_DOWN
    _up_topic = Topic.CHARGER_UP

    def __init__(self, model: Warehouse, index: int, cell: int) -> None:
        spans = [(w.start_s, w.duration_s) for w in model.config.faults.charger_outages if w.charger == index]
        super().__init__(model, index, cell, spans)
        self.queue: deque[int] = deque()
        self.charging: int | None = None
        self.sessions = 0
        self.busy_ticks = 0

    def step(self) -> None:
        """Grant queued requests, track the bay, count occupancy; on an outage send its robots elsewhere."""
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
                self.queue.clear()
        for msg in bus.receive(self.unique_id):
            if msg.topic is Topic.CHARGE_REQUESTED:
                self.queue.append(msg.sender)
            elif msg.topic is Topic.CHARGING_DONE:
                self.charging = None
                self.sessions += 1
        if self.charging is None and self.queue and self.in_service:
            self.charging = self.queue.popleft()
            bus.publish(Topic.CHARGE_GRANTED, self.unique_id, self.charging, charger=self.index)
        if self.charging is not None:
            self.busy_ticks += 1

    def __repr__(self) -> str:
        return (
            f"ChargingStation({self.index}, charging={self.charging}, queue={list(self.queue)}, "
            f"in_service={self.in_service})"
        )
