"""The RMFS SolaraViz app: ``solara run --production examples/app.py`` (or ``rmfs viz``, which adds it).

The app itself lives in :mod:`rmfs_agents.viz.app` so that ``rmfs viz`` works from an installed package; this
file re-exports its page for ``solara run``. Each browser session gets its own model.
"""

from __future__ import annotations

from rmfs_agents.viz.app import COMPONENTS, VizModel, model_params
from rmfs_agents.viz.app import Page as Page

__all__ = ["COMPONENTS", "Page", "VizModel", "model_params"]
