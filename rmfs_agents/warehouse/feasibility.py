"""What a scenario must satisfy on its own warehouse before a model runs it (checked at build time).

The config validates each setting alone; these checks need the built layout too:

* every fault names a charger or station the map has (a hand-drawn map has its own counts);
* every robot can reach a charger with the lowest starting battery (``energy.initial_min_pct``),
  ``energy.energy_margin`` included, so that no cycle starts with a robot that must run dry;
* a charged robot can do the task of every shelf (Eq. 4 can hold at all), else the cycle could only stall;
* the chargers can carry the fleet's energy draw (a warning, not an error: the run is valid, robots
  will queue for chargers).

Each refusal is a :class:`~rmfs_agents.config.ConfigError` naming the field and the value.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import numpy as np

from rmfs_agents.config import ConfigError
from rmfs_agents.warehouse.geometry import loaded_legs
from rmfs_agents.warehouse.layout_generator import chargers_for_fleet

if TYPE_CHECKING:
    from rmfs_agents.config import ScenarioConfig
    from rmfs_agents.warehouse.layout import Layout

__all__ = ["check_scenario"]


def _cells_to_nearest_charger(layout: Layout, cells: np.ndarray) -> np.ndarray:
    """Unloaded cells from each of ``cells`` to its nearest charger (the layout's cached fields)."""
    return np.min([np.asarray(layout.field(ch, False))[cells] for ch in layout.charger_cells], axis=0)


def check_scenario(cfg: ScenarioConfig, layout: Layout) -> None:
    """Refuse a scenario its warehouse cannot run; warn when its chargers are too few for the fleet.

    Raises:
        ConfigError: a fault naming a charger or station the map lacks, or a robot that cannot reach any
            charger with ``energy.initial_min_pct``.
    """
    n_ch, n_st = len(layout.charger_cells), len(layout.station_cells)
    for i, o in enumerate(cfg.faults.charger_outages):
        if o.charger >= n_ch:
            raise ConfigError(
                f"faults.charger_outages[{i}].charger = {o.charger}: the warehouse has {n_ch} chargers"
            )
    for i, c in enumerate(cfg.faults.station_closures):
        if c.station >= n_st:
            raise ConfigError(
                f"faults.station_closures[{i}].station = {c.station}: the warehouse has {n_st} stations"
            )
    e = cfg.energy
    cells = np.asarray(layout.robot_cells, dtype=np.int64)
    nearest = _cells_to_nearest_charger(layout, cells)
    need = nearest.astype(np.float64) * e.move_pct * e.energy_margin
    j = int(np.argmax(need)) if len(need) else -1
    worst = float(need[j]) if j >= 0 else 0.0
    if worst > e.initial_min_pct:
        x, y = layout.xy(int(cells[j]))
        raise ConfigError(
            f"energy.initial_min_pct = {e.initial_min_pct:g}: the robot starting at ({x}, {y}) needs "
            f"{worst:.3g} % to reach its nearest charger (energy.move_pct = {e.move_pct:g} per cell, "
            f"energy.energy_margin = {e.energy_margin:g}); raise energy.initial_min_pct or place a charger "
            "nearer"
        )
    _check_every_task_fits_a_charge(cfg, layout)
    draw = (e.move_pct + e.move_loaded_pct) / 2 / cfg.tick_s * cfg.fleet.n_robots
    if draw > n_ch * e.charge_pct_per_s * (1 + 1e-9):
        warnings.warn(
            f"energy: {n_ch} chargers give {n_ch * e.charge_pct_per_s:.3g} %/s, a fleet of "
            f"{cfg.fleet.n_robots} robots at work draws about {draw:.3g} %/s: robots will queue for chargers "
            f"(the fleet rule places {chargers_for_fleet(cfg)}; leave energy.n_chargers unset, "
            "docs/scenario.md)",
            UserWarning,
            stacklevel=3,
        )


def _check_every_task_fits_a_charge(cfg: ScenarioConfig, layout: Layout) -> None:
    """Refuse a warehouse with a shelf whose task no charged robot could ever do (Eq. 4 can never hold).

    The least a task on a shelf can cost: lift, the loaded drive to the nearest station and back, set
    down, and the reserve to the nearest charger afterwards (Eq. 4's, with ``energy.energy_margin``),
    for a robot that already stands under the shelf. If that exceeds a charged battery
    (``energy.charge_target_pct``), the cycle could only stall.
    """
    e = cfg.energy
    shelves = np.arange(layout.n_shelves)
    out, back = loaded_legs(layout, shelves)
    cells = layout.shelf_cells
    to_charger = _cells_to_nearest_charger(layout, cells)
    need = ((out + back).min(axis=1) * e.move_loaded_pct + 2 * e.lift_pct + to_charger * e.move_pct)
    need *= e.energy_margin
    k = int(np.argmax(need))
    if need[k] > e.charge_target_pct:
        x, y = layout.xy(int(cells[k]))
        raise ConfigError(
            f"energy.move_loaded_pct = {e.move_loaded_pct:g}: a task on the shelf at ({x}, {y}) needs at "
            f"least {need[k]:.3g} % (lift, carry to the nearest station and back, set down, the reserve to a "
            f"charger, energy.energy_margin = {e.energy_margin:g}), more than a charged battery "
            f"(energy.charge_target_pct = {e.charge_target_pct:g}); no robot could ever do it"
        )
