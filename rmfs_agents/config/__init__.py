"""Scenario configuration: one validated pydantic model for everything a run needs.

The defaults are the paper's scenario (Section 5.1, Table 1): a 7x8-block warehouse, 6 picking
stations at (2,37) ... (22,37), 10 robots at (26,5) ... (26,23), 180 tasks per allocation cycle,
task revenue omega_k uniform in 1-10, battery range 15-100 %. Timing and energy defaults are
documented assumptions (see ``docs/scenario.md``), since the paper gives none.

Every field carries its meaning and unit in ``Field(description=...)``: the one source of the
descriptions, shown in ``ScenarioConfig.model_json_schema()``, in the ``Attributes`` of each class's
docstring (generated from them), as comments in :func:`to_commented_toml` (``rmfs config --out``) and in
:func:`flat_keys_help` (``rmfs config --keys``).

Every field can be overridden by a *flat* name (``n_robots=500``) for sweeps with
``mesa.batch_run``; see :data:`FLAT_OVERRIDES`. Configs load from and save to TOML, YAML and JSON
and round-trip losslessly. An unknown key is reported with the closest known names
("did you mean 'n_robots'?").

Import every name from this package (``from rmfs_agents.config import ScenarioConfig``); its modules
are, from the bottom up (each imports only those above it):

- ``base``: the strict base of the sections (``_Strict``), ``Cell``, :class:`ConfigError`.
- ``values``: :func:`parse_value` (a ``--set`` value), :func:`whole_number`, the one whole-number rule, and
  :func:`check_nesting`, the depth and size limits of config files and ``policy_kwargs``.
- ``schema_warehouse``, ``schema_operations``, ``schema_learning``: the sections of the scenario.
- ``names``: :data:`FLAT_OVERRIDES`, :data:`RENAMED_KEYS`, :func:`did_you_mean`.
- ``toml``: :func:`to_commented_toml`, the commented TOML file.
- ``scenario``: :class:`ScenarioConfig`, :func:`build_config`, :func:`setting_paths`,
  :func:`format_validation_error`.
- ``describe``: :func:`flat_keys_help`, the text of ``rmfs config --keys``.
"""

from __future__ import annotations

from rmfs_agents.config.base import Cell, ConfigError
from rmfs_agents.config.base import _Strict as _Strict
from rmfs_agents.config.describe import flat_keys_help
from rmfs_agents.config.names import FLAT_OVERRIDES, RENAMED_KEYS, did_you_mean
from rmfs_agents.config.scenario import (
    MAX_CONFIG_BYTES,
    MAX_PAIRS,
    MAX_YAML_ALIASES,
    ScenarioConfig,
    build_config,
    format_validation_error,
    setting_paths,
)
from rmfs_agents.config.schema_learning import RewardConfig, TrainingConfig
from rmfs_agents.config.schema_operations import (
    MAX_TASKS,
    ChargerOutage,
    EnergyConfig,
    FaultConfig,
    OrderBurst,
    OrderConfig,
    PriorityClass,
    StationClosure,
    TrafficConfig,
)
from rmfs_agents.config.schema_warehouse import (
    MAX_BLOCK_WIDTH,
    MAX_CELLS,
    PAPER_ROBOTS,
    PAPER_STATIONS,
    FleetConfig,
    LayoutConfig,
    StationConfig,
)
from rmfs_agents.config.toml import to_commented_toml
from rmfs_agents.config.values import (
    MAX_DEPTH,
    MAX_ITEMS,
    MAX_KWARGS_DEPTH,
    MAX_KWARGS_ITEMS,
    MAX_WHOLE,
    check_nesting,
    parse_value,
    whole_number,
)

__all__ = [
    "FLAT_OVERRIDES",
    "MAX_BLOCK_WIDTH",
    "MAX_CELLS",
    "MAX_CONFIG_BYTES",
    "MAX_DEPTH",
    "MAX_ITEMS",
    "MAX_KWARGS_DEPTH",
    "MAX_KWARGS_ITEMS",
    "MAX_PAIRS",
    "MAX_TASKS",
    "MAX_WHOLE",
    "MAX_YAML_ALIASES",
    "PAPER_ROBOTS",
    "PAPER_STATIONS",
    "RENAMED_KEYS",
    "Cell",
    "ChargerOutage",
    "ConfigError",
    "EnergyConfig",
    "FaultConfig",
    "FleetConfig",
    "LayoutConfig",
    "OrderBurst",
    "OrderConfig",
    "PriorityClass",
    "RewardConfig",
    "ScenarioConfig",
    "StationClosure",
    "StationConfig",
    "TrafficConfig",
    "TrainingConfig",
    "build_config",
    "check_nesting",
    "did_you_mean",
    "flat_keys_help",
    "format_validation_error",
    "parse_value",
    "setting_paths",
    "to_commented_toml",
    "whole_number",
]
