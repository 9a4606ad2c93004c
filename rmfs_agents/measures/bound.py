"""A makespan lower bound for an allocation cycle: how far is each policy from the best possible.

The bound relaxes everything a policy cannot avoid losing time to (congestion, waits, queues,
charging, faults, detours) and keeps only what the simulation's timing model makes unavoidable:

* one tick per cell driven (``tick_s``), ``ceil(lift_s / tick_s)`` ticks to lift a shelf (the last one
  shared with the first move of the carry),
  ``ceil(set_down_s / tick_s)`` to set it down, ``max(1, ceil(pick_s / tick_s))`` ticks of picking per
  task (``pick_s = pick_setup_s + pick_s_per_item * items``);
* shortest loaded distances shelf home -> station and station -> shelf home (one-way aisles make them
  differ), unloaded distances robot start -> shelf, and loaded station -> station legs (a robot that
  holds a shelf after a pick may chain a task of the same shelf at another station).

Four terms, each a valid lower bound on the makespan (in seconds):

``robot_work_s``
    Total unavoidable robot work divided among the robots. Every shelf with tasks costs its robot at
    least one lift, the shorter carry to one of its stations, every pick on it, the legs to reach its
    other stations, the shorter return and one set-down (``W``); every shelf trip but each robot's
    first is preceded by at least the drive from the nearest other task shelf (``g``), and each robot
    needs at least ``a_r`` ticks to reach its first shelf. With ``k`` working robots
    ``k * M >= W + sum(g) - (k largest g) + (k smallest a_r)``; the bound is the minimum over ``k``.
    Tighter, where the matrix is small enough: every shelf visit is preceded by a *distinct* shelf visit
    or robot start, so the least empty driving is a linear assignment (``empty_travel_s``), and
    ``M >= (W + assignment) / min(R, U)``. And charging: the work costs at least ``energy_pct``
    (cheapest pieces first); robots that never charge can pay only with the batteries they start with,
    robots that charge lose the charge's duration (threshold rule: from the threshold to the target),
    so ``M`` is at least the least makespan at which the fleet's capacity covers the work
    (``charging_s``: the robot-seconds of charging this forces; needs the initial batteries).
``station_s``
    The busiest station: its picks are sequential; each task's pick cannot start before a robot
    could have brought its shelf (a release date), so the last pick ends no earlier than
    ``max_k r_k + sum(P_j for r_j >= r_k)``; then a shelf still has to go home.
``shelf_s``
    The longest shelf: all picks of one shelf are sequential, between the first lift and the final
    set-down, with the carries in between.
``longest_task_s``
    The longest single task: reach, lift, carry, pick, return, set down.

``bound = max(...)`` of the four, and ``gap = makespan / bound - 1`` is the optimality gap. The bound
is tick-exact (it reproduces the simulation's per-tick sequencing: a robot moves in the tick it is
assigned and in the last tick of a lift, the station starts a pick the tick after the robot arrives,
the return starts in the tick the pick ends) and checked against every policy in
``tests/test_bound.py``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from rmfs_agents.warehouse.geometry import loaded_legs, station_legs, ticks, unloaded_distances

if TYPE_CHECKING:
    from rmfs_agents.config import ScenarioConfig
    from rmfs_agents.warehouse.layout import Layout
    from rmfs_agents.world import Warehouse


def _min_plus(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Min-plus product ``c[i, j] = min_k a[i, k] + b[k, j]``."""
    return (a[:, :, None] + b[None, :, :]).min(axis=1)


def _closure(d: np.ndarray) -> np.ndarray:
    """Shortest walks over a small dense distance matrix (Floyd-Warshall by repeated min-plus squaring)."""
    c = d.copy()
    for _ in range(max(1, int(np.ceil(np.log2(max(2, len(d))))))):
        nxt = np.minimum(c, _min_plus(c, c))
        if np.array_equal(nxt, c):
            break
        c = nxt
    return c


# --------------------------------------------------------------------------------- the bound
def _distance_minima(
    layout: Layout, starts: np.ndarray, shelves: np.ndarray, itself: bool = False, chunk: int = 4_000_000
) -> tuple[np.ndarray, np.ndarray]:
    """Column and row minima of ``unloaded_distances(layout, starts, shelves)``, a block of shelves at a time.

    With ``itself`` (``starts`` are those shelves' own cells) each shelf's distance to itself is left out.
    The same minima as of the whole matrix, which at 10,000 robots and 15,000 shelves is gigabytes.
    """
    n, n_u = len(starts), len(shelves)
    col_min, row_min = np.empty(n_u), np.full(n, np.inf)
    step = max(1, chunk // max(1, n))
    for lo in range(0, n_u, step):
        hi = min(n_u, lo + step)
        d = unloaded_distances(layout, starts, shelves[lo:hi])
        if itself:
            d[np.arange(lo, hi), np.arange(hi - lo)] = np.inf
        col_min[lo:hi] = d.min(axis=0)
        np.minimum(row_min, d.min(axis=1), out=row_min)
    return col_min, row_min


def _pair_min(uses: np.ndarray, m_u: np.ndarray, dss: np.ndarray, chunk: int = 4_000_000) -> np.ndarray:
    """Per shelf, the shortest station -> station leg between two different stations it uses (inf: none).

    Only shelves with two stations or more have such a pair; they are taken a block at a time, so the
    shelves x stations x stations mask stays within ``chunk`` cells (100 stations and 15,000 shelves
    would be 12 GB at once). The same minimum over the same legs as one broadcast.
    """
    n_u, n_s = uses.shape
    out = np.full(n_u, np.inf)
    rows = np.flatnonzero(m_u > 1) if n_s > 1 else np.zeros(0, dtype=np.int64)
    off = ~np.eye(n_s, dtype=bool)[None]
    step = max(1, chunk // (n_s * n_s))
    for lo in range(0, len(rows), step):
        r = rows[lo : lo + step]
        u = uses[r]
        pair = np.where(u[:, :, None] & u[:, None, :] & off, dss[None], np.inf)
        out[r] = pair.reshape(len(r), -1).min(axis=1)
    return out


def bound_from_tasks(
    layout: Layout,
    config: ScenarioConfig,
    shelf: np.ndarray,
    station: np.ndarray,
    pick_s: np.ndarray,
    created_s: np.ndarray,
    robot_cells: np.ndarray | None = None,
    robot_battery: np.ndarray | None = None,
) -> dict[str, Any]:
    """The lower bound for a given task set (the pure core of :func:`makespan_lower_bound`).

    Args:
        layout: The warehouse.
        config: The scenario (timing: ``tick_s``, ``fleet.lift_s``, ``fleet.set_down_s``).
        shelf: Shelf id of each task, shape (T,).
        station: Station index of each task, shape (T,).
        pick_s: Picking seconds of each task, shape (T,).
        created_s: Creation time of each task, shape (T,).
        robot_cells: Start cells of the robots (default: the layout's robot cells).
        robot_battery: Initial battery of each robot in percent (``None``: no charging term).

    Returns:
        Dict with ``bound`` and the terms ``robot_work_s``, ``station_s``, ``shelf_s``,
        ``longest_task_s`` (seconds), ``binding`` (the name of the largest term), ``total_work_s``
        (robot-seconds of unavoidable work), ``empty_travel_s`` (robot-seconds of unavoidable empty
        driving, first reach included, by the assignment relaxation), ``energy_pct`` (unavoidable energy),
        ``charging_s`` (robot-seconds of unavoidable charging) and the counts ``n_tasks``, ``n_shelves``,
        ``n_robots``.
    """
    tick = float(config.tick_s)
    robots = np.asarray(layout.robot_cells if robot_cells is None else robot_cells, dtype=np.int64)
    shelf = np.asarray(shelf, dtype=np.int64)
    station = np.asarray(station, dtype=np.int64)
    n_t, n_r = len(shelf), len(robots)
    terms = {"robot_work_s": 0.0, "station_s": 0.0, "shelf_s": 0.0, "longest_task_s": 0.0}
    if n_t == 0 or n_r == 0:
        return {
            **terms,
            "bound": 0.0,
            "binding": "none",
            "total_work_s": 0.0,
            "empty_travel_s": 0.0,
            "energy_pct": 0.0,
            "charging_s": 0.0,
            "n_tasks": n_t,
            "n_shelves": 0,
            "n_robots": n_r,
        }
    lift = float(
        max(0.0, ticks(config.fleet.lift_s, tick) - 1)
    )  # the carry's first move is in the lift's last tick
    down = float(ticks(config.fleet.set_down_s, tick))
    pick = np.maximum(1.0, ticks(pick_s, tick))
    created = np.rint(np.asarray(created_s, dtype=np.float64) / tick)  # the tick a task appears in
    uniq, u_of = np.unique(shelf, return_inverse=True)
    n_u, n_s = len(uniq), len(layout.station_cells)

    out, back = loaded_legs(layout, uniq)  # (U, S)
    dss = _closure(station_legs(layout))  # shortest station -> station walks (chains)
    out_w = _min_plus(out, dss)  # shelf -> station, possibly via other stations
    back_w = _min_plus(dss, back.T).T  # station -> shelf, possibly via other stations: (U, S)
    # The empty-travel assignment is solved only for small task sets (``_empty_travel``); a larger one
    # needs only the minima of the robot x shelf and shelf x shelf distances, taken a block at a time.
    small = n_u * (n_u + n_r) <= MAX_ASSIGNMENT_CELLS
    if small:
        reach = unloaded_distances(layout, robots, uniq)  # (R, U)
        reach_min, reach_rows = reach.min(axis=0), reach.min(axis=1)  # (U,), (R,)
    else:
        reach = None
        reach_min, reach_rows = _distance_minima(layout, robots, uniq)

    # Per shelf: its station set, first appearance, picks.
    uses = np.zeros((n_u, n_s), dtype=bool)
    uses[u_of, station] = True
    m_u = uses.sum(axis=1)
    first_c = np.full(n_u, np.inf)
    np.minimum.at(first_c, u_of, created)
    pick_sum = np.bincount(u_of, weights=pick, minlength=n_u)
    n_picks = np.bincount(u_of, minlength=n_u)
    out_min = np.where(uses, out_w, np.inf).min(axis=1)
    back_min = np.where(uses, back_w, np.inf).min(axis=1)
    # Each further station of a shelf: a station -> station leg, or home, set down, lift and out again.
    dss_min = _pair_min(uses, m_u, dss)
    legs = (m_u - 1) * np.minimum(dss_min, back_min + down + lift + out_min)
    legs = np.where(m_u > 1, legs, 0.0)

    # Longest single task and longest shelf (arrival at the shelf: not before the task exists, nor
    # before the nearest robot could drive there).
    arrive_t = np.maximum(created, reach_min[u_of])
    task_t = arrive_t + lift + out_w[u_of, station] + pick + back_w[u_of, station] - 1 + down
    arrive_u = np.maximum(first_c, reach_min)
    shelf_t = arrive_u + lift + out_min + pick_sum + legs + back_min - 1 + down

    # Robot work: W per shelf after the robot's arrival (a pick's first tick may overlap the arrival move).
    work_u = lift + out_min + (pick_sum - n_picks) + legs + back_min + down
    between = None
    if n_u > 1 and small:
        between = unloaded_distances(layout, layout.shelf_cells[uniq], uniq)
        np.fill_diagonal(between, np.inf)
        gap_u = np.maximum(between.min(axis=0), 0.0)
    elif n_u > 1:
        gap_u = np.maximum(_distance_minima(layout, layout.shelf_cells[uniq], uniq, itself=True)[0], 0.0)
    else:
        gap_u = np.zeros(1)
    a_r = np.sort(np.maximum(created.min(), reach_rows))  # each robot's earliest first arrival
    k = np.arange(1, min(n_r, n_u) + 1)
    g_desc = np.sort(gap_u)[::-1]
    total = work_u.sum() + gap_u.sum()
    need_k = total - np.cumsum(g_desc)[: len(k)] + np.cumsum(a_r)[: len(k)]  # robot-ticks with k robots
    robot_t = (need_k / k).min()
    # Tighter empty travel: every shelf visit is preceded by a distinct shelf visit or robot start.
    empty = _empty_travel(between, reach, first_c) if small else None
    need = need_k.min() if empty is None else max(need_k.min(), work_u.sum() + empty)
    robot_t = max(robot_t, need / min(n_r, n_u))
    # Charging: a robot whose battery cannot pay for its share of the work loses time at a charger.
    e_u = _energy_pct(config, out_min, back_min, m_u, dss_min)
    energy = float(e_u.sum() + np.minimum(gap_u, reach_min).sum() * config.energy.move_pct)
    charging_t = 0.0
    if robot_battery is not None:
        # the pool of work: each shelf's visit, and the rest (empty drives; waits for tasks that appear
        # over time cost only the idle drain)
        rest = max(0.0, need - work_u.sum())
        rest_pct = config.energy.move_pct if created.max() == created.min() else config.energy.idle_pct_per_s
        m_star = _charging_makespan(
            config,
            np.asarray(robot_battery, dtype=np.float64),
            np.append(work_u, rest),
            np.append(e_u, rest * rest_pct * (1.0 if created.max() == created.min() else tick)),
            need,
            tick,
            bays=len(layout.charger_cells),
        )
        charging_t = round(max(0.0, m_star * min(n_r, n_u) - need), 6)
        robot_t = max(robot_t, m_star)

    # Stations: release dates r_k (robot arrival at the station), sequential picks, then a shelf goes home.
    release = arrive_t + lift + out_w[u_of, station]
    station_t = 0.0
    for s in range(n_s):
        ks = np.flatnonzero(station == s)
        if not len(ks):
            continue
        order = np.argsort(release[ks], kind="stable")
        r, p = release[ks][order], pick[ks][order]
        tail_p = np.cumsum(p[::-1])[::-1]  # picks released at or after each r (ties: a lower bound still)
        end = (r + tail_p).max()
        station_t = max(station_t, end + back_w[u_of[ks], s].min() - 1 + down)

    terms = {
        "robot_work_s": float(robot_t * tick),
        "station_s": float(station_t * tick),
        "shelf_s": float(shelf_t.max() * tick),
        "longest_task_s": float(task_t.max() * tick),
    }
    binding = max(terms, key=terms.get)
    return {
        **terms,
        "bound": terms[binding],
        "binding": binding,
        "total_work_s": float(total * tick),
        "empty_travel_s": float((gap_u.sum() if empty is None else empty) * tick),
        "energy_pct": float(energy),
        "charging_s": float(charging_t * tick),
        "n_tasks": n_t,
        "n_shelves": n_u,
        "n_robots": n_r,
    }


#: Largest assignment (successor shelves x predecessors) solved for the empty-travel term; beyond it the
#: bound keeps the nearest-predecessor relaxation alone (the dense matrix would cost too much memory).
MAX_ASSIGNMENT_CELLS = 4_000_000


def _empty_travel(between: np.ndarray | None, reach: np.ndarray, first_c: np.ndarray) -> float | None:
    """Least total empty driving (ticks) to reach every task shelf, or ``None`` if too large to solve.

    Each shelf visit is preceded either by another shelf's visit (the drive from that shelf's home) or
    by a robot's start (its drive, and not before the shelf's first task exists), and no visit or robot
    precedes two shelves: a linear assignment, tighter than each shelf's nearest predecessor.
    """
    from scipy.optimize import linear_sum_assignment

    n_r, n_u = reach.shape
    if n_u * (n_u + n_r) > MAX_ASSIGNMENT_CELLS:
        return None
    big = 1e12
    from_shelf = np.full((n_u, n_u), big) if between is None else np.minimum(between.T, big)
    np.fill_diagonal(from_shelf, big)
    from_robot = np.maximum(first_c[:, None], reach.T)  # (U, R)
    cost = np.hstack([from_shelf, from_robot])
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].sum())


def _energy_pct(
    config: ScenarioConfig, out_min: np.ndarray, back_min: np.ndarray, m_u: np.ndarray, dss_min: np.ndarray
) -> np.ndarray:
    """Least energy (percent) of each shelf's work: its loaded legs, one lift and one set-down, shape (U,)."""
    e = config.energy
    extra = np.where(m_u > 1, (m_u - 1) * np.minimum(dss_min, back_min + out_min), 0.0)
    return (out_min + back_min + extra) * e.move_loaded_pct + 2 * e.lift_pct


def _charging_makespan(
    config: ScenarioConfig,
    battery: np.ndarray,
    work: np.ndarray,
    energy: np.ndarray,
    need: float,
    tick: float,
    bays: int | None = None,
) -> float:
    """Least makespan (ticks) at which the robots can do ``need`` ticks of work, charging included.

    The work is a pool of pieces (``work`` ticks costing at least ``energy`` percent each: a shelf's visit,
    the empty drives); any ``w`` ticks of it cost at least ``E(w)``, the cheapest pieces first (fractional,
    convex). The battery never goes below zero and a robot takes no task below the threshold, so robots
    that never charge do together at most ``E^-1(sum of their batteries)`` ticks (robots starting below
    the threshold do none). A robot that charges under the threshold rule spends at least
    ``(charge_target_pct - threshold_pct) / rate`` seconds at the charger (it charges from below the
    threshold to the target; with charger outages a charge may be cut short, so then as with
    opportunistic charging), leaving at most ``M`` minus that for work. With opportunistic charging the
    fleet gains at most ``rate`` percent per robot-second it charges. The work is divisible among robots
    (a relaxation); the bound is the least ``M`` at which the fleet's capacity reaches ``need``.

    The chargers' capacity (``bays``, threshold rule): the ``c`` robots that charge occupy a bay for at
    least their ``c`` shortest charges together, and ``bays`` bays give at most ``bays * M`` bay-ticks,
    so a plan in which more robots charge than that fits is not counted.
    """
    e = config.energy
    rate = e.charge_pct_per_s * tick  # percent per tick
    order = np.argsort(energy / np.maximum(work, 1e-12), kind="stable")
    w_cum = np.concatenate([[0.0], np.cumsum(work[order])])
    e_cum = np.concatenate([[0.0], np.cumsum(energy[order])])

    def work_for(pct: np.ndarray | float) -> np.ndarray:  # E^-1: most work a battery budget pays for
        return np.interp(pct, e_cum, w_cum, right=w_cum[-1])

    def energy_for(w: float) -> float:  # E(w)
        return float(np.interp(w, w_cum, e_cum))

    usable = np.sort(np.where(battery < e.threshold_pct, 0.0, battery))[::-1]
    n_r = len(battery)
    if e.charging == "threshold" and not config.faults.charger_outages:
        lump = np.sort((e.charge_target_pct - np.minimum(battery, e.threshold_pct)) / rate)  # ascending
        pool = work_for(np.concatenate([[0.0], np.cumsum(usable)]))  # n largest batteries never charge
        n = np.arange(n_r + 1)

        bay_need = np.concatenate([[0.0], np.cumsum(lump)])[::-1]  # bay-ticks of the n_r - n charges

        def capacity(m: float) -> float:
            # the n fullest robots never charge; the other n_r - n charge once (at best the shortest charges)
            charged = np.concatenate([[0.0], np.cumsum(np.maximum(0.0, m - lump))])[::-1]
            total = np.minimum(n * m, pool) + charged
            if bays is not None:  # the chargers serve at most bays * m bay-ticks
                total = np.where(bay_need <= bays * m + 1e-9, total, -np.inf)
            return float(total.max())

    else:
        total_b = float(usable.sum())

        def capacity(m: float) -> float:
            lo, hi = 0.0, n_r * m  # most work W with W + (E(W) - B)^+ / rate <= n_r * m
            for _ in range(50):
                mid = 0.5 * (lo + hi)
                fits = mid + max(0.0, energy_for(mid) - total_b) / rate <= n_r * m
                lo, hi = (mid, hi) if fits else (lo, mid)
            return lo

    lo = hi = need / n_r
    while capacity(hi) < need:
        hi *= 2.0
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if capacity(mid) < need else (lo, mid)
    return hi


def start_batteries(model: Warehouse) -> np.ndarray:
    """Each robot's battery at the start of the cycle, in percent."""
    return np.array([r.start_battery for r in model.robots], dtype=np.float64)


def task_arrays(model: Warehouse) -> tuple[np.ndarray, ...]:
    """A model's tasks as the arrays :func:`bound_from_tasks` takes (shelf, station, pick s, created s)."""
    tasks = list(model.info.tasks.values())
    n = len(tasks)
    return (
        np.fromiter((t.shelf for t in tasks), dtype=np.int64, count=n),
        np.fromiter((t.station for t in tasks), dtype=np.int64, count=n),
        np.fromiter((model.pick_seconds(t) for t in tasks), dtype=np.float64, count=n),
        np.fromiter((t.created_s for t in tasks), dtype=np.float64, count=n),
    )


def bound_reporter(model: Warehouse) -> float:
    """DataCollector reporter: the model's lower bound in seconds (cached; NaN until every order arrived).

    Computed once per model, the first time it is collected after the last order arrived, so it is
    cheap enough for :data:`rmfs_agents.measures.metrics.MODEL_REPORTERS` (``mesa.batch_run`` then returns
    it).
    """
    cached = getattr(model, "_makespan_bound", None)
    if cached is not None:
        return cached
    if not (model.info.tasks and model.order_processing.all_released):
        return float("nan")
    arrays = task_arrays(model)
    value = float(
        bound_from_tasks(model.layout, model.config, *arrays, robot_battery=start_batteries(model))["bound"]
    )
    model._makespan_bound = value
    return value
