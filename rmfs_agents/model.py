"""The RMFS model: a ``mesa.Model`` that runs the paper's three layers on a message bus.

``RMFSModel()`` is the paper's scenario with the config's default policy, ``improved_dqn`` (the shipped
checkpoint; without torch, the error says how to install it). It works step by step in Python
(``model.step()``, ``model.explain()``, ``model.bus.history(...)``), for whole allocation cycles
(``model.run()``, ``model.summary()``), and with ``mesa.batch_run`` on the flat override names::

    from mesa import batch_run
    batch_run(
        RMFSModel,
        parameters={"policy": ["greedy", "hungarian"], "n_tasks": [60, 180], "seed": range(5)},
        iterations=1,
        max_steps=20_000,
        number_processes=1,
    )

All randomness flows from one seed (``config.seed`` or ``seed=``): same seed, same results.
"""

from __future__ import annotations

import difflib
import math
import time
from pathlib import Path
from typing import Any

import mesa
import numpy as np
from mesa.discrete_space import OrthogonalVonNeumannGrid

from layers import ExecutionLayer, ProcessingLayer, SchedulingLayer
from policies.base import Policy, is_policy_spec, make_policy, policy_parameters, registered_policies
from rmfs_agents.bus import MessageBus, Topic
from rmfs_agents.config import ConfigError, ScenarioConfig, build_config, whole_number
from rmfs_agents.decision import Decision, DecisionRecord
from rmfs_agents.measures.bound import bound_from_tasks, start_batteries, task_arrays
from rmfs_agents.measures.explain import AgentNames
from rmfs_agents.measures.metrics import KPICollector, compute_summary, rollout_cost
from rmfs_agents.process import startup_done
from rmfs_agents.snapshot import Snapshot
from rmfs_agents.warehouse.feasibility import check_scenario
from rmfs_agents.warehouse.layout import LayoutError
from rmfs_agents.warehouse.layout_generator import build_layout

#: Every this many ticks (and at the end) the invariant check reads every robot's cell and battery from the
#: registry; in between it checks the tick's moves only (``RMFSModel._check_moves``).
FULL_CHECK_TICKS = 32


def _forget_mesa_registry(model: mesa.Model) -> None:
    """Let a finished model be garbage-collected like any other object.

    Mesa 3.3 counts agent ids in ``mesa.Agent._ids``, a class-level dict keyed by the model, which keeps
    every model that ever created an agent alive for the whole process (mesa issue #3179, fixed upstream by
    mesa PR #3180). Mesa 3.3 has no public API to drop that entry (``Model.remove_all_agents`` and
    ``Agent.remove`` only deregister agents from the model), so this one place drops it, and does nothing
    on a Mesa without that dict. No agent is created after the cycle ends, so no id is reused.
    """
    ids = getattr(mesa.Agent, "_ids", None)
    if isinstance(ids, dict):
        ids.pop(model, None)


class WarehouseGrid(OrthogonalVonNeumannGrid):
    """Mesa's von Neumann grid, without the cells' neighbour links until someone asks for them.

    Robots move by the layout's own neighbour lists (``Layout.neighbors``, PIBT), never by Mesa's
    ``cell.neighborhood``. Building those links for every cell took about a sixth of a paper cycle's wall
    time, and they were pickled with every rollout copy. :meth:`connect_neighbors` builds them, the same
    as Mesa would, for code that wants Mesa's neighbourhoods.
    """

    _connected = False
    _empty_cache: tuple[np.ndarray, np.ndarray] | None = None

    def __getstate__(self) -> dict[str, Any]:
        """Mesa's state, without the flat view of the ``empty`` layer (a copy's view is made anew)."""
        state = super().__getstate__()
        state.pop("_empty_cache", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Mesa's, then every cell back in the grid's one cell class.

        Mesa 3.3 unpickles each cell into a class of its own and gives only the first cell's class the
        property layers' descriptors, so on a copy ``cell.empty`` failed for every other cell.
        """
        super().__setstate__(state)
        klass = self.cell_klass
        for cell in self._cells.values():
            if type(cell) is not klass:
                cell.__class__ = klass

    def empty_flat(self) -> np.ndarray:
        """Mesa's ``empty`` property layer as a flat, writable view: cell ``(x, y)`` at ``x * height + y``.

        What ``cell.empty = value`` writes, without the descriptor call (robots move every tick).
        """
        data = self._mesa_property_layers["empty"].data
        cache = self._empty_cache
        if cache is None or cache[0] is not data:
            flat = data.reshape(-1)
            if not np.shares_memory(flat, data):  # pragma: no cover - Mesa's layers are C-contiguous
                raise RuntimeError("the grid's empty layer is not contiguous")
            cache = self._empty_cache = (data, flat)
        return cache[1]

    def _connect_cells(self) -> None:
        """Not at construction; again after unpickling (Mesa relinks there) only if they were built."""
        if self._connected:
            super()._connect_cells()

    def connect_neighbors(self) -> None:
        """Build Mesa's cell links (``cell.connections``, ``cell.neighborhood``) once."""
        if not self._connected:
            self._connected = True
            super()._connect_cells()


class RMFSModel(mesa.Model):
    """A Robotic Mobile Fulfillment System running one allocation cycle.

    Args:
        config: A :class:`ScenarioConfig`, a dict, a path to a TOML/YAML/JSON file, or ``None`` (paper).
        policy: A registered policy name or a policy object; overrides ``config.policy``.
        seed: Overrides ``config.seed``.
        checkpoint: Checkpoint for a learning policy (``policy="improved_dqn"``).
        **overrides: Flat names (``n_robots=50``) or dotted paths (``energy.threshold_pct=20``).

    Attributes:
        config: The validated scenario.
        layout: The warehouse grid with cached distance fields.
        grid: The Mesa ``OrthogonalVonNeumannGrid`` the agents stand on.
        bus: The message bus.
        processing, scheduling, execution: The three layers.
        info, env, picking: The scheduling layer's agents.
        robots, shelves, stations, chargers: The execution layer's agents.
        datacollector: Model KPIs every ``config.collect_every`` ticks.

    Memory: a model that finishes its cycle (complete, stalled or at ``max_ticks``, through :meth:`run`,
    :meth:`step` or ``mesa.batch_run``) is freed like any object once the caller drops it; nothing has to be
    called (Mesa 3.3 itself would keep every model alive, see :func:`_forget_mesa_registry`). A finished
    model keeps everything for inspection: :meth:`summary`, ``datacollector``, ``decisions``, ``bus``,
    :meth:`explain`. A model dropped before its cycle ends (stepped by hand, or cut short by a
    ``batch_run`` ``max_steps`` below ``max_ticks``) is freed only after :meth:`close`.

    Raises:
        ConfigError: ``config``, ``policy``, ``seed`` or ``checkpoint`` is of the wrong kind (``seed=1.7``,
            ``policy=42``), a setting is invalid, or a checkpoint is given to a policy that takes none.
        ValueError: The policy refuses its ``policy_kwargs``, or the checkpoint is unusable
            (:class:`policies.learning.checkpoint.CheckpointError`).
    """

    def __new__(cls, *args: Any, **kwargs: Any) -> RMFSModel:
        """``gc.freeze()`` before the first model where the process asked for it (:mod:`.process`)."""
        startup_done()  # before the model exists, so that it can be collected like any other
        return super().__new__(cls)

    def __init__(
        self,
        config: ScenarioConfig | dict[str, Any] | str | Path | None = None,
        *,
        policy: str | Policy | None = None,
        seed: int | None = None,
        checkpoint: str | Path | None = None,
        **overrides: Any,
    ) -> None:
        if config is not None and not isinstance(config, ScenarioConfig | dict | str | Path):
            raise ConfigError(
                f"config = {config!r}: expected a ScenarioConfig, a dict, a path to a .toml/.yaml/.json file "
                "or None"
            )
        if (
            policy is not None
            and not isinstance(policy, str)
            and not callable(getattr(policy, "decide", None))
        ):
            raise ConfigError(
                f"policy = {policy!r}: expected a registered policy name (see 'rmfs policies') or an object "
                f"with a decide(ctx) method"
            )
        if checkpoint is not None:
            if not isinstance(checkpoint, str | Path):
                raise ConfigError(f"checkpoint = {checkpoint!r}: expected a path to a checkpoint file")
            if policy is not None and not isinstance(policy, str):
                raise ConfigError(
                    f"checkpoint = {str(checkpoint)!r}: a checkpoint is loaded only for a policy given by "
                    "name "
                    f"(policy='improved_dqn' or 'dqn'), not for the policy object {policy!r}"
                )
        if seed is not None:
            overrides["seed"] = whole_number(seed, "seed")
        if isinstance(policy, str):
            overrides["policy"] = policy
        if isinstance(config, str | Path):
            cfg = ScenarioConfig.load(config, **overrides)
        else:
            cfg = build_config(config, **overrides)
        known = registered_policies()
        if cfg.policy not in known and not is_policy_spec(cfg.policy):  # package.module:Class: at make_policy
            close = difflib.get_close_matches(cfg.policy, known, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(
                f"policy = {cfg.policy!r}: unknown policy{hint}; known policies: {', '.join(known)}"
            )
        takes = policy_parameters(cfg.policy) if checkpoint is not None else None
        if takes is not None and "checkpoint" not in takes:
            raise ConfigError(
                f"checkpoint = {str(checkpoint)!r}: policy {cfg.policy!r} takes no checkpoint "
                f"(the learning policies improved_dqn and dqn do)"
            )
        super().__init__(rng=cfg.seed)
        self.step = self._counted_step  # Mesa's step wrapper, without its log message formatted every tick
        self.config = cfg
        try:
            self.layout = build_layout(cfg)
        except LayoutError as exc:
            raise ConfigError(str(exc)) from None
        check_scenario(cfg, self.layout)
        if isinstance(policy, str) or policy is None:
            kwargs = dict(cfg.policy_kwargs)
            if checkpoint is not None:
                kwargs["checkpoint"] = checkpoint
            policy = make_policy(cfg.policy, **kwargs)
        self.policy = policy
        self.time_s = 0.0
        self.time_scale_s = (self.layout.width + self.layout.height) * cfg.tick_s
        # Battery of a long task (there and back across the warehouse, loaded): feature normalisation.
        self.energy_scale = (
            2 * (self.layout.width + self.layout.height) * cfg.energy.move_loaded_pct
            + 2 * cfg.energy.lift_pct
        )
        self.violations: list[str] = []
        self.bus = MessageBus(cfg.history_size)
        self.grid = WarehouseGrid((self.layout.width, self.layout.height), torus=False, random=self.random)
        w = self.layout.width
        self.cells = [self.grid[(c % w, c // w)] for c in range(self.layout.n_cells)]
        h = self.layout.height
        #: Each cell's index in :meth:`WarehouseGrid.empty_flat` (Mesa's layers are indexed ``(x, y)``).
        self.empty_index = [(c % w) * h + c // w for c in range(self.layout.n_cells)]
        self.station_at = {c: i for i, c in enumerate(self.layout.station_cells)}
        fr = cfg.faults.robot_rate_per_h
        self._fault_mean_ticks = (3600.0 / fr) / cfg.tick_s if fr > 0 else None
        self.stalled = False
        self._stall_ticks = self.ticks(cfg.traffic.stall_s)
        self._last_done_tick = 0
        self._last_done = 0

        self.scheduling = SchedulingLayer(self, policy)
        self.info = self.scheduling.info
        self.env = self.scheduling.env
        self.picking = self.scheduling.picking
        self.processing = ProcessingLayer(self)
        self.order_processing = self.processing.order_processing
        self.execution = ExecutionLayer(self)
        self.robots = self.execution.robots
        self.shelves = self.execution.shelves
        self.stations = self.execution.stations
        self.chargers = self.execution.chargers
        self.layers = (self.processing, self.scheduling, self.execution)
        self.bus.names.update(AgentNames(self).names)  # messages print, and are found, by agent name
        for robot in self.robots:
            self.env.park(robot, robot.c)
            self.info.report_robot(robot)
        self._prev_pos: list[int] = self.info.pos.tolist()
        self._shared_cell = len(set(self._prev_pos)) != len(self._prev_pos)
        self._checked_at = {c: i for i, c in enumerate(self._prev_pos)}  # cell -> robot, as last checked
        for sku, shelf in enumerate(self.order_processing.sku_shelf):
            self.shelves[int(shelf)].skus.append(sku)
        self._wall_s = 0.0
        self.finished = False
        self.datacollector = KPICollector(cfg.collect_every)
        if hasattr(self.policy, "reset"):
            try:  # a policy may refuse the scenario (e.g. a checkpoint trained on other reward units)
                self.policy.reset(self.info.scenario_view())
            except BaseException:
                _forget_mesa_registry(self)  # a refused model must not stay pinned by Mesa's registry
                raise
        self.datacollector.collect(self)

    # ----------------------------------------------------------------------------- helpers
    def ticks(self, seconds: float) -> int:
        """Whole ticks that ``seconds`` take (rounded up; :func:`~rmfs_agents.warehouse.geometry.ticks`).

        The same float64 arithmetic as that function, for one number without numpy's per-call cost.
        """
        return math.ceil(float(seconds) / self.config.tick_s - 1e-9)

    def pick_seconds(self, task) -> float:
        """Picker time for a task: set-up plus seconds per item."""
        st = self.config.stations
        return st.pick_setup_s + st.pick_s_per_item * task.items

    def fault_interval_ticks(self) -> float:
        """Ticks from now until a robot's next breakdown, or infinity if off.

        The interval is exponential (a constant rate).
        """
        if self._fault_mean_ticks is None:
            return math.inf
        return max(1, int(self.rng.exponential(self._fault_mean_ticks)))

    def invariant_violation(self, what: str) -> None:
        """Record a broken invariant (they are counted in the summary; tests demand zero)."""
        self.violations.append(f"step {self.steps}: {what}")

    @property
    def tasks(self):
        """All tasks of the cycle by id (the information-management agent's records)."""
        return self.info.tasks

    @property
    def decisions(self):
        """Records of the latest decision epochs (context, answer, assignment, Eq. 7 rewards)."""
        return self.picking.decisions

    @property
    def cycle_complete(self) -> bool:
        """Every order arrived and every task done (shelves back home)."""
        return (
            self.order_processing.all_released
            and not self.picking.open_tasks
            and self.picking.completed == len(self.info.tasks)
        )

    # ----------------------------------------------------------------------------- stepping
    def step(self) -> None:
        """One tick: processing layer, scheduling layer, execution layer, invariants, data.

        With an external policy (``policy.external = True``, see :mod:`rmfs_agents.envs`) a tick with a
        decision epoch pauses after the scheduling layer: ``picking.pending`` holds the context and
        :meth:`resume` finishes the tick with the answer.
        """
        if self.picking.pending is not None:
            raise RuntimeError(
                f"step {self.steps}: the decision epoch is waiting for its answer; call resume(decision)"
            )
        t0 = time.perf_counter()
        self.bus.step = self.steps
        self.time_s = self.steps * self.config.tick_s
        processing, scheduling, _ = self.layers
        processing.step()
        scheduling.step()
        self._wall_s += time.perf_counter() - t0
        if self.picking.pending is None:
            self._end_tick()

    def _counted_step(self) -> None:
        """Mesa's ``Model._wrapped_step`` (count the step, then call :meth:`step`) without its log line."""
        self.steps += 1
        self._user_step()

    def resume(self, decision: Decision) -> DecisionRecord:
        """Finish a paused tick: execute ``decision`` for ``picking.pending``, then the execution layer.

        Raises:
            RuntimeError: No decision epoch is waiting.
        """
        ctx = self.picking.pending
        if ctx is None:
            raise RuntimeError(f"step {self.steps}: no decision epoch is waiting for an answer")
        t0 = time.perf_counter()
        record = self.picking.answer(ctx, decision, 0.0)
        first = self.scheduling.last_events[0]
        self.scheduling.last_events = (first, self.bus.sent)  # the epoch's messages belong to the layer
        self._wall_s += time.perf_counter() - t0
        self._end_tick()
        return record

    def _end_tick(self) -> None:
        """The rest of a tick after the scheduling layer: execution layer, invariants, data, the end."""
        t0 = time.perf_counter()
        self.layers[2].step()
        if self.steps % FULL_CHECK_TICKS:
            self._check_moves(self.env.last_moves)
        else:
            self.check_invariants()
        if self.steps % self.config.collect_every == 0:
            self.datacollector.collect(self)
        done = self.picking.completed
        if done != self._last_done or done == len(self.info.tasks):
            # a task finished, or none is unfinished (the cycle waits for orders scheduled later): the
            # stall clock counts only time in which some task is open or under way
            self._last_done, self._last_done_tick = done, self.steps
        elif self.steps - self._last_done_tick > self._stall_ticks:
            self.stalled = True
        if self.cycle_complete or self.stalled or self.steps >= self.config.max_ticks:
            self._finish()
        self._wall_s += time.perf_counter() - t0

    def _finish(self) -> None:
        if self.finished:
            return
        self.check_invariants()  # the registry read whole once more, whatever tick the run ends on
        self.finished = True
        self.running = False
        self.datacollector.collect(self)
        self.bus.publish(Topic.CYCLE_COMPLETE, self.picking.unique_id, completed=self.picking.completed)
        if hasattr(self.policy, "end_episode"):
            self.policy.end_episode()
        _forget_mesa_registry(self)

    def run(self, max_ticks: int | None = None, progress: Any = None) -> dict[str, Any]:
        """Step until the cycle is complete (or ``max_ticks``) and return :meth:`summary`.

        Args:
            max_ticks: Stop after this many ticks, a whole number in ``[1, 100_000_000]`` (default
                ``config.max_ticks``).
            progress: Optional callable ``progress(model)`` called every 100 ticks.

        Raises:
            ConfigError: ``max_ticks`` is not a whole number in range (``-5``, ``2.5``, ``True``), or
                ``progress`` is not callable; nothing is run.
        """
        if max_ticks is not None:
            max_ticks = whole_number(max_ticks, "run: max_ticks", 1, 100_000_000)
        if progress is not None and not callable(progress):
            raise ConfigError(f"run: progress = {progress!r}: expected a callable progress(model) or None")
        limit = max_ticks or self.config.max_ticks
        while self.running and self.steps < limit:
            self.step()
            if progress is not None and self.steps % 100 == 0:
                progress(self)
        if self.running:
            self._finish()
        if progress is not None:
            progress(self)
        return self.summary()

    def _check_moves(self, moves: list[tuple[int, int, int]]) -> None:
        """The physics of one tick, checked on its moves only: O(moves), not O(fleet).

        The same three tests as :meth:`check_invariants` (a move of one cell, no swap, one robot per cell)
        on the moves the environment agent applied, each from the cell this check last saw the robot on
        (its own record, not the planner's). :meth:`check_invariants` compares that record with the
        registry every :data:`FULL_CHECK_TICKS` ticks, so a cell changed behind the moves' back is found
        too.
        """
        if not moves:
            if self._shared_cell:
                self.invariant_violation("two robots on one cell")
            return
        prev, at, w = self._prev_pos, self._checked_at, self.layout.width
        was = {}
        for i, _c, _v in moves:  # vacate first, then occupy
            b = prev[i]
            was[b] = i
            if at.get(b) == i:
                del at[b]
        jumped = swapped = None
        shared = self._shared_cell
        for i, _c, a in moves:
            b = prev[i]
            d = a - b  # one cell: a neighbour in the row (same row) or in the column (one row apart)
            if jumped is None and not (d == w or d == -w or ((d == 1 or d == -1) and a // w == b // w)):
                jumped = i
            if a in at:
                shared = True
            at[a] = i
        for i, _c, a in moves:
            if swapped is None:
                j = was.get(a)  # the robot that was on i's new cell moved to i's old one
                if j is not None and at.get(prev[i]) == j:
                    swapped = (i, j) if i < j else (j, i)
            prev[i] = a  # (later moves read only their own row)
        self._shared_cell = shared
        if shared:
            self.invariant_violation("two robots on one cell")
        if jumped is not None:
            self.invariant_violation(f"robot {jumped} moved more than one cell in a tick")
        if swapped is not None:
            self.invariant_violation(f"robots {swapped[0]} and {swapped[1]} swapped cells")

    def check_invariants(self) -> None:
        """Eq. 2-4 and the physics, checked from the registry: every robot's cell and battery.

        One robot per cell everywhere (stations, chargers and queue lanes included), no robot moved more
        than one cell since the cells this check last saw, no two robots swapped cells, no battery below
        zero. It runs every :data:`FULL_CHECK_TICKS` ticks and at the end of the run; the ticks between
        check their moves (:meth:`_check_moves`). Plain Python on the registry's rows: for a fleet of ten,
        numpy's per-call overhead cost several times more, and the pass stays linear for large fleets.
        """
        info = self.info
        now, before = info.pos.tolist(), self._prev_pos
        if now != before or self._shared_cell:
            self._shared_cell = len(set(now)) != len(now)
            self._checked_at = {c: i for i, c in enumerate(now)}
            if self._shared_cell:
                self.invariant_violation("two robots on one cell")
            w = self.layout.width
            moved = [i for i, (a, b) in enumerate(zip(now, before, strict=True)) if a != b]
            was = {before[i]: i for i in moved}  # a swap takes two robots that moved
            jumped = swapped = None
            for i in moved:
                a, b = now[i], before[i]
                d = a - b  # one cell: a neighbour in the row (same row) or in the column (one row apart)
                if jumped is None and not (d == w or d == -w or ((d == 1 or d == -1) and a // w == b // w)):
                    jumped = i
                j = was.get(a)
                if swapped is None and j is not None and now[j] == b:
                    swapped = (i, j)
            if jumped is not None:
                self.invariant_violation(f"robot {jumped} moved more than one cell in a tick")
            if swapped is not None:
                self.invariant_violation(f"robots {swapped[0]} and {swapped[1]} swapped cells")
            self._prev_pos = now
        elif self._shared_cell:
            self.invariant_violation("two robots on one cell")
        battery = info.battery
        if (min(battery.tolist(), default=0.0) if len(battery) <= 64 else battery.min(initial=0.0)) < 0:
            self.invariant_violation("battery below zero")

    def snapshot(self, policy: Policy) -> Snapshot:
        """Copies of this model as it is now, run by ``policy`` (:mod:`rmfs_agents.snapshot`).

        Taken at a decision epoch (a planning policy's :meth:`decide`), every copy is paused at that epoch:
        ``copy.resume(decision)`` answers it, then ``copy.step()`` goes on under ``policy``.
        """
        return Snapshot(self, policy)

    def rollout_cost(self) -> float:
        """The run's cost for a planner, in s (:func:`rmfs_agents.measures.metrics.rollout_cost`)."""
        return rollout_cost(self)

    def summary(self) -> dict[str, Any]:
        """KPIs of the run (see :mod:`rmfs_agents.measures.metrics`)."""
        return compute_summary(self)

    def explain(self, verbose: bool = False) -> str:
        """What happened in the last tick: per layer, the messages, and the allocation decision.

        Args:
            verbose: Every message with its payload and every robot, instead of a short summary.
        """
        from rmfs_agents.measures.explain import explain

        return explain(self, verbose=verbose)

    def close(self) -> None:
        """Release the model now, finished or not (a finished model needs no call; see the class docstring).

        After ``close`` the model can no longer be stepped (its grid is gone); :meth:`summary`,
        ``datacollector`` and the records stay readable.
        """
        _forget_mesa_registry(self)
        self.running = False
        self.cells = []
        self.grid = None

    def __repr__(self) -> str:
        return (
            f"RMFSModel(step={self.steps}, time={self.time_s:.0f}s, "
            f"policy={getattr(self.policy, 'name', '?')!r}, "
            f"robots={len(self.robots)}, tasks done={self.picking.completed}/{len(self.info.tasks)}, "
            f"running={self.running})"
        )


def _scenario_model(config: Any, **overrides: Any) -> RMFSModel:
    """A throw-away model of the scenario whose whole batch of tasks has been created (one tick)."""
    model = RMFSModel(config, **{"policy": "greedy", "policy_kwargs": {}, **overrides})
    if model.config.orders.arrival != "batch":
        model.close()
        raise ValueError(
            "makespan_lower_bound: with orders.arrival = 'poisson' the task set depends on the run "
            "(lines merge only while a task is open); pass the model after its run instead of a config"
        )
    model.step()  # all orders arrive at t = 0 and become tasks in the first tick
    return model


def makespan_lower_bound(
    model_or_config: RMFSModel | ScenarioConfig | dict | None = None, **overrides: Any
) -> dict:
    """The makespan lower bound of a scenario or of a model's allocation cycle.

    Args:
        model_or_config: An :class:`~rmfs_agents.model.RMFSModel` (read only: its tasks once every
            order has arrived), or a config / dict / ``None`` (the paper) plus flat ``overrides``.
            For a config the tasks are generated by a throw-away model (batch arrivals only: with
            Poisson arrivals the task set depends on the run, so pass the finished model).
        **overrides: Flat or dotted config overrides (``n_tasks=60``), for a config only.

    Returns:
        See :func:`bound_from_tasks`; with ``bound`` in seconds.

    Raises:
        ValueError: Poisson arrivals given as a config, or a model whose orders have not all arrived.
    """
    if isinstance(model_or_config, RMFSModel):
        model = model_or_config
        if overrides:
            raise ValueError("makespan_lower_bound: overrides apply to a config, not to a model")
        if model.info.tasks and model.order_processing.all_released:
            return bound_from_tasks(
                model.layout, model.config, *task_arrays(model), robot_battery=start_batteries(model)
            )
        if model.config.orders.arrival != "batch":
            raise ValueError(
                "makespan_lower_bound: not every order of this model has arrived yet; run it first"
            )
        model_or_config = model.config
    scratch = _scenario_model(model_or_config, **overrides)
    try:
        return bound_from_tasks(
            scratch.layout, scratch.config, *task_arrays(scratch), robot_battery=start_batteries(scratch)
        )
    finally:
        scratch.close()
