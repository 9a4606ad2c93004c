"""The MDP view of the allocation problem (paper Section 3.3).

* State of agent i: ``s_i = [f_i, B_i]`` (working state, remaining energy).
* Action: ``a_i in {refuse, accept}`` for an offered task (Eq. 5); the joint action is Eq. 6.
* Reward: Eq. 7, :func:`eq7_reward` (``reward.objective = "paper"``), or the time the decision costs,
  :func:`time_cost_s` (``reward.objective = "time"``, a semi-MDP discounted per second,
  :func:`semi_mdp_discount`; ``docs/learning.md`` writes out both). With order priority
  (``reward.priority_weight > 0``) :func:`priority_eq7_reward` and :func:`priority_time_cost_s` weight them.

A Q-value over ``[f_i, B_i]`` alone cannot tell two tasks apart (every task offered to robot i would
get the same Q), so a learning policy observes a *pair* ``(i, k)``: ``[f_i, B_i]`` extended with
normalised task and pair features (:data:`OBS_FEATURES`). The schema is versioned and stored in every
checkpoint, so a checkpoint cannot silently be used with other features.
"""

from __future__ import annotations

import numpy as np

from rmfs_agents.decision import DecisionContext

#: Names of the observation features of one (robot, task) pair, in order.
OBS_FEATURES: tuple[str, ...] = (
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
OBS_VERSION = 2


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


def observation(ctx: DecisionContext) -> np.ndarray:
    """Observations of every (robot, task) pair of an epoch, shape (R, T, len(OBS_FEATURES)), float32."""
    n_r, n_t = ctx.n_robots, ctx.n_tasks
    scale = float(ctx.info.get("time_scale_s", 100.0))
    revenue_max = float(ctx.info.get("revenue_max", max(1.0, float(ctx.task_revenue.max(initial=1.0)))))
    energy_scale = float(ctx.info.get("energy_scale", 1.0))
    obs = np.empty((n_r, n_t, len(OBS_FEATURES)), dtype=np.float32)
    obs[..., 0] = ctx.robot_free[:, None]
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
    return obs


def observation_schema() -> dict:
    """What a checkpoint records about the observation, to refuse an incompatible one."""
    return {"version": OBS_VERSION, "features": list(OBS_FEATURES)}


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
