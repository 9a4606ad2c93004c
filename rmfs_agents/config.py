"""Scenario configuration: one validated pydantic model for everything a run needs.

The defaults are the paper's scenario (Section 5.1, Table 1): a 7x8-block warehouse, 6 picking
stations at (2,37) ... (22,37), 10 robots at (26,5) ... (26,23), 180 tasks per allocation cycle,
task revenue omega_k uniform in 1-10, battery range 15-100 %. Timing and energy defaults are
documented assumptions (see ``docs/scenario.md``), since the paper gives none.

Every field can be overridden by a *flat* name (``n_robots=500``) for sweeps with
``mesa.batch_run``; see :data:`FLAT_OVERRIDES`. Configs load from and save to TOML, YAML and JSON
and round-trip losslessly.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

Cell = tuple[int, int]

PAPER_STATIONS: list[Cell] = [(2, 37), (6, 37), (10, 37), (14, 37), (18, 37), (22, 37)]
PAPER_ROBOTS: list[Cell] = [(26, y) for y in range(5, 24, 2)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class LayoutConfig(_Strict):
    """Block layout (Fig. 4): shelf blocks separated by aisles, stations on the top edge.

    Attributes:
        block_rows: Number of shelf blocks along y.
        block_cols: Number of shelf blocks along x.
        block_width: Shelves per block along x.
        block_depth: Shelves per block along y.
        aisle_width: Cells of aisle between blocks.
        margin_left: Aisle cells left of the first block column.
        margin_bottom: Aisle cells below the first block row.
        margin_right: Cells right of the last block column (robot parking and chargers live there).
        margin_top: Cells above the last block row (cross-aisle and the station row).
        ascii_map: A hand-drawn map instead of the generator (see :mod:`rmfs_agents.layout`).
    """

    block_rows: int = Field(7, gt=0, le=500)
    block_cols: int = Field(8, gt=0, le=500)
    block_width: int = Field(2, gt=0, le=20)
    block_depth: int = Field(4, gt=0, le=20)
    aisle_width: int = Field(1, gt=0, le=10)
    margin_left: int = Field(1, ge=1, le=50)
    margin_bottom: int = Field(1, ge=1, le=50)
    margin_right: int = Field(4, ge=3, le=50)
    margin_top: int = Field(3, ge=2, le=50)
    ascii_map: str | None = None


class FleetConfig(_Strict):
    """Robots.

    Attributes:
        n_robots: Number of robots I.
        positions: Start cells; ``None`` places them by rule (the paper's parking column when it fits).
        lift_s: Seconds to lift a shelf.
        set_down_s: Seconds to set a shelf down.

    A robot drives one cell (1 m) per tick (1 s by default): about 1 m/s, a Kiva-class robot.
    """

    n_robots: int = Field(10, gt=0, le=20000)
    positions: list[Cell] | None = None
    lift_s: float = Field(3.0, ge=0, le=600)
    set_down_s: float = Field(3.0, ge=0, le=600)


class StationConfig(_Strict):
    """Picking stations.

    Attributes:
        n_stations: Number of picking stations (S_num).
        positions: Station cells; ``None`` places them by rule (the paper's (2,37) ... (22,37) when they fit).
        pick_s_per_item: Picker seconds per item.
        pick_setup_s: Picker seconds per shelf presentation (scan, confirm).
        queue_length: Cells of the queue lane in front of each station (robots wait there in single
            file, one per cell; the one being picked stands on the station cell).
    """

    n_stations: int = Field(6, gt=0, le=2000)
    positions: list[Cell] | None = None
    pick_s_per_item: float = Field(10.0, gt=0, le=3600)
    pick_setup_s: float = Field(2.0, ge=0, le=3600)
    queue_length: int = Field(2, ge=0, le=50)


class EnergyConfig(_Strict):
    """Battery and charging (percent of a full battery).

    Attributes:
        n_chargers: Number of charging stations (one bay each).
        charger_positions: Charger cells; ``None`` places them by rule on the right edge.
        threshold_pct: Below this a robot takes no task and goes to charge (paper: 15 %).
        charge_target_pct: A robot leaves the charger at this level.
        initial_min_pct: Lowest initial battery level (uniform draw).
        initial_max_pct: Highest initial battery level.
        move_pct: Battery per cell driven unloaded.
        move_loaded_pct: Battery per cell driven with a shelf.
        lift_pct: Battery per lift or set-down.
        idle_pct_per_s: Battery per second standing.
        charge_pct_per_s: Charging rate.
        charger_queue_length: Cells of the queue lane in front of each charger (one robot per cell).
        energy_margin: A task is feasible if B_i >= margin * (G_k + energy to the nearest charger
            afterwards): Eq. 4 with room for detours and waits, so that energy never reaches zero.
    """

    n_chargers: int = Field(2, ge=1, le=2000)
    charger_positions: list[Cell] | None = None
    threshold_pct: float = Field(15.0, ge=0, le=100)
    charge_target_pct: float = Field(95.0, ge=0, le=100)
    initial_min_pct: float = Field(15.0, ge=0, le=100)
    initial_max_pct: float = Field(100.0, ge=0, le=100)
    move_pct: float = Field(0.01, ge=0, le=100)
    move_loaded_pct: float = Field(0.015, ge=0, le=100)
    lift_pct: float = Field(0.05, ge=0, le=100)
    idle_pct_per_s: float = Field(0.0005, ge=0, le=100)
    charge_pct_per_s: float = Field(0.1, gt=0, le=100)
    charger_queue_length: int = Field(2, ge=0, le=50)
    energy_margin: float = Field(1.25, ge=1, le=10)

    @model_validator(mode="after")
    def _ordered(self) -> EnergyConfig:
        if self.initial_min_pct > self.initial_max_pct:
            raise ValueError(
                f"initial_min_pct ({self.initial_min_pct}) must not exceed initial_max_pct ({self.initial_max_pct})"
            )
        if self.charge_target_pct <= self.threshold_pct:
            raise ValueError(
                f"charge_target_pct ({self.charge_target_pct}) must exceed threshold_pct ({self.threshold_pct})"
            )
        return self


class OrderConfig(_Strict):
    """Orders and tasks of one allocation cycle.

    Attributes:
        n_tasks: Order lines per allocation cycle (paper: 180 tasks). Each line becomes one task unless
            batching merges lines of one shelf for one station into a single shelf trip.
        lines_per_order_min: Fewest order lines in one order.
        lines_per_order_max: Most order lines in one order.
        items_per_line_min: Fewest items (units) in one order line.
        items_per_line_max: Most items in one order line.
        skus_per_shelf: SKUs stored on each shelf.
        sku_popularity: ``uniform`` or ``zipf`` (skewed demand).
        zipf_s: Exponent of the Zipf popularity.
        arrival: ``batch`` (all orders at the start of the cycle, as in the paper) or ``poisson``.
        arrival_rate_per_h: Orders per hour for Poisson arrivals.
        batching: Order-to-station rule: ``round_robin``, ``least_loaded`` or ``shelf_affinity``.
        merge_lines: Merge open lines of the same shelf and station into one task.
        revenue_min: Lowest task revenue omega_k.
        revenue_max: Highest task revenue omega_k.
    """

    n_tasks: int = Field(180, gt=0, le=1_000_000)
    lines_per_order_min: int = Field(1, gt=0, le=100)
    lines_per_order_max: int = Field(3, gt=0, le=100)
    items_per_line_min: int = Field(1, gt=0, le=1000)
    items_per_line_max: int = Field(3, gt=0, le=1000)
    skus_per_shelf: int = Field(4, gt=0, le=1000)
    sku_popularity: Literal["uniform", "zipf"] = "uniform"
    zipf_s: float = Field(1.0, gt=0, le=5)
    arrival: Literal["batch", "poisson"] = "batch"
    arrival_rate_per_h: float = Field(600.0, gt=0, le=1e7)
    batching: Literal["round_robin", "least_loaded", "shelf_affinity"] = "least_loaded"
    merge_lines: bool = True
    revenue_min: float = Field(1.0, ge=0, le=1e6)
    revenue_max: float = Field(10.0, ge=0, le=1e6)

    @model_validator(mode="after")
    def _ordered(self) -> OrderConfig:
        for lo, hi in (
            ("lines_per_order_min", "lines_per_order_max"),
            ("items_per_line_min", "items_per_line_max"),
            ("revenue_min", "revenue_max"),
        ):
            if getattr(self, lo) > getattr(self, hi):
                raise ValueError(f"{lo} ({getattr(self, lo)}) must not exceed {hi} ({getattr(self, hi)})")
        return self


class TrafficConfig(_Strict):
    """The motion layer (see ``rmfs_agents/traffic.py`` and ``docs/architecture.md``).

    Attributes:
        watchdog_s: A moving robot that has not come closer to its goal for this long, and is not
            waiting behind a robot at work or in a queue lane, is reported as a livelock and resolved.
        stall_s: A cycle in which no task finishes for this long (while tasks are open) is stalled:
            it ends with ``complete = false``.
    """

    watchdog_s: float = Field(600.0, gt=0, le=1e7)
    stall_s: float = Field(6000.0, gt=0, le=1e8)


class ChargerOutage(_Strict):
    """A charger out of service from ``start_s`` for ``duration_s`` seconds."""

    charger: int = Field(ge=0)
    start_s: float = Field(ge=0)
    duration_s: float = Field(gt=0)


class StationClosure(_Strict):
    """A picking station closed from ``start_s`` for ``duration_s`` seconds."""

    station: int = Field(ge=0)
    start_s: float = Field(ge=0)
    duration_s: float = Field(gt=0)


class OrderBurst(_Strict):
    """Extra orders with ``n_lines`` order lines in total, all arriving at ``start_s``."""

    start_s: float = Field(ge=0)
    n_lines: int = Field(gt=0, le=1_000_000)


class FaultConfig(_Strict):
    """Disturbances, all off by default.

    Attributes:
        robot_rate_per_h: Robot breakdowns per robot-hour (exponential, constant over a run; 0: none).
        robot_repair_s: Seconds a broken robot stands still before it works again.
        charger_outages: Chargers out of service for a while.
        station_closures: Picking stations closed for a while; their tasks move to open stations.
        order_bursts: Extra orders arriving at once.
    """

    robot_rate_per_h: float = Field(0.0, ge=0, le=100)
    robot_repair_s: float = Field(120.0, ge=0, le=86400)
    charger_outages: list[ChargerOutage] = Field(default_factory=list)
    station_closures: list[StationClosure] = Field(default_factory=list)
    order_bursts: list[OrderBurst] = Field(default_factory=list)


class RewardConfig(_Strict):
    """Eq. 7: r = omega_k * alpha - (G_k / omega_k) * beta for an accepted, feasible task.

    Attributes:
        alpha: Normalised gain index.
        beta: Normalised loss index (G_k is in percent of battery).
    """

    alpha: float = Field(1.0, ge=0, le=1e6)
    beta: float = Field(1.0, ge=0, le=1e6)


class TrainingConfig(_Strict):
    """DQN / improved-DQN hyperparameters; defaults are the paper's Table 1.

    Attributes:
        learning_rate: Adam learning rate.
        replay_size: Experience pool size D.
        epsilon_start: Initial greedy probability (the paper's "exploration value" 0.7).
        epsilon_end: Final greedy probability (0.9995).
        epsilon_increment: Greedy probability added per step (1e-5).
        gamma: Discount (attenuation) coefficient.
        batch_size: Sample size of a gradient step.
        learning_starts: Samples in the pool before training starts.
        train_every: Gradient steps happen every this many decision steps (online net "every step").
        target_update: Steps between target-network copies.
        episodes: Training episodes (allocation cycles).
        hidden: Hidden layer sizes of the Q-network.
        utilitarian: Improved DQN switch: shared utilitarian selection (Eq. 12).
        prioritized: Improved DQN switch: prioritized replay (Eq. 13-14).
        per_alpha: Priority exponent (the paper's Eq. 14 is alpha = 1).
        per_beta0: Initial importance-sampling exponent, annealed to 1.
        per_eps: Small constant added to |delta| (Eq. 13).
        max_next: Candidate pairs kept for a transition's next state.
        torch_threads: torch.set_num_threads during training.
    """

    learning_rate: float = Field(1e-3, gt=0, le=1)
    replay_size: int = Field(10_000, gt=0, le=10_000_000)
    epsilon_start: float = Field(0.7, ge=0, le=1)
    epsilon_end: float = Field(0.9995, ge=0, le=1)
    epsilon_increment: float = Field(1e-5, ge=0, le=1)
    gamma: float = Field(0.9, ge=0, le=1)
    batch_size: int = Field(128, gt=0, le=100_000)
    learning_starts: int = Field(128, ge=0, le=10_000_000)
    train_every: int = Field(1, gt=0, le=10_000)
    target_update: int = Field(200, gt=0, le=10_000_000)
    episodes: int = Field(6000, gt=0, le=10_000_000)
    hidden: list[int] = Field(default_factory=lambda: [64, 64])
    utilitarian: bool = True
    prioritized: bool = True
    per_alpha: float = Field(1.0, ge=0, le=10)
    per_beta0: float = Field(0.4, ge=0, le=1)
    per_eps: float = Field(1e-3, gt=0, le=1)
    max_next: int = Field(16, gt=0, le=1024)
    torch_threads: int = Field(1, gt=0, le=256)

    @field_validator("hidden")
    @classmethod
    def _hidden(cls, v: list[int]) -> list[int]:
        if not v or any(h <= 0 for h in v):
            raise ValueError(f"hidden must be a non-empty list of positive sizes, got {v}")
        return v


class ScenarioConfig(_Strict):
    """Everything one run needs. ``ScenarioConfig()`` is the paper's scenario.

    Attributes:
        name: Free label.
        seed: The one seed all randomness flows from.
        tick_s: Seconds per tick.
        max_ticks: Safety stop: a run ends here even if tasks are open (reported, never silent).
        policy: Name of the allocation policy (see ``rmfs policies``).
        policy_kwargs: Keyword arguments for the policy.
        max_candidates_per_robot: Offer each free robot only its nearest N open tasks (``None``: all).
        layout: Layout.
        fleet: Robots.
        stations: Picking stations.
        energy: Battery and charging.
        orders: Orders and tasks.
        traffic: The motion layer's watchdog and stall limits.
        faults: Robot breakdowns, charger outages, station closures, order bursts.
        reward: Eq. 7 parameters.
        training: Learning-policy hyperparameters (Table 1).
        history_size: Messages the bus keeps for inspection.
        collect_every: DataCollector period in ticks.
    """

    name: str = "paper"
    seed: int = Field(0, ge=0, le=2**63 - 1)
    tick_s: float = Field(1.0, gt=0, le=3600)
    max_ticks: int = Field(200_000, gt=0, le=100_000_000)
    policy: str = "greedy"
    policy_kwargs: dict[str, Any] = Field(default_factory=dict)
    max_candidates_per_robot: int | None = Field(None, gt=0)
    layout: LayoutConfig = Field(default_factory=LayoutConfig)
    fleet: FleetConfig = Field(default_factory=FleetConfig)
    stations: StationConfig = Field(default_factory=StationConfig)
    energy: EnergyConfig = Field(default_factory=EnergyConfig)
    orders: OrderConfig = Field(default_factory=OrderConfig)
    traffic: TrafficConfig = Field(default_factory=TrafficConfig)
    faults: FaultConfig = Field(default_factory=FaultConfig)
    reward: RewardConfig = Field(default_factory=RewardConfig)
    training: TrainingConfig = Field(default_factory=TrainingConfig)
    history_size: int = Field(5000, ge=0, le=10_000_000)
    collect_every: int = Field(10, gt=0, le=1_000_000)

    @field_validator("policy")
    @classmethod
    def _known_policy(cls, v: str) -> str:
        from policies.base import registered_policies

        known = registered_policies()
        if v not in known:
            raise ValueError(f"unknown policy {v!r}; known policies: {', '.join(known)}")
        return v

    @model_validator(mode="after")
    def _fault_targets(self) -> ScenarioConfig:
        for i, o in enumerate(self.faults.charger_outages):
            if o.charger >= self.energy.n_chargers:
                raise ValueError(
                    f"faults.charger_outages[{i}].charger = {o.charger}: there are {self.energy.n_chargers} chargers"
                )
        for i, c in enumerate(self.faults.station_closures):
            if c.station >= self.stations.n_stations:
                raise ValueError(
                    f"faults.station_closures[{i}].station = {c.station}: there are {self.stations.n_stations} stations"
                )
        return self

    # ----------------------------------------------------------------------------------- I/O
    def to_dict(self) -> dict[str, Any]:
        """Plain dict (JSON-compatible; ``None`` values dropped so TOML can hold them)."""
        return _drop_none(self.model_dump(mode="json"))

    def save(self, path: str | Path) -> None:
        """Write the config as TOML, YAML or JSON, by the file's suffix."""
        path = Path(path)
        data = self.to_dict()
        suffix = path.suffix.lower()
        if suffix == ".json":
            text = json.dumps(data, indent=2)
        elif suffix in (".yaml", ".yml"):
            import yaml

            text = yaml.safe_dump(data, sort_keys=False)
        elif suffix == ".toml":
            import tomli_w

            text = tomli_w.dumps(data)
        else:
            raise ValueError(f"config file: unsupported suffix {path.suffix!r} of {str(path)!r} (use .toml, .yaml or .json)")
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
                raise ConfigError(f"config file {str(path)!r}: unsupported suffix {path.suffix!r} (use .toml, .yaml or .json)")
        except ConfigError:
            raise
        except Exception as exc:  # each parser has its own error type
            raise ConfigError(f"config file {str(path)!r} is malformed: {exc}") from None
        if not isinstance(data, dict):
            raise ConfigError(f"config file {str(path)!r} must hold a mapping at the top level, got {type(data).__name__}")
        return build_config(data, **overrides)


def _drop_none(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _drop_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list):
        return [_drop_none(v) for v in obj]
    return obj


class ConfigError(ValueError):
    """An invalid scenario: the message names the field and the offending value."""


#: Flat override names (for ``mesa.batch_run``, ``--set`` and keyword arguments) -> dotted paths.
FLAT_OVERRIDES: dict[str, str] = {
    "n_robots": "fleet.n_robots",
    "robot_positions": "fleet.positions",
    "n_stations": "stations.n_stations",
    "station_positions": "stations.positions",
    "n_tasks": "orders.n_tasks",
    "n_chargers": "energy.n_chargers",
    "charger_positions": "energy.charger_positions",
    "block_rows": "layout.block_rows",
    "block_cols": "layout.block_cols",
    "block_width": "layout.block_width",
    "block_depth": "layout.block_depth",
    "ascii_map": "layout.ascii_map",
    "batching": "orders.batching",
    "arrival": "orders.arrival",
    "arrival_rate_per_h": "orders.arrival_rate_per_h",
    "threshold_pct": "energy.threshold_pct",
    "alpha": "reward.alpha",
    "beta": "reward.beta",
    "pick_s_per_item": "stations.pick_s_per_item",
    "fault_rate_per_h": "faults.robot_rate_per_h",
    "queue_length": "stations.queue_length",
    "episodes": "training.episodes",
    "utilitarian": "training.utilitarian",
    "prioritized": "training.prioritized",
}
_TOP_LEVEL = set(ScenarioConfig.model_fields)


def build_config(base: ScenarioConfig | dict[str, Any] | None = None, **overrides: Any) -> ScenarioConfig:
    """Build a validated config from a base (config, dict or ``None`` for the paper) plus overrides.

    Overrides may be flat names (``n_robots``), top-level fields (``seed``, ``policy``) or dotted
    paths (``energy.threshold_pct``).

    Raises:
        ConfigError: an unknown key or an invalid value; the message names both.
    """
    data = base.model_dump() if isinstance(base, ScenarioConfig) else dict(base or {})
    for key, value in overrides.items():
        path = FLAT_OVERRIDES.get(key, key)
        parts = path.split(".")
        if parts[0] not in _TOP_LEVEL:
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
    """One readable paragraph naming every bad field and its value."""
    parts = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "config"
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        parts.append(f"{loc} = {err.get('input')!r}: {msg}")
    return "invalid scenario: " + "; ".join(parts) + "."


def parse_value(text: str) -> Any:
    """Parse a ``--set key=value`` value: JSON if it parses (numbers, booleans, lists), else the string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        low = text.lower()
        if low in ("true", "false"):
            return low == "true"
        return text
