"""Drawing helpers for the RMFS model: a fast matplotlib grid renderer, KPI plots, decision tables, ``rmfs viz``.

The same renderer serves the Solara app (:mod:`rmfs_agents.app`), the GIF exporter
(:mod:`rmfs_agents.animate`) and notebooks::

    from rmfs_agents.model import RMFSModel
    from rmfs_agents.viz import GridRenderer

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
= battery level). Nothing is created per frame except the pixels.

This module imports only numpy and matplotlib (no Solara), so the GIF export works without the ``viz``
extra; :func:`viz_main` starts ``solara run`` on the app.
"""

from __future__ import annotations

import argparse
import html
import io
import os
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LinearSegmentedColormap, to_rgb
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from rmfs_agents.agents.execution import RobotState
from rmfs_agents.layout import CHARGER, FLOOR, QUEUE, SHELF, STATION, WALL

if TYPE_CHECKING:
    from rmfs_agents.decision import DecisionRecord
    from rmfs_agents.layout import Layout
    from rmfs_agents.model import RMFSModel

# ----------------------------------------------------------------------------- colours

#: Colours of the cell kinds of the background image.
KIND_COLOURS: dict[int, str] = {
    FLOOR: "#f4f4f0",  # aisle / floor
    SHELF: "#c8a165",  # storage location holding its shelf
    STATION: "#3b6fd1",  # picking station
    CHARGER: "#2e9e4f",  # charging station
    WALL: "#3a3a3a",
    QUEUE: "#b9cdf0",  # queue lane of a station or charger (single file)
}
#: Colour of a storage location whose shelf is away on a robot.
EMPTY_SHELF_COLOUR = "#ece3d2"

#: Display categories of the robot states, in legend order, with their colours.
CATEGORY_COLOURS: dict[str, str] = {
    "idle": "#9e9e9e",
    "to shelf": "#1f77b4",
    "carrying": "#ff7f0e",
    "queueing": "#e6c300",
    "picking": "#9467bd",
    "returning": "#17becf",
    "charging": "#2ca02c",
    "fault": "#d62728",
}

#: Which display category each :class:`RobotState` falls in.
STATE_CATEGORY: dict[RobotState, str] = {
    RobotState.IDLE: "idle",
    RobotState.PARKING: "idle",
    RobotState.TO_SHELF: "to shelf",
    RobotState.LIFTING: "to shelf",
    RobotState.CARRYING: "carrying",
    RobotState.QUEUEING: "queueing",
    RobotState.PICKING: "picking",
    RobotState.HOLDING: "picking",
    RobotState.RETURNING: "returning",
    RobotState.SETTING_DOWN: "returning",
    RobotState.TO_CHARGER: "charging",
    RobotState.CHARGE_QUEUE: "charging",
    RobotState.CHARGING: "charging",
    RobotState.FAULT: "fault",
}

#: Ring colour of a robot by battery level (0 % red, 50 % yellow, 100 % green).
BATTERY_CMAP = LinearSegmentedColormap.from_list("rmfs_battery", ["#b2182b", "#f5d000", "#1a9850"])

_STATE_RGB = np.array(
    [to_rgb(CATEGORY_COLOURS[STATE_CATEGORY[s]]) for s in sorted(RobotState, key=int)], dtype=np.float64
)


def state_colour(state: RobotState | int) -> tuple[float, float, float]:
    """Return the RGB colour (floats in [0, 1]) the renderer gives a robot in ``state``.

    Args:
        state: A :class:`RobotState` or its integer code.

    Returns:
        The colour of the state's display category.
    """
    return tuple(float(v) for v in _STATE_RGB[int(state)])  # type: ignore[return-value]


def background_rgb(layout: Layout) -> np.ndarray:
    """Return the static warehouse as an RGB image, one pixel per cell.

    Args:
        layout: The warehouse layout.

    Returns:
        ``(height, width, 3)`` float array; row ``y`` is grid row ``y`` (draw with ``origin="lower"``).
    """
    lut = np.zeros((max(KIND_COLOURS) + 1, 3), dtype=np.float64)
    for kind, colour in KIND_COLOURS.items():
        lut[kind] = to_rgb(colour)
    return lut[np.asarray(layout.kinds, dtype=np.int64)]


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


# ----------------------------------------------------------------------------- grid renderer


class GridRenderer:
    """Draws the warehouse and its robots into one reusable matplotlib figure.

    Args:
        model: A model; its layout fixes the background. Call :meth:`update` with the same model (or another
            model on the same layout) to draw a frame; the constructor draws the first one.
        width_px: Width of the image in pixels (the height follows the grid's aspect ratio).
        legend: Draw the legend of robot states under the grid.
        title: Draw a title line with the step, time and tasks done.
        station_labels: Write each picking station's queue length above it.

    Attributes:
        fig: The matplotlib figure (no pyplot; safe in threads and servers).
        ax: Its grid axes.
        image: The ``AxesImage`` of the background.
        robots: The ``PathCollection`` of the robots.
    """

    def __init__(
        self,
        model: RMFSModel,
        *,
        width_px: int = 440,
        legend: bool = True,
        title: bool = True,
        station_labels: bool = True,
    ) -> None:
        layout = model.layout
        self.layout = layout
        self.dpi = 100
        w, h = layout.width, layout.height
        legend_h = 0.55 if legend else 0.0
        title_h = 0.3 if title else 0.05
        fig_w = width_px / self.dpi
        grid_h = fig_w * h / w
        fig_h = grid_h + legend_h + title_h
        self.fig = Figure(figsize=(fig_w, fig_h), dpi=self.dpi, facecolor="white")
        self.canvas = FigureCanvasAgg(self.fig)
        self.ax = self.fig.add_axes((0.0, legend_h / fig_h, 1.0, grid_h / fig_h))
        self.ax.set_axis_off()
        self.ax.set_xlim(-0.5, w - 0.5)
        self.ax.set_ylim(-0.5, h - 0.5)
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
        self._station_text = []
        if station_labels:
            for c in layout.station_cells:
                x, y = layout.xy(c)
                self._station_text.append(
                    self.ax.text(x, y - 1.0, "", ha="center", va="center", fontsize=6, color="#14306b", zorder=4)
                )
        if legend:
            handles = [Patch(facecolor=col, edgecolor="none", label=name) for name, col in CATEGORY_COLOURS.items()]
            handles.append(
                Line2D([], [], marker="o", linestyle="none", markerfacecolor="white", markeredgecolor="#1a9850",
                       markeredgewidth=1.5, label="ring: battery")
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
        self._animated = [self.image, self.robots, *self._station_text]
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
        self.robots.set_facecolors(_STATE_RGB[states])
        self.robots.set_edgecolors(BATTERY_CMAP(np.clip(battery, 0.0, 100.0) / 100.0))
        for text, station in zip(self._station_text, model.stations, strict=False):
            n = station.queue_length
            text.set_text(str(n) if n else "")
        if self._title is not None:
            self._title.set_text(
                f"step {model.steps}  t={model.time_s:.0f}s  tasks {model.picking.completed}/{len(model.tasks)}"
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
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()

    def to_png(self) -> bytes:
        """Render the figure and return it as PNG bytes (fast, lightly compressed)."""
        return _png_bytes(self.to_array())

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


def _png_bytes(pixels: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(pixels).save(buf, format="png", compress_level=1)
    return buf.getvalue()


def plot_grid(model: RMFSModel, **kwargs: Any) -> Figure:
    """Draw the model's current state once and return the figure (for notebooks).

    Args:
        model: The model.
        **kwargs: Passed to :class:`GridRenderer`.

    Returns:
        The figure (Jupyter displays it).
    """
    return GridRenderer(model, **kwargs).fig


# ----------------------------------------------------------------------------- KPI plots

#: The live KPIs: (datacollector column, panel title).
KPI_PANELS: tuple[tuple[str, str], ...] = (
    ("completed_tasks", "completed tasks"),
    ("revenue", "revenue (Eq. 7 reward)"),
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
        """
        data = model.datacollector.model_vars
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
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()

    def to_png(self) -> bytes:
        """Render and return PNG bytes (cached until :meth:`update` sees new data)."""
        if self._png is None:
            self._png = _png_bytes(self.to_array())
        return self._png

    def _repr_png_(self) -> bytes:
        """Show the plots in Jupyter."""
        return self.to_png()


# ----------------------------------------------------------------------------- decision and bus tables


def decision_rows(record: DecisionRecord, limit: int = 30) -> list[dict[str, Any]]:
    """Tabulate an allocation decision: one row per offered (robot, task) pair, the most telling first.

    Pairs are listed assigned first, then the policy's other accepts (dropped by Eq. 2-4), then refused
    feasible pairs by descending score, and infeasible ones last. Only the first ``limit`` rows are built,
    so a 1000 x 1000 epoch costs a few array sorts.

    Args:
        record: A :class:`~rmfs_agents.decision.DecisionRecord` (``model.decisions[-1]``).
        limit: At most this many rows.

    Returns:
        Dicts with ``robot``, ``task``, ``battery``, ``travel_s``, ``energy``, ``reward`` (Eq. 7 reward of
        accepting), ``score`` (``decision.scores``, Q advantage / negated bid / negated time, or None), one
        key per (R, T) array in ``decision.info`` (e.g. Q-values, bids), and ``status``: ``"assigned"``,
        ``"accepted, dropped"``, ``"refused"`` or ``"infeasible"``.
    """
    ctx, dec = record.context, record.decision
    shape = (ctx.n_robots, ctx.n_tasks)
    if 0 in shape:
        return []
    rank = np.where(np.asarray(ctx.feasible, dtype=bool), 2, 3).astype(np.int8)
    for i, k in dec.accepts:
        rank[i, k] = 1
    for i, k in record.assigned:
        rank[i, k] = 0
    extras = {
        k: np.asarray(v, dtype=np.float64)
        for k, v in (dec.info or {}).items()
        if isinstance(v, np.ndarray | list) and np.shape(v) == shape
    }
    scores = np.asarray(dec.scores, dtype=np.float64) if dec.scores is not None and np.shape(dec.scores) == shape else None
    key = np.nan_to_num(-scores, nan=np.inf, posinf=np.inf, neginf=-np.inf) if scores is not None else np.zeros(shape)
    order = np.lexsort((key.ravel(), rank.ravel()))[:limit]
    names = ("assigned", "accepted, dropped", "refused", "infeasible")
    rows = []
    for flat in order:
        i, k = divmod(int(flat), ctx.n_tasks)
        rows.append(
            {
                "robot": int(ctx.robot_ids[i]),
                "task": int(ctx.task_ids[k]),
                "battery": float(ctx.robot_battery[i]),
                "travel_s": float(ctx.travel_s[i, k]),
                "energy": float(ctx.energy[i, k]),
                "reward": float(ctx.reward[i, k]),
                "score": float(scores[i, k]) if scores is not None else None,
                **{name: float(arr[i, k]) for name, arr in extras.items()},
                "status": names[int(rank[i, k])],
            }
        )
    return rows


_STATUS_STYLE = {
    "assigned": "background:#d8f0d8",
    "accepted, dropped": "background:#fde7c8",
    "refused": "",
    "infeasible": "color:#999",
}


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 1e4 else f"{value:.0f}"
    return html.escape(str(value))


def decision_html(record: DecisionRecord | None, limit: int = 20) -> str:
    """Return an HTML account of an allocation decision (offered pairs, scores, accepted and refused).

    Args:
        record: The decision record, or None when no decision was taken yet.
        limit: At most this many pairs in the table.

    Returns:
        An HTML fragment.
    """
    if record is None:
        return "<p><i>No allocation decision yet: step the model.</i></p>"
    ctx = record.context
    rows = decision_rows(record, limit=limit)
    n_pairs = ctx.n_robots * ctx.n_tasks
    head = (
        f"<p><b>step {ctx.step}</b>, policy <b>{html.escape(record.policy)}</b>: {ctx.n_robots} free robots x "
        f"{ctx.n_tasks} open tasks = {n_pairs} offered pairs ({int(ctx.feasible.sum())} feasible); "
        f"{len(record.decision.accepts)} accepted by the policy, {len(record.assigned)} assigned, "
        f"{record.conflicts} conflicts, {record.infeasible} infeasible; Eq. 7 reward "
        f"{record.total_reward:.3f}; decided in {1000 * record.seconds:.1f} ms.</p>"
    )
    scalars = {
        k: v for k, v in (record.decision.info or {}).items() if isinstance(v, int | float | str | bool)
    }
    if scalars:
        head += "<p>" + ", ".join(f"{html.escape(str(k))} = {_fmt(v)}" for k, v in scalars.items()) + "</p>"
    if not rows:
        return head
    columns = [c for c in rows[0] if c != "status"] + ["status"]
    label = {"travel_s": "travel s", "energy": "G_k %", "reward": "Eq.7 r", "battery": "B_i %"}
    out = [head, '<table style="border-collapse:collapse;font-size:11px">', "<tr>"]
    out += [f'<th style="padding:1px 4px;text-align:right">{html.escape(label.get(c, c))}</th>' for c in columns]
    out.append("</tr>")
    for r in rows:
        out.append(f'<tr style="{_STATUS_STYLE[r["status"]]}">')
        out += [f'<td style="padding:1px 4px;text-align:right">{_fmt(r[c])}</td>' for c in columns]
        out.append("</tr>")
    out.append("</table>")
    if n_pairs > len(rows):
        out.append(f"<p><i>{n_pairs - len(rows)} more pairs not shown.</i></p>")
    return "".join(out)


def bus_html(model: RMFSModel, limit: int = 15) -> str:
    """Return the latest bus messages as an HTML list, newest first.

    Args:
        model: The model.
        limit: At most this many messages.

    Returns:
        An HTML fragment.
    """
    recent = model.bus.history(step=(max(0, model.steps - 50), model.steps))[-limit:]
    if not recent:
        return "<p><i>No messages in the last 50 steps.</i></p>"
    items = "".join(f"<li><code>{html.escape(repr(m))}</code></li>" for m in reversed(recent))
    return (
        f'<p>{len(model.bus)} messages kept; latest {len(recent)}:</p>'
        f'<ul style="font-size:11px;padding-left:14px;margin:0">{items}</ul>'
    )


# ----------------------------------------------------------------------------- rmfs viz


def app_path() -> Path:
    """Return the path of the Solara app file (:mod:`rmfs_agents.app`, inside the installed package)."""
    return Path(__file__).resolve().with_name("app.py")


def _solara_command() -> list[str]:
    candidate = Path(sys.executable).with_name("solara")
    if candidate.is_file():
        return [str(candidate)]
    found = shutil.which("solara")
    if found:
        return [found]
    return [sys.executable, "-m", "solara"]


def viz_main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``rmfs viz``: serve the interactive app with ``solara run``.

    Args:
        argv: Command-line arguments (without the program name): ``--host``, ``--port``, ``--open``,
            ``--dry-run`` (print the command instead of running it); anything after ``--`` goes to
            ``solara run`` unchanged (e.g. ``-- --production``).

    Returns:
        The exit status of ``solara run`` (0 for ``--dry-run``; 2 when Solara is not installed).
    """
    parser = argparse.ArgumentParser(
        prog="rmfs viz", description="Serve the interactive RMFS visualisation (Mesa SolaraViz) in a browser."
    )
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8765, help="port (default 8765)")
    parser.add_argument("--open", action="store_true", help="open a browser tab")
    parser.add_argument("--dry-run", action="store_true", help="print the solara command and exit")
    parser.add_argument("solara_args", nargs=argparse.REMAINDER, help="after --: more `solara run` options")
    args = parser.parse_args(list(argv) if argv is not None else None)
    extra = [a for a in args.solara_args if a != "--"]
    cmd = [
        *_solara_command(),
        "run",
        str(app_path()),
        "--host",
        args.host,
        "--port",
        str(args.port),
        "--no-check-version",
        *([] if args.open else ["--no-open"]),
        *extra,
    ]
    if args.dry_run:
        print(" ".join(cmd))
        return 0
    try:
        import solara  # noqa: F401
    except ImportError:
        print("rmfs viz needs the viz extra: pip install 'rmfs-agents[viz]'", file=sys.stderr)
        return 2
    env = dict(os.environ)
    env.setdefault("SOLARA_ASSETS_PROXY", "True")  # serve JS from the local CDN cache (offline)
    env.setdefault("SOLARA_TELEMETRY_MIXPANEL_ENABLE", "False")
    print(f"serving the RMFS app at http://{args.host}:{args.port}/ (Ctrl-C stops)", file=sys.stderr)
    try:
        return subprocess.call(cmd, env=env)
    except KeyboardInterrupt:
        return 130
