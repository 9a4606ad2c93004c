"""The task time-cost model of the market planners, with task correlation (ref [14]'s cost model).

A task's cost includes bringing its shelf home, so a robot's plan is a chain of costs: :func:`follow_costs`
gives the cost of every task done right after a previous node (a task, or a robot's state before its first
task). A task on the shelf the robot already carries costs only the legs actually driven; everything else
pays the full unloaded drive, lift, carry, pick, return and set-down. The function is pure (arrays in,
seconds out); :class:`policies.market.planner.SequencePlanner` fills the arrays from the simulation's timing
model.
See ``docs/market.md`` for the rules.
"""

from __future__ import annotations

import numpy as np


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
