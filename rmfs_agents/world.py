"""What the agents, layers, KPIs and inspection helpers may read of the model: :class:`Warehouse`.

The agents live below the model in the import graph (``docs/architecture.md``): they are built by the
layers, which the model builds, so they must not import :mod:`rmfs_agents.model`. They type their
``model`` as this protocol instead, and the protocol lists in one place what an agent may use of the
model it lives in. :class:`rmfs_agents.model.RMFSModel` satisfies it.

The agents' own types (robots, stations, the scheduling agents) are ``Any`` here: naming them would
make this module import the agents back.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    import numpy as np
    from mesa.discrete_space import Cell

    from rmfs_agents.bus import MessageBus
    from rmfs_agents.config import ScenarioConfig
    from rmfs_agents.entities import Task
    from rmfs_agents.warehouse.layout import Layout


class Warehouse(Protocol):
    """The model as the agents see it (a ``mesa.Model`` with these attributes).

    Attributes:
        config: The validated scenario.
        layout: The warehouse grid with its cached distance fields.
        bus: The message bus all agents talk through.
        cells: Mesa cell of each flat cell index.
        station_at: Flat cell -> picking-station index.
        rng: The model's numpy generator (all randomness flows from the one seed).
        steps: Ticks done so far.
        time_s: Simulated seconds.
        time_scale_s: Seconds across the warehouse (feature normalisation).
        energy_scale: Battery percent of a long loaded task (feature normalisation).
        info, env, picking, order_processing: The scheduling and processing agents.
        robots, shelves, stations, chargers: The execution agents, in index order.
        policy: The allocation policy.
    """

    config: ScenarioConfig
    layout: Layout
    bus: MessageBus
    cells: list[Cell]
    station_at: dict[int, int]
    rng: np.random.Generator
    steps: int
    time_s: float
    time_scale_s: float
    energy_scale: float
    info: Any
    env: Any
    picking: Any
    order_processing: Any
    robots: list[Any]
    shelves: list[Any]
    stations: list[Any]
    chargers: list[Any]
    policy: Any

    @property
    def tasks(self) -> dict[int, Task]:
        """All tasks of the cycle by id."""
        ...

    def ticks(self, seconds: float) -> int:
        """Whole ticks that ``seconds`` take (rounded up)."""
        ...

    def pick_seconds(self, task: Task) -> float:
        """Picker time for a task."""
        ...

    def fault_interval_ticks(self) -> float:
        """Ticks from now until a robot's next breakdown (infinity if off)."""
        ...

    def invariant_violation(self, what: str) -> None:
        """Record a broken invariant."""
        ...
