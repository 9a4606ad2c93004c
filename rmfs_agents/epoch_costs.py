"""The cost arithmetic of one decision epoch: travel, G_k, Eq. 4 and Eq. 7 of every (robot, task) pair.

The picking agent (:mod:`rmfs_agents.agents.picking`) builds one :class:`EpochCosts` per decision epoch
from its task table and the registry's rows of the free robots, and reads from it either dense robot x
task matrices (:meth:`EpochCosts.matrices`) or, for a large pruned epoch, the candidate pairs only
(:meth:`EpochCosts.candidates`). The formulas are written once and broadcast, so both routes give the
same numbers bit for bit.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from rmfs_agents.decision import CandidatePairs
from rmfs_agents.mdp import eq7_reward, priority_eq7_reward
from rmfs_agents.warehouse.candidates import nearest_mask, nearest_pairs
from rmfs_agents.warehouse.geometry import cells_xy

if TYPE_CHECKING:
    from rmfs_agents.world import Warehouse

__all__ = ["EpochCosts"]


class EpochCosts:
    """One epoch's free robots and open tasks, and the pair formulas on them: travel, G_k, Eq. 4, Eq. 7.

    The formulas broadcast: the same code fills dense robot x task matrices (:meth:`dense`) and flat
    lists of pairs (:meth:`pair_costs`), so both give the same numbers, bit for bit.
    """

    def __init__(
        self,
        model: Warehouse,
        table: dict[str, np.ndarray],
        pos: np.ndarray,
        battery: np.ndarray,
        holding: np.ndarray,
        ids: np.ndarray,
        busy_shelves: np.ndarray,
    ) -> None:
        cfg = model.config
        self.layout = layout = model.layout
        self.pos, self.battery, self.holding = pos, battery, holding
        self.shelf = table["shelf"][ids]
        self.station = table["station"][ids]
        self.shelf_cell = layout.shelf_cells[self.shelf]
        self.carry = table["carry"][ids]
        self.back = table["back"][ids]
        self.reserve = table["reserve"][ids]
        self.pick_s = table["pick_s"][ids]
        self.revenue = table["revenue"][ids]
        self.priority = table["priority"][ids]
        busy = np.zeros(len(layout.shelf_cells), dtype=bool)  # np.isin's answer by a lookup table
        busy[busy_shelves] = True
        self.busy = busy[self.shelf]
        self.tick = cfg.tick_s
        self.lift_s = model.ticks(cfg.fleet.lift_s) * self.tick
        self.handling_s = cfg.fleet.lift_s + cfg.fleet.set_down_s
        self.energy_cfg = cfg.energy
        self.reward_cfg = cfg.reward

    def costs(
        self, to_shelf: np.ndarray, carry: np.ndarray, back: np.ndarray, pick_s: np.ndarray, lifts
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Travel seconds, energy G_k (%) and seconds to the station of pairs (broadcastable arrays).

        ``to_shelf``, ``carry``, ``back`` are cells; ``lifts`` is 2 (lift and set down) or 1 (the robot
        holds the shelf already).
        """
        travel = to_shelf + carry  # (to_shelf + carry + back) * tick + lifts / 2 * (lift + set down) + pick
        travel += back
        travel *= self.tick
        travel += lifts / 2 * self.handling_s
        travel += pick_s
        e = self.energy_cfg
        energy = to_shelf * e.move_pct  # + (carry + back) * loaded move + lifts * lift
        work = carry + back
        work *= e.move_loaded_pct
        energy += work
        energy += lifts * e.lift_pct
        to_station = to_shelf + carry  # (to_shelf + carry) * tick + (lifts - 1) * lift
        to_station *= self.tick
        to_station += (lifts - 1) * self.lift_s
        return travel, energy, to_station

    def fits(self, battery: np.ndarray, energy: np.ndarray, reserve: np.ndarray) -> np.ndarray:
        """Eq. 4: B_i >= G_k, with a margin for detours and the reserve to reach a charger afterwards."""
        need = energy + reserve
        need *= self.energy_cfg.energy_margin
        return battery >= need

    def reward(self, energy: np.ndarray, feasible: np.ndarray, cols: np.ndarray | None = None) -> np.ndarray:
        """Eq. 7 of pairs (of the columns ``cols`` for a list of pairs; every task for dense matrices)."""
        revenue = self.revenue if cols is None else self.revenue[cols]
        rw = self.reward_cfg
        if rw.priority_weight and rw.objective == "paper":  # Eq. 7 weighted by priority
            priority = self.priority if cols is None else self.priority[cols]
            return priority_eq7_reward(
                revenue, energy, feasible, rw.alpha, rw.beta, priority, rw.priority_weight
            )
        return eq7_reward(revenue, energy, feasible, rw.alpha, rw.beta)

    def _held_carry(self, i: int, cols: np.ndarray) -> np.ndarray:
        """Cells from robot ``i``'s cell (at a station, holding a shelf) to the stations of tasks ``cols``."""
        layout, cell = self.layout, int(self.pos[i])
        return np.array(
            [layout.distance(cell, layout.station_cells[int(self.station[k])], True) for k in cols],
            dtype=np.float64,
        )

    def dense(self) -> tuple[np.ndarray, ...]:
        """Robot x task matrices: empty drive (cells), travel s, G_k, seconds to the station, Eq. 4 fits."""
        layout, pos = self.layout, self.pos
        n_r, n_t = len(pos), len(self.shelf)
        if layout.has_walls:  # the unloaded drive to each task's shelf (Manhattan is exact without walls)
            to_shelf = np.stack([layout.field(int(c), False)[pos] for c in self.shelf_cell], axis=1).astype(
                np.float64
            )
        else:
            to_shelf = layout.manhattan(pos[:, None], self.shelf_cell[None, :]).astype(np.float64)
        fits = np.empty((n_r, n_t), dtype=bool)  # every row: the shelf is not on a trip
        fits[:] = ~self.busy
        holder_rows = (self.holding >= 0).nonzero()[0]
        # carry and lifts stay one row (broadcast) unless a robot holds a shelf: the same numbers, fewer
        # full robot x task matrices (a 1,000 x 5,000 epoch allocates each one at 40 MB).
        carry: np.ndarray = self.carry
        lifts: np.ndarray | float = 2.0
        if len(holder_rows):
            carry = np.broadcast_to(self.carry, (n_r, n_t)).copy()
            lifts = np.full((n_r, n_t), 2.0)
        for i in holder_rows:  # a robot holding a shelf at a station: only tasks on that shelf
            same = self.holding[i] == self.shelf
            fits[i] = same
            to_shelf[i] = 0.0
            lifts[i] = 1.0
            carry[i, same] = self._held_carry(i, np.flatnonzero(same))
        travel, energy, to_station = self.costs(to_shelf, carry, self.back, self.pick_s, lifts)
        fits &= self.fits(self.battery[:, None], energy, self.reserve)
        return to_shelf, travel, energy, to_station, fits

    def matrices(
        self, k: int | None = None, feasible: np.ndarray | None = None
    ) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """The context's robot x task matrices and its feasible mask (pruned to ``k``, or as given)."""
        to_shelf, travel, energy, to_station, fits = self.dense()
        if feasible is None:
            feasible = nearest_mask(to_shelf, fits, k) if k else fits  # nearest by empty drive
        return self._named(to_shelf, travel, energy, to_station, self.reward(energy, feasible)), feasible

    def _named(self, to_shelf, travel, energy, to_station, reward) -> dict[str, np.ndarray]:  # noqa: ANN001
        """The context's pair values by name (:data:`~rmfs_agents.decision.PAIR_MATRICES`)."""
        return {
            "to_shelf_s": to_shelf * self.tick,
            "to_station_s": to_station,
            "travel_s": travel,
            "energy": energy,
            "reward": reward,
        }

    def pair_costs(self, rows: np.ndarray, cols: np.ndarray, drive: np.ndarray) -> tuple[np.ndarray, ...]:
        """:meth:`dense`'s numbers at the pairs ``(rows[j], cols[j])``: drive, travel s, G_k, to station s.

        ``drive`` is the empty drive in cells (ignored for a robot that holds the pair's shelf).
        """
        to_shelf = drive.astype(np.float64)
        carry = self.carry[cols]
        lifts = np.full(len(rows), 2.0)
        held = self.holding[rows] >= 0
        to_shelf[held] = 0.0
        lifts[held] = 1.0
        for j in np.flatnonzero(held & (self.holding[rows] == self.shelf[cols])):
            carry[j] = self._held_carry(int(rows[j]), cols[j : j + 1])[0]
        travel, energy, to_station = self.costs(to_shelf, carry, self.back[cols], self.pick_s[cols], lifts)
        return to_shelf, travel, energy, to_station

    def candidates(self, k: int) -> CandidatePairs:
        """The pruned epoch's pairs (each robot's ``k`` fitting tasks nearest by empty drive), no matrices.

        Only for maps without walls: the empty drive is the Manhattan distance.
        """
        w = self.layout.width
        robot_xy, task_xy = cells_xy(self.pos, w), cells_xy(self.shelf_cell, w)
        others = np.flatnonzero(self.holding < 0)

        def fits(r: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
            rows = others[r]
            energy = self.pair_costs(rows, c, d)[2]
            return self.fits(self.battery[rows], energy, self.reserve[c])

        r, c, d = nearest_pairs(robot_xy[others], task_xy, np.flatnonzero(~self.busy), k, fits)
        parts = [(others[r], c, d)]
        for i in np.flatnonzero(self.holding >= 0):  # a robot holding a shelf: only tasks on that shelf
            same = np.flatnonzero(self.shelf == self.holding[i])  # drive 0: the first k that fit, by column
            ri, di = np.full(len(same), i), np.zeros(len(same), dtype=np.int64)
            ok = self.fits(self.battery[ri], self.pair_costs(ri, same, di)[2], self.reserve[same])
            parts.append((ri[ok][:k], same[ok][:k], di[ok][:k]))
        rows, cols, drive = (np.concatenate(p).astype(np.int64) for p in zip(*parts, strict=True))
        order = np.lexsort((cols, rows))
        rows, cols, drive = rows[order], cols[order], drive[order]
        to_shelf, travel, energy, to_station = self.pair_costs(rows, cols, drive)
        reward = self.reward(energy, np.ones(len(rows), dtype=bool), cols)
        values = self._named(to_shelf, travel, energy, to_station, reward)
        return CandidatePairs(rows, cols, values, len(self.shelf))
