"""The message bus: topics, mailboxes, bounded history and its queries."""

from __future__ import annotations

from rmfs_agents.bus import MessageBus, Topic


def test_publish_subscribe_mailboxes_and_history() -> None:
    bus = MessageBus(history_size=5)
    got = []
    bus.subscribe(Topic.PICK_DONE, got.append)
    bus.step = 3
    m1 = bus.publish(Topic.PICK_DONE, sender=1, recipient=2, task=7)
    bus.step = 4
    bus.publish(Topic.TASK_CREATED, sender=1, task=8)
    assert got == [m1]
    assert bus.pending(2) == 1 and [m.payload["task"] for m in bus.receive(2)] == [7] and bus.pending(2) == 0
    assert [m.payload["task"] for m in bus.history(step=4)] == [8]
    assert [m.payload["task"] for m in bus.history(agent=2)] == [7]
    assert [m.payload["task"] for m in bus.history(topic="task_created")] == [8]
    assert bus.history(step=(3, 4), task=7) == [m1]
    for i in range(10):
        bus.publish(Topic.TASK_CREATED, sender=1, task=100 + i)
    assert len(bus) == 5 and bus.history()[0].payload["task"] == 105  # bounded, oldest dropped
    assert bus.counts[Topic.TASK_CREATED] == 11
    assert "task_created" in repr(bus) and "step 3" in repr(m1)
