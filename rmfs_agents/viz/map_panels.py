"""HTML of the app's warehouse card: the picture with hover areas, the legend, station queues, one robot.

* :func:`grid_html`: the renderer's PNG as an ``<img class="rmfs-grid">`` with a transparent hover area over
  every robot, station and charger whose tooltip (``title``) says what it is and does;
* :func:`legend_html`: every colour of the picture (:func:`rmfs_agents.viz.labels.legend_entries`);
* :func:`stations_html`: the robots queueing at each station now, and those bound for it;
* :func:`robot_html`: one robot's state, battery, task and plan
  (:func:`rmfs_agents.viz.labels.robot_details`).

Each returns an HTML fragment (a string), for :mod:`rmfs_agents.viz.app` and notebooks.
"""

from __future__ import annotations

import base64
import html
from typing import TYPE_CHECKING

from rmfs_agents.viz.labels import legend_entries, robot_details, station_queues

if TYPE_CHECKING:
    from rmfs_agents.model import RMFSModel
    from rmfs_agents.viz.render import GridRenderer

__all__ = ["grid_html", "legend_html", "robot_html", "robot_tooltip", "stations_html"]


def robot_tooltip(model: RMFSModel, idx: int) -> str:
    """One line per field of :func:`robot_details`, for a hover tooltip."""
    details = robot_details(model, idx)
    return details["robot"] + "".join(f"\n{k}: {v}" for k, v in details.items() if k != "robot")


def _area(renderer: GridRenderer, x: float, y: float, size: tuple[int, int], tip: str, kind: str) -> str:
    """An absolutely placed, transparent square over cell ``(x, y)`` whose tooltip is ``tip``."""
    height, width = size
    row, col = renderer.cell_pixel(x, y)
    cell = renderer.cell_px
    left = 100.0 * (col - cell / 2.0) / width
    top = 100.0 * (row - cell / 2.0) / height
    return (
        f'<div class="rmfs-hover rmfs-hover-{kind}" title="{html.escape(tip)}" '
        f'style="position:absolute;left:{left:.2f}%;top:{top:.2f}%;'
        f'width:{100.0 * cell / width:.2f}%;height:{100.0 * cell / height:.2f}%"></div>'
    )


def grid_html(renderer: GridRenderer, model: RMFSModel, png: bytes, size: tuple[int, int]) -> str:
    """The warehouse picture with hover areas over the robots, stations and chargers.

    Args:
        renderer: The renderer that drew ``png`` (for the cell-to-pixel mapping).
        model: The model drawn.
        png: The picture (``renderer.to_png()``).
        size: ``(height, width)`` of the picture in pixels.

    Returns:
        An HTML fragment: a relatively placed box holding ``<img class="rmfs-grid">`` (a data URL) and one
        ``div.rmfs-hover`` per robot, station and charger whose ``title`` describes it.
    """
    layout = model.layout
    areas = []
    for q in station_queues(model):
        x, y = layout.xy(q.cell)
        tip = (
            f"{q.name}: picking station\n{q.in_lane} robots in its queue lane, {q.at_station} on the station"
            f"\n{q.bound} robots bound for it (assigned a task here, not picked yet)"
        )
        areas.append(_area(renderer, x, y, size, tip, "station"))
    for charger in model.chargers:
        x, y = layout.xy(charger.c)
        areas.append(_area(renderer, x, y, size, f"C{charger.index}: charger", "charger"))
    for robot in model.robots:
        x, y = layout.xy(robot.c)
        areas.append(_area(renderer, x, y, size, robot_tooltip(model, robot.idx), "robot"))
    src = "data:image/png;base64," + base64.b64encode(png).decode("ascii")
    return (
        '<div class="rmfs-grid-box" style="position:relative;display:inline-block;line-height:0">'
        f'<img class="rmfs-grid" src="{src}" alt="the warehouse" '
        'style="display:block;max-width:100%;max-height:calc(100vh - 165px);width:auto;height:auto">'
        + "".join(areas)
        + "</div>"
    )


def legend_html() -> str:
    """The legend of the warehouse picture: every colour and label, grouped (floor, robots, ring, labels)."""
    items = []
    for entry in legend_entries():
        colour = html.escape(entry.colour)
        if entry.kind == "cell":
            swatch = (
                f'<span class="rmfs-swatch" style="display:inline-block;width:10px;height:10px;'
                f'background:{colour}"></span>'
            )
        elif entry.kind == "robot":
            swatch = (
                f'<span class="rmfs-swatch" style="display:inline-block;width:10px;height:10px;'
                f'border-radius:50%;background:{colour}"></span>'
            )
        elif entry.kind == "ring":
            swatch = (
                f'<span class="rmfs-swatch" style="display:inline-block;width:6px;height:6px;'
                f'border-radius:50%;border:2px solid {colour}"></span>'
            )
        else:
            swatch = f'<b style="color:{colour}">Aa</b>'
        items.append(f'<li class="rmfs-legend-entry">{swatch} {html.escape(entry.label)}</li>')
    return (
        '<ul class="rmfs-legend" style="list-style:none;padding:0;margin:0;font-size:10px;line-height:1.25">'
        + "".join(items)
        + "</ul>"
    )


def stations_html(model: RMFSModel) -> str:
    """One line per station: robots queueing now (in the lane and on the station), and robots bound for it."""
    parts = [
        f'<span class="rmfs-station" data-name="{q.name}" data-queued="{q.queued}">'
        f"<b>{q.name}</b> {q.queued} queued (lane {q.in_lane}, station {q.at_station}), "
        f"{q.bound} bound</span>"
        for q in station_queues(model)
    ]
    head = (
        '<div style="font-size:11px;font-weight:500">Station queues now</div>'
        '<div style="font-size:10px;line-height:1.2">queued: robots in the lane or on the station; '
        "bound: robots with an unpicked task there</div>"
    )
    return (
        head
        + '<div class="rmfs-stations" style="font-size:10px;line-height:1.3">'
        + "<br>".join(parts)
        + "</div>"
    )


def robot_html(model: RMFSModel, idx: int) -> str:
    """The details of robot ``R<idx>``: state, what it is doing, battery, where, task and plan."""
    details = robot_details(model, idx)
    rows = "".join(
        f'<tr><th style="text-align:left;padding:0 6px 0 0">{html.escape(k)}</th>'
        f"<td>{html.escape(v)}</td></tr>"
        for k, v in details.items()
    )
    return f'<table class="rmfs-robot-details" style="font-size:11px">{rows}</table>'
