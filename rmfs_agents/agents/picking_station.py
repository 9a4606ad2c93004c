"""The picking-station agent (paper Section 2, execution layer): a station with its picker and queue lane."""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

from rmfs_agents.agents.facility import Facility
from rmfs_agents.bus import Topic

if TYPE_CHECKING:
    from rmfs_agents.world import Warehouse


class PickingStationAgent(Facility):
    """A picking station with its picker: robots queue in its lane, are picked one at a time, leave.

    The robot being picked stands on the station cell; the next ones wait in the station's queue lane,
    one per cell, in arrival order. A robot given a task asks for a place (``STATION_REQUESTED``) and, if
    the station has not called it by the time it reaches the shelf, waits under the shelf (unloaded,
    movable) until the station calls it forward (``STATION_GRANTED``): never more robots come at once than
    the station cell and its lane hold, so loaded robots never queue in the aisles. A place is given back
    when the robot's pick is done. The station times each pick. While the station is closed
    (``faults.station_closures``) it starts no pick and calls nobody; the picking agent moves its tasks
    elsewhere, and their robots give their places here back.
    """

    _down_topic = Topic.STATION_CLOSED
    _up_topic = Topic.STATION_OPENED
    _grant_topic = Topic.STATION_GRANTED

    def __init__(self, model: Warehouse, index: int, cell: int) -> None:
        spans = [
            (w.start_s, w.duration_s) for w in model.config.faults.station_closures if w.station == index
        ]
        super().__init__(model, index, cell, spans)
        self.current: tuple[int, int, int] | None = None  # (robot unique id, ticks left, task id)
        self.queue: deque[tuple[int, int]] = deque()  # (robot unique id, task id) arrived, waiting
        self.busy_ticks = 0
        self.picked_items = 0
        self.picked_tasks = 0

    def step(self) -> None:
        """Start the pick of an arrived robot, or count down the pick in progress."""
        model = self.model
        if self._windows:
            self._update_service()
        bus = model.bus
        for msg in bus.receive(self.unique_id) if bus.mailboxes.get(self.unique_id) else ():
            if msg.topic is Topic.ARRIVED_AT_STATION:
                self.queue.append((msg.sender, msg.payload["task"]))
            elif msg.topic is Topic.STATION_REQUESTED:
                pay = msg.payload
                self._ticket(msg.sender, pay["at_once"], pay["drive_s"], pay["pick_s"])
            elif msg.topic is Topic.PLACE_RETURNED:
                self._done(msg.sender)
        if self.current is not None or self.queue:
            self._step_pick()
        if self.waiting:
            self._call_forward()

    def _step_pick(self) -> None:
        """Start the pick of an arrived robot, or count down the pick in progress."""
        model = self.model
        if self.current is None:
            if not self.queue or not self.in_service:
                return
            robot, task_id = self.queue.popleft()
            if model.tasks[task_id].station != self.index:  # rerouted while it waited here
                return
            ticks = model.ticks(model.pick_seconds(model.tasks[task_id]))
            self.current = (robot, max(1, ticks), task_id)
            model.bus.publish(Topic.PICK_STARTED, self.unique_id, robot, task=task_id)
        robot, left, task_id = self.current
        self.busy_ticks += 1
        left -= 1
        if left <= 0:
            task = model.tasks[task_id]
            self.picked_items += task.items
            self.picked_tasks += 1
            self.current = None
            self._done(robot)
            model.bus.publish(Topic.PICK_DONE, self.unique_id, robot, task=task_id, items=task.items)
        else:
            self.current = (robot, left, task_id)

    def _room_for(self, robot: int) -> bool:
        """Call the first waiting robot just in time: when it could not find the lane full on arrival.

        With fewer robots called than the station cell and its lane hold, at once. Beyond that, when the
        picks of the robots that must leave before it (the first ``called - capacity + 1``, in call
        order; of the pick under way, what is left) take no longer than its drive here: by then a lane
        cell is free, unless those robots arrive late themselves.
        """
        n = len(self.admitted)
        if n < self.capacity:
            return True
        need = n - self.capacity + 1
        picks = dict(self.admitted)
        if self.current is not None and self.current[0] in picks:  # the pick under way: what is left of it
            picks[self.current[0]] = self.current[1] * self.model.config.tick_s
        ahead = sum(list(picks.values())[:need])
        return ahead <= self._asked[robot][0]

    @property
    def queue_length(self) -> int:
        """Robots assigned to this station's tasks that have not been picked yet.

        The current one is included.
        """
        return int(self.model.info.station_bound[self.index])

    def __repr__(self) -> str:
        return (
            f"PickingStation({self.index}, at={self.model.layout.xy(self.c)}, bound={self.queue_length}, "
            f"waiting={[r for r, _ in self.queue]}, picking={self.current}, open={self.in_service}, "
            f"picked={self.picked_tasks} tasks / {self.picked_items} items)"
        )
