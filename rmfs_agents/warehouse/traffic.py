"""The motion layer: lifelong multi-robot path finding by PIBT, one robot per cell, and a watchdog.

Every tick the environment agent asks :class:`TrafficPlanner` for the joint move of the whole fleet.
The planner is PIBT, *priority inheritance with backtracking* (Okumura et al., "Priority
inheritance with backtracking for iterative multi-agent path finding", AIJ 2022), run once per
tick as in its lifelong form:

* each robot that is not at its goal gains one unit of priority per tick and drops back to its
  small, unique base value when it reaches the goal;
* in order of priority, a robot takes the free neighbouring cell (or its own) that is closest to
  its goal; if another robot stands there and has not moved yet, that robot *inherits* the
  priority and must move away first (recursively); if it cannot, the first robot *backtracks* to
  its next choice;
* a cell is given to at most one robot per tick, no two robots swap cells, and nobody moves more
  than one cell: the result is a valid joint move by construction.

Robots at work (lifting, picking, charging, broken down) stand still and are obstacles for the
tick; idle robots rest on their parking cell and are moved only when someone needs it. Loaded
robots choose moves along the one-way aisles but may be *pushed* against the lane (an aisle is
one robot wide, and a robot can always back up); queue lanes are single file towards their station
or charger. The guarantee relied on and the conditions the layout must meet are in
``docs/architecture.md``.

The :class:`Watchdog` reports anything that slips through: a robot with work to do (idle robots park
as best they can) that has not come closer to its goal for ``traffic.watchdog_s``, unless it is queued in
the lane of its own goal; the environment agent resolves each report.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from rmfs_agents.warehouse.layout import INF, Layout

NOBODY = -1
#: The longest chain of robots one robot may push in a tick (PIBT's recursion): a longer chain waits a tick.
MAX_PUSH_DEPTH = 256


@dataclass(slots=True)
class Livelock:
    """One watchdog report: who made no progress, where, and since when.

    Attributes:
        tick: When the watchdog fired.
        robot: The registry row of the robot that made no progress.
        since_tick: The last tick it came closer to its goal.
        goal: Its goal cell.
        chain: ``(robot, cell)`` of the robots it was waiting for, in order, starting with itself.
    """

    tick: int
    robot: int
    since_tick: int
    goal: int
    chain: list[tuple[int, int]] = field(default_factory=list)


class TrafficPlanner:
    """PIBT over the warehouse graph, for the whole fleet, one tick at a time.

    Args:
        layout: The warehouse (move tables, queue lanes, distance fields).
        cells: Start cell of each robot (registry row order).

    Attributes:
        pos: Current cell of each robot.
        occupant: Robot on each cell, ``NOBODY`` if none (one robot per cell, everywhere).
        goal: Goal cell of each robot (for a resting robot: its parking cell).
        busy: Robots at work: they stand still this tick.
        loaded: Robots carrying a shelf (aisles only).
        priority: PIBT priorities.
        moves: Cells driven so far (all robots).
        waited: Cells of the robots that wanted to move in the last tick but stood still.
    """

    def __init__(self, layout: Layout, cells: list[int]) -> None:
        self.layout = layout
        n = len(cells)
        self.n = n
        self.pos = [int(c) for c in cells]
        self.occupant = [NOBODY] * layout.n_cells
        for i, c in enumerate(self.pos):
            if self.occupant[c] != NOBODY:
                x, y = layout.xy(c)
                raise ValueError(f"fleet.positions: two robots on cell ({x}, {y})")
            self.occupant[c] = i
        self.goal = list(self.pos)
        self.busy = [False] * n
        self.loaded = [False] * n
        self.parking = [True] * n
        self._base = [i / (n + 1) for i in range(n)]  # unique tie-breaks in [0, 1)
        self.priority = list(self._base)
        self._entry = list(self.pos)
        self._field: list[memoryview | None] = [None] * n
        self._gxy = [layout.xy(c) for c in self.pos]
        self._reserved = [NOBODY] * layout.n_cells
        self._next = [NOBODY] * n
        self._tick = 0
        self._w = layout.width
        self._ncells = layout.n_cells
        self._cx = [c % layout.width for c in range(layout.n_cells)]
        self._cy = [c // layout.width for c in range(layout.n_cells)]
        self._qnext = layout.queue_next.tolist()
        # Robots on a queue lane or leaving a station or charger go first: the lane behind them waits on them.
        self._urgent = [0.0] * layout.n_cells
        for f, lane in layout.queue_cells.items():
            for c in (f, *lane):
                self._urgent[c] = 1e6
        self._nbrs = layout.neighbors
        self._mu, self._ml, self._pl = layout.moves_unloaded, layout.moves_loaded, layout.push_loaded
        self.moves = 0
        self.waited: list[int] = []

    # ----------------------------------------------------------------------------- robots' wishes
    def set_goal(self, i: int, goal: int, loaded: bool, parking: bool = False) -> None:
        """Robot ``i`` drives to ``goal`` from now on (loaded: in aisles only).

        A *parking* robot (idle, on its way to or resting on its parking cell) gains no priority: it
        yields to every robot with work to do.
        """
        layout = self.layout
        goal = int(goal)
        self.goal[i] = goal
        self.loaded[i] = loaded
        self.busy[i] = False
        self.parking[i] = parking
        self._entry[i] = layout.entry.get(goal, goal)
        if layout.uses_manhattan(goal, loaded):
            self._field[i] = None
            self._gxy[i] = layout.xy(goal)
        else:
            self._field[i] = memoryview(layout.field(goal, loaded))
        self.priority[i] = self._base[i]

    def hold(self, i: int) -> None:
        """Robot ``i`` works where it stands (an obstacle until it gets a goal again)."""
        self.busy[i] = True
        self.priority[i] = self._base[i]

    def distance(self, i: int, c: int | None = None) -> int:
        """Cells from ``c`` (default: robot ``i``'s cell) to robot ``i``'s goal."""
        c = self.pos[i] if c is None else c
        f = self._field[i]
        if f is None:
            gx, gy = self._gxy[i]
            w = self._w
            return abs(c % w - gx) + abs(c // w - gy)
        return f[c]

    # ----------------------------------------------------------------------------- one tick
    def step(self) -> list[tuple[int, int, int]]:
        """Plan and apply one joint move.

        Returns ``(robot, from_cell, to_cell)`` of every robot that moved.
        """
        self._tick += 1
        pos, goal, busy, parking = self.pos, self.goal, self.busy, self.parking
        nxt, res, prio = self._next, self._reserved, self.priority
        seeking = []
        for i, c in enumerate(pos):
            if busy[i]:
                nxt[i] = c
                res[c] = i
            elif c != goal[i]:
                if not parking[i]:
                    prio[i] += 1.0
                seeking.append(i)
        if seeking:
            urgent = self._urgent
            seeking.sort(key=lambda i: prio[i] + urgent[pos[i]], reverse=True)
            pibt = self._pibt
            for i in seeking:
                if nxt[i] == NOBODY:
                    pibt(i, False)
        moved = []
        occ = self.occupant
        for i, v in enumerate(nxt):  # robots nobody pushed stay; then apply (vacate first, then occupy)
            if v == NOBODY:
                continue  # it stays, and nobody reserved its cell (a reservation there pushes it)
            c = pos[i]
            res[v] = NOBODY
            res[c] = NOBODY
            nxt[i] = NOBODY
            if v != c:
                moved.append((i, c, v))
                if occ[c] == i:
                    occ[c] = NOBODY
        for i, _c, v in moved:
            occ[v] = i
            pos[i] = v
        self.moves += len(moved)
        self.waited = self._waited(seeking, moved) if seeking else []
        return moved

    def _waited(self, seeking: list[int], moved: list[tuple[int, int, int]]) -> list[int]:
        """Cells of the robots that wanted to move this tick but stood still (for congestion)."""
        if len(moved) >= len(seeking):
            return []
        went = {i for i, _, _ in moved}
        return [self.pos[i] for i in seeking if i not in went]

    def _candidates(self, i: int, c: int, pushed: bool) -> list[int]:
        """Cells robot ``i`` may take next from ``c`` (itself included), closest to its goal first.

        Ties are broken by a cheap hash of the cell, the robot and the tick, so that no direction is
        always preferred. Each key packs (distance, tie-break, cell) into one int for a fast sort.
        """
        q = self._qnext[c]
        if q >= 0:
            return [q, c]  # single file
        opts = ((self._pl if pushed else self._ml) if self.loaded[i] else self._mu)[c]
        e = self._entry[i]
        if e in self._nbrs[c] and e != c and e not in opts:  # the rarest test first
            opts = [*opts, e]
        f = self._field[i]
        salt = (i * 40503 + self._tick * 9973) & 7
        big = self._ncells
        if f is None:
            gx, gy = self._gxy[i]
            cx, cy = self._cx, self._cy
            keys = [((abs(cx[n] - gx) + abs(cy[n] - gy)) * 8 + ((n + salt) & 7)) * big + n for n in opts]
            keys.append(((abs(cx[c] - gx) + abs(cy[c] - gy)) * 8 + ((c + salt) & 7)) * big + c)
        else:
            keys = [(f[n] * 8 + ((n + salt) & 7)) * big + n for n in opts if f[n] < INF]
            fc = f[c]
            keys.append(((fc if fc < INF else INF) * 8 + ((c + salt) & 7)) * big + c)
        if len(keys) == 2:  # most cells: one way on, or a lane
            a, b = keys
            return [a % big, b % big] if a < b else [b % big, a % big]
        keys.sort()
        return [k % big for k in keys]

    def _cornered(self, k: int, c: int) -> bool:
        """Whether robot ``k`` can leave its cell only into cell ``c``."""
        pk = self.pos[k]
        q = self._qnext[pk]
        if q >= 0:
            return q == c
        opts = self._pl[pk] if self.loaded[k] else self._mu[pk]
        return all(n == c for n in opts)

    def _pibt(self, i: int, pushed: bool, depth: int = 0) -> bool:
        """PIBT(i) (Okumura et al. 2022, Alg. 1): give robot ``i`` a cell for the next tick.

        In order of preference robot ``i`` reserves a cell; a robot standing there that has no cell yet
        inherits the priority and must make room first (recursively); if it cannot, ``i`` backtracks to
        its next choice. Two refinements order the choices (:meth:`_choices`): stepping aside from a
        robot cornered in a dead end, and letting a head-on robot follow into the freed cell.

        Returns:
            False if the robot must stay where it is (it was pushed and found no room).
        """
        pos, nxt, res, occ = self.pos, self._next, self._reserved, self.occupant
        c = pos[i]
        if depth > MAX_PUSH_DEPTH:  # recursion guard: a chain this long waits a tick instead
            nxt[i] = c
            res[c] = i
            return False
        cands, follower, v0 = self._choices(i, c, pushed)
        for v in cands:
            if res[v] != NOBODY:
                continue
            k = occ[v]
            if k != NOBODY and k != i and nxt[k] == c:
                continue  # no swaps
            nxt[i] = v
            res[v] = i
            if k != NOBODY and k != i and nxt[k] == NOBODY and not self._pibt(k, True, depth + 1):
                continue  # k could not make room: backtrack to the next choice
            if follower != NOBODY and v != v0 and v != c and nxt[follower] == NOBODY and res[c] == NOBODY:
                nxt[follower] = c  # refinement 2: the head-on robot moves into the freed cell now
                res[c] = follower
            return True
        nxt[i] = c
        res[c] = i
        return False

    def _choices(self, i: int, c: int, pushed: bool) -> tuple[list[int], int, int]:
        """Robot ``i``'s cells in order of preference, after the two refinements of plain PIBT.

        Returns:
            ``(cells, follower, best)``: the cells to try in order, the robot that follows into ``c``
            if ``i`` steps aside (refinement 2; ``NOBODY`` if none), and ``i``'s first choice.
        """
        cands = self._candidates(i, c, pushed)
        v0 = cands[0]
        k = self.occupant[v0]
        if k in (NOBODY, i) or self._next[k] != NOBODY or v0 == c:
            return cands, NOBODY, v0
        if self._cornered(k, c):
            # Refinement 1, dead end: its best cell holds a robot whose only way out is through this
            # robot's cell (e.g. a loaded robot under the shelf it just lifted): step aside, never wait.
            return [v for v in cands[1:] if v != c] + [c], NOBODY, v0
        if self._head_on(i, k, c, pushed):
            # Refinement 2, head to head: the robot in its best cell wants this one. Step aside if it
            # can, and the other moves into the freed cell in the same tick (reserved for it at once, so
            # that no third robot takes it); else push it, else wait.
            return [v for v in cands[1:] if v != c] + [v0, c], k, v0
        return cands, NOBODY, v0

    def _head_on(self, i: int, k: int, c: int, pushed: bool) -> bool:
        """Whether robot ``k`` (in ``i``'s best cell, with work to do) wants ``i``'s cell ``c`` next."""
        return (
            not pushed
            and not self.parking[k]
            and self.pos[k] != self.goal[k]
            and self._candidates(k, self.pos[k], False)[0] == c
        )


class Watchdog:
    """Counts robots that make no progress towards their goal without a reason (livelocks).

    Args:
        planner: The planner whose robots it watches.
        limit_ticks: Ticks without coming closer to the goal before a robot is examined.
        every: Examine once per this many ticks.

    Attributes:
        reports: Every livelock found, in order.
    """

    def __init__(self, planner: TrafficPlanner, limit_ticks: int, every: int = 25) -> None:
        self.planner = planner
        self.limit = max(1, int(limit_ticks))
        self.every = every
        n = planner.n
        self._best = [INF] * n
        self._since = [0] * n
        self._goal = [NOBODY] * n
        self.reports: list[Livelock] = []

    def check(self, tick: int, queued) -> list[Livelock]:
        """Every ``every`` ticks: note each robot's distance to its goal; report those without progress.

        A robot with work (not at work where it stands, not parking, not at its goal) that has not come
        closer to its goal than ever before for ``limit`` ticks is reported, whatever it waits for: no
        exemption can hide a jam. The one exception is a robot queued in the lane of its own goal (a
        station or charger serves its lane in order; tickets keep lanes from overflowing). Progress is
        sampled, not tracked every tick (a robot's best distance is the least one seen at a look), so
        the watchdog costs nothing on most ticks.

        Args:
            tick: The current tick.
            queued: ``queued(robot) -> bool``: whether ``robot`` stands in the queue lane of its own goal.

        Returns:
            The livelocks found now (also appended to :attr:`reports`).
        """
        if tick % self.every:
            return []
        p = self.planner
        best, since, goals = self._best, self._since, self._goal
        found: list[Livelock] = []
        for i in range(p.n):
            if p.busy[i] or p.parking[i] or p.pos[i] == p.goal[i]:  # idle robots park as they can
                best[i] = INF
                since[i] = tick
                continue
            if goals[i] != p.goal[i]:
                goals[i] = p.goal[i]
                best[i] = INF
                since[i] = tick
            d = p.distance(i)
            if d < best[i]:
                best[i] = d
                since[i] = tick
            elif tick - since[i] > self.limit:
                if not queued(i):
                    found.append(Livelock(tick, i, since[i], p.goal[i], self._wait_chain(i)))
                best[i] = d
                since[i] = tick
        self.reports.extend(found)
        return found

    def _wait_chain(self, i: int) -> list[tuple[int, int]]:
        """Who robot ``i`` waits for: ``(robot, cell)`` along each one's best next cell, itself first."""
        p = self.planner
        chain = [(i, p.pos[i])]
        seen = {i}
        cur = i
        for _ in range(64):
            best = p._candidates(cur, p.pos[cur], False)[0]
            k = p.occupant[best]
            if k in (NOBODY, cur) or k in seen:
                return chain
            chain.append((k, p.pos[k]))
            seen.add(k)
            cur = k
        return chain
