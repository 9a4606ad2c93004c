"""The message bus: topics, mailboxes, bounded history and its queries."""

from __future__ import annotations

import pytest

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


def test_history_finds_agents_by_name_and_refuses_unknown_names() -> None:
    from rmfs_agents.model import RMFSModel

    model = RMFSModel(policy="greedy", seed=1, n_tasks=10)
    for _ in range(3):
        model.step()
    robot0 = model.robots[0].unique_id
    by_name = model.bus.history(agent="R0")
    assert by_name and by_name == model.bus.history(agent=robot0)
    assert all(robot0 in (m.sender, m.recipient) for m in by_name)
    assert model.bus.history(agent="picking")
    assert "picking -> R0" in " ".join(repr(m) for m in by_name)  # messages print names, not ids
    for bad in ("R99", "robot0", 10**9):
        with pytest.raises(ValueError, match="no such agent"):
            model.bus.history(agent=bad)
