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
"""

from __future__ import annotations

import difflib
import inspect
import json
import re
import textwrap
import typing
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

Cell = tuple[int, int]

PAPER_STATIONS: list[Cell] = [(2, 37), (6, 37), (10, 37), (14, 37), (18, 37), (22, 37)]
PAPER_ROBOTS: list[Cell] = [(26, y) for y in range(5, 24, 2)]


class _Strict(BaseModel):
    """Base of the config sections: unknown keys are errors, assignments are validated.

    A subclass whose docstring has no ``Attributes:`` section gets one generated from its fields'
    descriptions, so that the descriptions are written once.
    """

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    @classmethod
    def __pydantic_init_subclass__(cls, **kwargs: Any) -> None:
        super().__pydantic_init_subclass__(**kwargs)
        doc = cls.__doc__ or ""
        if cls.model_fields and "Attributes:" not in doc:
            items = []
            for name, field in cls.model_fields.items():
                text = textwrap.fill(
                    f"{name}: {field.description or ''}",
                    100,
                    initial_indent="        ",
                    subsequent_indent="            ",
                )
                items.append(text)
            cls.__doc__ = doc.rstrip() + "\n\n    Attributes:\n" + "\n".join(items) + "\n    "

    @classmethod
    def __get_pydantic_json_schema__(cls, core_schema: Any, handler: Any) -> dict[str, Any]:
        """The JSON schema with the docstring's summary as the model description (the fields have theirs)."""
        schema = handler(core_schema)
        target = handler.resolve_ref_schema(schema)
        summary = inspect.cleandoc(cls.__doc__ or "").split("Attributes:")[0].strip()
        if summary:
            target["description"] = summary
        return schema


#: The largest grid a scenario may build: about 200 x 200 blocks of 2 x 4 shelves (10 s, 0.6 GB here).
MAX_CELLS = 1_000_000


class LayoutConfig(_Strict):
    """Block layout (Fig. 4): shelf blocks separated by aisles, stations on the top edge."""

    block_rows: int = Field(7, gt=0, le=500, description="Shelf blocks along y (count).")
    block_cols: int = Field(8, gt=0, le=500, description="Shelf blocks along x (count).")
    block_width: int = Field(2, gt=0, le=20, description="Shelves per block along x, one cell each (cells).")
    block_depth: int = Field(4, gt=0, le=20, description="Shelves per block along y, one cell each (cells).")
    aisle_width: int = Field(1, gt=0, le=10, description="Aisle between two blocks (cells).")
    margin_left: int = Field(1, ge=1, le=50, description="Aisle left of the first block column (cells).")
    margin_bottom: int = Field(1, ge=1, le=50, description="Aisle below the first block row (cells).")
    margin_right: int = Field(
        4,
        ge=3,
        le=50,
        description="Floor right of the last block column: robot parking and chargers (cells).",
    )
    margin_top: int = Field(
        3,
        ge=2,
        le=50,
        description="Floor above the last block row: the cross-aisle and the station row (cells).",
    )
    ascii_map: str | None = Field(
        None,
        description="A hand-drawn map instead of the generator ('S' shelf, 'P' station, 'C' charger, "
        "'R' robot, '#' wall, '.' floor, arrows for one-way aisles; see rmfs_agents.warehouse.layout); "
        "unset: the block generator.",
    )

    def grid_size(self) -> tuple[int, int]:
        """``(width, height)`` in cells of the generated block layout."""
        cols, rows, aisle = self.block_cols, self.block_rows, self.aisle_width
        width = self.margin_left + cols * self.block_width + (cols - 1) * aisle + self.margin_right
        height = self.margin_bottom + rows * self.block_depth + (rows - 1) * aisle + self.margin_top
        return width, height

    @model_validator(mode="after")
    def _bounded(self) -> LayoutConfig:
        if self.ascii_map is not None:
            lines = self.ascii_map.splitlines()
            cells = len(lines) * max((len(ln) for ln in lines), default=0)
            what = "layout.ascii_map"
        else:
            width, height = self.grid_size()
            cells = width * height
            what = f"layout.block_rows = {self.block_rows}, block_cols = {self.block_cols} ({width}x{height})"
        if cells > MAX_CELLS:
            raise ValueError(
                f"{what}: a grid of {cells:,} cells; at most {MAX_CELLS:,} (building and routing a larger "
                "one takes minutes and GBs; real sites have up to about 100,000 storage locations)"
            )
        return self


class FleetConfig(_Strict):
    """Robots. A robot drives one cell (1 m) per tick (1 s by default): about 1 m/s, a Kiva-class robot."""

    n_robots: int = Field(10, gt=0, le=20000, description="Number of robots I (count).")
    positions: list[Cell] | None = Field(
        None,
        description="Start cells (x, y); unset: placed by rule (the paper's parking column when it fits).",
    )
    lift_s: float = Field(3.0, ge=0, le=600, description="Time to lift a shelf (s).")
    set_down_s: float = Field(3.0, ge=0, le=600, description="Time to set a shelf down (s).")


class StationConfig(_Strict):
    """Picking stations."""

    n_stations: int = Field(6, gt=0, le=2000, description="Number of picking stations S_num (count).")
    positions: list[Cell] | None = Field(
        None,
        description="Station cells (x, y); unset: placed by rule (the paper's (2,37) ... (22,37) when they "
        "fit).",
    )
    pick_s_per_item: float = Field(10.0, gt=0, le=3600, description="Picker time per item (s per item).")
    pick_setup_s: float = Field(
        2.0, ge=0, le=3600, description="Picker time per shelf presentation: scan, confirm (s)."
    )
    queue_length: int = Field(
        2,
        ge=0,
        le=50,
        description="Queue lane in front of each station: robots wait there in single file, one per cell; "
        "the one being picked stands on the station cell (cells).",
    )


class EnergyConfig(_Strict):
    """Battery and charging, in percent of a full battery."""

    n_chargers: int = Field(
        2, ge=1, le=2000, description="Number of charging stations, one bay each (count)."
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
        15.0, ge=0, le=100, description="Lowest initial battery level, uniform draw (% of battery)."
    )
    initial_max_pct: float = Field(
        100.0, ge=0, le=100, description="Highest initial battery level, uniform draw (% of battery)."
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
        le=1_000_000,
        description="Picking tasks (shelf trips) per allocation cycle, exactly (paper: 180). Orders are "
        "drawn until their lines make this many tasks; with merge_lines a cycle may hold more order lines "
        "(tasks).",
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
        watchdog_s: A moving robot that has not come closer to its goal for this long, and is not
            waiting behind a robot at work or in a queue lane, is reported as a livelock and resolved.
        stall_s: A cycle in which no task finishes for this long (while tasks are open) is stalled:
            it ends with ``complete = false``.
    """

    watchdog_s: float = Field(
        600.0,
        gt=0,
        le=1e7,
        description="A moving robot that has not come closer to its goal for this long, and is not waiting "
        "behind a robot at work or in a queue lane, is reported as a livelock and resolved (s).",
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
    n_lines: int = Field(gt=0, le=1_000_000, description="Order lines of the burst in total (lines).")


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


class RewardConfig(_Strict):
    """What a learning policy is paid: Eq. 7 (``objective = "paper"``) or the time it costs (``"time"``).

    Eq. 7: r = omega_k * alpha - (G_k / omega_k) * beta for an accepted, feasible task; it is computed and
    reported for every decision whatever the objective. ``docs/learning.md`` writes out both objectives.
    """

    objective: Literal["paper", "time"] = Field(
        "time",
        description=(
            "What the learner is paid: 'paper' (Eq. 7, gamma per decision, for reproduction) or 'time' (a "
            "semi-MDP: minus the seconds of empty drive, station wait and idling a decision causes, per "
            "tau_s, discounted gamma ** (dt / tau_s) over the seconds between decisions)."
        ),
    )
    tau_s: float = Field(
        100.0,
        gt=0,
        le=1e6,
        description="Time unit of the 'time' objective: rewards in units of tau_s, gamma per tau_s (s).",
    )

    alpha: float = Field(1.0, ge=0, le=1e6, description="Normalised gain index alpha (dimensionless).")
    beta: float = Field(
        1.0,
        ge=0,
        le=1e6,
        description="Normalised loss index beta; G_k is in percent of battery (dimensionless).",
    )
    priority_weight: float = Field(
        0.0,
        ge=0,
        le=100,
        description="Order priority in the reward (orders.priority_classes, orders.due_s): 'paper' pays "
        "omega_k * w_k ** priority_weight in Eq. 7's gain; 'time' adds priority_weight * w_k * the predicted "
        "lateness of the pick to the time cost; 0: off, the rewards are exactly those without priority "
        "(dimensionless).",
    )
    refusal_until: Literal["next_epoch", "next_accept"] = Field(
        "next_epoch",
        description="'time' objective: a refusal's transition closes at the robot's next decision epoch "
        "(one step, as an accept's), or at its next accept (the idle seconds of the whole chain of refusals "
        "in one reward, bootstrapped from the state it accepts in: a multi-step target).",
    )


class TrainingConfig(_Strict):
    """DQN / improved-DQN hyperparameters; defaults are the paper's Table 1."""

    learning_rate: float = Field(1e-3, gt=0, le=1, description="Adam learning rate (per gradient step).")
    replay_size: int = Field(10_000, gt=0, le=10_000_000, description="Experience pool size D (transitions).")
    greedy_prob_start: float = Field(
        0.7,
        ge=0,
        le=1,
        description="Initial greedy probability: the probability of taking the greedy action (a robot "
        "explores otherwise); the paper calls it epsilon, 'exploration value' 0.7 in Table 1 (probability).",
    )
    greedy_prob_end: float = Field(0.9995, ge=0, le=1, description="Final greedy probability (probability).")
    greedy_prob_increment: float = Field(
        1e-5, ge=0, le=1, description="Greedy probability added per decision epoch (probability per step)."
    )
    gamma: float = Field(0.9, ge=0, le=1, description="Discount (attenuation) coefficient (dimensionless).")
    batch_size: int = Field(
        128, gt=0, le=100_000, description="Sample size of a gradient step (transitions)."
    )
    learning_starts: int = Field(
        128, ge=0, le=10_000_000, description="Samples in the pool before training starts (transitions)."
    )
    train_every: int = Field(
        1,
        gt=0,
        le=10_000,
        description="A gradient step every this many decision steps; the paper trains the online net every "
        "step (decision steps).",
    )
    target_update: int = Field(
        200, gt=0, le=10_000_000, description="Steps between target-network copies (gradient steps)."
    )
    episodes: int = Field(
        6000, gt=0, le=10_000_000, description="Training episodes, one allocation cycle each (episodes)."
    )
    hidden: list[int] = Field(
        default_factory=lambda: [64, 64], description="Hidden layer sizes of the Q-network (units per layer)."
    )
    utilitarian: bool = Field(True, description="Improved-DQN switch: shared utilitarian selection (Eq. 12).")
    prioritized: bool = Field(True, description="Improved-DQN switch: prioritized replay (Eq. 13-14).")
    per_alpha: float = Field(
        1.0, ge=0, le=10, description="Priority exponent; the paper's Eq. 14 is alpha = 1 (dimensionless)."
    )
    per_beta0: float = Field(
        0.4, ge=0, le=1, description="Initial importance-sampling exponent, annealed to 1 (dimensionless)."
    )
    per_eps: float = Field(
        1e-3, gt=0, le=1, description="Small constant added to |delta|, Eq. 13 (dimensionless)."
    )
    max_next: int = Field(
        16, gt=0, le=1024, description="Candidate pairs kept for a transition's next state (pairs)."
    )
    torch_threads: int = Field(
        1, gt=0, le=256, description="torch.set_num_threads during training (threads)."
    )
    warm_start_episodes: int = Field(
        0,
        ge=0,
        le=10_000_000,
        description="Beyond the paper: the first episodes act like queue_aware (demonstrations the learner "
        "learns from, off-policy); 0 is the paper's protocol (episodes).",
    )
    work_conserving: bool = Field(
        False,
        description="Beyond the paper: a robot with a feasible task it can get never refuses; the selection "
        "(utilitarian matching or per-robot argmax) ranks tasks by Q(accept) alone and the target bootstraps "
        "from Q(accept) of the next state's candidates. False is the paper's accept/refuse choice.",
    )
    joint_target: bool = Field(
        False,
        description="Beyond the paper, with work_conserving: the improved DQN's target values the robot's "
        "pair in the greedy utilitarian joint action of its next epoch (chosen by the online network, "
        "valued by the target network) instead of the max over its stored next candidates.",
    )
    q_residual: bool = Field(
        False,
        description="Beyond the paper, reward.objective = 'time' only: Q(accept) = the accept's own time "
        "cost (its reward, -(empty drive + predicted wait) / tau_s, known in closed form) + what the "
        "network learns, which is then only the discounted value of what follows. False: the network "
        "learns all of Q.",
    )
    updates_per_step: int = Field(
        1,
        gt=0,
        le=1000,
        description="Gradient steps taken each time training happens (every train_every decision steps); "
        "1 is the paper's (gradient steps).",
    )
    actors: int = Field(
        0,
        ge=0,
        le=64,
        description="Worker processes that simulate episodes side by side with a frozen copy of the weights "
        "and ship their transitions to the learner (rmfs train --actors); 0: the episodes run in the "
        "training process and learn online, the paper's loop (processes).",
    )
    device: Literal["cpu", "cuda"] = Field(
        "cpu", description="Where the learner's networks live and train (rmfs train --device)."
    )
    inference: Literal["numpy", "torch"] = Field(
        "numpy",
        description="How the Q-network is evaluated for acting: a numpy copy of the MLP (faster for its "
        "small batches) or torch.",
    )
    eval_every: int = Field(
        0,
        ge=0,
        le=10_000_000,
        description="A greedy evaluation on the held-out seeds every this many training episodes, written "
        "to eval.csv; 0: none (episodes).",
    )
    eval_seeds: int = Field(
        5,
        gt=0,
        le=1000,
        description="Held-out simulation seeds of each evaluation; they never equal a training episode's "
        "seed (seeds).",
    )

    @field_validator("hidden")
    @classmethod
    def _hidden(cls, v: list[int]) -> list[int]:
        if not v or any(h <= 0 for h in v):
            raise ValueError(f"hidden must be a non-empty list of positive sizes, got {v}")
        return v

    @model_validator(mode="after")
    def _joint_target(self) -> TrainingConfig:
        if self.joint_target and not self.work_conserving:
            raise ValueError(
                "joint_target = true needs work_conserving = true (the joint action's value of a robot is "
                "the Q(accept) of the pair it gets)"
            )
        return self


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
            if o.charger >= self.energy.n_chargers:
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
    "objective": "reward.objective",
    "tau_s": "reward.tau_s",
    "pick_s_per_item": "stations.pick_s_per_item",
    "fault_rate_per_h": "faults.robot_rate_per_h",
    "queue_length": "stations.queue_length",
    "episodes": "training.episodes",
    "utilitarian": "training.utilitarian",
    "prioritized": "training.prioritized",
}
_TOP_LEVEL = set(ScenarioConfig.model_fields)


def _section_model(annotation: Any) -> type[BaseModel] | None:
    """The config model inside a field annotation (``FleetConfig``, ``list[ChargerOutage]``), if any."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        found = _section_model(arg)
        if found is not None:
            return found
    return None


def _model_at(loc: tuple[str | int, ...] | list[str | int]) -> type[BaseModel] | None:
    """The config model that holds the keys at ``loc`` (``()``: the scenario; ``("fleet",)``: the fleet)."""
    model: type[BaseModel] | None = ScenarioConfig
    for part in loc:
        if isinstance(part, int) or model is None:
            continue  # a list index: the list's item model is already the current one
        field = model.model_fields.get(part)
        model = _section_model(field.annotation) if field is not None else None
        if model is None:
            return None
    return model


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
#: Settings renamed since earlier versions, old name -> new name: a config or checkpoint with an old name is
#: refused (configs, naming the new one) or migrated (checkpoints, :mod:`policies.learning.checkpoint`).
RENAMED_KEYS: dict[str, str] = {
    "epsilon_start": "greedy_prob_start",
    "epsilon_end": "greedy_prob_end",
    "epsilon_increment": "greedy_prob_increment",
}


def did_you_mean(name: str, candidates: list[str] | tuple[str, ...] | set[str]) -> list[str]:
    """Known names close to a mistyped one, best first (at most three).

    A candidate whose last dotted part equals ``name``'s (``move_pct`` -> ``energy.move_pct``) comes first,
    then those similar to ``name`` both as a whole and in their last part (:class:`difflib.SequenceMatcher`
    ratio >= 0.6, as :func:`difflib.get_close_matches`). An old name of a renamed setting
    (:data:`RENAMED_KEYS`) also puts its new name first. A flat override name and its dotted path are one
    setting: only the first of the two is kept.

    Args:
        name: The unknown name.
        candidates: The names it could have meant.

    Returns:
        Up to three candidates, possibly none.
    """
    pool = sorted(set(candidates) - {name})
    last = name.rsplit(".", 1)[-1]

    def ratio(a: str, b: str) -> float:
        return difflib.SequenceMatcher(None, a, b).ratio()

    renamed = RENAMED_KEYS.get(last)
    same_leaf = [c for c in pool if c.rsplit(".", 1)[-1] in (last, renamed)]
    scored = [(ratio(name, c), c) for c in pool if ratio(last, c.rsplit(".", 1)[-1]) >= 0.6]
    close = [c for score, c in sorted(scored, key=lambda sc: -sc[0]) if score >= 0.6]
    found: list[str] = []
    for c in dict.fromkeys(same_leaf + close):
        setting = FLAT_OVERRIDES.get(c, c)
        if all(FLAT_OVERRIDES.get(f, f) != setting for f in found):
            found.append(c)
    return found[:3]


def _alternatives(names: list[str]) -> str:
    quoted = [repr(n) for n in names]
    return quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + " or " + quoted[-1]


def _unknown_key_hint(loc: tuple[str | int, ...]) -> str:
    """`` (did you mean 'fleet.n_robots'?)`` for an unknown key at ``loc``, else the keys its section has."""
    parent, name = loc[:-1], str(loc[-1])
    model = _model_at(parent)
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


# ----------------------------------------------------------------------------- documented output

_KEY_LINE = re.compile(r"^([A-Za-z0-9_-]+) = ")
_TABLE_LINE = re.compile(r"^\[([A-Za-z0-9_.-]+)\]$")
_UNIT = re.compile(r"\(([^()]+)\)\.?$")


def _comment(text: str, width: int) -> list[str]:
    return ["# " + line for line in textwrap.wrap(text, width - 2, break_on_hyphens=False)]


def _field_comment(field: Any, width: int) -> list[str]:
    lines = _comment(field.description or "", width)
    item = _section_model(field.annotation)
    if item is not None and typing.get_origin(field.annotation) is list:
        keys = []
        for name, sub in item.model_fields.items():
            unit = _UNIT.search(sub.description or "")
            keys.append(f"{name} = ... ({unit.group(1)})" if unit else f"{name} = ...")
        lines += _comment("an item: {" + ", ".join(keys) + "}", width)
    return lines


def to_commented_toml(cfg: ScenarioConfig, *, width: int = 100) -> str:
    """Render a config as TOML with each field's description (and unit) as a comment above its key.

    The keys and values are exactly those of ``cfg.save("x.toml")``, so the file loads back to ``cfg``;
    an unset optional field (``fleet.positions``) appears as a comment only. This is the output of
    ``rmfs config --out FILE.toml``.

    Args:
        cfg: The config.
        width: Wrap the comments at this many characters.

    Returns:
        The TOML text.
    """
    import tomli_w

    body = tomli_w.dumps(cfg.to_dict()).splitlines()
    out = _comment(
        "RMFS scenario: every setting with its description and unit. A key left out takes its default; "
        "load the file with `rmfs run --config FILE` or ScenarioConfig.load(FILE).",
        width,
    )
    out.append("")
    model: type[BaseModel] | None = ScenarioConfig
    values: Any = cfg
    done: set[str] = set()

    def unset_before(key: str | None) -> None:
        """Comments for the unset fields of the current table that come before ``key`` (all for None)."""
        if model is None:
            return
        for name, field in model.model_fields.items():
            if name == key:
                return
            if name not in done and getattr(values, name, 0) is None:
                out.extend(_field_comment(field, width))
                out.append(f"# {name}: unset")
                done.add(name)

    for line in body:
        table = _TABLE_LINE.match(line)
        key = _KEY_LINE.match(line)
        if table:
            if out and out[-1] == "":
                out.pop()
            unset_before(None)
            parts = table.group(1).split(".")
            parent = _model_at(parts[:-1])
            field = parent.model_fields.get(parts[-1]) if parent is not None else None
            out.append("")
            if field is not None:
                out.extend(_field_comment(field, width))
            out.append(line)
            model, done = _model_at(parts), set()
            values = cfg
            for p in parts:
                values = getattr(values, p, None)
        elif key and model is not None and key.group(1) in model.model_fields:
            unset_before(key.group(1))
            out.extend(_field_comment(model.model_fields[key.group(1)], width))
            done.add(key.group(1))
            out.append(line)
        else:
            out.append(line)
    unset_before(None)
    return "\n".join(out).rstrip("\n") + "\n"


def _show(value: Any) -> str:
    if value is None:
        return "unset"
    if isinstance(value, str):
        return value
    return json.dumps(value)


def flat_keys_help(*, every: bool = False, width: int = 110) -> str:
    """The text of ``rmfs config --keys``: each flat override name, its dotted path, default and description.

    Args:
        every: Also list every other setting by its dotted path (all of ``rmfs config``).
        width: Wrap the descriptions to this line width.

    Returns:
        A table, one setting per row (descriptions wrapped under their column), and a closing note.
    """
    defaults = ScenarioConfig()

    def default_of(path: str) -> str:
        value: Any = defaults
        for part in path.split("."):
            value = getattr(value, part)
        if isinstance(value, BaseModel):
            return "-"
        if isinstance(value, list) and value and isinstance(value[0], BaseModel):
            return json.dumps([v.model_dump(mode="json") for v in value])
        return _show(value)

    rows = [(name, path) for name, path in FLAT_OVERRIDES.items()]
    rows += [
        (name, name)
        for name, field in ScenarioConfig.model_fields.items()
        if _section_model(field.annotation) is None
    ]
    if every:
        flat_paths = {path for _, path in rows}
        rows += [
            ("", path)
            for path, field in _PATHS.items()
            if path not in flat_paths and "." in path and _section_model(field.annotation) is None
        ]
    lines = [
        "Settings for --set NAME=VALUE, also keyword arguments of RMFSModel and parameters of "
        "mesa.batch_run:",
        "NAME = default, its dotted path in a config file, then what it means and its unit.",
    ]
    for name, path in rows:
        head = f"{name or path} = {default_of(path)}"
        where = path if name and path != name else ""
        lines.append("")
        lines.append(f"{head:<38}  {where}".rstrip())
        wrapped = textwrap.wrap(_PATHS[path].description or "", width - 4, break_on_hyphens=False)
        lines += ["    " + line for line in wrapped]
    lines += [
        "",
        "Values are JSON (numbers, true/false, lists) or plain text.",
        *([] if every else ["Any other setting works by its dotted path: --set energy.move_pct=0.02."]),
        "`rmfs config` prints every setting with its value; `rmfs config --out FILE.toml` writes them with",
        "these descriptions as comments.",
    ]
    return "\n".join(lines)


def parse_value(text: str) -> Any:
    """Parse a ``--set key=value`` value: JSON if it parses (numbers, booleans, lists), else the string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        low = text.lower()
        if low in ("true", "false"):
            return low == "true"
        return text
