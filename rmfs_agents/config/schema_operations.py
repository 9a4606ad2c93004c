"""The operating sections of the config: energy and charging, orders, the motion layer's limits, faults.

The paper gives no timing or energy values; the defaults are documented assumptions (``docs/scenario.md``).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from rmfs_agents.config.base import Cell, _Strict

#: The most tasks (and order lines of one burst) a cycle may hold: the first tick releases and offers every
#: task of a batch cycle, about 0.1 ms each (a million would take minutes before tick 1).
MAX_TASKS = 100_000


class EnergyConfig(_Strict):
    """Battery and charging, in percent of a full battery."""

    n_chargers: int | None = Field(
        None,
        ge=1,
        le=2000,
        description="Number of charging stations, one bay each; unset: by the fleet rule, enough bays for "
        "the fleet's draw, at least 2 (docs/scenario.md; the paper's 10 robots: 2) (count).",
    )
    charger_positions: list[Cell] | None = Field(
        None, description="Charger cells (x, y); unset: placed by rule on the right edge."
    )
    threshold_pct: float = Field(
        15.0,
        ge=0,
        le=100,
        description="Below this level a robot takes no task and goes to charge; paper: 15 (% of battery).",
    )
    charge_target_pct: float = Field(
        95.0, ge=0, le=100, description="A robot leaves the charger at this level (% of battery)."
    )
    initial_min_pct: float = Field(
        15.0,
        gt=0,
        le=100,
        description="Lowest initial battery level, uniform draw; above 0, and enough for every robot to "
        "reach a charger (checked when the model is built) (% of battery).",
    )
    initial_max_pct: float = Field(
        100.0, gt=0, le=100, description="Highest initial battery level, uniform draw (% of battery)."
    )
    move_pct: float = Field(
        0.01, ge=0, le=100, description="Battery per cell driven unloaded (% of battery per cell)."
    )
    move_loaded_pct: float = Field(
        0.015, ge=0, le=100, description="Battery per cell driven with a shelf (% of battery per cell)."
    )
    lift_pct: float = Field(
        0.05, ge=0, le=100, description="Battery per lift or set-down (% of battery per lift)."
    )
    idle_pct_per_s: float = Field(
        0.0005, ge=0, le=100, description="Battery per second standing (% of battery per s)."
    )
    charge_pct_per_s: float = Field(0.1, gt=0, le=100, description="Charging rate (% of battery per s).")
    charger_queue_length: int = Field(
        2, ge=0, le=50, description="Queue lane in front of each charger, one robot per cell (cells)."
    )
    charging: Literal["threshold", "opportunistic"] = Field(
        "threshold",
        description="When robots charge: 'threshold' (paper: only below threshold_pct) or 'opportunistic' "
        "(also when idle with no task below opportunistic_below_pct, leaving early when work waits).",
    )
    opportunistic_below_pct: float = Field(
        60.0,
        ge=0,
        le=100,
        description="Opportunistic charging: an idle robot below this level goes to a free charger "
        "(% of battery).",
    )
    opportunistic_idle_s: float = Field(
        10.0,
        ge=0,
        le=86_400,
        description="Opportunistic charging: after this long idle without a task (s).",
    )
    opportunistic_resume_pct: float = Field(
        40.0,
        ge=0,
        le=100,
        description="Opportunistic charging: a robot charging by choice leaves at this level once tasks wait "
        "for robots or another robot queues for its charger (% of battery).",
    )
    charge_options_pct: list[float] = Field(
        default_factory=list,
        max_length=5,
        description="Charging as a decision: the charge targets a scheduling decision may send a free robot "
        "above the threshold to ('charge now to T'), each above threshold_pct, at most 5; the documented "
        "set is [50, 80, 95]; empty: robots charge only by the rule of 'charging' (% of battery).",
    )
    energy_margin: float = Field(
        1.25,
        ge=1,
        le=10,
        description="A task is feasible if B_i >= margin * (G_k + energy to the nearest charger afterwards): "
        "Eq. 4 with room for detours and waits, so that energy never reaches zero (factor).",
    )

    @model_validator(mode="after")
    def _ordered(self) -> EnergyConfig:
        if self.initial_min_pct > self.initial_max_pct:
            raise ValueError(
                f"initial_min_pct ({self.initial_min_pct}) must not exceed initial_max_pct "
                f"({self.initial_max_pct})"
            )
        if self.charge_target_pct <= self.threshold_pct:
            raise ValueError(
                f"charge_target_pct ({self.charge_target_pct}) must exceed threshold_pct "
                f"({self.threshold_pct})"
            )
        for target in self.charge_options_pct:
            if not self.threshold_pct < target <= 100:
                raise ValueError(
                    f"charge_options_pct: each target must exceed threshold_pct ({self.threshold_pct}) "
                    f"and not exceed 100, got {target}"
                )
        if len(set(self.charge_options_pct)) != len(self.charge_options_pct):
            raise ValueError(f"charge_options_pct: the targets must differ, got {self.charge_options_pct}")
        if self.charging == "opportunistic" and not (
            self.threshold_pct < self.opportunistic_resume_pct <= self.charge_target_pct
        ):
            raise ValueError(
                f"opportunistic_resume_pct ({self.opportunistic_resume_pct}) must exceed threshold_pct "
                f"({self.threshold_pct}) and not exceed charge_target_pct ({self.charge_target_pct})"
            )
        return self


class PriorityClass(_Strict):
    """One priority class of orders: its share of the orders, its weight and its due-time slack."""

    name: str = Field(min_length=1, max_length=40, description="Name of the class, unique (text).")
    share: float = Field(
        gt=0, le=1, description="Share of the orders drawn into this class; the shares sum to 1 (fraction)."
    )
    weight: float = Field(
        1.0,
        gt=0,
        le=1e6,
        description="Priority weight w of the class's order lines and tasks (dimensionless).",
    )
    due_s: float | None = Field(
        None,
        ge=0,
        le=1e8,
        description="Due-time slack: a line of this class is due this long after its order arrives; unset: "
        "orders.due_s (s).",
    )


class OrderConfig(_Strict):
    """Orders and tasks of one allocation cycle."""

    n_tasks: int = Field(
        180,
        gt=0,
        le=MAX_TASKS,
        description="Picking tasks (shelf trips) per allocation cycle, exactly (paper: 180; at most "
        "MAX_TASKS = 100,000: every task is released, offered and tracked, about 0.1 ms each per epoch). "
        "Orders are drawn until their lines make this many tasks; with merge_lines a cycle may hold more "
        "order lines (tasks).",
    )
    lines_per_order_min: int = Field(1, gt=0, le=100, description="Fewest order lines in one order (lines).")
    lines_per_order_max: int = Field(3, gt=0, le=100, description="Most order lines in one order (lines).")
    items_per_line_min: int = Field(1, gt=0, le=1000, description="Fewest items in one order line (items).")
    items_per_line_max: int = Field(3, gt=0, le=1000, description="Most items in one order line (items).")
    skus_per_shelf: int = Field(4, gt=0, le=1000, description="SKUs stored on each shelf (SKUs).")
    sku_popularity: Literal["uniform", "zipf"] = Field(
        "uniform", description="SKU demand: uniform, or zipf (skewed, exponent zipf_s)."
    )
    zipf_s: float = Field(1.0, gt=0, le=5, description="Exponent s of the Zipf popularity (dimensionless).")
    arrival: Literal["batch", "poisson"] = Field(
        "batch",
        description="batch: all orders at the start of the cycle, as in the paper; poisson: orders arrive at "
        "arrival_rate_per_h.",
    )
    arrival_rate_per_h: float = Field(
        600.0, gt=0, le=1e7, description="Order rate of Poisson arrivals (orders per h)."
    )
    batching: Literal["round_robin", "least_loaded", "shelf_affinity"] = Field(
        "least_loaded", description="Order-to-station rule: round_robin, least_loaded or shelf_affinity."
    )
    merge_lines: bool = Field(
        True,
        description="An order line whose shelf already has an open task for the same station joins that "
        "task (one shelf trip serves several lines).",
    )
    revenue_min: float = Field(
        1.0, ge=0, le=1e6, description="Lowest task revenue omega_k, uniform draw (revenue units)."
    )
    revenue_max: float = Field(
        10.0, ge=0, le=1e6, description="Highest task revenue omega_k, uniform draw (revenue units)."
    )
    priority_classes: list[PriorityClass] = Field(
        default_factory=list,
        description="Order priority classes [{name, share, weight, due_s}], each order drawn into one by its "
        "share (a stream of its own: the other draws stay the same); empty: every line has weight 1 (off).",
    )
    due_s: float | None = Field(
        None,
        ge=0,
        le=1e8,
        description="Due-time slack of every order line whose class sets none: due = order arrival + due_s; "
        "unset: no due times (off) (s).",
    )

    @model_validator(mode="after")
    def _ordered(self) -> OrderConfig:
        for lo, hi in (
            ("lines_per_order_min", "lines_per_order_max"),
            ("items_per_line_min", "items_per_line_max"),
            ("revenue_min", "revenue_max"),
        ):
            if getattr(self, lo) > getattr(self, hi):
                raise ValueError(f"{lo} ({getattr(self, lo)}) must not exceed {hi} ({getattr(self, hi)})")
        if self.priority_classes:
            names = [c.name for c in self.priority_classes]
            twice = sorted({n for n in names if names.count(n) > 1})
            if twice:
                raise ValueError(
                    f"priority_classes: the name {twice[0]!r} is given twice; names must be unique"
                )
            total = sum(c.share for c in self.priority_classes)
            if abs(total - 1.0) > 1e-6:
                shares = ", ".join(f"{c.name!r} {c.share:g}" for c in self.priority_classes)
                raise ValueError(
                    f"priority_classes: the shares sum to {total:g} ({shares}); they must sum to 1"
                )
        return self


class TrafficConfig(_Strict):
    """The motion layer (see ``rmfs_agents/warehouse/traffic.py`` and ``docs/architecture.md``).

    Attributes:
        watchdog_s: A robot with work that has not come closer to its goal for this long, whatever it
            waits for (unless queued in the lane of its own goal), is reported as a livelock and resolved.
        stall_s: A cycle in which no task finishes for this long (while tasks are open) is stalled:
            it ends with ``complete = false``.
    """

    watchdog_s: float = Field(
        600.0,
        gt=0,
        le=1e7,
        description="A robot with work that has not come closer to its goal for this long, whatever it "
        "waits for (unless queued in the lane of its own goal), is reported as a livelock and resolved (s).",
    )
    stall_s: float = Field(
        6000.0,
        gt=0,
        le=1e8,
        description="A cycle in which no task finishes for this long (while tasks are open) is stalled: it "
        "ends with complete = false (s).",
    )


class ChargerOutage(_Strict):
    """A charger out of service from ``start_s`` for ``duration_s`` seconds."""

    charger: int = Field(ge=0, description="Which charger, 0-based (index).")
    start_s: float = Field(ge=0, description="Start of the outage in simulated time (s).")
    duration_s: float = Field(gt=0, description="Length of the outage (s).")


class StationClosure(_Strict):
    """A picking station closed from ``start_s`` for ``duration_s`` seconds."""

    station: int = Field(ge=0, description="Which picking station, 0-based (index).")
    start_s: float = Field(ge=0, description="Start of the closure in simulated time (s).")
    duration_s: float = Field(gt=0, description="Length of the closure (s).")


class OrderBurst(_Strict):
    """Extra orders with ``n_lines`` order lines in total, all arriving at ``start_s``."""

    start_s: float = Field(ge=0, description="Arrival of the burst in simulated time (s).")
    n_lines: int = Field(gt=0, le=MAX_TASKS, description="Order lines of the burst in total (lines).")


class FaultConfig(_Strict):
    """Disturbances, all off by default.

    Attributes:
        robot_rate_per_h: Robot breakdowns per robot-hour (exponential, constant over a run; 0: none).
        robot_repair_s: Seconds a broken robot stands still before it works again.
        charger_outages: Chargers out of service for a while.
        station_closures: Picking stations closed for a while; their tasks move to open stations.
        order_bursts: Extra orders arriving at once.
    """

    robot_rate_per_h: float = Field(
        0.0,
        ge=0,
        le=100,
        description="Robot breakdowns per robot-hour, exponential, constant over a run; 0: none "
        "(per robot-h).",
    )
    robot_repair_s: float = Field(
        120.0, ge=0, le=86400, description="Time a broken robot stands still before it works again (s)."
    )
    charger_outages: list[ChargerOutage] = Field(
        default_factory=list, description="Chargers out of service for a while."
    )
    station_closures: list[StationClosure] = Field(
        default_factory=list,
        description="Picking stations closed for a while; their tasks move to open stations.",
    )
    order_bursts: list[OrderBurst] = Field(default_factory=list, description="Extra orders arriving at once.")
