"""The message bus: how the agents of the three layers talk (paper Section 2, Fig. 2).

Every interaction of the allocation cycle is a typed :class:`Message` on a :class:`Topic`. Agents
subscribe to topics (publish/subscribe) or read their direct mailbox (``recipient=<agent id>``).
Delivery is synchronous into mailboxes; an agent handles its mail when it steps, so no agent mutates
another agent's state directly. A bounded history keeps the latest messages for inspection and can
be queried by step, agent and topic.

Messages are only sent when something happens (no per-tick chatter), so the bus stays off the hot
path of a large fleet.
"""

from __future__ import annotations

from collections import defaultdict, deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any


class Topic(StrEnum):
    """Message topics of the allocation cycle, in the order a task meets them."""

    ORDER_ARRIVED = "order_arrived"
    TASK_CREATED = "task_created"
    TASK_OFFERED = "task_offered"
    TASK_ACCEPTED = "task_accepted"
    TASK_REFUSED = "task_refused"
    TASK_ASSIGNED = "task_assigned"
    SHELF_PICKED_UP = "shelf_picked_up"
    STATION_REQUESTED = "station_requested"
    STATION_GRANTED = "station_granted"
    PLACE_RETURNED = "place_returned"
    ARRIVED_AT_STATION = "arrived_at_station"
    PICK_STARTED = "pick_started"
    PICK_DONE = "pick_done"
    SHELF_RETURNED = "shelf_returned"
    TASK_COMPLETED = "task_completed"
    CHARGE_ORDERED = "charge_ordered"
    BATTERY_LOW = "battery_low"
    CHARGE_REQUESTED = "charge_requested"
    CHARGE_GRANTED = "charge_granted"
    CHARGING_STARTED = "charging_started"
    CHARGING_DONE = "charging_done"
    CONGESTION_UPDATE = "congestion_update"
    LIVELOCK = "livelock"
    ROBOT_FAULT = "robot_fault"
    ROBOT_REPAIRED = "robot_repaired"
    TASK_RELEASED = "task_released"
    TASK_REROUTED = "task_rerouted"
    STATION_CLOSED = "station_closed"
    STATION_OPENED = "station_opened"
    CHARGER_DOWN = "charger_down"
    CHARGER_UP = "charger_up"
    CYCLE_COMPLETE = "cycle_complete"


@dataclass(slots=True)
class Message:
    """One message.

    Attributes:
        topic: What happened.
        sender: Unique id of the sending agent.
        step: Model step at which it was sent.
        recipient: Unique id of the addressee for a direct message, ``None`` for a broadcast.
        payload: Topic-specific data (task id, robot id, station, ...).
        seq: Sequence number on the bus (total order).
    """

    topic: Topic
    sender: int
    step: int
    recipient: int | None = None
    payload: dict[str, Any] = field(default_factory=dict)
    seq: int = 0
    #: The bus's display names by unique id (shared, filled by the model): how the message prints.
    names: dict[int, str] | None = field(default=None, repr=False, compare=False)

    def __repr__(self) -> str:
        names = self.names or {}
        to = f" -> {names.get(self.recipient, self.recipient)}" if self.recipient is not None else ""
        body = ", ".join(f"{k}={v}" for k, v in self.payload.items())
        who = names.get(self.sender, self.sender)
        return f"<#{self.seq} step {self.step} {self.topic.value}: {who}{to} ({body})>"


Handler = Callable[[Message], None]


class MessageBus:
    """Topic publish/subscribe plus per-agent mailboxes, with a bounded, queryable history.

    Args:
        history_size: Messages kept for inspection (oldest dropped first); 0 keeps none.
    """

    def __init__(self, history_size: int = 5000) -> None:
        self._subscribers: dict[Topic, list[Handler]] = defaultdict(list)
        #: Each agent's mailbox by unique id. Agents that step every tick look with
        #: ``bus.mailboxes.get(uid)`` before draining (no call on the ticks without mail); read only.
        self.mailboxes: dict[int, deque[Message]] = defaultdict(deque)
        self._history: deque[Message] = (
            deque(maxlen=history_size or None) if history_size else deque(maxlen=0)
        )
        self.counts: dict[Topic, int] = defaultdict(int)
        self._seq = 0
        self.step = 0
        #: Display name by unique id (``R0``, ``P1``, ``picking``...), filled by the model once its agents
        #: exist: messages print with them and :meth:`history` takes them for ``agent``.
        self.names: dict[int, str] = {}

    def subscribe(self, topic: Topic, handler: Handler) -> None:
        """Call ``handler(message)`` for every message published on ``topic``."""
        self._subscribers[topic].append(handler)

    def publish(self, topic: Topic, sender: int, recipient: int | None = None, **payload: Any) -> Message:
        """Send a message: to ``recipient``'s mailbox if given, and to every subscriber of ``topic``."""
        self._seq += 1
        msg = Message(topic, sender, self.step, recipient, payload, self._seq, self.names)
        self.counts[topic] += 1
        self._history.append(msg)
        if recipient is not None:
            self.mailboxes[recipient].append(msg)
        for handler in self._subscribers.get(topic, ()):
            handler(msg)
        return msg

    def receive(self, agent_id: int) -> Iterator[Message]:
        """Drain and yield the mailbox of ``agent_id`` in arrival order."""
        box = self.mailboxes.get(agent_id)
        while box:
            yield box.popleft()

    def pending(self, agent_id: int) -> int:
        """Messages waiting in the mailbox of ``agent_id``."""
        box = self.mailboxes.get(agent_id)
        return len(box) if box else 0

    def history(
        self,
        step: int | tuple[int, int] | None = None,
        topic: Topic | str | None = None,
        agent: int | str | None = None,
        **payload: Any,
    ) -> list[Message]:
        """Messages still in the history that match all given filters.

        Args:
            step: One step, or an inclusive ``(first, last)`` range.
            topic: A topic (or its string value).
            agent: Sender or recipient: a display name (``"R0"``, ``"P1"``, ``"picking"``) or a unique id.
            **payload: Payload fields that must be equal (e.g. ``task=12``).

        Raises:
            ValueError: ``agent`` names no agent of the model.
        """
        if isinstance(topic, str) and not isinstance(topic, Topic):
            topic = Topic(topic)
        if agent is not None:
            agent = self.agent_id(agent)
        lo, hi = (step, step) if isinstance(step, int) else (step or (None, None))
        out = []
        for m in self._history:
            if lo is not None and not (lo <= m.step <= hi):
                continue
            if topic is not None and m.topic is not topic:
                continue
            if agent is not None and m.sender != agent and m.recipient != agent:
                continue
            if payload and any(m.payload.get(k) != v for k, v in payload.items()):
                continue
            out.append(m)
        return out

    def agent_id(self, agent: int | str) -> int:
        """The unique id of ``agent``, given by its display name or its id.

        Raises:
            ValueError: no agent of the model has that name or id.
        """
        if self.names:
            if isinstance(agent, str):
                for uid, name in self.names.items():
                    if name == agent:
                        return uid
            elif isinstance(agent, int) and not isinstance(agent, bool) and agent in self.names:
                return agent
            robots = sum(1 for n in self.names.values() if n[:1] == "R" and n[1:].isdigit())
            raise ValueError(
                f"bus.history: agent = {agent!r}: no such agent; the names are R0..R{robots - 1} (robots), "
                "P0.. (stations), C0.. (chargers), S0.. (shelves), orders, picking, info, env, or an agent's "
                "unique id"
            )
        if isinstance(agent, int) and not isinstance(agent, bool):
            return agent
        raise ValueError(f"bus.history: agent = {agent!r}: this bus has no agent names to look it up by")

    @property
    def sent(self) -> int:
        """Messages published so far (the sequence number of the latest one)."""
        return self._seq

    def __len__(self) -> int:
        return len(self._history)

    def __repr__(self) -> str:
        top = sorted(self.counts.items(), key=lambda kv: -kv[1])[:4]
        counts = ", ".join(f"{t.value}={n}" for t, n in top)
        return f"MessageBus(sent={self._seq}, kept={len(self._history)}, {counts})"
