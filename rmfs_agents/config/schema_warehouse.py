"""The warehouse sections of the config: the block layout (or a hand-drawn map), the robots, the stations.

The defaults are the paper's scenario (Section 5.1, Table 1): a 7x8-block warehouse, 6 picking
stations at (2,37) ... (22,37), 10 robots at (26,5) ... (26,23).
"""

from __future__ import annotations

from pydantic import Field, field_validator, model_validator

from rmfs_agents.config.base import Cell, _Strict

#: The paper's six picking stations (Section 5.1).
PAPER_STATIONS: list[Cell] = [(2, 37), (6, 37), (10, 37), (14, 37), (18, 37), (22, 37)]
#: The paper's ten robots in their parking column (Section 5.1).
PAPER_ROBOTS: list[Cell] = [(26, y) for y in range(5, 24, 2)]


#: The widest shelf block deeper than 2 shelves: with 3 or more along x and along y the middle ones have no
#: aisle beside them, and a loaded robot (which drives only on aisles, never under other shelves) could not
#: reach them. A block 1 or 2 shelves deep may be wider (every shelf touches the aisle above or below).
MAX_BLOCK_WIDTH = 2

#: The largest grid a scenario may build: about 200 x 200 blocks of 2 x 4 shelves (10 s, 0.6 GB here).
MAX_CELLS = 1_000_000


class LayoutConfig(_Strict):
    """Block layout (Fig. 4): shelf blocks separated by aisles, stations on the top edge."""

    block_rows: int = Field(7, gt=0, le=500, description="Shelf blocks along y (count).")
    block_cols: int = Field(8, gt=0, le=500, description="Shelf blocks along x (count).")
    block_width: int = Field(
        2,
        gt=0,
        le=20,
        description="Shelves per block along x, one cell each; at most 2 in blocks deeper than 2, so that "
        "every shelf has an aisle beside it (cells).",
    )
    block_depth: int = Field(4, gt=0, le=20, description="Shelves per block along y, one cell each (cells).")
    aisle_width: int = Field(1, gt=0, le=10, description="Aisle between two blocks (cells).")
    margin_left: int = Field(1, ge=1, le=50, description="Aisle left of the first block column (cells).")
    margin_bottom: int = Field(1, ge=1, le=50, description="Aisle below the first block row (cells).")
    margin_right: int = Field(
        4,
        ge=3,
        le=50,
        description="Floor right of the last block column: robot parking and chargers (cells).",
    )
    margin_top: int = Field(
        3,
        ge=2,
        le=50,
        description="Floor above the last block row: the cross-aisle and the station row (cells).",
    )
    ascii_map: str | None = Field(
        None,
        description="A hand-drawn map instead of the generator ('S' shelf, 'P' station, 'C' charger, "
        "'R' robot start (closed to loaded robots), '#' wall, '.' floor, arrows for one-way aisles; see "
        "rmfs_agents.warehouse.layout and docs/scenario.md); "
        "unset: the block generator.",
    )

    def grid_size(self) -> tuple[int, int]:
        """``(width, height)`` in cells of the generated block layout."""
        cols, rows, aisle = self.block_cols, self.block_rows, self.aisle_width
        width = self.margin_left + cols * self.block_width + (cols - 1) * aisle + self.margin_right
        height = self.margin_bottom + rows * self.block_depth + (rows - 1) * aisle + self.margin_top
        return width, height

    @field_validator("ascii_map")
    @classmethod
    def _map_drawn(cls, value: str | None) -> str | None:
        if value is not None and not value.strip():
            raise ValueError(
                "the map is empty (or only blanks): draw one with at least a row of cells, or leave "
                "layout.ascii_map unset for the block generator"
            )
        return value

    @model_validator(mode="after")
    def _bounded(self) -> LayoutConfig:
        if self.ascii_map is None and self.block_width > MAX_BLOCK_WIDTH and self.block_depth > 2:
            raise ValueError(
                f"layout.block_width = {self.block_width} with layout.block_depth = {self.block_depth}: at "
                f"most {MAX_BLOCK_WIDTH} shelves per block along x (MAX_BLOCK_WIDTH) in blocks deeper than 2 "
                "(a loaded robot drives only on the aisles, so the middle shelves could not be reached); use "
                "more block_cols, a block_depth of 1 or 2, or draw the map (layout.ascii_map)"
            )
        if self.ascii_map is not None:
            lines = self.ascii_map.splitlines()
            cells = len(lines) * max((len(ln) for ln in lines), default=0)
            what = "layout.ascii_map"
        else:
            width, height = self.grid_size()
            cells = width * height
            what = f"layout.block_rows = {self.block_rows}, block_cols = {self.block_cols} ({width}x{height})"
        if cells > MAX_CELLS:
            raise ValueError(
                f"{what}: a grid of {cells:,} cells; at most {MAX_CELLS:,} (building and routing a larger "
                "one takes minutes and GBs; real sites have up to about 100,000 storage locations)"
            )
        return self


class FleetConfig(_Strict):
    """Robots. A robot drives one cell (1 m) per tick (1 s by default): about 1 m/s, a Kiva-class robot."""

    n_robots: int = Field(10, gt=0, le=20000, description="Number of robots I (count).")
    positions: list[Cell] | None = Field(
        None,
        description="Start cells (x, y); unset: placed by rule (the paper's parking column when it fits).",
    )
    lift_s: float = Field(3.0, ge=0, le=600, description="Time to lift a shelf (s).")
    set_down_s: float = Field(3.0, ge=0, le=600, description="Time to set a shelf down (s).")


class StationConfig(_Strict):
    """Picking stations."""

    n_stations: int = Field(6, gt=0, le=2000, description="Number of picking stations S_num (count).")
    positions: list[Cell] | None = Field(
        None,
        description="Station cells (x, y); unset: placed by rule (the paper's (2,37) ... (22,37) when they "
        "fit).",
    )
    pick_s_per_item: float = Field(10.0, gt=0, le=3600, description="Picker time per item (s per item).")
    pick_setup_s: float = Field(
        2.0, ge=0, le=3600, description="Picker time per shelf presentation: scan, confirm (s)."
    )
    queue_length: int = Field(
        2,
        ge=0,
        le=50,
        description="Queue lane in front of each station: robots wait there in single file, one per cell; "
        "the one being picked stands on the station cell (cells).",
    )
