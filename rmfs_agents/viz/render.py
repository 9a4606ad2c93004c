"""The grid renderer: the warehouse and its robots drawn fast into one reusable matplotlib figure.

The same renderer serves the Solara app (:mod:`rmfs_agents.viz.app`), the GIF exporter
(:mod:`rmfs_agents.viz.animate`) and notebooks::

    from rmfs_agents.model import RMFSModel
    from rmfs_agents.viz.render import GridRenderer

    model = RMFSModel(seed=1)
    renderer = GridRenderer(model)
    for _ in range(50):
        model.step()
    renderer.update(model)
    renderer              # displays the frame in Jupyter (``_repr_png_``)
    renderer.fig          # the matplotlib Figure
    renderer.to_png()     # PNG bytes
    renderer.to_array()   # (H, W, 3) uint8 pixels

Speed comes from reusing artists: the static warehouse (aisles, shelves, stations, chargers, walls) is one
precomputed RGB image drawn with a single ``imshow``; a frame only rewrites the pixels of storage locations
whose shelf is away, and moves one ``scatter`` of robots (face colour = what the robot is doing, ring colour
= battery level). Nothing is created per frame except the pixels. The colours are those of
:mod:`rmfs_agents.viz.palette`.

This module imports only numpy and matplotlib (no Solara), so the GIF export works without the ``viz`` extra.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from rmfs_agents.measures.explain import robot_label
from rmfs_agents.viz.labels import facility_labels, station_queues
from rmfs_agents.viz.palette import (
    BATTERY_CMAP,
    CATEGORY_COLOURS,
    EMPTY_SHELF_COLOUR,
    KIND_COLOURS,
    PARKING_COLOUR,
    STATE_RGB,
)
from rmfs_agents.viz.raster import canvas_pixels, png_bytes
from rmfs_agents.viz.text_stamps import ink_for, stamp
from rmfs_agents.warehouse.layout import FLOOR, STATION

#: Robots are named on the picture (``R0`` ...) up to this fleet size; beyond it the names would overlap.
MAX_ROBOT_LABELS = 60
#: Height, in cells, of the band above the grid that holds the station queue counts.
BAND_CELLS = 1.3

if TYPE_CHECKING:
    from rmfs_agents.model import RMFSModel
    from rmfs_agents.warehouse.layout import Layout


def background_rgb(layout: Layout) -> np.ndarray:
    """Return the static warehouse as an RGB image, one pixel per cell.

    Parking places (floor cells off the aisles, with no lane direction, where idle robots wait) are drawn
    in :data:`~rmfs_agents.viz.palette.PARKING_COLOUR` when the layout has lanes at all.

    Args:
        layout: The warehouse layout.

    Returns:
        ``(height, width, 3)`` float array; row ``y`` is grid row ``y`` (draw with ``origin="lower"``).
    """
    lut = np.zeros((max(KIND_COLOURS) + 1, 3), dtype=np.float64)
    for kind, colour in KIND_COLOURS.items():
        lut[kind] = to_rgb(colour)
    kinds = np.asarray(layout.kinds, dtype=np.int64)
    rgb = lut[kinds]
    floor = kinds == FLOOR
    lanes = np.asarray(layout.lanes).reshape(kinds.shape)
    if (floor & (lanes != 0)).any():
        rgb[floor & (lanes == 0)] = to_rgb(PARKING_COLOUR)
    return rgb


def robot_arrays(model: RMFSModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the robots' cells, state codes and battery levels.

    Args:
        model: The model.

    Returns:
        ``(xy, state, battery)``: ``(I, 2)`` float cell coordinates, ``(I,)`` int state codes, ``(I,)``
        battery percentages.
    """
    w = model.layout.width
    robots = model.robots
    cells = np.fromiter((r.c for r in robots), dtype=np.int64, count=len(robots))
    states = np.fromiter((int(r.state) for r in robots), dtype=np.int64, count=len(robots))
    battery = np.fromiter((r.battery for r in robots), dtype=np.float64, count=len(robots))
    xy = np.stack([cells % w, cells // w], axis=1).astype(np.float64)
    return xy, states, battery


def _away_shelf_cells(model: RMFSModel) -> np.ndarray:
    """Flat storage cells whose shelf is currently carried by a robot."""
    cells = [s.home for s in model.shelves if s.carried_by is not None]
    return np.asarray(cells, dtype=np.int64)


class GridRenderer:
    """Draws the warehouse and its robots into one reusable matplotlib figure.

    Args:
        model: A model; its layout fixes the background. Call :meth:`update` with the same model (or another
            model on the same layout) to draw a frame; the constructor draws the first one.
        width_px: Width of the image in pixels (the height follows the grid's aspect ratio).
        legend: Draw the legend of robot states under the grid (the app draws a full legend in HTML:
            :func:`rmfs_agents.viz.labels.legend_entries`).
        title: Draw a title line with the step, time and tasks done.
        station_labels: Write above each picking station how many robots queue there *now*: in its lane and
            on the station (:func:`rmfs_agents.viz.labels.station_queues`), e.g. ``2 queued``; in a band
            above the grid.
        labels: Name the robots (``R0`` ..., up to :data:`MAX_ROBOT_LABELS` robots), stations (``P0`` ...)
            and chargers (``C0`` ...) on the picture, as on the bus and in the decision table.

    Attributes:
        fig: The matplotlib figure (no pyplot; safe in threads and servers).
        ax: Its grid axes.
        image: The ``AxesImage`` of the background.
        robots: The ``PathCollection`` of the robots.
        cell_px: One grid cell in pixels.
        drawn_labels: What the last frame (:meth:`to_array`, :meth:`to_png`) wrote on the picture:
            ``(text, x, y)`` in grid coordinates (names, ``"2 queued"``). The names and counts are stamped
            into the pixels (:mod:`rmfs_agents.viz.text_stamps`), so :attr:`fig` alone does not show them.
    """

    def __init__(
        self,
        model: RMFSModel,
        *,
        width_px: int = 440,
        legend: bool = True,
        title: bool = True,
        station_labels: bool = True,
        labels: bool = False,
    ) -> None:
        layout = model.layout
        self.layout = layout
        self.dpi = 100
        w, h = layout.width, layout.height
        band = BAND_CELLS if station_labels else 0.0
        legend_h = 0.55 if legend else 0.0
        title_h = 0.3 if title else 0.05
        fig_w = width_px / self.dpi
        grid_h = fig_w * (h + band) / w
        fig_h = grid_h + legend_h + title_h
        self.fig = Figure(figsize=(fig_w, fig_h), dpi=self.dpi, facecolor="white")
        self.canvas = FigureCanvasAgg(self.fig)
        self.ax = self.fig.add_axes((0.0, legend_h / fig_h, 1.0, grid_h / fig_h))
        self.ax.set_axis_off()
        self.ax.set_xlim(-0.5, w - 0.5)
        self.ax.set_ylim(-0.5, h - 0.5 + band)
        self._background = background_rgb(layout)
        self._frame = self._background.copy()
        self._empty_rgb = np.asarray(to_rgb(EMPTY_SHELF_COLOUR))
        self._shown_away = np.zeros(0, dtype=np.int64)
        self.image = self.ax.imshow(
            self._frame, origin="lower", interpolation="nearest", extent=(-0.5, w - 0.5, -0.5, h - 0.5)
        )
        cell_pt = fig_w * 72.0 / w  # one cell in points
        self._marker_area = (0.78 * cell_pt) ** 2
        self.robots = self.ax.scatter(
            np.zeros(0),
            np.zeros(0),
            s=self._marker_area,
            marker="o",
            linewidths=max(0.8, 0.12 * cell_pt),
            zorder=3,
        )
        self._title = (
            self.fig.text(0.01, 1.0 - 0.5 * title_h / fig_h, "", ha="left", va="center", fontsize=8)
            if title
            else None
        )
        self.station_labels = station_labels
        self.labels = labels
        self.cell_px = width_px / w  # one cell in pixels
        #: What the last frame wrote on the picture: ``(text, x, y)`` in grid coordinates.
        self.drawn_labels: list[tuple[str, float, float]] = []
        if legend:
            handles = [
                Patch(facecolor=col, edgecolor="none", label=name) for name, col in CATEGORY_COLOURS.items()
            ]
            handles.append(
                Line2D(
                    [],
                    [],
                    marker="o",
                    linestyle="none",
                    markerfacecolor="white",
                    markeredgecolor="#1a9850",
                    markeredgewidth=1.5,
                    label="ring: battery",
                )
            )
            self.fig.legend(
                handles=handles,
                loc="lower center",
                ncol=5,
                fontsize=6,
                frameon=False,
                handlelength=1.0,
                columnspacing=0.8,
                borderaxespad=0.1,
            )
        self._animated = [self.image, self.robots]
        if self._title is not None:
            self._animated.append(self._title)
        for artist in self._animated:
            artist.set_animated(True)
        self._static = None  # pixels of everything that does not move, cached on the first render
        self.frames = 0
        self.update(model)

    def update(self, model: RMFSModel) -> GridRenderer:
        """Move the artists to the model's current state (robots, shelves away, queues, title).

        Args:
            model: The model to draw (same layout as at construction).

        Returns:
            ``self``, for chaining (``renderer.update(m).to_png()``).
        """
        away = _away_shelf_cells(model)
        if len(away) or len(self._shown_away):
            frame = self._frame.reshape(-1, 3)
            frame[self._shown_away] = self._background.reshape(-1, 3)[self._shown_away]
            frame[away] = self._empty_rgb
            self._shown_away = away
            self.image.set_data(self._frame)
        xy, states, battery = robot_arrays(model)
        self.robots.set_offsets(xy)
        self.robots.set_facecolors(STATE_RGB[states])
        self.robots.set_edgecolors(BATTERY_CMAP(np.clip(battery, 0.0, 100.0) / 100.0))
        self._model = model
        if self._title is not None:
            self._title.set_text(
                f"step {model.steps}  t={model.time_s:.0f}s"
                f"  tasks {model.picking.completed}/{len(model.tasks)}"
                f"  policy {getattr(model.policy, 'name', '?')}"
            )
        self.frames += 1
        return self

    def render(self) -> None:
        """Render the current frame into the canvas (blitting: static parts are drawn once and cached)."""
        if self._static is None:
            self.canvas.draw()  # animated artists are skipped: this is the static layer (legend, frame)
            self._static = self.canvas.copy_from_bbox(self.fig.bbox)
        else:
            self.canvas.restore_region(self._static)
        renderer = self.canvas.get_renderer()
        for artist in self._animated:
            artist.draw(renderer)

    def to_array(self) -> np.ndarray:
        """Render the figure and return its pixels.

        Returns:
            ``(H, W, 3)`` uint8 RGB array (row 0 is the top of the image).
        """
        self.render()
        pixels = canvas_pixels(self.canvas)
        self._stamp_labels(pixels)
        return pixels

    def _stamp_labels(self, pixels: np.ndarray) -> None:
        """Write the names and queue counts of the current frame into ``pixels`` (see :mod:`text_stamps`)."""
        model = self._model
        drawn: list[tuple[str, float, float]] = []
        if self.labels:
            size = 0.62 * self.cell_px
            fill = to_rgb(KIND_COLOURS[STATION])
            for name, c in facility_labels(model):
                x, y = self.layout.xy(c)
                drawn.append((name, float(x), float(y)))
                row, col = self.cell_pixel(x, y)
                stamp(pixels, name, row, col, ink_for(fill), size * 0.9)
            if len(model.robots) <= MAX_ROBOT_LABELS:
                xy, _states, _battery = robot_arrays(model)
                for robot, (x, y) in zip(model.robots, xy.tolist(), strict=True):
                    name = robot_label(robot.idx)
                    drawn.append((name, x, y))
                    # up and right of the disc's centre: the name reads, and the fill stays visible
                    row, col = self.cell_pixel(x + 0.45, y + 0.4)
                    small = 1.0 if robot.idx < 10 else 0.85
                    stamp(pixels, name, row, col, (0.0, 0.0, 0.0), size * small, halo=(1.0, 1.0, 1.0))
        if self.station_labels:
            size = 0.62 * self.cell_px
            for queue in station_queues(model):
                if not queue.queued:
                    continue
                x, y = self.layout.xy(queue.cell)
                lane = self.layout.queue_cells.get(queue.cell, [])
                cx = (x + self.layout.xy(lane[-1])[0]) / 2.0 if lane else float(x)
                text = f"{queue.queued} queued"
                drawn.append((text, cx, y + 0.5 + BAND_CELLS / 2.0))
                row, col = self.cell_pixel(cx, y + 0.5 + BAND_CELLS / 2.0)
                stamp(pixels, text, row, col, to_rgb("#14306b"), size)
        self.drawn_labels = drawn

    def to_png(self) -> bytes:
        """Render the figure and return it as PNG bytes (fast, lightly compressed)."""
        return png_bytes(self.to_array())

    def _repr_png_(self) -> bytes:
        """Show the current frame in Jupyter."""
        return self.to_png()

    def cell_pixel(self, x: float, y: float) -> tuple[int, int]:
        """Return the ``(row, column)`` pixel of :meth:`to_array` at the centre of grid cell ``(x, y)``.

        Args:
            x: Grid column.
            y: Grid row.

        Returns:
            Pixel row (from the top) and column.
        """
        px, py = self.ax.transData.transform((x, y))
        height = int(round(self.fig.get_figheight() * self.dpi))
        return int(round(height - py - 0.5)), int(round(px - 0.5))


def plot_grid(model: RMFSModel, **kwargs: Any) -> Figure:
    """Draw the model's current state once and return the figure (for notebooks).

    Args:
        model: The model.
        **kwargs: Passed to :class:`GridRenderer`.

    Returns:
        The figure (Jupyter displays it).
    """
    return GridRenderer(model, **kwargs).fig
