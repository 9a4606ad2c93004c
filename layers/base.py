"""What the three layers share: a name, their agents as a Mesa AgentSet, and per-tick wall time."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from mesa import Agent
from mesa.agent import AgentSet

if TYPE_CHECKING:
    from rmfs_agents.world import Warehouse


class Layer:
    """A layer of the framework: owns agents and activates them in a fixed order each tick.

    Attributes:
        name: Layer name as in the paper.
        agents: The layer's agents, in activation order.
        seconds: Wall time spent in this layer's steps.
        last_events: Messages published during this layer's latest step (for ``model.explain()``).
    """

    name = "layer"

    def __init__(self, model: Warehouse) -> None:
        self.model = model
        self.agents = AgentSet([], random=model.random)
        self._order: list[Agent] = []  # the same agents in activation order, stepped without weak references
        self.seconds = 0.0
        self.last_events: tuple[int, int] = (0, 0)

    def add(self, agent: Agent) -> Agent:
        """Register an agent with this layer."""
        self.agents.add(agent)
        self._order.append(agent)
        return agent

    def step(self) -> None:
        """Activate this layer's agents (timed, and the bus messages it caused remembered)."""
        t0 = time.perf_counter()
        first = self.model.bus.sent
        self._step()
        self.last_events = (first + 1, self.model.bus.sent)
        self.seconds += time.perf_counter() - t0

    def _step(self) -> None:
        for agent in self._order:  # AgentSet.do's order, without its per-call weak-reference walk
            agent.step()

    def __repr__(self) -> str:
        kinds: dict[str, int] = {}
        for a in self.agents:
            kinds[type(a).__name__] = kinds.get(type(a).__name__, 0) + 1
        return f"{type(self).__name__}({', '.join(f'{k} x{n}' for k, n in kinds.items())})"
