"""The whole scenario: :class:`ScenarioConfig`, its files, and :func:`build_config`, the one way to build it.

:func:`build_config` takes a base (a config, a dict, ``None`` for the paper) and overrides by flat name
(:data:`~rmfs_agents.config.FLAT_OVERRIDES`), top-level field or dotted path; every error it raises is a
:class:`~rmfs_agents.config.ConfigError` that names the setting, its value and, for an unknown name, the
closest known ones. It lives here, with the model, because ``ScenarioConfig.load`` ends in it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from pydantic import BaseModel, Field, ValidationError, model_validator

from rmfs_agents.config.base import ConfigError, _Strict
from rmfs_agents.config.names import FLAT_OVERRIDES, _alternatives, _model_at, did_you_mean
from rmfs_agents.config.schema_learning import RewardConfig, TrainingConfig
from rmfs_agents.config.schema_operations import EnergyConfig, FaultConfig, OrderConfig, TrafficConfig
from rmfs_agents.config.schema_warehouse import FleetConfig, LayoutConfig, StationConfig
from rmfs_agents.config.toml import _drop_none, to_commented_toml


class ScenarioConfig(_Strict):
    """Everything one run needs. ``ScenarioConfig()`` is the paper's scenario."""

    name: str = Field("paper", description="Free label of the scenario.")
    seed: int = Field(0, ge=0, le=2**63 - 1, description="The one seed all randomness flows from.")
    tick_s: float = Field(1.0, gt=0, le=3600, description="Simulated time per tick (s).")
    max_ticks: int = Field(
        200_000,
        gt=0,
        le=100_000_000,
        description="Safety stop: a run ends here even if tasks are open, reported, never silent (ticks).",
    )
    policy: str = Field(
        "greedy",
        description="Allocation policy: a name from rmfs policies (built-in or an installed plugin) or a "
        "class of your own as package.module:ClassName (docs/plugins.md); checked when the model is built.",
    )
    policy_kwargs: dict[str, Any] = Field(
        default_factory=dict, description="Keyword arguments for the policy."
    )
    max_candidates_per_robot: int | None = Field(
        None,
        gt=0,
        description="Offer each free robot only its N open tasks nearest by empty drive (to the shelf); "
        "unset: all (tasks).",
    )
    layout: LayoutConfig = Field(
        default_factory=LayoutConfig,
        description="Warehouse layout: blocks, aisles, margins, or a hand-drawn map.",
    )
    fleet: FleetConfig = Field(default_factory=FleetConfig, description="Robots.")
    stations: StationConfig = Field(default_factory=StationConfig, description="Picking stations.")
    energy: EnergyConfig = Field(default_factory=EnergyConfig, description="Battery and charging.")
    orders: OrderConfig = Field(default_factory=OrderConfig, description="Orders and tasks.")
    traffic: TrafficConfig = Field(
        default_factory=TrafficConfig, description="The motion layer's watchdog and stall limits."
    )
    faults: FaultConfig = Field(
        default_factory=FaultConfig,
        description="Robot breakdowns, charger outages, station closures, order bursts (all off by default).",
    )
    reward: RewardConfig = Field(default_factory=RewardConfig, description="Eq. 7 parameters.")
    training: TrainingConfig = Field(
        default_factory=TrainingConfig, description="Learning-policy hyperparameters (Table 1)."
    )
    history_size: int = Field(
        5000, ge=0, le=10_000_000, description="Messages the bus keeps for inspection (messages)."
    )
    collect_every: int = Field(10, gt=0, le=1_000_000, description="DataCollector period (ticks).")

    @model_validator(mode="after")
    def _fault_targets(self) -> ScenarioConfig:
        for i, o in enumerate(self.faults.charger_outages):
            if self.energy.n_chargers is not None and o.charger >= self.energy.n_chargers:
                raise ValueError(
                    f"faults.charger_outages[{i}].charger = {o.charger}: there are {self.energy.n_chargers} "
                    "chargers"
                )
        for i, c in enumerate(self.faults.station_closures):
            if c.station >= self.stations.n_stations:
                raise ValueError(
                    f"faults.station_closures[{i}].station = {c.station}: there are "
                    f"{self.stations.n_stations} stations"
                )
        horizon = self.max_ticks * self.tick_s
        f = self.faults
        windows = [
            *(("charger_outages", i, w.start_s, w.duration_s) for i, w in enumerate(f.charger_outages)),
            *(("station_closures", i, w.start_s, w.duration_s) for i, w in enumerate(f.station_closures)),
            *(("order_bursts", i, w.start_s, 0.0) for i, w in enumerate(f.order_bursts)),
        ]
        for kind, i, start, duration in windows:
            if not math.isfinite(start) or not math.isfinite(duration):
                what = "start_s" if not math.isfinite(start) else "duration_s"
                value = start if what == "start_s" else duration
                raise ValueError(f"faults.{kind}[{i}].{what} = {value}: expected a finite number of seconds")
            if start >= horizon:
                raise ValueError(
                    f"faults.{kind}[{i}].start_s = {start:g}: at or after the end of the run (max_ticks = "
                    f"{self.max_ticks} ticks of tick_s = {self.tick_s:g} s = {horizon:g} s); it would never "
                    "happen, yet the cycle would wait for it"
                )
        if self.training.q_residual and self.reward.objective != "time":
            raise ValueError(
                f"training.q_residual = true needs reward.objective = 'time' (the known part of Q(accept) is "
                f"the time cost), got reward.objective = {self.reward.objective!r}"
            )
        return self

    # ----------------------------------------------------------------------------------- I/O
    def to_dict(self) -> dict[str, Any]:
        """Plain dict (JSON-compatible; ``None`` values dropped so TOML can hold them)."""
        return _drop_none(self.model_dump(mode="json"))

    def save(self, path: str | Path, *, commented: bool = False) -> None:
        """Write the config as TOML, YAML or JSON, by the file's suffix.

        Args:
            path: The file; its suffix (``.toml``, ``.yaml``/``.yml``, ``.json``) picks the format.
            commented: For TOML, write each field's description as a comment above its key
                (:func:`to_commented_toml`); YAML and JSON are written without comments.

        Raises:
            ValueError: an unsupported suffix.
        """
        path = Path(path)
        data = self.to_dict()
        suffix = path.suffix.lower()
        if suffix == ".json":
            text = json.dumps(data, indent=2)
        elif suffix in (".yaml", ".yml"):
            import yaml

            text = yaml.safe_dump(data, sort_keys=False)
        elif suffix == ".toml" and commented:
            text = to_commented_toml(self)
        elif suffix == ".toml":
            import tomli_w

            text = tomli_w.dumps(data)
        else:
            raise ValueError(
                f"config file: unsupported suffix {path.suffix!r} of {str(path)!r} (use .toml, .yaml or "
                ".json)"
            )
        path.write_text(text)

    @classmethod
    def load(cls, path: str | Path, **overrides: Any) -> ScenarioConfig:
        """Read a TOML, YAML or JSON config, then apply flat or dotted overrides.

        Raises:
            ConfigError: the file is missing or malformed, or a value is invalid.
        """
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"config file {str(path)!r} does not exist")
        text = path.read_text()
        suffix = path.suffix.lower()
        try:
            if suffix == ".json":
                data = json.loads(text)
            elif suffix in (".yaml", ".yml"):
                import yaml

                data = yaml.safe_load(text)
            elif suffix == ".toml":
                import tomllib

                data = tomllib.loads(text)
            else:
                raise ConfigError(
                    f"config file {str(path)!r}: unsupported suffix {path.suffix!r} (use .toml, .yaml or "
                    ".json)"
                )
        except ConfigError:
            raise
        except Exception as exc:  # each parser has its own error type
            raise ConfigError(f"config file {str(path)!r} is malformed: {exc}") from None
        if not isinstance(data, dict):
            raise ConfigError(
                f"config file {str(path)!r} must hold a mapping at the top level, got {type(data).__name__}"
            )
        return build_config(data, **overrides)


_TOP_LEVEL = set(ScenarioConfig.model_fields)


def setting_paths(model: type[BaseModel] = ScenarioConfig, prefix: str = "") -> dict[str, Any]:
    """Every setting of the config by its dotted path, sections included (``"fleet"``, ``"fleet.n_robots"``).

    Args:
        model: The config model to list (default: the whole scenario).
        prefix: Dotted path of ``model`` inside the scenario.

    Returns:
        ``{dotted path: pydantic FieldInfo}`` in declaration order; a section comes before its fields.
        Lists of models (``faults.charger_outages``) are single settings.
    """
    out: dict[str, Any] = {}
    for name, field in model.model_fields.items():
        path = f"{prefix}{name}"
        out[path] = field
        sub = field.annotation
        if isinstance(sub, type) and issubclass(sub, BaseModel):
            out.update(setting_paths(sub, prefix=f"{path}."))
    return out


_PATHS = setting_paths()


def _unknown_key_hint(loc: tuple[str | int, ...]) -> str:
    """`` (did you mean 'fleet.n_robots'?)`` for an unknown key at ``loc``, else the keys its section has."""
    parent, name = loc[:-1], str(loc[-1])
    model = _model_at(ScenarioConfig, parent)
    if model is None:
        return ""
    prefix = "".join(f"{p}." for p in parent)
    if parent:
        found = [f"{prefix}{k}" for k in did_you_mean(name, list(model.model_fields))]
    else:  # the top level of a file: also a nested name written flat, e.g. n_robots -> fleet.n_robots
        found = did_you_mean(name, list(_PATHS))
    if found:
        return f" (did you mean {_alternatives(found)}?)"
    where = ".".join(str(p) for p in parent) or "the top level"
    return f" ({where} has: {', '.join(model.model_fields)})"


def build_config(base: ScenarioConfig | dict[str, Any] | None = None, **overrides: Any) -> ScenarioConfig:
    """Build a validated config from a base (config, dict or ``None`` for the paper) plus overrides.

    Overrides may be flat names (``n_robots``), top-level fields (``seed``, ``policy``) or dotted
    paths (``energy.threshold_pct``).

    Raises:
        ConfigError: an unknown key or an invalid value; the message names both, and for an unknown
            key the closest known names (``unknown setting 'n_robot' (value 5); did you mean 'n_robots'?``).
    """
    data = base.model_dump() if isinstance(base, ScenarioConfig) else dict(base or {})
    for key, value in overrides.items():
        path = FLAT_OVERRIDES.get(key, key)
        parts = path.split(".")
        if parts[0] not in _TOP_LEVEL:
            found = did_you_mean(key, [*FLAT_OVERRIDES, *_PATHS])
            if found:
                raise ConfigError(
                    f"unknown setting {key!r} (value {value!r}); did you mean {_alternatives(found)}?"
                )
            known = ", ".join(sorted(set(FLAT_OVERRIDES) | _TOP_LEVEL))
            raise ConfigError(f"unknown setting {key!r} (value {value!r}); known names: {known}")
        node = data
        for part in parts[:-1]:
            sub = node.get(part)
            if isinstance(sub, BaseModel):
                sub = sub.model_dump()
            node[part] = dict(sub or {})
            node = node[part]
        node[parts[-1]] = value
    try:
        return ScenarioConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc)) from None


def format_validation_error(exc: ValidationError) -> str:
    """One readable paragraph naming every bad field and its value (and, for an unknown key, close names)."""
    parts = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "config"
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = "unknown key" + _unknown_key_hint(tuple(err["loc"]))
        parts.append(f"{loc} = {err.get('input')!r}: {msg}")
    return "invalid scenario: " + "; ".join(parts) + "."
