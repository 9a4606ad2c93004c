"""rmfs-agents: multi-robot task allocation in a Robotic Mobile Fulfillment System, on Mesa.

The main public names can be imported from the package itself::

    from rmfs_agents import RMFSModel, ScenarioConfig, makespan_lower_bound

They are loaded on first use (PEP 562), so ``import rmfs_agents`` alone stays cheap and imports no model.
"""

from __future__ import annotations

import importlib
from typing import Any

from rmfs_agents import _moved

#: Public name -> the module that defines it.
_PUBLIC = {
    "RMFSModel": "rmfs_agents.model",
    "makespan_lower_bound": "rmfs_agents.model",
    "ScenarioConfig": "rmfs_agents.config",
    "build_config": "rmfs_agents.config",
    "ConfigError": "rmfs_agents.config",
    "DecisionContext": "rmfs_agents.decision",
    "Decision": "rmfs_agents.decision",
    "DecisionRecord": "rmfs_agents.decision",
    "BasePolicy": "policies.base",
    "register_policy": "policies.base",
    "make_policy": "policies.base",
    "registered_policies": "policies.base",
}

__all__ = sorted(_PUBLIC)

_moved.install()  # the module paths of release 0.1 import for one more release, with a warning


def __getattr__(name: str) -> Any:
    """Load a public name from its module the first time it is asked for."""
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'rmfs_agents' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_PUBLIC})
