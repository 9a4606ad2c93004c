"""The faces that draw: the teaching app, the grid renderer, KPI plots, HTML panels, the GIF export.

The drawing helpers live one concept per module and are re-exported here, so one import serves a
notebook:

* :mod:`rmfs_agents.viz.palette`: the colours (cell kinds, robot states, battery ring);
* :mod:`rmfs_agents.viz.render`: the fast grid renderer (:class:`GridRenderer`, :func:`plot_grid`);
* :mod:`rmfs_agents.viz.raster`: cell-to-pixel rasterising shared by the renderer and the GIF;
* :mod:`rmfs_agents.viz.kpi_plots`: the live KPI plots (:class:`KpiPlotter`, :data:`KPI_PANELS`);
* :mod:`rmfs_agents.viz.text_stamps`: small text labels stamped into a frame's pixels;
* :mod:`rmfs_agents.viz.labels`: names, station queue counts, the legend, robot details (pure functions);
* :mod:`rmfs_agents.viz.html_panels`: the decision table and the bus list (:func:`decision_html`, ...);
* :mod:`rmfs_agents.viz.decision_text`: the decision panel's per-policy columns and plain-words reasons;
* :mod:`rmfs_agents.viz.map_panels`: the app's warehouse card (picture with hover areas, legend, queues);
* :mod:`rmfs_agents.viz.animate`: the GIF export (:func:`animate`);
* :mod:`rmfs_agents.viz.app`: the Mesa SolaraViz app; :mod:`rmfs_agents.viz.launcher`: ``rmfs viz``.

For example::

    from rmfs_agents.model import RMFSModel
    from rmfs_agents.viz import GridRenderer

    model = RMFSModel(seed=1)
    renderer = GridRenderer(model)
    for _ in range(50):
        model.step()
    renderer.update(model).to_png()   # PNG bytes (``renderer`` alone displays in Jupyter)

Importing this package needs numpy and matplotlib only (no Solara: the app imports it, the launcher only
when it serves); the GIF export writes with Pillow, which matplotlib itself depends on.
"""

from __future__ import annotations

from rmfs_agents.viz.html_panels import bus_html, decision_html, decision_rows
from rmfs_agents.viz.kpi_plots import KPI_PANELS, KpiPlotter
from rmfs_agents.viz.launcher import app_path, viz_main
from rmfs_agents.viz.palette import (
    BATTERY_CMAP,
    CATEGORY_COLOURS,
    EMPTY_SHELF_COLOUR,
    KIND_COLOURS,
    STATE_CATEGORY,
    state_colour,
)
from rmfs_agents.viz.render import GridRenderer, background_rgb, plot_grid, robot_arrays

__all__ = [
    "BATTERY_CMAP",
    "CATEGORY_COLOURS",
    "EMPTY_SHELF_COLOUR",
    "KIND_COLOURS",
    "KPI_PANELS",
    "STATE_CATEGORY",
    "GridRenderer",
    "KpiPlotter",
    "app_path",
    "background_rgb",
    "bus_html",
    "decision_html",
    "decision_rows",
    "plot_grid",
    "robot_arrays",
    "state_colour",
    "viz_main",
]
