"""Transitions of the DQN learners: the named records a decision opens and closes, and their replay batch.

A robot's transition is opened when it decides (:class:`Pending`: the observation of the pair it chose, its
action, the reward it was paid, the time) and closed at its next decision epoch, when its next state is
known (:class:`Transition`). The learner (:class:`~policies.learning.learner.DQNLearner`) keeps the open ones
per robot; this module says how one is closed (:func:`close_transition`: the reward and discount of the
objective), which of the robot's pairs make its next state (:func:`next_candidates`), how ``n`` consecutive
transitions of a robot make one n-step transition (:func:`n_step_transition`, ``training.n_step``), and how a
list of transitions becomes the arrays the replay buffer stores (:func:`stack_transitions`,
:data:`ReplayArrays`).

**Objectives** (``reward.objective``, ``docs/learning.md``). ``"paper"``: ``r`` is the Eq. 7 reward and the
discount ``gamma`` per decision. ``"time"``: a semi-MDP; an accept earns ``-(empty drive + predicted station
wait) / tau`` when it is opened, a refusal ``-dt / tau`` for the ``dt`` seconds until the robot's next
decision, and the discount is ``gamma ** (dt / tau)`` over those seconds
(:func:`rmfs_agents.mdp.semi_mdp_discount`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from policies.learning.networks import ACCEPT, REFUSE
from rmfs_agents.mdp import semi_mdp_discount

__all__ = [
    "Pending",
    "ReplayArrays",
    "Transition",
    "chosen_tasks",
    "close_transition",
    "n_step_transition",
    "next_candidates",
    "stack_transitions",
]


class Pending(NamedTuple):
    """A robot's decision whose next state is not known yet (an open transition).

    Attributes:
        obs: Observation of the pair it chose, ``[obs_dim]`` float32.
        action: 0 refuses, 1 accepts (Eq. 5).
        reward: The reward paid when it was opened (Eq. 7, or an accept's time cost; a refusal's time cost is
            paid when it is closed).
        time_s: Simulated time of the decision.
    """

    obs: np.ndarray
    action: int
    reward: float
    time_s: float


class Transition(NamedTuple):
    """One closed transition ``(s, a, r, s', done, discount)`` of one robot.

    Attributes:
        obs: ``s``, the observation of the pair it chose, ``[obs_dim]``.
        action: ``a``, 0 refuses, 1 accepts.
        reward: ``r`` of the objective.
        next_obs: ``s'``, the observations of the robot's next candidate pairs, ``[K, obs_dim]`` (``K = 0`` at
            the episode's end).
        done: Whether the episode ended (the target is then ``y = r``).
        discount: The factor of the bootstrap term (``gamma``, or ``gamma ** (dt / tau)``).
        next_known: The known part of ``Q(accept)`` of each next candidate ``[K]`` (``training.q_residual``),
            else ``None``.
    """

    obs: np.ndarray
    action: int
    reward: float
    next_obs: np.ndarray
    done: bool
    discount: float
    next_known: np.ndarray | None = None


#: Transitions stacked as the arguments of the replay buffer's ``add``, in order: ``obs [B, obs_dim]``,
#: ``action [B]``, ``reward [B]``, ``next_obs [B, max_next, obs_dim]`` (zero padded), ``next_mask
#: [B, max_next]``, ``done [B]``, ``discount [B]`` and, with ``training.q_residual``, ``next_known
#: [B, max_next]`` (``buffer.add(*arrays)``).
ReplayArrays = tuple[np.ndarray, ...]


def close_transition(
    pending: Pending,
    now_s: float,
    next_obs: np.ndarray,
    done: bool,
    next_known: np.ndarray | None = None,
    *,
    objective: str,
    gamma: float,
    tau_s: float,
) -> Transition:
    """Close ``pending`` at ``now_s``: the transition with the reward and discount of the objective.

    Under the time objective a refusal pays ``-dt / tau`` for the ``dt`` seconds it waited and the discount is
    ``gamma ** (dt / tau)``; under the paper's, the discount is ``gamma`` per decision. An episode's end
    closes every transition with ``dt = 0`` (the target is then ``y = r``).

    Args:
        pending: The open transition.
        now_s: Simulated time of the robot's next decision (or of the decision itself at the episode's end).
        next_obs: Observations of the next candidate pairs, ``[K, obs_dim]``.
        done: Whether the episode ended.
        next_known: Known parts of ``Q(accept)`` of the next candidates (``training.q_residual``).
        objective: ``reward.objective``, ``"paper"`` or ``"time"``.
        gamma: The discount (per decision, or per ``tau_s`` seconds).
        tau_s: ``reward.tau_s``, the unit of time of the time objective.
    """
    obs, action, reward, t0 = pending
    if objective != "time":
        return Transition(obs, action, reward, next_obs, done, gamma, next_known)
    dt = max(0.0, now_s - t0)
    if action == REFUSE:
        reward = -dt / tau_s
    discount = float(semi_mdp_discount(gamma, dt, tau_s))
    return Transition(obs, action, reward, next_obs, done, discount, next_known)


def n_step_transition(chain: list[Transition], residual: bool = False) -> Transition:
    """The n-step transition of ``chain[0]`` over one robot's consecutive transitions ``chain``.

    ``R = r_0 + d_0 r_1 + d_0 d_1 r_2 + ... + (d_0 ... d_{n-2}) r_{n-1}`` and ``D = d_0 ... d_{n-1}``, with
    ``d_j`` the discount of transition ``j`` (``gamma ** (dt_j / tau)`` over the seconds to the robot's next
    decision under the time objective, so ``D`` is ``gamma ** ((t_n - t_0) / tau)``); the state, action and
    next state are those of the first and last transitions, ``done`` the last's (an episode's end cuts the
    chain short: its transitions are the last). The target is then ``y = R + D * max Q_target(s'_n, .)``.

    Args:
        chain: The robot's transitions in order (at most ``training.n_step``; only the last may be done).
        residual: ``training.q_residual``: an accept's stored reward leaves out its own known part
            ``r_0`` (the network learns ``Q(accept) - r_0``; see the learner's ``update``).
    """
    first, last = chain[0], chain[-1]
    rest, disc = 0.0, first.discount
    for t in chain[1:]:
        rest += disc * t.reward
        disc *= t.discount
    reward = rest if residual and first.action == ACCEPT else first.reward + rest
    return Transition(first.obs, first.action, reward, last.next_obs, last.done, disc, last.next_known)


def chosen_tasks(accepts: list[tuple[int, int]]) -> dict[int, int]:
    """Robot row -> the task it chose: the first accept of its row in ``accepts``."""
    chosen: dict[int, int] = {}
    for i, k in accepts:
        chosen.setdefault(int(i), int(k))
    return chosen


def next_candidates(
    candidates: np.ndarray, values: np.ndarray, max_next: int, joint: int | None
) -> np.ndarray:
    """The tasks whose pairs make a robot's next state ``s'``.

    Args:
        candidates: The robot's feasible tasks this epoch (indices, ascending).
        values: What the selection ranks the robot's pairs by, ``[T]``.
        max_next: ``training.max_next``, the most candidates kept.
        joint: The robot's task in the greedy joint action ``a*(s')`` (``training.joint_target``), or
            ``None``.

    Returns:
        ``[joint]`` if given; else all candidates if at most ``max_next``, else the ``max_next`` the
        selection values most.
    """
    if joint is not None:
        return np.array([joint])
    if len(candidates) > max_next:
        return candidates[np.argpartition(-values[candidates], max_next - 1)[:max_next]]
    return candidates


def stack_transitions(
    batch: list[Transition], max_next: int, obs_dim: int, known: bool
) -> ReplayArrays | None:
    """Transitions as the replay buffer's ``add`` arrays (``None`` for none).

    Args:
        batch: The transitions.
        max_next: ``training.max_next``, the width of the padded next-state arrays.
        obs_dim: Observation length.
        known: Whether to stack ``next_known`` too (``training.q_residual``).
    """
    if not batch:
        return None
    n = len(batch)
    next_obs = np.zeros((n, max_next, obs_dim), dtype=np.float32)
    next_mask = np.zeros((n, max_next), dtype=bool)
    next_known = np.zeros((n, max_next), dtype=np.float32) if known else None
    for j, t in enumerate(batch):
        next_obs[j, : len(t.next_obs)] = t.next_obs
        next_mask[j, : len(t.next_obs)] = True
        if next_known is not None and t.next_known is not None:
            next_known[j, : len(t.next_obs)] = t.next_known
    extra = () if next_known is None else (next_known,)
    return (
        np.stack([t.obs for t in batch]).astype(np.float32, copy=False),
        np.array([t.action for t in batch]),
        np.array([t.reward for t in batch]),
        next_obs,
        next_mask,
        np.array([t.done for t in batch]),
        np.array([t.discount for t in batch]),
        *extra,
    )
