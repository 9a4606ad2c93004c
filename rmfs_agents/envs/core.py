"""What both environments share: the paused model, the top-k candidates, the answer and the rewards.

The environments drive the one :class:`~rmfs_agents.model.RMFSModel` (no second simulator): its policy is
an :class:`ExternalPolicy`, so every tick with a decision epoch (free robots, open tasks, at least one
feasible pair) pauses after the scheduling layer with the context in ``model.picking.pending``;
:meth:`EpochDriver.answer` hands the model a :class:`~rmfs_agents.decision.Decision` built from the
agents' choices (``model.resume``: Eq. 2-4 enforced, conflicts counted, the execution layer run) and
steps the model to the next epoch.

Robot ``R{row}`` (its registry row, as in every face of the project) owns row ``row`` of every array.
Its ``k`` candidates are its feasible tasks with the smallest :func:`~rmfs_agents.mdp.time_cost_s` (empty
drive plus predicted station wait; ties by whole task time, then task order); choice ``0`` refuses, choice
``j`` accepts candidate ``j - 1``. Two robots that accept one task are a conflict: the scheduler gives it
to the robot it costs least (``Decision.scores = -time_cost_s``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rmfs_agents.config import ScenarioConfig, build_config
from rmfs_agents.decision import Decision, DecisionContext, DecisionRecord
from rmfs_agents.mdp import OBS_FEATURES, observation, semi_mdp_discount, time_cost_s
from rmfs_agents.model import RMFSModel

#: Number of features of one (robot, candidate) pair: the project's pair observation.
N_FEATURES = len(OBS_FEATURES)
#: Bounds of the features in the observation spaces (finite, as the checkers ask): every feature is a
#: non-negative ratio except the energy margin ``(B_i - G_k) / 100``, which Eq. 4 keeps above -1.
OBS_LOW, OBS_HIGH = -10.0, 1e6


class ExternalPolicy:
    """The model's policy while an environment drives it: the model pauses instead of calling it."""

    name = "external"
    external = True

    def decide(self, ctx: DecisionContext) -> Decision:
        """Never called (the picking agent leaves the context pending for the environment)."""
        raise RuntimeError("ExternalPolicy.decide: the decision comes from the environment (model.resume)")


def scenario_config(
    config: ScenarioConfig | dict | str | Path | None, overrides: dict[str, Any]
) -> ScenarioConfig:
    """The validated scenario of an environment: a config, a dict, a file or ``None``, plus overrides.

    Raises:
        ConfigError: A setting is invalid (the message names it and its value).
    """
    if isinstance(config, str | Path):
        return ScenarioConfig.load(config, **overrides)
    return build_config(config, **overrides)


def check_k(k: Any) -> int:
    """``k``, the candidates per robot, as an int >= 1.

    Raises:
        ValueError: ``k`` is not a whole number >= 1.
    """
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
        raise ValueError(f"k = {k!r}: expected a whole number >= 1 (candidate tasks offered to each robot)")
    return int(k)


@dataclass
class Epoch:
    """One decision epoch seen through the environments.

    Attributes:
        ctx: The model's decision context.
        candidates: Column in ``ctx`` of each robot's candidate ``j`` (-1: none), shape (N, k).
        obs: The pair features of each (robot, candidate), zero where there is none, shape (N, k, F).
        mask: Allowed choices per robot (``[:, 0]`` refuse, always allowed), shape (N, k + 1).
        cost_s: :func:`~rmfs_agents.mdp.time_cost_s` of every pair of ``ctx``, shape (R, T).
    """

    ctx: DecisionContext
    candidates: np.ndarray
    obs: np.ndarray
    mask: np.ndarray
    cost_s: np.ndarray


def encode(ctx: DecisionContext, n_robots: int, k: int) -> Epoch:
    """The top-``k`` candidates of every robot of the epoch, their features and the action mask."""
    pairs = observation(ctx)
    cost = time_cost_s(ctx)
    cand = np.full((n_robots, k), -1, dtype=np.int64)
    obs = np.zeros((n_robots, k, N_FEATURES), dtype=np.float32)
    mask = np.zeros((n_robots, k + 1), dtype=bool)
    mask[:, 0] = True
    for i, row in enumerate(ctx.robot_rows):
        feas = np.flatnonzero(ctx.feasible[i])
        best = feas[np.lexsort((feas, ctx.travel_s[i, feas], cost[i, feas]))][:k]
        cand[row, : len(best)] = best
        obs[row, : len(best)] = pairs[i, best]
        mask[row, 1 : 1 + len(best)] = True
    return Epoch(ctx, cand, obs, mask, cost)


def decision_from_choices(epoch: Epoch, choices: np.ndarray) -> tuple[Decision, int]:
    """The :class:`Decision` of per-robot choices (0 refuse, j accept candidate j - 1).

    Also returns the count of choices that were not allowed (a masked candidate, or a choice other than
    0 for a robot outside the epoch); those are refusals.
    """
    ctx = epoch.ctx
    choices = np.asarray(choices, dtype=np.int64)
    in_epoch = np.zeros(len(choices), dtype=bool)
    in_epoch[ctx.robot_rows] = True
    invalid = int(np.count_nonzero(choices[~in_epoch]))
    accepts = []
    for i, row in enumerate(ctx.robot_rows):
        c = int(choices[row])
        if c == 0:
            continue
        if not 0 < c < epoch.mask.shape[1] or not epoch.mask[row, c]:
            invalid += 1
            continue
        accepts.append((i, int(epoch.candidates[row, c - 1])))
    return Decision(accepts, scores=-epoch.cost_s, info={"source": "env"}), invalid


class EpochDriver:
    """Runs one model per episode and stops it at each decision epoch.

    Args:
        config: A :class:`ScenarioConfig`, a dict, a TOML/YAML/JSON path or ``None`` (the paper).
        k: Candidate tasks offered to each robot per epoch.
        max_epochs: Truncate an episode after this many epochs (``None``: only the model's own end).
        **overrides: Flat or dotted config overrides (``n_robots=4``, ``objective="paper"``).

    Raises:
        ValueError: ``k`` or ``max_epochs`` is not a whole number >= 1, or a setting is invalid.
    """

    def __init__(
        self,
        config: ScenarioConfig | dict | str | Path | None = None,
        *,
        k: int = 4,
        max_epochs: int | None = None,
        **overrides: Any,
    ) -> None:
        self.k = check_k(k)
        if max_epochs is not None and (
            isinstance(max_epochs, bool) or not isinstance(max_epochs, int | np.integer) or max_epochs < 1
        ):
            raise ValueError(f"max_epochs = {max_epochs!r}: expected a whole number >= 1 or None")
        self.max_epochs = max_epochs
        self.config = scenario_config(config, overrides)
        self.n_robots = self.config.fleet.n_robots
        self.objective = self.config.reward.objective
        self.tau_s = float(self.config.reward.tau_s)
        self.gamma = float(self.config.training.gamma)
        self._next_seed = self.config.seed
        self.model: RMFSModel | None = None
        self.epoch: Epoch | None = None
        self.epochs = 0
        self.episode_seed = self.config.seed

    def reset(self, seed: int | None = None) -> Epoch:
        """A new episode: seed ``seed``, else the config's seed for the first episode and one more each next.

        Raises:
            RuntimeError: The scenario has no decision epoch at all.
        """
        if seed is not None:
            self._next_seed = int(seed)
        self.episode_seed = self._next_seed
        self._next_seed += 1
        self.close()
        self.model = RMFSModel(self.config, policy=ExternalPolicy(), seed=self.episode_seed)
        self.epochs = 0
        ctx = self._advance()
        if ctx is None:
            raise RuntimeError(f"seed {self.episode_seed}: the cycle ended without a single decision epoch")
        self.epoch = encode(ctx, self.n_robots, self.k)
        return self.epoch

    def _advance(self) -> DecisionContext | None:
        model = self.model
        while model.running:
            model.step()
            if model.picking.pending is not None:
                return model.picking.pending
        return None

    def answer(self, choices: np.ndarray) -> tuple[np.ndarray, DecisionRecord, dict[str, Any]]:
        """Execute the choices of the current epoch and run the model to the next one.

        Returns:
            The reward of every robot (shape (N,), see :meth:`rewards`), the scheduler's record of the
            epoch, and an info dict: ``conflicts``, ``infeasible``, ``invalid``, ``dt_s`` (seconds to the
            next epoch or to the end), ``discount`` (``gamma ** (dt / tau)`` under the time objective,
            ``gamma`` under the paper's), ``terminated``, ``truncated``.
        """
        epoch = self.epoch
        if epoch is None:
            raise RuntimeError("answer: the episode is over (or not started); call reset()")
        decision, invalid = decision_from_choices(epoch, choices)
        record = self.model.resume(decision)
        self.epochs += 1
        nxt = self._advance()
        now = nxt.time_s if nxt is not None else self.model.time_s
        dt = max(0.0, now - epoch.ctx.time_s)
        rewards = self.rewards(epoch, record, dt)
        terminated = nxt is None and self.model.cycle_complete
        truncated = not terminated and (
            nxt is None or (self.max_epochs is not None and self.epochs >= self.max_epochs)
        )
        self.epoch = None if terminated or truncated else encode(nxt, self.n_robots, self.k)
        if self.objective == "time":
            discount = float(semi_mdp_discount(self.gamma, dt, self.tau_s))
        else:
            discount = self.gamma
        info = {
            "conflicts": record.conflicts,
            "infeasible": record.infeasible,
            "invalid": invalid,
            "dt_s": dt,
            "discount": discount,
            "terminated": terminated,
            "truncated": truncated,
        }
        return rewards, record, info

    def rewards(self, epoch: Epoch, record: DecisionRecord, dt_s: float) -> np.ndarray:
        """Each robot's reward for an epoch under ``reward.objective``, shape (N,).

        ``"paper"``: the Eq. 7 reward the scheduler paid for the robot's executed assignment
        (``record.rewards``; 0 for a refusal or an accept lost to a conflict). ``"time"``: an assigned
        robot earns ``-time_cost_s / tau_s`` of its pair; a robot that was offered a task and got none
        earns ``-dt_s / tau_s`` for the seconds until the next epoch. Robots outside the epoch earn 0.
        """
        ctx = epoch.ctx
        out = np.zeros(self.n_robots)
        if self.objective == "paper":
            out[ctx.robot_rows] = record.rewards.sum(axis=1)
            return out
        offered = ctx.feasible.any(axis=1)
        out[ctx.robot_rows[offered]] = -dt_s / self.tau_s
        for i, k in record.assigned:
            out[ctx.robot_rows[i]] = -float(epoch.cost_s[i, k]) / self.tau_s
        return out

    def summary(self) -> dict[str, Any]:
        """The KPIs of the current (or last) episode's model (``makespan_s``, ``conflicts``, ...)."""
        if self.model is None:
            raise RuntimeError("summary: no episode yet; call reset()")
        return self.model.summary()

    def close(self) -> None:
        """Release the current model."""
        if self.model is not None:
            self.model.close()
            self.model = None
        self.epoch = None
