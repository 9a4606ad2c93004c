"""The four-stage balanced heuristic auction of the paper's ref [14] (``market``), over cost arrays.

Yuan, Li, Wang, He (2021), "Multirobot Task Allocation in e-Commerce Robotic Mobile Fulfillment
Systems", Mathematical Problems in Engineering, 6308950. :func:`balanced_auction` is a pure function of
the cost arrays of :func:`policies.task_costs.follow_costs`:

1. initial allocation: each robot (earliest available first) starts with its nearest task;
2. correlation: each robot appends the tasks correlated with its last one (same shelf: the same station
   first, then the other stations, cheapest next; :func:`_chain`);
3. auction with picking-station balance and robot load balance: the station with the smallest
   accumulated picking time is auctioned first; every robot bids its available time plus the task's
   time cost after its current sequence; the lowest bid wins, one task per round
   (:func:`policies.market.auction.auction_round`);
4. a balancing pass moves tasks from the most- to the least-loaded robots while it lowers the makespan
   (:func:`_balance`).

``docs/market.md`` gives the rules and the choices made where ref [14] leaves them open.
"""

from __future__ import annotations

import numpy as np

from policies.market.auction import AuctionBook, auction_round, sequence_costs

_INF = np.inf


def _chain(book: AuctionBook, r: int, shelf: np.ndarray, station: np.ndarray, weak: bool) -> None:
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


def _links(first_row: np.ndarray, follow: np.ndarray, prev: np.ndarray, nxt: np.ndarray) -> np.ndarray:
    """Cost of the steps ``prev -> nxt`` of one robot's sequence (arrays broadcast together).

    ``prev`` -1 is the robot's start (the step costs ``first_row[nxt]``); ``nxt`` -1 is the end of the
    sequence (the step costs 0).
    """
    p, n = np.maximum(prev, 0), np.maximum(nxt, 0)
    return np.where(nxt >= 0, np.where(prev < 0, first_row[n], follow[p, n]), 0.0)


def _balance(
    avail: np.ndarray,
    first: np.ndarray,
    follow: np.ndarray,
    seqs: list[list[int]],
    moves: int,
    candidates: int,
    tol: float = 1e-9,
) -> int:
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
        link_in = _links(first[a], follow, prev_a, sa)
        link_out = _links(first[a], follow, sa, nxt_a)
        bridge = _links(first[a], follow, prev_a, nxt_a)
        new_a = fin[a] - link_in - link_out + bridge  # (n_a,)
        best = (fin[a] - tol, -1, -1, -1)
        for b in np.argsort(fin, kind="stable")[: candidates + 1]:
            b = int(b)
            if b == a:
                continue
            sb = np.asarray(seqs[b], dtype=np.int64)
            prev_b = np.concatenate([[-1], sb])  # insertion slots 0..len(sb)
            nxt_b = np.concatenate([sb, [-1]])
            ins_in = _links(first[b], follow, prev_b[:, None], sa[None, :])
            ins_out = _links(first[b], follow, sa[None, :], nxt_b[:, None])
            old = _links(first[b], follow, prev_b, nxt_b)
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
        follow: Cost of task ``k`` right after task ``j`` (:func:`~policies.task_costs.follow_costs`),
            shape (T, T).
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
    book = AuctionBook(
        avail, first, follow, max(n_s, 1), station, np.asarray(pick, dtype=np.float64), station_load
    )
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
        winner = auction_round(book, cand, "minimax")
        if winner < 0 and station_balance:  # nobody may do this station's tasks: auction the rest
            winner = auction_round(book, np.flatnonzero(book.free), "minimax")
        if winner < 0:
            break
        if chain_after_win:
            _chain(book, winner, shelf, station, weak=False)
    if balance_moves > 0:
        _balance(avail, first, follow, book.seqs, balance_moves, balance_candidates)
    return book.seqs
