"""What the picking agent hands a policy, and what a policy answers.

A :class:`DecisionContext` is one *decision epoch* of the paper's MDP (Section 3.3): the free robots
with their state ``s_i = [f_i, B_i]`` and position, the open tasks with their features, per-pair
estimates (travel time, energy ``G_k``), the Eq. 7 reward each accept would earn, and the feasibility
mask (``B_i >= G_k``, Eq. 4). A policy answers with a :class:`Decision`: the (robot, task) pairs it
*accepts*; every other offered pair is *refused* (Eq. 1 and Eq. 5). The scheduling layer enforces
Eq. 2-4 on whatever the policy answers, so a policy cannot break the constraints.

Charging as a decision (``energy.charge_options_pct``, beyond the paper): a policy may also send a free
robot above its threshold to "charge now to T" for a target T of :attr:`DecisionContext.charge_options_pct`
(:attr:`Decision.charges`); such a robot takes no task this epoch.

All arrays are indexed by position in ``robot_ids`` (rows, ``i``) and ``task_ids`` (columns, ``k``).

A large pruned epoch (``max_candidates_per_robot``) is built from its candidate pairs
(:class:`CandidatePairs`, ``ctx.candidates``): its robot x task matrices (:data:`PAIR_MATRICES`) are
computed the first time a policy reads one, with the same numbers a dense build gives; read the pairs'
values with :meth:`DecisionContext.at` to avoid that.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.sparse import csr_array

if TYPE_CHECKING:
    from rmfs_agents.fleet import FleetSnapshot


#: The robot x task matrices of a context that one built from candidate pairs computes only when read.
PAIR_MATRICES: tuple[str, ...] = ("to_shelf_s", "to_station_s", "travel_s", "energy", "reward")


@dataclass
class CandidatePairs:
    """The feasible pairs of a pruned epoch and their values, without robot x task matrices.

    Attributes:
        rows: Robot index ``i`` of each pair, shape (P,), ordered by row, then column.
        cols: Task index ``k`` of each pair, shape (P,).
        values: Each of :data:`PAIR_MATRICES` at the pairs, shape (P,) each.
        n_tasks: Columns of the context (T).
    """

    rows: np.ndarray
    cols: np.ndarray
    values: dict[str, np.ndarray]
    n_tasks: int

    def __post_init__(self) -> None:
        self._keys = self.rows * self.n_tasks + self.cols  # sorted: row-major order

    def find(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Position of each pair ``(rows[j], cols[j])`` among the candidates, -1 where it is none."""
        keys = np.asarray(rows, dtype=np.int64) * self.n_tasks + np.asarray(cols, dtype=np.int64)
        if len(self._keys) == 0:
            return np.full(np.shape(keys), -1)
        pos = np.minimum(np.searchsorted(self._keys, keys), len(self._keys) - 1)
        return np.where(self._keys[pos] == keys, pos, -1)

    def matrix(self, values: np.ndarray, n_robots: int) -> csr_array:
        """``values`` of the pairs as a sparse (R, T) matrix (0 elsewhere), e.g. a policy's scores."""
        indptr = np.searchsorted(self.rows, np.arange(n_robots + 1))  # the pairs are row-major already
        return csr_array((values, self.cols, indptr), shape=(n_robots, self.n_tasks))

    def __len__(self) -> int:
        return len(self.rows)


@dataclass
class DecisionContext:
    """One decision epoch: free robots x open tasks.

    Attributes:
        step: Model step (tick) at which the decision is taken.
        time_s: Simulated time in seconds.
        robot_ids: Unique (Mesa) ids of the free robots, shape (R,).
        robot_rows: Registry rows of the free robots, shape (R,): robot ``R{row}`` in every face, 0..N-1.
        robot_pos: Grid cells (x, y) of the free robots, shape (R, 2).
        robot_battery: Battery level B_i in percent, shape (R,).
        robot_free: Working state f_i (1 free, 0 busy), shape (R,). Robots offered are free.
        robot_shelf: Id of the shelf a robot already holds (-1 if none), shape (R,). A robot that holds
            a shelf after a pick may only chain a task on that same shelf.
        task_ids: Ids of the open tasks, shape (T,).
        task_revenue: Execution revenue omega_k, shape (T,).
        task_station: Picking-station index of each task, shape (T,).
        task_shelf: Shelf id of each task, shape (T,).
        task_items: Number of items to pick, shape (T,).
        task_pick_s: Picking time at the station in seconds, shape (T,).
        task_age_s: Seconds since the task was created, shape (T,).
        station_queue: Robots queued or bound for each task's station, shape (T,).
        to_shelf_s: Travel time robot -> shelf (0 if the robot holds it), shape (R, T).
        to_station_s: Seconds until the robot would reach the task's station (to the shelf, lift, carry;
            traffic-free), shape (R, T).
        travel_s: Estimated total time of the task for the robot (to shelf, lift, carry, pick, return,
            set down), shape (R, T).
        energy: Estimated energy G_k of the task for the robot, percent of battery, shape (R, T).
        reward: Eq. 7 reward of accepting each pair, shape (R, T).
        feasible: Pairs that may be accepted (Eq. 4 energy budget, shelf available), shape (R, T).
        task_priority: Priority weight w_k of each task (``orders.priority_classes``; 1 without), shape (T,).
        task_due_s: Due time of each task, absolute simulated seconds (``inf``: no due time), shape (T,).
            Both default to "no priority" (ones, ``inf``) in a hand-made context.
        info: Free-form extras (normalisation scales) for policies that want more.
        snapshot: Builds the read-only :class:`~rmfs_agents.fleet.FleetSnapshot` of the whole fleet;
            read it as :attr:`fleet` (built once per epoch, only if a policy asks).
        forecast: Builds the stations' ``(free_s, backlog_s)`` forecast; read it as
            :attr:`station_free_s` and :attr:`station_backlog_s` (built once per epoch, only if asked).
        task_pos: Grid cell (x, y) of each task's shelf, shape (T, 2) (``None`` in a hand-made context).
        battery_threshold_pct: The charging threshold: below it a robot takes no task (% of battery).
        fleet_size: Robots in the fleet, free or not (0 in a hand-made context).
        charge_options_pct: The targets of "charge now to T" a decision may order
            (``energy.charge_options_pct``; empty: charging is not part of the decision).
        candidates: The feasible pairs with their values, for a context built from them (None: a
            dense context). Such a context is given ``None`` for each of :data:`PAIR_MATRICES`.
        matrices: Builds the dense :data:`PAIR_MATRICES` of a context built from candidate pairs, on
            first read of one of them.
    """

    step: int
    time_s: float
    robot_ids: np.ndarray
    robot_rows: np.ndarray
    robot_pos: np.ndarray
    robot_battery: np.ndarray
    robot_free: np.ndarray
    robot_shelf: np.ndarray
    task_ids: np.ndarray
    task_revenue: np.ndarray
    task_station: np.ndarray
    task_shelf: np.ndarray
    task_items: np.ndarray
    task_pick_s: np.ndarray
    task_age_s: np.ndarray
    station_queue: np.ndarray
    to_shelf_s: np.ndarray
    to_station_s: np.ndarray
    travel_s: np.ndarray
    energy: np.ndarray
    reward: np.ndarray
    feasible: np.ndarray
    task_priority: np.ndarray | None = None
    task_due_s: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)
    snapshot: Callable[[], FleetSnapshot] | None = field(default=None, repr=False, compare=False)
    _fleet: FleetSnapshot | None = field(default=None, init=False, repr=False, compare=False)
    forecast: Callable[[], tuple[np.ndarray, np.ndarray]] | None = field(
        default=None, repr=False, compare=False
    )
    _forecast: tuple[np.ndarray, np.ndarray] | None = field(
        default=None, init=False, repr=False, compare=False
    )
    task_pos: np.ndarray | None = None
    battery_threshold_pct: float = 0.0
    fleet_size: int = 0
    charge_options_pct: tuple[float, ...] = ()
    candidates: CandidatePairs | None = field(default=None, repr=False, compare=False)
    matrices: Callable[[], dict[str, np.ndarray]] | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        lazy = [name for name in PAIR_MATRICES if self.__dict__[name] is None]
        if lazy and self.matrices is None:
            raise ValueError(
                f"DecisionContext: {', '.join(lazy)} are None and nothing builds them (matrices)"
            )
        for name in lazy:  # computed on first read (__getattr__)
            del self.__dict__[name]
        if self.task_priority is None:  # order priority off, or a hand-made context
            self.task_priority = np.ones(len(self.task_ids))
        if self.task_due_s is None:
            self.task_due_s = np.full(len(self.task_ids), np.inf)

    def __getattr__(self, name: str) -> Any:
        # Reached only when an attribute is missing: a matrix of a context built from candidate pairs.
        build = self.__dict__.get("matrices") if name in PAIR_MATRICES else None
        if build is None:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        self.__dict__.update(build())
        return self.__dict__[name]

    def at(self, name: str, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """One of :data:`PAIR_MATRICES` at the pairs ``(rows[j], cols[j])``, without building the matrix.

        A context built from candidate pairs reads its pairs' values (the matrix is built only for a
        pair that is not a candidate); a dense context indexes the matrix.
        """
        cand = self.candidates
        if cand is not None and name not in self.__dict__:
            if rows is cand.rows and cols is cand.cols:  # all the pairs, in their order: no lookup
                return cand.values[name]
            pos = cand.find(rows, cols)
            if (pos >= 0).all():
                return cand.values[name][pos]
        return getattr(self, name)[rows, cols]

    def _station_forecast(self) -> tuple[np.ndarray, np.ndarray]:
        if self._forecast is None:
            if self.forecast is None:
                raise RuntimeError("this DecisionContext carries no station forecast (forecast=None)")
            self._forecast = self.forecast()
        return self._forecast

    @property
    def station_free_s(self) -> np.ndarray:
        """Seconds from now until each station has picked every task already assigned to it, shape (S,).

        A first-come first-served forecast: the pick in progress, the queue in order, then the robots on
        their way in order of arrival, each after its remaining legs (traffic-free).
        """
        return self._station_forecast()[0]

    @property
    def station_backlog_s(self) -> np.ndarray:
        """Picking seconds assigned to each station and not yet picked, shape (S,)."""
        return self._station_forecast()[1]

    @property
    def fleet(self) -> FleetSnapshot:
        """The whole fleet and the open tasks at this epoch (read only), for planning policies.

        Raises:
            RuntimeError: The context was built without a snapshot (a hand-made context in a test).
        """
        if self._fleet is None:
            if self.snapshot is None:
                raise RuntimeError("this DecisionContext carries no fleet snapshot (snapshot=None)")
            self._fleet = self.snapshot()
        return self._fleet

    @property
    def wait_s(self) -> np.ndarray:
        """Predicted wait of robot i at task k's station, shape (R, T), in seconds.

        The station's first-come first-served forecast (:attr:`station_free_s`) minus the robot's arrival
        (:attr:`to_station_s`), at least zero: the robot joins the end of the station's queue.
        """
        free = self.station_free_s[self.task_station]
        return np.maximum(0.0, free[None, :] - self.to_station_s)

    def open_tasks_near(self, radius_cells: int = 5) -> np.ndarray:
        """Open tasks whose shelf lies within ``radius_cells`` (Manhattan) of each task's shelf, shape (T,).

        The task itself and the other tasks on its shelf count: a robot that takes task k finds that many
        tasks nearby when it is done (a cluster worth staying in). Computed on demand, O(T^2).

        Raises:
            RuntimeError: The context carries no shelf positions (``task_pos=None``).
        """
        if self.task_pos is None:
            raise RuntimeError("this DecisionContext carries no shelf positions (task_pos=None)")
        d = np.abs(self.task_pos[:, None, :] - self.task_pos[None, :, :]).sum(axis=2)
        return (d <= radius_cells).sum(axis=1)

    @property
    def tasks_on_battery(self) -> np.ndarray:
        """Battery against remaining work: how many of its feasible tasks robot i could still do, shape (R,).

        (B_i - threshold) divided by the median energy of the tasks offered to robot i (all offered tasks
        if none is feasible); compare it with :attr:`open_tasks_per_robot`: a robot whose battery holds
        fewer tasks than its share of the remaining work will have to charge before the cycle ends.
        """
        spare = np.maximum(0.0, self.robot_battery - self.battery_threshold_pct)
        if self.n_tasks == 0:
            return np.full(self.n_robots, np.inf)
        energy = np.where(self.feasible, self.energy, np.nan)
        none = ~self.feasible.any(axis=1)
        energy[none] = self.energy[none]
        per_task = np.maximum(np.nanmedian(energy, axis=1), 1e-9)
        return spare / per_task

    def may_charge(self, target_pct: float) -> np.ndarray:
        """Free robots that may be ordered to "charge now to ``target_pct``", shape (R,) bool.

        The target must be one of :attr:`charge_options_pct`; the robot must hold no shelf and be below
        the target. (Robots offered are above the threshold: below it they charge by the rule.)
        """
        if target_pct not in self.charge_options_pct:
            return np.zeros(self.n_robots, dtype=bool)
        return (self.robot_shelf < 0) & (self.robot_battery < target_pct)

    def charge_rows(self) -> list[int]:
        """Rows of the free robots that may charge to some target, lowest battery first (ties by row).

        The order in which charge orders are tried (the rollout planner's, ``charge_q``'s).
        """
        may = np.zeros(self.n_robots, dtype=bool)
        for target in self.charge_options_pct:
            may |= self.may_charge(target)
        return [int(i) for i in np.argsort(self.robot_battery, kind="stable") if may[i]]

    @property
    def open_tasks_per_robot(self) -> float:
        """The remaining work per robot: open tasks over the fleet size (the free robots if it is unknown)."""
        return self.n_tasks / max(1, self.fleet_size or self.n_robots)

    @property
    def n_robots(self) -> int:
        """Number of free robots R offered in this epoch."""
        return len(self.robot_ids)

    @property
    def n_tasks(self) -> int:
        """Number of open tasks T offered in this epoch."""
        return len(self.task_ids)

    def __repr__(self) -> str:
        return (
            f"DecisionContext(step={self.step}, robots={self.n_robots}, tasks={self.n_tasks}, "
            f"feasible_pairs={int(self.feasible.sum())})"
        )


@dataclass
class Decision:
    """A policy's answer for one epoch.

    Attributes:
        accepts: (i, k) index pairs into the context that the policy accepts. May contain conflicts
            (two robots on one task, as independent DQN produces); the scheduling layer resolves them
            deterministically by ``scores`` (highest first, then lowest index) and counts them.
        scores: Optional (R, T) matrix the policy based its choice on (Q advantages, negated bids,
            negated travel times), shown by the inspection helpers.
        info: Optional extras for inspection (Q-values, bids, ...).
        charges: ``(i, target_pct)``: robot ``i`` charges now, to ``target_pct`` (charging as a decision;
            see :meth:`DecisionContext.may_charge`). A robot both accepted for a task and ordered to
            charge takes the task; an order the context does not allow is dropped and counted infeasible.
    """

    accepts: list[tuple[int, int]]
    scores: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)
    charges: list[tuple[int, float]] = field(default_factory=list)


@dataclass
class DecisionRecord:
    """What happened in one epoch, kept by the picking agent for inspection and learning.

    Attributes:
        context: The context the policy saw.
        decision: The policy's raw answer.
        assigned: (i, k) pairs that survived Eq. 2-4 and were assigned.
        conflicts: Accepts dropped because another robot got the same task, or the robot got another task.
        infeasible: Accepts dropped because they broke the energy budget or the shelf was not available.
        rewards: Eq. 7 reward of every offered pair under the executed joint action, shape (R, T);
            zero for refused pairs (Eq. 7 "otherwise").
        policy: Name of the policy.
        seconds: Wall time the policy took to decide.
        charged: ``(i, target_pct)`` charge orders that were carried out (robots sent to charge).
    """

    context: DecisionContext
    decision: Decision
    assigned: list[tuple[int, int]]
    conflicts: int
    infeasible: int
    rewards: np.ndarray
    policy: str
    seconds: float
    charged: list[tuple[int, float]] = field(default_factory=list)

    @property
    def total_reward(self) -> float:
        """Sum of the Eq. 7 rewards earned in this epoch."""
        return float(self.rewards.sum())

    def __repr__(self) -> str:
        ctx = self.context  # registry rows: robots are R0..R(N-1) in every face
        pairs = ", ".join(
            f"R{int(ctx.robot_rows[i])} <- task {int(ctx.task_ids[k])}" for i, k in self.assigned
        )
        return (
            f"DecisionRecord(step={self.context.step}, policy={self.policy!r}, offered="
            f"{self.context.n_robots}x{self.context.n_tasks}, assigned=[{pairs}], "
            f"conflicts={self.conflicts}, "
            f"reward={self.total_reward:.3f})"
        )
