"""Readable views of the last tick, for Jupyter cells, the teaching demo, the app and debugging.

Every face numbers the robots the same way: ``R0`` ... ``R{N-1}``, by their row ``robot.idx`` in the fleet
registry (the ``i`` of the paper's robot ``i``), never by their Mesa ``unique_id``. The other agents get short
names too: ``P3`` (picking station 3), ``C1`` (charger 1), ``S12`` (shelf 12), ``orders``, ``picking``,
``info``, ``env`` (the letters of the ASCII map: :mod:`rmfs_agents.warehouse.layout`)::

    from rmfs_agents.measures.explain import AgentNames, explain

    print(explain(model))                 # short: counts per layer, one example message each, the decision
    print(explain(model, verbose=True))   # every message and every robot of the decision
    names = AgentNames(model)
    for m in model.bus.history(task=0):
        print(names.message(m))           # "#12 step 1 task_assigned: picking -> R3 (task=0, robot=R3)"
"""

from __future__ import annotations

import weakref
from collections import Counter
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rmfs_agents.bus import Message
    from rmfs_agents.world import Warehouse

#: Longest line of the short :func:`explain`.
LINE_WIDTH = 110
#: Most lines of the short :func:`explain`.
MAX_LINES = 20
#: A list payload longer than this is shown as a count in short views (``175 tasks``).
MAX_LIST = 5


def robot_label(idx: int) -> str:
    """The display name of the robot in registry row ``idx``: ``R<idx>``."""
    return f"R{int(idx)}"


class AgentNames:
    """Short display names of a model's agents, and message formatting with them.

    Args:
        model: The model whose agents to name.

    Attributes:
        names: Display name by Mesa ``unique_id``.
        robot_idx: Registry row (``robot.idx``, 0..N-1) by Mesa ``unique_id``, for the robots.
        n_robots: Fleet size N.
    """

    def __init__(self, model: Warehouse) -> None:
        names: dict[int, str] = {}
        for attr, label in (
            ("order_processing", "orders"),
            ("picking", "picking"),
            ("info", "info"),
            ("env", "env"),
        ):
            agent = getattr(model, attr, None)
            if agent is not None:
                names[agent.unique_id] = label
        for shelf in getattr(model, "shelves", ()):
            names[shelf.unique_id] = f"S{shelf.shelf_id}"
        for station in getattr(model, "stations", ()):
            names[station.unique_id] = f"P{station.index}"
        for charger in getattr(model, "chargers", ()):
            names[charger.unique_id] = f"C{charger.index}"
        self.robot_idx: dict[int, int] = {r.unique_id: r.idx for r in model.robots}
        for uid, idx in self.robot_idx.items():
            names[uid] = robot_label(idx)
        self.names = names
        self.n_robots = len(self.robot_idx)

    def agent(self, unique_id: int | None) -> str:
        """The display name of the agent with this Mesa id (the id itself for an unknown agent)."""
        if unique_id is None:
            return "all"
        return self.names.get(int(unique_id), str(unique_id))

    def robot_row(self, unique_id: int) -> int:
        """The registry row (0..N-1) of the robot with this Mesa id."""
        return self.robot_idx[int(unique_id)]

    def robot_in(self, msg: Message, value: Any) -> str:
        """The display name of a ``robot=`` payload value of ``msg``.

        Robot messages carry the robot's row (``robot=self.idx``), a few scheduling messages its Mesa id. A
        value that is the Mesa id or the row of the message's sender or recipient robot is that robot; else a
        known Mesa id of a robot, else a row in 0..N-1.
        """
        if not isinstance(value, int) or isinstance(value, bool):
            return str(value)
        ends = [u for u in (msg.sender, msg.recipient) if u is not None and u in self.robot_idx]
        for uid in ends:
            if value == uid or value == self.robot_idx[uid]:
                return robot_label(self.robot_idx[uid])
        if value in self.robot_idx:
            return robot_label(self.robot_idx[value])
        if 0 <= value < self.n_robots:
            return robot_label(value)
        return str(value)

    def payload(self, msg: Message, *, short: bool = False) -> str:
        """The payload of ``msg`` as ``key=value`` pairs, robots as ``R<idx>``.

        Args:
            msg: The message.
            short: Show a list longer than :data:`MAX_LIST` as its length (``175 tasks``).
        """
        parts = []
        for key, value in msg.payload.items():
            if key == "robot":
                parts.append(f"robot={self.robot_in(msg, value)}")
            elif key == "robots" and isinstance(value, list | tuple):
                shown = [
                    robot_label(v) if isinstance(v, int) and 0 <= v < self.n_robots else str(v) for v in value
                ]
                if short and len(shown) > MAX_LIST:
                    parts.append(f"{len(shown)} robots")
                else:
                    parts.append(f"robots=[{', '.join(shown)}]")
            elif short and isinstance(value, list | tuple) and len(value) > MAX_LIST:
                parts.append(f"{len(value)} {key}" if key.endswith("s") else f"{key}=[{len(value)} items]")
            else:
                parts.append(f"{key}={value}")
        return ", ".join(parts)

    def message(self, msg: Message, *, short: bool = False, step: bool = True) -> str:
        """One message: ``#280 step 1 task_assigned: picking -> R0 (task=0, robot=R0)``.

        Args:
            msg: The message.
            short: Summarise long lists as counts (see :meth:`payload`).
            step: Include the step.
        """
        to = f" -> {self.agent(msg.recipient)}" if msg.recipient is not None else ""
        when = f" step {msg.step}" if step else ""
        body = self.payload(msg, short=short)
        return f"#{msg.seq}{when} {msg.topic.value}: {self.agent(msg.sender)}{to}" + (
            f" ({body})" if body else ""
        )


_NAMES: weakref.WeakKeyDictionary[Any, AgentNames] = weakref.WeakKeyDictionary()


def agent_names(model: Warehouse) -> AgentNames:
    """The :class:`AgentNames` of ``model`` (built once per model and cached)."""
    try:
        names = _NAMES.get(model)
    except TypeError:  # not weak-referenceable
        return AgentNames(model)
    if names is None or names.n_robots != len(model.robots):
        names = AgentNames(model)
        _NAMES[model] = names
    return names


def _clip(line: str, width: int | None) -> str:
    if width is None or len(line) <= width:
        return line
    return line[: width - 3].rstrip() + "..."


def explain(model: Warehouse, verbose: bool = False, max_messages: int | None = None) -> str:
    """Text account of the last tick: each layer's messages and the allocation decision, if any.

    The short account (the default) fits a screen: at most :data:`MAX_LINES` lines of at most
    :data:`LINE_WIDTH` characters; per layer the message count by topic and one example, offered tasks as
    counts, and as many robots of the decision as fit. ``verbose=True`` lists every message with its full
    payload and every robot of the decision. Robots are ``R0`` ... ``R{N-1}`` (:class:`AgentNames`).

    Args:
        model: The model, after at least one step.
        verbose: Everything instead of the short account.
        max_messages: Messages shown per layer (default: 1 short, all verbose).

    Returns:
        The text, lines separated by newlines.
    """
    names = agent_names(model)
    width = None if verbose else LINE_WIDTH
    per_layer = max_messages if max_messages is not None else (None if verbose else 1)
    lines = [
        f"step {model.steps} (t = {model.time_s:.0f} s): "
        f"{model.picking.completed}/{len(model.tasks)} tasks done"
    ]
    states = Counter(r.state.name.lower() for r in model.robots)
    lines.append(
        "  robots: " + ", ".join(f"{n} {state}" for state, n in sorted(states.items(), key=lambda sn: -sn[1]))
    )
    history = {m.seq: m for m in model.bus.history(step=model.steps)}
    for layer in model.layers:
        first, last = layer.last_events
        msgs = [history[s] for s in range(first, last + 1) if s in history]
        counts = ", ".join(f"{topic.value} {n}" for topic, n in Counter(m.topic for m in msgs).items())
        lines.append(f"  {layer.name} layer: {len(msgs)} messages" + (f": {counts}" if counts else ""))
        shown = msgs if per_layer is None else msgs[:per_layer]
        prefix = "    " if verbose else "    e.g. "
        lines += [prefix + names.message(m, short=not verbose, step=verbose) for m in shown]
        if verbose and len(msgs) > len(shown):
            lines.append(f"    ... {len(msgs) - len(shown)} more")
    rec = model.decisions[-1] if model.decisions else None
    if rec is not None and rec.context.step == model.steps:
        lines += _decision_lines(rec, budget=None if verbose else MAX_LINES - len(lines))
    return "\n".join(_clip(line, width) for line in lines)


def _decision_lines(rec: Any, budget: int | None) -> list[str]:
    """The decision part of :func:`explain`; at most ``budget`` lines when given."""
    ctx = rec.context
    rows = [int(r) for r in ctx.robot_rows]
    n_offers = int(ctx.n_robots * ctx.n_tasks)
    out = [
        f"  decision by {rec.policy!r}: {ctx.n_robots} free robots x {ctx.n_tasks} open tasks "
        f"({n_offers} offers, {int(ctx.feasible.sum())} feasible); {len(rec.assigned)} assigned"
    ]
    assigned = dict(rec.assigned)
    charged = dict(getattr(rec, "charged", []))
    robot_lines = []
    for i in sorted(range(ctx.n_robots), key=lambda i: (i not in assigned, rows[i])):
        who = f"{robot_label(rows[i])} (battery {ctx.robot_battery[i]:.1f}%)"
        if i in assigned:
            k = assigned[i]
            why = f"score {rec.decision.scores[i, k]:.3f}, " if rec.decision.scores is not None else ""
            travel, energy = float(ctx.at("travel_s", i, k)), float(ctx.at("energy", i, k))  # no matrix built
            robot_lines.append(
                f"    {who} ACCEPTS task {int(ctx.task_ids[k])}: {why}travel {travel:.0f}s, "
                f"G_k {energy:.2f}%, Eq.7 reward {rec.rewards[i, k]:.3f}"
            )
        elif i in charged:
            robot_lines.append(f"    {who} CHARGES NOW to {charged[i]:.0f}% (charging as a decision)")
        else:
            robot_lines.append(f"    {who} refuses all {int(ctx.feasible[i].sum())} feasible offers")
    tail = []
    if rec.conflicts:
        tail.append(f"    {rec.conflicts} conflicting accepts resolved (two robots, one task)")
    if budget is not None:
        room = max(0, budget - len(out) - len(tail))
        if len(robot_lines) > room:
            keep = max(0, room - 1)
            more = len(robot_lines) - keep
            robot_lines = robot_lines[:keep] + [
                f"    ... {more} more robots (explain(verbose=True) lists all)"
            ]
    return out + robot_lines + tail
