"""The MDP view of the allocation problem (paper Section 3.3).

* State of agent i: ``s_i = [f_i, B_i]`` (working state, remaining energy).
* Action: ``a_i in {refuse, accept}`` for an offered task (Eq. 5); the joint action is Eq. 6.
* Reward: Eq. 7, :func:`eq7_reward` (``reward.objective = "paper"``), or the time the decision costs,
  :func:`time_cost_s` (``reward.objective = "time"``, a semi-MDP discounted per second,
  :func:`semi_mdp_discount`; ``docs/learning.md`` writes out both). With order priority
  (``reward.priority_weight > 0``) :func:`priority_eq7_reward` and :func:`priority_time_cost_s` weight them.

A Q-value over ``[f_i, B_i]`` alone cannot tell two tasks apart (every task offered to robot i would
get the same Q), so a learning policy observes a *pair* ``(i, k)``: ``[f_i, B_i]`` extended with
normalised task and pair features (:data:`OBS_FEATURES`). The schema is versioned
(:data:`OBS_SCHEMAS`) and stored in every checkpoint, so a checkpoint cannot silently be used with other
features: version 2 (:data:`OBS_FEATURES_V2`, the shipped checkpoints) and version 3
(:data:`OBS_FEATURES_V3`, a new training's): ``f_i`` replaced by the fleet's busy share, plus battery
against remaining work, the charger backlog, the open work and the congestion near the task, what the
known time cost (:func:`known_accept_q`) does not price.
"""

from __future__ import annotations

import numpy as np

from rmfs_agents.decision import DecisionContext

#: Observation schema version 2: the paper's ``[f_i, B_i]`` and ten task and pair features (the shipped
#: checkpoints of ``rmfs_agents/data/`` observe it).
OBS_FEATURES_V2: tuple[str, ...] = (
    "f_i",  # working state, 1 = free (paper s_i)
    "B_i",  # battery / 100 (paper s_i)
    "to_shelf",  # travel time robot -> shelf / time scale
    "travel",  # whole task time (to shelf, carry, pick, return) / time scale
    "G_k",  # estimated energy of the task / battery energy scale
    "omega_k",  # revenue / max revenue
    "station_queue",  # robots bound for the task's station / 10
    "age",  # task age / time scale
    "holds_shelf",  # 1 if the robot already holds this task's shelf
    "margin",  # (B_i - G_k) / 100: energy left after the task
    "wait",  # predicted wait at the task's station (FCFS forecast) / time scale
    "station_free",  # seconds until the task's station has picked what is assigned to it / time scale
)

#: Observation schema version 3: what the time cost's formula does not know. ``f_i`` (always 1 here) is
#: replaced by the busy share of the fleet, and four features are added (``docs/learning.md``).
OBS_FEATURES_V3: tuple[str, ...] = (
    "busy_share",  # robots not offered this epoch / fleet size (replaces f_i)
    *OBS_FEATURES_V2[1:],
    "battery_vs_work",  # x / (1 + x), x = tasks the battery still holds / open tasks per robot
    "charger_backlog",  # seconds of charge owed per charger bay in service / (10 * time scale)
    "open_work",  # open tasks / fleet size / 10
    "congestion",  # robots within CONGESTION_RADIUS cells of the task's shelf / 10
)

#: The observation schemas this code can build, by version.
OBS_SCHEMAS: dict[int, tuple[str, ...]] = {2: OBS_FEATURES_V2, 3: OBS_FEATURES_V3}
#: The schema a new training observes.
OBS_VERSION = 3
#: Names of the observation features of one (robot, task) pair of the current schema, in order.
OBS_FEATURES: tuple[str, ...] = OBS_SCHEMAS[OBS_VERSION]
#: Manhattan radius (cells) of the ``congestion`` feature (schema 3).
CONGESTION_RADIUS = 3


def eq7_reward(
    revenue: np.ndarray,
    energy: np.ndarray,
    feasible: np.ndarray,
    alpha: float,
    beta: float,
    gain_scale: np.ndarray | float = 1.0,
) -> np.ndarray:
    """Eq. 7: ``r = omega_k * alpha - (G_k / omega_k) * beta`` if accepted, free and ``B_i >= G_k``; else 0.

    Args:
        revenue: omega_k, broadcastable to ``energy``.
        energy: G_k of each pair.
        feasible: Pairs where the robot is free and ``B_i >= G_k``.
        alpha: Normalised gain index.
        beta: Normalised loss index.
        gain_scale: A factor on the gain term only (order priority: see :func:`priority_eq7_reward`);
            1 is Eq. 7 exactly.
    """
    revenue = np.asarray(revenue)
    gain = revenue * gain_scale * alpha  # one row (the revenue's shape): broadcast below
    r = np.divide(
        energy, revenue, out=np.zeros(np.shape(energy), dtype=np.float64), where=revenue > 0
    )  # G_k / omega_k, in place from here on (one robot x task matrix)
    r *= beta
    np.subtract(gain, r, out=r)
    np.copyto(r, 0.0, where=~np.asarray(feasible, dtype=bool))
    return r


def time_cost_s(ctx: DecisionContext) -> np.ndarray:
    """Seconds an accept of ``(i, k)`` costs that the allocation controls, shape (R, T).

    The empty drive to the shelf plus the predicted wait in the station's queue
    (``ctx.to_shelf_s + ctx.wait_s``). The loaded legs and the pick are the task's own and cost the same
    whoever takes it. Under ``objective = "time"`` an accept earns ``-time_cost_s / tau_s`` and a
    refusal ``-dt / tau_s`` for the ``dt`` seconds until the robot's next decision.
    """
    return ctx.to_shelf_s + ctx.wait_s


def semi_mdp_discount(gamma: float, dt_s: np.ndarray | float, tau_s: float) -> np.ndarray:
    """``gamma ** (dt / tau)``: the discount over ``dt`` seconds, ``gamma`` per ``tau`` seconds."""
    return np.power(gamma, np.asarray(dt_s, dtype=np.float64) / tau_s)


def observation(ctx: DecisionContext, version: int = OBS_VERSION) -> np.ndarray:
    """Observations of every (robot, task) pair of an epoch, shape (R, T, len(features)), float32.

    Args:
        ctx: The decision epoch.
        version: The observation schema (:data:`OBS_SCHEMAS`): a checkpoint is acted on with the schema
            it was trained on.

    Raises:
        ValueError: ``version`` is not a schema of :data:`OBS_SCHEMAS`.
    """
    if version not in OBS_SCHEMAS:
        raise ValueError(f"observation schema version {version!r}: this code builds {sorted(OBS_SCHEMAS)}")
    n_r, n_t = ctx.n_robots, ctx.n_tasks
    scale = float(ctx.info.get("time_scale_s", 100.0))
    revenue_max = float(ctx.info.get("revenue_max", max(1.0, float(ctx.task_revenue.max(initial=1.0)))))
    energy_scale = float(ctx.info.get("energy_scale", 1.0))
    obs = np.empty((n_r, n_t, len(OBS_SCHEMAS[version])), dtype=np.float32)
    obs[..., 0] = ctx.robot_free[:, None] if version == 2 else busy_share(ctx)
    obs[..., 1] = ctx.robot_battery[:, None] / 100.0
    obs[..., 2] = ctx.to_shelf_s / scale
    obs[..., 3] = ctx.travel_s / scale
    obs[..., 4] = ctx.energy / energy_scale
    obs[..., 5] = ctx.task_revenue[None, :] / revenue_max
    obs[..., 6] = ctx.station_queue[None, :] / 10.0
    obs[..., 7] = ctx.task_age_s[None, :] / scale
    obs[..., 8] = ctx.robot_shelf[:, None] == ctx.task_shelf[None, :]
    obs[..., 9] = (ctx.robot_battery[:, None] - ctx.energy) / 100.0
    obs[..., 10] = ctx.wait_s / scale
    obs[..., 11] = ctx.station_free_s[ctx.task_station][None, :] / scale
    if version >= 3:
        obs[..., 12] = battery_vs_work(ctx)[:, None]
        obs[..., 13] = charger_backlog_s(ctx) / (10.0 * scale)
        obs[..., 14] = ctx.open_tasks_per_robot / 10.0
        obs[..., 15] = robots_near_task(ctx)[None, :] / 10.0
    return obs


def busy_share(ctx: DecisionContext) -> float:
    """The share of the fleet not offered in this epoch (busy, charging, broken down), in [0, 1].

    It replaces the paper's ``f_i``, which is always 1 in a decision epoch (only free robots are offered).
    A hand-made context without a fleet size counts the offered robots as the fleet (share 0).
    """
    fleet = max(1, ctx.fleet_size or ctx.n_robots)
    return max(0.0, 1.0 - ctx.n_robots / fleet)


def battery_vs_work(ctx: DecisionContext) -> np.ndarray:
    """Battery against remaining work, ``x / (1 + x)`` per robot, shape (R,), in [0, 1].

    ``x = ctx.tasks_on_battery / ctx.open_tasks_per_robot``: below 1/2 the robot's battery holds fewer
    tasks than its share of the open work, so it will have to charge before the cycle ends.
    """
    x = ctx.tasks_on_battery / max(ctx.open_tasks_per_robot, 1e-9)
    return np.where(np.isfinite(x), x / (1.0 + x), 1.0)


def charger_backlog_s(ctx: DecisionContext) -> float:
    """Seconds of charge still owed per charger bay in service: how long the bays stay busy, on average.

    Read from ``ctx.info["charger_free_s"]`` (per bay in service, the seconds until it is free: the charge
    owed to the robots charging, called or queued there, written by the picking agent); 0 when the context
    carries none (a hand-made context). The mean and not the first free bay: on the paper scenario one of
    the two bays is free at almost every decision epoch, while the other's backlog varies from 0 to 800 s.
    """
    free = np.asarray(ctx.info.get("charger_free_s", ()), dtype=np.float64)
    return float(free.mean()) if free.size else 0.0


def robots_near_task(ctx: DecisionContext, radius_cells: int = CONGESTION_RADIUS) -> np.ndarray:
    """Robots of the whole fleet within ``radius_cells`` (Manhattan) of each task's shelf, shape (T,).

    Congestion near the task: robots there slow the drive to the shelf and its way out. Counts every robot
    (free, busy, charging) at its cell ``ctx.info["fleet_pos"]`` (x, y), written by the picking agent; 0
    everywhere when the context carries no positions (a hand-made context).
    """
    pos = ctx.info.get("fleet_pos")
    if pos is None or ctx.task_pos is None or len(pos) == 0:
        return np.zeros(ctx.n_tasks)
    d = np.abs(ctx.task_pos[:, None, :] - np.asarray(pos)[None, :, :]).sum(axis=2)
    return (d <= radius_cells).sum(axis=1).astype(np.float64)


def observation_schema(version: int = OBS_VERSION) -> dict:
    """What a checkpoint records about the observation, to refuse an incompatible one."""
    return {"version": version, "features": list(OBS_SCHEMAS[version])}


def priority_eq7_reward(
    revenue: np.ndarray,
    energy: np.ndarray,
    feasible: np.ndarray,
    alpha: float,
    beta: float,
    priority: np.ndarray,
    weight: float,
) -> np.ndarray:
    """Eq. 7 with order priority: ``r = omega_k * w_k ** lambda * alpha - (G_k / omega_k) * beta``.

    ``w_k`` is the task's priority weight (``DecisionContext.task_priority``) and ``lambda`` is
    ``reward.priority_weight``; the energy term keeps the plain ``omega_k``. ``lambda = 0`` is
    :func:`eq7_reward` exactly (the same array, bit for bit). ``docs/learning.md`` writes it out.

    Args:
        revenue: omega_k, broadcastable to ``energy``.
        energy: G_k of each pair.
        feasible: Pairs where the robot is free and ``B_i >= G_k``.
        alpha: Normalised gain index.
        beta: Normalised loss index.
        priority: w_k (> 0), broadcastable to ``energy``.
        weight: lambda >= 0.
    """
    if not weight:
        return eq7_reward(revenue, energy, feasible, alpha, beta)
    return eq7_reward(revenue, energy, feasible, alpha, beta, gain_scale=np.power(priority, weight))


def predicted_lateness_s(ctx: DecisionContext) -> np.ndarray:
    """Seconds by which task k's pick would end after its due time if robot i took it now, shape (R, T).

    The pick would end at ``time_s + to_station_s + wait_s + task_pick_s`` (traffic-free); the lateness is
    that minus ``task_due_s``, at least zero, and zero for a task without a due time (``inf``).
    """
    due = ctx.task_due_s
    if not np.isfinite(due).any():
        return np.zeros((ctx.n_robots, ctx.n_tasks))
    end = ctx.time_s + ctx.to_station_s + ctx.wait_s + ctx.task_pick_s[None, :]
    return np.maximum(0.0, end - due[None, :])  # due = inf: end - inf = -inf, so 0


def priority_time_cost_s(ctx: DecisionContext, weight: float, energy_weight: float = 0.0) -> np.ndarray:
    """:func:`time_cost_s` plus a priority-weighted lateness penalty and an energy price, (R, T), in seconds.

    ``cost = to_shelf_s + wait_s + lambda * w_k * predicted_lateness_s + mu * energy_price_s`` with
    ``lambda`` the ``reward.priority_weight``, ``w_k`` the task's priority, ``mu`` the
    ``reward.energy_weight`` and :func:`energy_price_s`; ``lambda = mu = 0`` is :func:`time_cost_s` exactly.
    An accept under ``objective = "time"`` would earn ``-cost / tau_s`` (``docs/learning.md``).
    """
    cost = time_cost_s(ctx)
    if weight:
        cost = cost + weight * ctx.task_priority[None, :] * predicted_lateness_s(ctx)
    if energy_weight:
        cost = cost + energy_weight * energy_price_s(ctx)
    return cost


def known_accept_q(
    ctx: DecisionContext,
    tau_s: float,
    priority_weight: float = 0.0,
    energy_weight: float = 0.0,
    cost: np.ndarray | None = None,
) -> np.ndarray:
    """The known part of ``Q(accept)`` (``training.q_residual``): an accept's reward, ``(R, T)`` float32.

    Under the time objective an accept earns ``-cost / tau_s`` at once (:func:`priority_time_cost_s`; pass
    ``cost`` where it is already computed). The residual learner adds the network's value of what follows;
    the ``formula`` control (``policies/learning/formula.py``) selects on this part alone.
    """
    if cost is None:
        cost = priority_time_cost_s(ctx, priority_weight, energy_weight)
    return (-cost / tau_s).astype(np.float32)


def energy_price_s(ctx: DecisionContext, energy: np.ndarray | None = None) -> np.ndarray:
    """What the energy ``G_k`` of an accept costs the energy-neutral makespan, in robot-seconds.

    Every % of battery a cycle uses must be charged back before the next cycle starts as this one did: at
    best all chargers at once, ``1 / (charge_pct_per_s * chargers)`` seconds of energy-neutral makespan
    per %, i.e. ``robots / (charge_pct_per_s * chargers)`` robot-seconds (the unit of the time cost).

    Args:
        ctx: The epoch.
        energy: The energies to price (e.g. at candidate pairs only); default ``ctx.energy``, (R, T).
    """
    energy = ctx.energy if energy is None else energy
    return energy * float(ctx.info.get("payback_robot_s_per_pct", 0.0))
