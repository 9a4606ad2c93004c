"""Market-mechanism baseline ``market``: the four-stage balanced heuristic auction of the paper's ref [14].

Yuan, Li, Wang, He (2021), "Multirobot Task Allocation in e-Commerce Robotic Mobile Fulfillment
Systems", Mathematical Problems in Engineering, 6308950. The mechanism plans a whole task *sequence*
per robot; see ``docs/market.md`` for the rules implemented and the choices made. In short:

1. a task time-cost model with task correlation (:func:`follow_costs`): a task on the shelf a robot
   already carries costs only the legs actually driven (same shelf and station: only the pick);
2. initial allocation: each robot starts with its nearest task, then appends the tasks correlated
   with it (same shelf: the same station first, then the other stations in cost order);
3. auction with picking-station balance and robot load balance: the station with the smallest
   accumulated picking time is auctioned first; every robot bids its available time plus the task's
   time cost after its current sequence; the lowest bid wins, one task per round;
4. a balancing pass moves tasks from the most- to the least-loaded robots while it lowers the makespan.

The auction core (:func:`balanced_auction`) is a pure function over cost arrays. The simulation side
(:class:`SequencePlanner`) estimates every robot's available time from the model (read only), re-runs
the auction when tasks arrive or a robot is lost, and lets each free robot accept the first task of
its sequence. :class:`SequencePlanner` is shared with :mod:`policies.ssi`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from policies.base import BasePolicy, register_policy
from rmfs_agents.agents.execution import FREE_STATES, RobotState
from rmfs_agents.bound import station_legs, ticks, unloaded_distances
from rmfs_agents.decision import Decision, DecisionContext

_INF = np.inf


# --------------------------------------------------------------------------------- cost model
def follow_costs(
    prev_shelf: np.ndarray,
    prev_station: np.ndarray,
    prev_back_s: np.ndarray,
    shelf: np.ndarray,
    station: np.ndarray,
    out_s: np.ndarray,
    back_s: np.ndarray,
    pick_s: np.ndarray,
    unloaded_s: np.ndarray,
    station_s: np.ndarray,
    lift_s: float,
    set_down_s: float,
    chain_s: float = 0.0,
    task_s: float = 0.0,
) -> np.ndarray:
    """Time cost of each task ``k`` done right after a previous node ``p`` (a task or a robot's state).

    The cost of a node already includes bringing its shelf home; appending ``k`` adds:

    * another shelf (or no previous shelf): drive there unloaded, lift, carry, pick, return, set down;
    * the same shelf at the same station (strong correlation): only the pick (plus ``chain_s``);
    * the same shelf at another station (weak correlation): the station -> station leg, the pick and
      the new return leg instead of the old one.

    Args:
        prev_shelf: Shelf of each previous node, -1 for none (a robot that holds nothing), shape (P,).
        prev_station: Station of each previous node (ignored where ``prev_shelf`` is -1), shape (P,).
        prev_back_s: Return seconds (station -> shelf home) already counted in each previous node, (P,).
        shelf: Shelf of each task, shape (T,).
        station: Station of each task, shape (T,).
        out_s: Loaded seconds shelf home -> station of each task, shape (T,).
        back_s: Loaded seconds station -> shelf home of each task, shape (T,).
        pick_s: Picking seconds of each task, shape (T,).
        unloaded_s: Unloaded seconds from each previous node's position to each task's shelf, (P, T).
        station_s: Loaded seconds station -> station, shape (S, S).
        lift_s: Seconds to lift a shelf.
        set_down_s: Seconds to set it down.
        chain_s: Extra seconds of a chained task (the decision tick).
        task_s: Extra seconds of every task (overhead).

    Returns:
        Cost in seconds, shape (P, T).
    """
    full = unloaded_s + (lift_s + set_down_s + task_s) + (out_s + pick_s + back_s)[None, :]
    same = (prev_shelf[:, None] == shelf[None, :]) & (prev_shelf[:, None] >= 0)
    if not same.any():
        return full
    legs = station_s[np.clip(prev_station, 0, None)[:, None], station[None, :]]
    chained = legs + (chain_s + task_s) + (pick_s + back_s)[None, :] - prev_back_s[:, None]
    return np.where(same, chained, full)


# --------------------------------------------------------------------------------- auction cores
def sequence_costs(avail: np.ndarray, first: np.ndarray, follow: np.ndarray, seqs: list[list[int]]) -> np.ndarray:
    """Finish time of every robot's sequence: its available time plus the chained task costs."""
    fin = np.asarray(avail, dtype=np.float64).copy()
    for r, seq in enumerate(seqs):
        if seq:
            s = np.asarray(seq)
            fin[r] += first[r, s[0]] + follow[s[:-1], s[1:]].sum()
    return fin


class _Book:
    """The growing allocation of an auction: sequences, finish times, last tasks, free tasks."""

    def __init__(self, avail: np.ndarray, first: np.ndarray, follow: np.ndarray, n_stations: int,
                 station: np.ndarray | None = None, pick: np.ndarray | None = None,
                 station_load: np.ndarray | None = None) -> None:
        self.first, self.follow = first, follow
        n_r, n_t = first.shape
        self.seqs: list[list[int]] = [[] for _ in range(n_r)]
        self.fin = np.asarray(avail, dtype=np.float64).copy()
        self.cost = np.zeros(n_r)  # sum of task costs (MiniSum's objective per robot)
        self.last = np.full(n_r, -1, dtype=np.int64)
        self.free = np.ones(n_t, dtype=bool)
        self.station, self.pick = station, pick
        self.load = np.zeros(n_stations) if station_load is None else np.asarray(station_load, dtype=float).copy()

    def increments(self, cand: np.ndarray) -> np.ndarray:
        """Cost of appending each candidate task to each robot's sequence, shape (R, C)."""
        inc = self.first[:, cand].copy()
        has = self.last >= 0
        if has.any():
            inc[has] = self.follow[self.last[has]][:, cand]
        return inc

    def assign(self, r: int, k: int) -> None:
        inc = self.first[r, k] if self.last[r] < 0 else self.follow[self.last[r], k]
        self.seqs[r].append(int(k))
        self.fin[r] += inc
        self.cost[r] += inc
        self.last[r] = k
        self.free[k] = False
        if self.station is not None:
            self.load[self.station[k]] += self.pick[k]


def _auction_round(book: _Book, cand: np.ndarray, rule: str) -> int:
    """One sequential single-item round over ``cand``: the lowest bid wins. The winner, or -1 if none."""
    inc = book.increments(cand)
    bids = inc if rule == "minisum" else book.fin[:, None] + inc
    flat = int(np.argmin(bids))
    r, c = divmod(flat, len(cand))
    if not np.isfinite(bids[r, c]):
        return -1
    book.assign(r, int(cand[c]))
    return r


def ssi_auction(avail: np.ndarray, first: np.ndarray, follow: np.ndarray, rule: str = "minisum") -> list[list[int]]:
    """Sequential single-item auction: every round, every robot bids on every unallocated task.

    Args:
        avail: Time each robot becomes available, shape (R,).
        first: Cost of each task as a robot's first task, shape (R, T) (``inf``: not allowed).
        follow: Cost of task ``k`` right after task ``j``, shape (T, T).
        rule: ``minisum`` (bid = the robot's added cost; minimises total work) or ``minimax`` (bid =
            the robot's finish time with the task; minimises the makespan).

    Returns:
        Task indices in execution order, per robot.
    """
    if rule not in ("minisum", "minimax"):
        raise ValueError(f"ssi: rule must be 'minisum' or 'minimax', got {rule!r}")
    book = _Book(avail, first, follow, 1)
    while book.free.any():
        if _auction_round(book, np.flatnonzero(book.free), rule) < 0:
            break
    return book.seqs


def _chain(book: _Book, r: int, shelf: np.ndarray, station: np.ndarray, weak: bool) -> None:
    """Append to robot ``r`` the free tasks correlated with its last task.

    Same shelf and station first, then (``weak``) the same shelf at other stations, each time the
    cheapest next one.
    """
    while book.last[r] >= 0:
        j = book.last[r]
        same_shelf = book.free & (shelf == shelf[j])
        cand = np.flatnonzero(same_shelf & (station == station[j]))
        if not len(cand) and weak:
            cand = np.flatnonzero(same_shelf)
        if not len(cand):
            return
        k = cand[int(np.argmin(book.follow[j, cand]))]
        if not np.isfinite(book.follow[j, k]):
            return
        book.assign(r, int(k))


def _balance(avail: np.ndarray, first: np.ndarray, follow: np.ndarray, seqs: list[list[int]], moves: int,
             candidates: int, tol: float = 1e-9) -> int:
    """Stage 4: move single tasks from the most-loaded robot to a less-loaded one.

    A move is made while it lowers the pair's later finish time (hence the makespan). Returns the
    number of moves made.
    """
    done = 0
    for _ in range(moves):
        fin = sequence_costs(avail, first, follow, seqs)
        a = int(np.argmax(fin))
        sa = np.asarray(seqs[a], dtype=np.int64)
        if len(sa) == 0:
            break
        # Removal delta of each position of robot a.
        prev_a = np.concatenate([[-1], sa[:-1]])
        nxt_a = np.concatenate([sa[1:], [-1]])
        link_in = np.where(prev_a < 0, first[a, sa], follow[np.maximum(prev_a, 0), sa])
        has_nxt = nxt_a >= 0
        link_out = np.where(has_nxt, follow[sa, np.maximum(nxt_a, 0)], 0.0)
        bridge = np.where(
            has_nxt, np.where(prev_a < 0, first[a, np.maximum(nxt_a, 0)], follow[np.maximum(prev_a, 0), np.maximum(nxt_a, 0)]),
            0.0,
        )
        new_a = fin[a] - link_in - link_out + bridge  # (n_a,)
        best = (fin[a] - tol, -1, -1, -1)
        for b in np.argsort(fin, kind="stable")[: candidates + 1]:
            b = int(b)
            if b == a:
                continue
            sb = np.asarray(seqs[b], dtype=np.int64)
            prev_b = np.concatenate([[-1], sb])  # insertion slots 0..len(sb)
            nxt_b = np.concatenate([sb, [-1]])
            pv = np.maximum(prev_b, 0)[:, None]
            ins_in = np.where(prev_b[:, None] < 0, first[b, sa][None, :], follow[pv, sa[None, :]])
            nb = nxt_b >= 0
            nv = np.maximum(nxt_b, 0)[:, None]
            ins_out = np.where(nb[:, None], follow[sa[None, :], nv], 0.0)
            old = np.where(nb, np.where(prev_b < 0, first[b, np.maximum(nxt_b, 0)], follow[np.maximum(prev_b, 0), np.maximum(nxt_b, 0)]), 0.0)
            new_b = fin[b] + ins_in + ins_out - old[:, None]  # (slots, n_a)
            obj = np.maximum(new_b, new_a[None, :])
            p, i = np.unravel_index(int(np.argmin(obj)), obj.shape)
            if obj[p, i] < best[0]:
                best = (float(obj[p, i]), b, int(i), int(p))
        if best[1] < 0:
            break
        _, b, i, p = best
        k = seqs[a].pop(i)
        seqs[b].insert(p, k)
        done += 1
    return done


def balanced_auction(
    avail: np.ndarray,
    first: np.ndarray,
    follow: np.ndarray,
    shelf: np.ndarray,
    station: np.ndarray,
    pick: np.ndarray,
    *,
    n_stations: int | None = None,
    station_load: np.ndarray | None = None,
    first_dist: np.ndarray | None = None,
    initial: bool = True,
    correlation: bool = True,
    chain_after_win: bool = True,
    station_balance: bool = True,
    balance_moves: int = 200,
    balance_candidates: int = 3,
) -> list[list[int]]:
    """The four-stage balanced heuristic auction (pure function over cost arrays).

    Args:
        avail: Time each robot becomes available, shape (R,).
        first: Cost of each task as a robot's first task, shape (R, T) (``inf``: not allowed).
        follow: Cost of task ``k`` right after task ``j`` (:func:`follow_costs`), shape (T, T).
        shelf: Shelf of each task, shape (T,).
        station: Station of each task, shape (T,).
        pick: Picking seconds of each task, shape (T,) (the station balance).
        n_stations: Number of stations (default ``station.max() + 1``).
        station_load: Picking seconds already bound to each station (tasks in progress).
        first_dist: Stage 1's "nearest task" measure, shape (R, T) (default: ``first``).
        initial: Stage 1: each robot (earliest available first) starts with its nearest task.
        correlation: Stage 2: after stage 1, each robot appends the tasks correlated with its task.
        chain_after_win: After every auction win, append the strongly correlated tasks too.
        station_balance: Stage 3 auctions the station with the smallest picking time first (else all
            tasks compete in every round).
        balance_moves: Stage 4: at most this many task moves (0 disables the stage).
        balance_candidates: Stage 4 tries the this many least-loaded robots as receivers.

    Returns:
        Task indices in execution order, per robot.
    """
    station = np.asarray(station, dtype=np.int64)
    shelf = np.asarray(shelf, dtype=np.int64)
    n_s = int(n_stations if n_stations is not None else (station.max(initial=-1) + 1))
    book = _Book(avail, first, follow, max(n_s, 1), station, np.asarray(pick, dtype=np.float64), station_load)
    if initial:
        near = first if first_dist is None else np.where(np.isfinite(first), first_dist, _INF)
        for r in np.argsort(book.fin, kind="stable"):
            if not book.free.any():
                break
            d = np.where(book.free, near[r], _INF)
            k = int(np.argmin(d))
            if np.isfinite(d[k]):
                book.assign(int(r), k)
    if correlation:
        for r in range(len(book.seqs)):
            _chain(book, r, shelf, station, weak=True)
    while book.free.any():
        if station_balance:
            open_st = np.unique(station[book.free])
            st = open_st[int(np.argmin(book.load[open_st]))]
            cand = np.flatnonzero(book.free & (station == st))
        else:
            cand = np.flatnonzero(book.free)
        winner = _auction_round(book, cand, "minimax")
        if winner < 0 and station_balance:  # nobody may do this station's tasks: auction the rest
            winner = _auction_round(book, np.flatnonzero(book.free), "minimax")
        if winner < 0:
            break
        if chain_after_win:
            _chain(book, winner, shelf, station, weak=False)
    if balance_moves > 0:
        _balance(avail, first, follow, book.seqs, balance_moves, balance_candidates)
    return book.seqs


# --------------------------------------------------------------------------------- the simulation side
@dataclass
class PlanningInstance:
    """What a sequence planner plans over: the plannable robots and the open tasks, with costs.

    Attributes:
        rows: Registry rows of the plannable robots, shape (R,).
        task_ids: Ids of the open tasks, shape (T,).
        avail: Seconds from now until each robot is available, shape (R,).
        first: Cost of each task as each robot's next task, shape (R, T).
        follow: Cost of task k right after task j, shape (T, T).
        first_dist: Unloaded seconds robot -> task shelf, shape (R, T).
        shelf, station, pick: Per-task shelf, station and picking seconds, shape (T,).
        station_load: Picking seconds of tasks assigned but not yet picked, per station.
        n_stations: Number of stations.
    """

    rows: np.ndarray
    task_ids: np.ndarray
    avail: np.ndarray
    first: np.ndarray
    follow: np.ndarray
    first_dist: np.ndarray
    shelf: np.ndarray
    station: np.ndarray
    pick: np.ndarray
    station_load: np.ndarray
    n_stations: int


_BEFORE_PICK = frozenset({RobotState.TO_SHELF, RobotState.LIFTING, RobotState.CARRYING, RobotState.QUEUEING,
                          RobotState.PICKING})


class SequencePlanner(BasePolicy):
    """A policy that plans a task sequence for every robot and lets free robots take their next task.

    Subclasses implement :meth:`plan`. The planner keeps a read-only reference to the model (set in
    :meth:`reset`); it re-plans when a task appears that is in no sequence (new orders, or an accept
    the scheduling layer refused), when a robot is lost (charging, fault) or becomes available again,
    and (``replan_on_idle``) when a free robot has run out of planned tasks while others still have some.

    Args:
        replan_on_idle: Re-plan when a free robot's sequence is empty but open tasks remain.
        chain_overhead_s: Extra seconds of a chained same-shelf task (default: one tick, the decision).
        task_overhead_s: Extra seconds added to every task's cost (e.g. expected congestion).
    """

    learning = False

    def __init__(self, replan_on_idle: bool = False, chain_overhead_s: float | None = None,
                 task_overhead_s: float = 0.0) -> None:
        self.replan_on_idle = bool(replan_on_idle)
        self.chain_overhead_s = chain_overhead_s
        self.task_overhead_s = float(task_overhead_s)
        self.model: Any = None
        self.plans: dict[int, list[int]] = {}
        self.replans = 0

    # ----------------------------------------------------------------------------- hooks
    def reset(self, model: Any) -> None:
        """Keep a read-only reference to the model; forget earlier plans."""
        self.model = model
        self.plans = {}
        self._planned: set[int] = set()
        self._robots: frozenset[int] = frozenset()
        self.replans = 0
        cfg = model.config
        tick = cfg.tick_s
        self._tick = tick
        self._lift = float(ticks(cfg.fleet.lift_s, tick)) * tick
        self._down = float(ticks(cfg.fleet.set_down_s, tick)) * tick
        self._chain = tick if self.chain_overhead_s is None else float(self.chain_overhead_s)
        self._station_s = station_legs(model.layout) * tick

    def plan(self, inst: PlanningInstance) -> list[list[int]]:  # pragma: no cover - abstract
        """Task indices (into ``inst.task_ids``) in execution order, per robot of ``inst.rows``."""
        raise NotImplementedError

    def decide(self, ctx: DecisionContext) -> Decision:
        """Re-plan if needed, then every free robot accepts the first task of its sequence if it may."""
        if self.model is None:
            raise RuntimeError(f"{self.name}: reset(model) was not called; the planner needs the model")
        open_ids = {int(t) for t in ctx.task_ids}
        for row in list(self.plans):
            self.plans[row] = [k for k in self.plans[row] if k in open_ids]
        fleet = self._fleet()
        rows = ctx.info.get("rows", np.arange(ctx.n_robots))
        stale = bool(open_ids - self._planned) or frozenset(fleet) != self._robots
        if not stale and self.replan_on_idle:
            stale = any(not self.plans.get(int(r)) for r in rows) and any(len(p) > 1 for p in self.plans.values())
        if stale:
            self._replan(fleet, ctx)
        col = {int(t): k for k, t in enumerate(ctx.task_ids)}
        accepts = []
        for i, row in enumerate(rows):
            seq = self.plans.get(int(row))
            if not seq:
                continue
            k = col.get(seq[0])
            if k is not None and ctx.feasible[i, k]:
                accepts.append((i, k))
                seq.pop(0)
                self._planned.discard(int(ctx.task_ids[k]))
        return Decision(accepts)

    # ----------------------------------------------------------------------------- planning
    def _fleet(self) -> dict[int, tuple[float, int, int, float, int]]:
        """Plannable robots: row -> (seconds until available, prev shelf, prev station, prev return s, cell).

        Free robots are available now (a robot holding a shelf after a pick: once it is home, unless it
        chains a task of that shelf); busy robots when their task's remaining legs are done; robots
        charging, faulted or about to need a charge are not plannable.
        """
        model = self.model
        cfg = model.config
        thr = cfg.energy.threshold_pct
        e = cfg.energy
        tick, lift, down = self._tick, self._lift, self._down
        layout = model.layout
        out: dict[int, tuple[float, int, int, float, int]] = {}
        for robot in model.robots:
            st = robot.state
            task = robot.task
            if st in FREE_STATES and st is not RobotState.HOLDING:
                if robot.battery >= thr:
                    out[robot.idx] = (0.0, -1, -1, 0.0, int(robot.c))
                continue
            if task is None or st not in (_BEFORE_PICK | {RobotState.HOLDING, RobotState.RETURNING,
                                                          RobotState.SETTING_DOWN}):
                continue
            home = int(layout.shelf_cells[task.shelf])
            back = task.return_cells * tick
            pick = model.pick_seconds(task)
            left = robot.remaining_cells
            path = left * tick
            left_s, loaded_cells, lifts = {
                RobotState.TO_SHELF: (path + lift + task.carry_cells * tick + pick + back + down,
                                      task.carry_cells + task.return_cells, 2),
                RobotState.LIFTING: (robot.timer * tick + task.carry_cells * tick + pick + back + down,
                                     task.carry_cells + task.return_cells, 1),
                RobotState.CARRYING: (path + pick + back + down, left + task.return_cells, 1),
                RobotState.QUEUEING: (self._station_wait(robot) + pick + back + down, task.return_cells, 1),
                RobotState.PICKING: (self._station_wait(robot) + back + down, task.return_cells, 1),
                RobotState.HOLDING: (back + down, task.return_cells, 1),
                RobotState.RETURNING: (path + down, left, 1),
                RobotState.SETTING_DOWN: (robot.timer * tick, 0, 0),
            }[st]
            unloaded = left if st is RobotState.TO_SHELF else 0
            need = unloaded * e.move_pct + loaded_cells * e.move_loaded_pct + lifts * e.lift_pct
            if robot.battery - need < thr:
                continue  # it will go charging after this task
            chainable = st in _BEFORE_PICK or st is RobotState.HOLDING
            station = model.station_at.get(int(robot.c), task.station) if st is RobotState.HOLDING else task.station
            out[robot.idx] = (float(left_s), task.shelf if chainable else -1, int(station), float(back), home)
        return out

    def _station_wait(self, robot: Any) -> float:
        """Seconds until ``robot``'s pick ends at its station (the pick in progress and the queue ahead)."""
        model = self.model
        station = model.stations[robot.task.station]
        tick = self._tick
        wait = 0.0
        if station.current is not None:
            wait += station.current[1] * tick
            if station.current[0] == robot.unique_id:
                return wait
        for rid, tid in station.queue:
            if rid == robot.unique_id:
                break
            wait += float(max(1.0, ticks(model.pick_seconds(model.tasks[tid]), tick))) * tick
        return wait

    def instance(self, fleet: dict[int, tuple[float, int, int, float, int]], ctx: DecisionContext | None = None
                 ) -> PlanningInstance:
        """The planning instance for the plannable robots ``fleet`` and all open tasks (vectorised)."""
        model = self.model
        layout = model.layout
        tick = self._tick
        tasks = list(model.picking.open_tasks.values())
        n_t = len(tasks)
        rows = np.fromiter(fleet, dtype=np.int64, count=len(fleet))
        vals = list(fleet.values())
        avail = np.array([v[0] for v in vals], dtype=np.float64)
        r_shelf = np.array([v[1] for v in vals], dtype=np.int64)
        r_station = np.array([v[2] for v in vals], dtype=np.int64)
        r_back = np.array([v[3] for v in vals], dtype=np.float64)
        r_cell = np.array([v[4] for v in vals], dtype=np.int64)
        shelf = np.fromiter((t.shelf for t in tasks), dtype=np.int64, count=n_t)
        station = np.fromiter((t.station for t in tasks), dtype=np.int64, count=n_t)
        out_s = np.fromiter((t.carry_cells for t in tasks), dtype=np.float64, count=n_t) * tick
        back_s = np.fromiter((t.return_cells for t in tasks), dtype=np.float64, count=n_t) * tick
        pick = np.fromiter((model.pick_seconds(t) for t in tasks), dtype=np.float64, count=n_t)
        pick = np.maximum(1.0, ticks(pick, tick)) * tick
        starts = np.concatenate([r_cell, layout.shelf_cells[shelf]])
        unloaded = unloaded_distances(layout, starts, shelf) * tick
        costs = follow_costs(
            np.concatenate([r_shelf, shelf]), np.concatenate([r_station, station]), np.concatenate([r_back, back_s]),
            shelf, station, out_s, back_s, pick, unloaded, self._station_s, self._lift, self._down,
            self._chain, self.task_overhead_s,
        )
        first, follow = costs[: len(rows)], costs[len(rows):]
        np.fill_diagonal(follow, _INF)
        if ctx is not None:  # a free robot may not start with a task the scheduling layer forbids it now
            row_pos = {int(r): i for i, r in enumerate(rows)}
            col = {int(t): k for k, t in enumerate(ctx.task_ids)}
            tcol = np.array([col.get(t.id, -1) for t in tasks], dtype=np.int64)
            known = tcol >= 0
            busy = np.fromiter((t.shelf in model.picking.busy_shelves for t in tasks), dtype=bool, count=n_t)
            for i, row in enumerate(ctx.info.get("rows", [])):
                j = row_pos.get(int(row))
                if j is None:
                    continue
                feas = np.where(known, ctx.feasible[i, np.maximum(tcol, 0)], True)
                held = int(ctx.robot_shelf[i])
                # Holding a shelf: its tasks as offered; other shelves once it is home. Otherwise a busy
                # shelf is only a wait, not a prohibition.
                ok = (shelf != held) | feas if held >= 0 else feas | busy
                first[j, ~ok] = _INF
        load = np.zeros(len(layout.station_cells))
        for t in model.info.tasks.values():
            if t.robot >= 0 and t.picked_s is None:
                load[t.station] += model.pick_seconds(t)
        return PlanningInstance(
            rows=rows, task_ids=np.fromiter((t.id for t in tasks), dtype=np.int64, count=n_t), avail=avail,
            first=first, follow=follow, first_dist=unloaded[: len(rows)], shelf=shelf, station=station, pick=pick,
            station_load=load, n_stations=len(layout.station_cells),
        )

    def _replan(self, fleet: dict[int, tuple[float, int, int, float, int]], ctx: DecisionContext) -> None:
        self.replans += 1
        self._robots = frozenset(fleet)
        self.plans = {}
        self._planned = set()
        if not fleet or not self.model.picking.open_tasks:
            return
        inst = self.instance(fleet, ctx)
        seqs = self.plan(inst)
        for row, seq in zip(inst.rows, seqs, strict=True):
            ids = [int(inst.task_ids[k]) for k in seq]
            self.plans[int(row)] = ids
            self._planned.update(ids)


@register_policy("market")
class MarketPolicy(SequencePlanner):
    """The four-stage balanced heuristic auction of ref [14], as a sequence planner.

    Args:
        initial: Stage 1 (each robot starts with its nearest task).
        correlation: Stage 2 (append correlated tasks after stage 1).
        chain_after_win: Append strongly correlated tasks after every auction win.
        station_balance: Stage 3 auctions the least-loaded station first.
        balance_moves: Stage 4's maximal number of task moves (0: off).
        balance_candidates: Receivers tried per move in stage 4.
        nearest_by: Stage 1's measure: ``distance`` (the paper: shortest distance) or ``cost``.
        **kwargs: :class:`SequencePlanner` options (``replan_on_idle``, ``chain_overhead_s``,
            ``task_overhead_s``).
    """

    def __init__(self, initial: bool = True, correlation: bool = True, chain_after_win: bool = True,
                 station_balance: bool = True, balance_moves: int = 200, balance_candidates: int = 3,
                 nearest_by: str = "distance", **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if nearest_by not in ("distance", "cost"):
            raise ValueError(f"market: nearest_by must be 'distance' or 'cost', got {nearest_by!r}")
        self.options = dict(initial=initial, correlation=correlation, chain_after_win=chain_after_win,
                            station_balance=station_balance, balance_moves=int(balance_moves),
                            balance_candidates=int(balance_candidates))
        self.nearest_by = nearest_by

    def plan(self, inst: PlanningInstance) -> list[list[int]]:
        """Run :func:`balanced_auction` on the instance."""
        return balanced_auction(
            inst.avail, inst.first, inst.follow, inst.shelf, inst.station, inst.pick,
            n_stations=inst.n_stations, station_load=inst.station_load,
            first_dist=inst.first_dist if self.nearest_by == "distance" else None, **self.options,
        )
