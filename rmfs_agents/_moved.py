"""The module paths of before the sub-packages (release 0.1), kept importable for one release.

``import rmfs_agents.layout`` still works and gives a module that forwards every name to
:mod:`rmfs_agents.warehouse.layout`, with one :class:`DeprecationWarning` naming the new path. The table
:data:`MOVED` is the whole list; nothing in this project imports an old path.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings
from types import ModuleType
from typing import Any

#: old module path -> new module path (moved in the house restructuring of release 0.2).
MOVED: dict[str, str] = {
    "rmfs_agents.layout": "rmfs_agents.warehouse.layout",
    "rmfs_agents.layout_ascii": "rmfs_agents.warehouse.layout_ascii",
    "rmfs_agents.layout_generator": "rmfs_agents.warehouse.layout_generator",
    "rmfs_agents.layout_cells": "rmfs_agents.warehouse.layout_cells",
    "rmfs_agents.distance_fields": "rmfs_agents.warehouse.distance_fields",
    "rmfs_agents.geometry": "rmfs_agents.warehouse.geometry",
    "rmfs_agents.traffic": "rmfs_agents.warehouse.traffic",
    "rmfs_agents.observe": "rmfs_agents.warehouse.physics_check",
    "rmfs_agents.candidates": "rmfs_agents.warehouse.candidates",
    "rmfs_agents.metrics": "rmfs_agents.measures.metrics",
    "rmfs_agents.bound": "rmfs_agents.measures.bound",
    "rmfs_agents.inspect": "rmfs_agents.measures.explain",
    "rmfs_agents.training": "rmfs_agents.experiments.training",
    "rmfs_agents.compare": "rmfs_agents.experiments.compare",
    "rmfs_agents.figures": "rmfs_agents.experiments.figures",
    "rmfs_agents.distributed": "rmfs_agents.experiments.backends",
    "rmfs_agents.app": "rmfs_agents.viz.app",
    "rmfs_agents.animate": "rmfs_agents.viz.animate",
    "rmfs_agents.render": "rmfs_agents.viz.render",
    "rmfs_agents.kpi_plots": "rmfs_agents.viz.kpi_plots",
    "rmfs_agents.html_panels": "rmfs_agents.viz.html_panels",
    "rmfs_agents.palette": "rmfs_agents.viz.palette",
    "rmfs_agents.raster": "rmfs_agents.viz.raster",
    "policies.dqn": "policies.learning.dqn",
    "policies.replay": "policies.learning.replay",
    "policies.networks": "policies.learning.networks",
    "policies.selection": "policies.learning.selection",
    "policies.checkpoint": "policies.learning.checkpoint",
    "policies.auction": "policies.market.auction",
    "policies.balanced_auction": "policies.market.balanced_auction",
    "policies.planner": "policies.market.planner",
}
#: Old modules that were split in two: the names of the old path are looked up in these too, in order.
ALSO: dict[str, tuple[str, ...]] = {"rmfs_agents.distributed": ("rmfs_agents.experiments.sweep",)}


class _Forwarder(importlib.abc.Loader):
    """Loads an old path as a module that forwards every attribute to the new one."""

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType | None:
        return None  # the default module object

    def exec_module(self, module: ModuleType) -> None:
        new = MOVED[module.__name__]
        warnings.warn(
            f"{module.__name__} moved to {new}; the old path goes away in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        targets = [importlib.import_module(m) for m in (new, *ALSO.get(module.__name__, ()))]

        def __getattr__(name: str) -> Any:  # noqa: N807 - the module-level hook of PEP 562
            for target in targets:
                if hasattr(target, name):
                    return getattr(target, name)
            raise AttributeError(f"module {module.__name__!r} (now {new}) has no attribute {name!r}")

        module.__getattr__ = __getattr__  # type: ignore[method-assign]
        module.__dir__ = lambda: sorted({n for t in targets for n in dir(t)})  # type: ignore[method-assign]
        module.__all__ = [
            n for t in targets for n in getattr(t, "__all__", [n for n in dir(t) if not n.startswith("_")])
        ]


class _OldPaths(importlib.abc.MetaPathFinder):
    """Finds the old paths of :data:`MOVED` (and nothing else)."""

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> Any:
        if fullname in MOVED:
            return importlib.machinery.ModuleSpec(fullname, _Forwarder())
        return None


def install() -> None:
    """Put the finder of the old paths on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, _OldPaths) for f in sys.meta_path):
        sys.meta_path.append(_OldPaths())
