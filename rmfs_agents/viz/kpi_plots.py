"""Live KPI plots: small line plots of the model's collected KPIs against simulated time.

:class:`KpiPlotter` draws the datacollector columns named in :data:`KPI_PANELS` (or the panels given) into
one reusable matplotlib figure, for the Solara app (:mod:`rmfs_agents.viz.app`) and notebooks::

    plotter = KpiPlotter()
    plotter.update(model).to_png()   # PNG bytes; drawn again only when a new datacollector row came in

Like the grid renderer it uses no pyplot and no Solara.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from rmfs_agents.viz.raster import canvas_pixels, png_bytes

if TYPE_CHECKING:
    from rmfs_agents.model import RMFSModel


#: The live KPIs: (datacollector column, panel title). Each column is one of
#: :data:`rmfs_agents.measures.metrics.MODEL_REPORTERS` (``tests/test_faces.py`` checks it).
KPI_PANELS: tuple[tuple[str, str], ...] = (
    ("completed_tasks", "completed tasks"),
    ("total_revenue", "revenue (sum of Eq. 7 rewards)"),
    ("utilisation", "utilisation"),
    ("queue_length", "robots bound for stations"),
)


class KpiPlotter:
    """Four small line plots of the model's KPIs against simulated time, with reused artists.

    Args:
        width_px: Width of the image in pixels.
        height_px: Height of the image in pixels.
        panels: (datacollector column, title) pairs; :data:`KPI_PANELS` when None.
    """

    def __init__(
        self, *, width_px: int = 440, height_px: int = 330, panels: Sequence[tuple[str, str]] | None = None
    ) -> None:
        self.panels = tuple(panels or KPI_PANELS)
        self.fig = Figure(figsize=(width_px / 100, height_px / 100), dpi=100, facecolor="white")
        self.canvas = FigureCanvasAgg(self.fig)
        axes = self.fig.subplots(2, 2, sharex=True, squeeze=False).ravel()
        self.axes = list(axes)
        self.lines = []
        for ax, (_, title) in zip(self.axes, self.panels, strict=False):
            (line,) = ax.plot([], [], color="#1f4e99", linewidth=1.2)
            ax.set_title(title, fontsize=7)
            ax.tick_params(labelsize=6)
            ax.grid(True, linewidth=0.3)
            self.lines.append(line)
        for ax in self.axes[2:]:
            ax.set_xlabel("simulated time (s)", fontsize=6)
        self.fig.subplots_adjust(left=0.11, right=0.98, top=0.93, bottom=0.12, hspace=0.35, wspace=0.28)
        self._key: tuple[int, int] | None = None
        self._png: bytes | None = None

    def update(self, model: RMFSModel) -> KpiPlotter:
        """Set the lines to the model's collected KPIs so far.

        The datacollector gains a row only every ``config.collect_every`` ticks, so an update that finds no
        new row keeps the last picture (and :meth:`to_png` returns it without drawing again).

        Args:
            model: The model (its ``datacollector`` must hold ``time_s`` and the panel columns).

        Returns:
            ``self``.

        Raises:
            KeyError: a panel's column is not collected (a panel must never stay silently empty).
        """
        data = model.datacollector.model_vars
        missing = [c for c, _ in self.panels if c not in data]
        if missing:
            raise KeyError(f"KPI panel columns {missing} are not collected; collected: {sorted(data)}")
        key = (id(model), len(data.get("time_s", ())))
        if key == self._key:
            return self
        self._key, self._png = key, None
        t = np.asarray(data.get("time_s", []), dtype=np.float64)
        for ax, line, (column, _) in zip(self.axes, self.lines, self.panels, strict=False):
            y = np.asarray(data.get(column, []), dtype=np.float64)
            n = min(len(t), len(y))
            line.set_data(t[:n], y[:n])
            if n:
                lo, hi = float(y[:n].min()), float(y[:n].max())
                pad = max(1e-6, 0.05 * (hi - lo)) if hi > lo else max(1.0, abs(hi) * 0.1)
                ax.set_ylim(min(0.0, lo), hi + pad)
                ax.set_xlim(0.0, max(1.0, float(t[n - 1])))
        return self

    def to_array(self) -> np.ndarray:
        """Render and return ``(H, W, 3)`` uint8 pixels."""
        self.canvas.draw()
        return canvas_pixels(self.canvas)

    def to_png(self) -> bytes:
        """Render and return PNG bytes (cached until :meth:`update` sees new data)."""
        if self._png is None:
            self._png = png_bytes(self.to_array())
        return self._png

    def _repr_png_(self) -> bytes:
        """Show the plots in Jupyter."""
        return self.to_png()
