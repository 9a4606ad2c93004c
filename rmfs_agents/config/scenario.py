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

from pydantic import BaseModel, Field, ValidationError, field_validator, model_validator

from rmfs_agents.config.base import ConfigError, _Strict
from rmfs_agents.config.names import FLAT_OVERRIDES, _alternatives, _model_at, did_you_mean
from rmfs_agents.config.schema_learning import RewardConfig, TrainingConfig
from rmfs_agents.config.schema_operations import EnergyConfig, FaultConfig, OrderConfig, TrafficConfig
from rmfs_agents.config.schema_warehouse import FleetConfig, LayoutConfig, StationConfig
from rmfs_agents.config.toml import _drop_none, to_commented_toml
from rmfs_agents.config.values import MAX_KWARGS_DEPTH, MAX_KWARGS_ITEMS, check_nesting

#: The shortest tick: below a millisecond every duration of the scenario (stall and watchdog limits,
#: picks, charging) becomes billions of ticks.
MIN_TICK_S = 1e-3
#: Robot-task pairs one decision epoch may weigh when every robot is offered every task
#: (``max_candidates_per_robot`` unset): several cost matrices of this many entries are built per epoch.
MAX_PAIRS = 20_000_000
#: ``max_candidates_per_robot`` unset (auto): an epoch of at least this many free-robot x open-task pairs
#: offers each free robot only its :data:`AUTO_CANDIDATES` nearest open tasks; smaller epochs (the paper's
#: scenario: at most 10 x 180 = 1,800 pairs) offer every task, as before.
AUTO_PRUNE_MIN_PAIRS = 200_000
#: The candidates per robot of an automatically pruned epoch.
AUTO_CANDIDATES = 16
#: The largest config file read (bytes): the largest map (MAX_CELLS) and fleet fit easily.
MAX_CONFIG_BYTES = 16 * 2**20
#: YAML aliases (``*name``) a config file may use: each may expand a whole subtree again (an alias bomb).
MAX_YAML_ALIASES = 100


class ScenarioConfig(_Strict):
    """Everything one run needs. ``ScenarioConfig()`` is the paper's scenario."""

    name: str = Field("paper", description="Free label of the scenario.")
    seed: int = Field(0, ge=0, le=2**63 - 1, description="The one seed all randomness flows from.")
    tick_s: float = Field(
        1.0, ge=MIN_TICK_S, le=3600, description="Simulated time per tick; at least 1 ms (MIN_TICK_S) (s)."
    )
    max_ticks: int = Field(
        200_000,
        gt=0,
        le=100_000_000,
        description="Safety stop: a run ends here even if tasks are open, reported, never silent (ticks).",
    )
    policy: str = Field(
        "improved_dqn",
        description="Allocation policy: a name from rmfs policies (built-in or an installed plugin) or a "
        "class of your own as package.module:ClassName (docs/plugins.md); checked when the model is built.",
    )
    policy_kwargs: dict[str, Any] = Field(
        default_factory=dict, description="Keyword arguments for the policy."
    )
    max_candidates_per_robot: int | None = Field(
        None,
        ge=0,
        description="Offer each free robot only its N open tasks nearest by empty drive (to the shelf); "
        f"0: every open task; unset: auto, every open task unless an epoch has at least "
        f"{AUTO_PRUNE_MIN_PAIRS:,} free-robot x open-task pairs, then the {AUTO_CANDIDATES} nearest (tasks).",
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

    @field_validator("policy_kwargs", mode="before")
    @classmethod
    def _kwargs_bounded(cls, value: Any) -> Any:
        if isinstance(value, dict):
            check_nesting(
                value,
                "the keyword arguments",
                MAX_KWARGS_DEPTH,
                MAX_KWARGS_ITEMS,
                limits=("MAX_KWARGS_DEPTH", "MAX_KWARGS_ITEMS"),
            )
        return value

    @model_validator(mode="after")
    def _pairs_bounded(self) -> ScenarioConfig:
        pairs = self.fleet.n_robots * self.orders.n_tasks
        if not self.max_candidates_per_robot and pairs > MAX_PAIRS:
            raise ValueError(
                f"fleet.n_robots = {self.fleet.n_robots} with orders.n_tasks = {self.orders.n_tasks}: "
                f"{pairs:,} robot-task pairs per decision epoch, at most {MAX_PAIRS:,} (MAX_PAIRS) when "
                "every robot is offered every task; set max_candidates_per_robot (e.g. 8) or make the cycle "
                "smaller"
            )
        return self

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

        The file must be a regular file of UTF-8 text (a byte-order mark is allowed) of at most
        :data:`MAX_CONFIG_BYTES`; its data may nest :data:`~rmfs_agents.config.MAX_DEPTH` levels and hold
        :data:`~rmfs_agents.config.MAX_ITEMS` values, and a YAML file may use :data:`MAX_YAML_ALIASES`
        aliases.

        Raises:
            ConfigError: the file is missing, not a regular file (a folder, a named pipe, a device), too
                large, not UTF-8 text, malformed, nested too deep, or a value is invalid; the message names
                the file.
        """
        path = Path(path)
        data = _parse_file(path, _read_text(path))
        return build_config(data, **overrides)


def _read_text(path: Path) -> str:
    """The text of the config file ``path``, checked: a regular file, not too large, UTF-8.

    A named pipe or a device is never opened (opening a pipe blocks until someone writes into it).
    """
    import stat

    name = f"config file {str(path)!r}"
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise ConfigError(f"{name} does not exist") from None
    except OSError as exc:
        raise ConfigError(f"{name} cannot be read: {exc.strerror or exc}") from None
    if stat.S_ISDIR(mode):
        raise ConfigError(f"{name} is a folder, not a file; give the scenario file in it")
    if not stat.S_ISREG(mode):
        kind = (
            "a named pipe (FIFO)"
            if stat.S_ISFIFO(mode)
            else "a socket"
            if stat.S_ISSOCK(mode)
            else "a device"
            if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
            else "not a regular file"
        )
        raise ConfigError(f"{name} is {kind}; give a .toml, .yaml or .json file")
    suffix = path.suffix.lower()
    if suffix not in (".json", ".yaml", ".yml", ".toml"):
        raise ConfigError(f"{name}: unsupported suffix {path.suffix!r} (use .toml, .yaml or .json)")
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"{name} cannot be read: {exc.strerror or exc}") from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(
            f"{name} is larger than {MAX_CONFIG_BYTES:,} bytes (MAX_CONFIG_BYTES); a scenario file is a few "
            "KB, even with a large hand-drawn map"
        )
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise ConfigError(f"{name} is UTF-16 text; save it as UTF-8")
    if b"\x00" in raw:
        raise ConfigError(f"{name} holds NUL bytes: it is a binary file, not a text file (or UTF-16/32 text)")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{name} is not UTF-8 text: byte {raw[exc.start]:#04x} at offset {exc.start} cannot be decoded; "
            "save it as UTF-8"
        ) from None


def _yaml_load(text: str) -> Any:
    """``yaml.safe_load`` that refuses an alias bomb while the file is composed, before any expansion.

    Refused: more than :data:`MAX_YAML_ALIASES` aliases, or aliases that expand to more than
    :data:`~rmfs_agents.config.MAX_ITEMS` values.
    """
    import yaml

    from rmfs_agents.config.values import MAX_ITEMS

    sizes: dict[int, int] = {}

    def size(node: Any) -> int:  # values a node expands to, aliases included (memoized: shared nodes)
        if id(node) not in sizes:
            value = node.value
            if isinstance(node, yaml.MappingNode):
                sizes[id(node)] = 1 + sum(size(k) + size(v) for k, v in value)
            elif isinstance(node, yaml.SequenceNode):
                sizes[id(node)] = 1 + sum(size(v) for v in value)
            else:
                sizes[id(node)] = 1
        return sizes[id(node)]

    class _Loader(yaml.SafeLoader):
        aliases = 0
        expanded = 0

        def compose_node(self, parent: Any, index: Any) -> Any:
            if self.check_event(yaml.AliasEvent):
                self.aliases += 1
                if self.aliases > MAX_YAML_ALIASES:
                    raise ConfigError(
                        f"uses more than {MAX_YAML_ALIASES} YAML aliases (MAX_YAML_ALIASES); write the "
                        "values out, a scenario needs few"
                    )
                anchor = self.peek_event().anchor
                if anchor in self.anchors:  # what this alias repeats: refused before it is expanded
                    self.expanded += size(self.anchors[anchor])
                    if self.expanded > MAX_ITEMS:
                        raise ConfigError(
                            f"has YAML aliases that expand to more than {MAX_ITEMS:,} values (MAX_ITEMS), "
                            "an alias bomb; write the values out, a scenario needs far fewer"
                        )
            return super().compose_node(parent, index)

    loader = _Loader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def _parse_file(path: Path, text: str) -> dict[str, Any]:
    """The data of a config file's ``text``, by ``path``'s suffix, checked: a mapping, bounded nesting."""
    name = f"config file {str(path)!r}"
    suffix = path.suffix.lower()
    try:
        if suffix == ".json":
            data = json.loads(text)
        elif suffix in (".yaml", ".yml"):
            data = _yaml_load(text)
        else:
            import tomllib

            data = tomllib.loads(text)
    except ConfigError as exc:
        raise ConfigError(f"{name} {exc}") from None
    except RecursionError:
        raise ConfigError(f"{name} is nested too deep to read; a scenario needs a few levels") from None
    except MemoryError:
        raise ConfigError(f"{name} expands to more data than fits in memory") from None
    except Exception as exc:  # each parser has its own error type
        raise ConfigError(f"{name} is malformed: {' '.join(str(exc).split())}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{name} must hold a mapping at the top level, got {type(data).__name__}")
    check_nesting(data, name)
    return data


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
        parts.append(f"{loc} = {_short_repr(err.get('input'))}: {msg}")
    return "invalid scenario: " + "; ".join(parts) + "."


#: The longest value a message quotes in full.
_MAX_QUOTE = 300


def _short_repr(value: Any) -> str:
    """``repr(value)``, shortened for a value too long or too deep to quote (messages stay one paragraph)."""
    import reprlib

    try:
        text = repr(value)
    except RecursionError:
        text = None
    if text is not None and len(text) <= _MAX_QUOTE:
        return text
    short = reprlib.Repr()
    short.maxlevel, short.maxstring, short.maxother = 3, 80, 80
    return short.repr(value)
