"""Sequential single-item auctions over cost arrays: the allocation book, one round, the plain SSI auction.

Both market mechanisms plan a task *sequence* per robot by auctioning tasks one at a time. What they share
lives here, as pure functions of cost arrays (no simulation):

* :class:`AuctionBook`: the growing allocation (sequences, finish times, last tasks, unallocated tasks,
  picking seconds bound to each station);
* :func:`auction_round`: one round over a set of candidate tasks, the lowest bid wins one task;
* :func:`ssi_auction`: rounds over all unallocated tasks until none is left (the ``ssi`` policy);
* :func:`sequence_costs`: the finish time of given sequences.

The four-stage auction of ref [14] (:func:`policies.market.balanced_auction.balanced_auction`) runs its
stage-3
rounds through :func:`auction_round`. Costs are ``first`` (a task as a robot's first task, ``inf``: not
allowed) and ``follow`` (task ``k`` right after task ``j``), from :func:`policies.task_costs.follow_costs`.
"""

from __future__ import annotations

import numpy as np


def sequence_costs(
    avail: np.ndarray, first: np.ndarray, follow: np.ndarray, seqs: list[list[int]]
) -> np.ndarray:
    """Finish time of every robot's sequence: its available time plus the chained task costs.

    Args:
        avail: Time each robot becomes available, shape (R,).
        first: Cost of each task as a robot's first task, shape (R, T).
        follow: Cost of task ``k`` right after task ``j``, shape (T, T).
        seqs: Task indices in execution order, per robot.

    Returns:
        Finish time of each robot, shape (R,).
    """
    fin = np.asarray(avail, dtype=np.float64).copy()
    for r, seq in enumerate(seqs):
        if seq:
            s = np.asarray(seq)
            fin[r] += first[r, s[0]] + follow[s[:-1], s[1:]].sum()
    return fin


class AuctionBook:
    """The growing allocation of an auction: sequences, finish times, last tasks, free tasks.

    Args:
        avail: Time each robot becomes available, shape (R,).
        first: Cost of each task as a robot's first task, shape (R, T).
        follow: Cost of task ``k`` right after task ``j``, shape (T, T).
        n_stations: Number of picking stations (the length of :attr:`load`).
        station: Station of each task, shape (T,); None: no station load is kept.
        pick: Picking seconds of each task, shape (T,) (with ``station``).
        station_load: Picking seconds already bound to each station (default: none).

    Attributes:
        seqs: Task indices in execution order, per robot.
        fin: Finish time of each robot's sequence so far.
        cost: Sum of each robot's task costs (MiniSum's objective per robot).
        last: Last task of each robot's sequence, -1 for none.
        free: Which tasks are not allocated yet.
        load: Picking seconds bound to each station.
    """

    def __init__(
        self,
        avail: np.ndarray,
        first: np.ndarray,
        follow: np.ndarray,
        n_stations: int,
        station: np.ndarray | None = None,
        pick: np.ndarray | None = None,
        station_load: np.ndarray | None = None,
    ) -> None:
        self.first, self.follow = first, follow
        n_r, n_t = first.shape
        self.seqs: list[list[int]] = [[] for _ in range(n_r)]
        self.fin = np.asarray(avail, dtype=np.float64).copy()
        self.cost = np.zeros(n_r)  # sum of task costs (MiniSum's objective per robot)
        self.last = np.full(n_r, -1, dtype=np.int64)
        self.free = np.ones(n_t, dtype=bool)
        self.station, self.pick = station, pick
        self.load = (
            np.zeros(n_stations) if station_load is None else np.asarray(station_load, dtype=float).copy()
        )

    def increments(self, cand: np.ndarray) -> np.ndarray:
        """Cost of appending each candidate task to each robot's sequence.

        Args:
            cand: Candidate task indices, shape (C,).

        Returns:
            Added cost per robot and candidate, shape (R, C).
        """
        inc = self.first[:, cand].copy()
        has = self.last >= 0
        if has.any():
            inc[has] = self.follow[self.last[has]][:, cand]
        return inc

    def assign(self, r: int, k: int) -> None:
        """Append task ``k`` to robot ``r``'s sequence and book its cost and picking time.

        Args:
            r: Robot index.
            k: Task index (must be free).
        """
        inc = self.first[r, k] if self.last[r] < 0 else self.follow[self.last[r], k]
        self.seqs[r].append(int(k))
        self.fin[r] += inc
        self.cost[r] += inc
        self.last[r] = k
        self.free[k] = False
        if self.station is not None:
            self.load[self.station[k]] += self.pick[k]


def auction_round(book: AuctionBook, cand: np.ndarray, rule: str) -> int:
    """One sequential single-item round over ``cand``: every robot bids on every candidate, the lowest wins.

    Args:
        book: The allocation so far; the winning task is appended to the winner's sequence.
        cand: Candidate task indices.
        rule: ``minisum`` (bid = the added cost) or ``minimax`` (bid = the finish time with the task).

    Returns:
        The winning robot, or -1 if no bid is finite (nothing is assigned then).
    """
    inc = book.increments(cand)
    bids = inc if rule == "minisum" else book.fin[:, None] + inc
    flat = int(np.argmin(bids))
    r, c = divmod(flat, len(cand))
    if not np.isfinite(bids[r, c]):
        return -1
    book.assign(r, int(cand[c]))
    return r


def ssi_auction(
    avail: np.ndarray, first: np.ndarray, follow: np.ndarray, rule: str = "minisum"
) -> list[list[int]]:
    """Sequential single-item auction: every round, every robot bids on every unallocated task.

    Args:
        avail: Time each robot becomes available, shape (R,).
        first: Cost of each task as a robot's first task, shape (R, T) (``inf``: not allowed).
        follow: Cost of task ``k`` right after task ``j``, shape (T, T).
        rule: ``minisum`` (bid = the robot's added cost; minimises total work) or ``minimax`` (bid =
            the robot's finish time with the task; minimises the makespan).

    Returns:
        Task indices in execution order, per robot.

    Raises:
        ValueError: ``rule`` is neither ``minisum`` nor ``minimax``.
    """
    if rule not in ("minisum", "minimax"):
        raise ValueError(f"ssi: rule must be 'minisum' or 'minimax', got {rule!r}")
    book = AuctionBook(avail, first, follow, 1)
    while book.free.any():
        if auction_round(book, np.flatnonzero(book.free), rule) < 0:
            break
    return book.seqs
