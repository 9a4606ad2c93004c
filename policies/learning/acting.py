"""How the DQN policies act: one shared Q network over the (robot, task) pairs and the selection on it.

:class:`QPolicy` is the acting side of DQN and the improved DQN: it builds the online
:class:`~policies.learning.networks.QNetwork` (from a checkpoint, the shipped pretrained file or a seeded
initialisation) and turns its Q-values into a joint accept/refuse action. It holds no target network,
optimizer or replay buffer; the learner (:class:`policies.learning.learner.DQNLearner`) adds them when it is
built to learn.

**Acting.** One forward pass of the shared network over every (robot, task) observation of the decision
epoch (:func:`rmfs_agents.mdp.observation`) gives ``Q(refuse)`` and ``Q(accept)``; the advantage
``A = Q(accept) - Q(refuse)`` is what both selections work on: independent argmax per robot (Eq. 8, the
DQN) or the shared utilitarian assignment (Eq. 10-12, the improved DQN). Exploration follows the greedy
probability ``p`` (the probability of the greedy action, 0.7 rising by 1e-5 per decision epoch to 0.9995;
``training.greedy_prob_*``): each robot explores with probability ``1 - p``. An exploring DQN robot picks
uniformly among "refuse" and its feasible tasks; an exploring improved-DQN robot has its row of ``A``
replaced by noise, and the assignment is still solved, so exploration never breaks Eq. 2-4.

**Warm start** (beyond the paper, off by default): for the first ``training.warm_start_episodes`` training
episodes the policy acts like ``queue_aware`` (:mod:`policies.queue_aware`) and the learner learns from those
demonstrations off-policy, as from its own actions (``Decision.info["demonstrated"]``).

**Work-conserving selection** (beyond the paper, ``training.work_conserving``, ``docs/learning.md``): a
robot never refuses a feasible task it can get; both selections rank pairs by ``Q(accept)`` through
:func:`~policies.learning.selection.work_conserving_scores`. It removes the one-second refusal self-loop
along which the time objective's learners drift to refusing.

**Idle guard.** Eq. 7 pays nothing for finishing the cycle, so a converged greedy policy refuses a task
with negative reward forever and the cycle never completes. A robot that refused all its feasible tasks for
``idle_patience`` consecutive epochs therefore accepts its best untaken task (recorded in
``Decision.info["forced"]``); set ``idle_patience=0`` to disable.
"""

from __future__ import annotations

import functools
import importlib.resources
import logging
from pathlib import Path
from typing import Any

import numpy as np
import torch

from policies.base import BasePolicy
from policies.learning.checkpoint import (
    CheckpointError,
    check_checkpoint,
    check_sizes,
    generator_from_state,
    load_checkpoint,
    training_config_problems,
)
from policies.learning.networks import QNetwork, limit_blas_threads
from policies.learning.selection import independent_argmax, utilitarian_assignment, work_conserving_scores
from policies.pruned import PAIR_FEATURES, sparse_decision, sparse_pairs
from policies.queue_aware import QueueAwarePolicy
from rmfs_agents.config import ConfigError, TrainingConfig, whole_number
from rmfs_agents.decision import Decision, DecisionContext
from rmfs_agents.fleet import ScenarioView
from rmfs_agents.mdp import OBS_SCHEMAS, known_accept_q, observation

__all__ = ["PRETRAINED_DIR", "QPolicy"]

log = logging.getLogger(__name__)

#: The warm start's demonstrator (``training.warm_start_episodes``): the ``queue_aware`` matching.
_DEMONSTRATOR = QueueAwarePolicy()

#: Where the shipped pretrained checkpoints live: the package data of ``rmfs_agents`` (``data/``), found
#: through :mod:`importlib.resources` so that an installed wheel finds them too.
PRETRAINED_DIR = importlib.resources.files("rmfs_agents") / "data"

_REWARD_KEYS = ("alpha", "beta", "priority_weight", "energy_weight")  # Q-values are in units of the reward


@functools.cache  # once per process (and thread count)
def _limit_acting_threads(n: int) -> None:
    """Let numpy's OpenBLAS use ``training.torch_threads`` threads (1 by default), once per process.

    Acting multiplies a few dozen observations by small matrices (:meth:`QNetwork.numpy_q_values`): a
    threaded OpenBLAS gains nothing there, and two such processes on two cores (``--jobs 2``) made the
    decision time 3-20 times longer and erratic (0.3-2.3 ms per epoch instead of 0.12;
    ``docs/benchmarks.md``, "Decision time"). Training limits it the same way.
    """
    limit_blas_threads(n)


def _training_config(training: Any) -> TrainingConfig:
    """``training`` (a config, a dict or ``None``) as a validated :class:`TrainingConfig`."""
    from pydantic import ValidationError

    if isinstance(training, TrainingConfig):
        return training
    if training is not None and not isinstance(training, dict):
        raise ConfigError(f"training = {training!r}: expected a TrainingConfig, a dict or None")
    try:
        return TrainingConfig.model_validate(training or {})
    except ValidationError as exc:
        raise ConfigError(f"invalid training config: {training_config_problems(exc)}.") from None


class QPolicy(BasePolicy):
    """A policy acting on a shared Q network: DQN, improved DQN and their ablations, acting only.

    Args:
        checkpoint: A checkpoint file (from ``DQNLearner.save`` or ``rmfs train``) to load; the policy then
            acts greedily unless ``learning`` is True. ``None``: the class's pretrained checkpoint if there is
            one and ``learning`` is False, else a freshly initialised network.
        learning: Training mode: explore (and, in the learner, build transitions and train).
        training: Hyperparameters (default: ``TrainingConfig()``, the paper's Table 1); ignored when a
            checkpoint is loaded (its own are used).
        utilitarian: Override the ``training.utilitarian`` switch.
        prioritized: Override the ``training.prioritized`` switch.
        seed: Seed of network initialisation, exploration and replay sampling.
        idle_patience: Epochs of refusing everything after which a robot must accept (0: never).
        scenario: The scenario dict the policy is trained on, recorded in checkpoints.

    Attributes:
        steps: Decision epochs seen in training mode (drives the greedy probability).
        updates: Gradient steps taken (by the learner, or as loaded from a checkpoint).
        episodes: Episodes ended in training mode.
    """

    name = "q_policy"
    #: Forced switch values of a subclass (``None``: taken from the training config).
    default_switches: dict[str, bool] = {}
    #: Pretrained checkpoint file name in :data:`PRETRAINED_DIR`.
    pretrained_file: str | None = None

    #: Greedy acting on an epoch of at least ``sparse_min_pairs`` pairs with at most ``sparse_max_share``
    #: of them feasible (``max_candidates_per_robot`` set) computes Q of the feasible pairs only and solves
    #: the sparse matching (:mod:`policies.pruned`); smaller or denser epochs act as before.
    sparse_min_pairs = 100_000
    sparse_max_share = 0.1

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        *,
        learning: bool = False,
        training: TrainingConfig | dict[str, Any] | None = None,
        utilitarian: bool | None = None,
        prioritized: bool | None = None,
        seed: int = 0,
        idle_patience: int = 30,
        scenario: dict[str, Any] | None = None,
    ) -> None:
        state = None
        seed = whole_number(seed, "seed")
        idle_patience = whole_number(idle_patience, "idle_patience")
        if scenario is not None and not isinstance(scenario, dict):
            raise ConfigError(f"scenario = {scenario!r}: expected a dict or None")
        if checkpoint is None and not learning and self.pretrained_file:
            pretrained = PRETRAINED_DIR / self.pretrained_file
            if pretrained.is_file():
                checkpoint = pretrained
        if checkpoint is not None:
            state = load_checkpoint(checkpoint)
            source = f"checkpoint {str(checkpoint)!r}"
            training = state["training"]
            if (
                isinstance(training, dict)
                and training.get("device") == "cuda"
                and not torch.cuda.is_available()
            ):
                training = {**training, "device": "cpu"}  # trained on a GPU, run here on the CPU
            utilitarian = state["utilitarian"] if utilitarian is None else utilitarian
            prioritized = state["prioritized"] if prioritized is None else prioritized
            scenario = state.get("scenario")
            idle_patience = int(state.get("idle_patience", idle_patience))
        elif not learning and type(self).pretrained_file:
            log.warning(
                "%s: no checkpoint and no pretrained file; acting with an untrained network", self.name
            )
        cfg = _training_config(training)
        switches = {"utilitarian": cfg.utilitarian, "prioritized": cfg.prioritized, **self.default_switches}
        if utilitarian is not None:
            switches["utilitarian"] = bool(utilitarian)
        if prioritized is not None:
            switches["prioritized"] = bool(prioritized)
        if state is not None:  # a checkpoint observes the schema it was trained on
            switches["obs_version"] = int(state["observation_schema"]["version"])
        self.training = cfg.model_copy(update=switches)
        self.utilitarian = self.training.utilitarian
        self.prioritized = self.training.prioritized
        self.learning = bool(learning)
        self.idle_patience = int(idle_patience)
        self.scenario = scenario
        self.seed = int(seed)
        self.checkpoint_path = None if checkpoint is None else str(checkpoint)
        #: The observation schema: a checkpoint's own (``rmfs_agents/data/``'s are version 2), else
        #: ``training.obs_version`` (:data:`~rmfs_agents.mdp.OBS_VERSION` by default).
        self.obs_version = self.training.obs_version
        self.obs_features = OBS_SCHEMAS[self.obs_version]
        self.obs_dim = len(self.obs_features)
        try:
            check_sizes(self.training, self.obs_dim, self.prioritized)
        except ConfigError as exc:
            if state is None:
                raise
            raise CheckpointError(f"{source}: {exc}") from None
        self.rng = np.random.default_rng(seed)
        self.device = torch.device(self.training.device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise ConfigError(
                "training.device = 'cuda': torch sees no CUDA GPU here (torch.cuda.is_available() is "
                "False); use training.device = 'cpu'"
            )
        with torch.random.fork_rng():  # seeded init without touching the global torch stream
            torch.manual_seed(seed)
            self.online = QNetwork(self.obs_dim, cfg.hidden)
        self.online.to(self.device)
        _limit_acting_threads(self.training.torch_threads)
        self.steps = 0
        self.updates = 0
        self.episodes = 0
        self.priority_weight = 0.0
        self.energy_weight = 0.0
        self.objective = "paper"  # set from the scenario in reset()
        self.tau_s = 100.0
        self._idle: dict[int, int] = {}  # robot id -> consecutive epochs refusing everything
        self._cache: tuple[DecisionContext, np.ndarray, np.ndarray] | None = None  # (ctx, obs, sel values)
        self._init_learning()
        if state is not None:
            self.load_state_dict(state, source)

    def _init_learning(self) -> None:
        """Build what learning needs before a checkpoint is loaded (nothing here; see the learner)."""

    # ------------------------------------------------------------------------------ Q-values
    @property
    def greedy_prob(self) -> float:
        """Probability of the greedy action, rising linearly per decision epoch (``greedy_prob_*``)."""
        t = self.training
        return min(t.greedy_prob_end, t.greedy_prob_start + t.greedy_prob_increment * self.steps)

    def q_matrices(self, ctx: DecisionContext) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Observations ``(R, T, D)`` and ``Q(refuse)``, ``Q(accept)`` ``(R, T)`` in one forward pass.

        With ``training.q_residual`` ``Q(accept)`` includes its known part (:meth:`known_q`).
        """
        obs = observation(ctx, self.obs_version)
        q = self._q_values(obs.reshape(-1, self.obs_dim)).reshape(ctx.n_robots, ctx.n_tasks, 2)
        if self.training.q_residual:
            return obs, q[..., 0], q[..., 1] + self.known_q(ctx)
        return obs, q[..., 0], q[..., 1]

    def known_q(self, ctx: DecisionContext, cost: np.ndarray | None = None) -> np.ndarray:
        """The known part of ``Q(accept)`` (``training.q_residual``): the accept's reward, ``(R, T)`` float32.

        Under the time objective an accept earns ``-cost / tau_s`` at once (:func:`priority_time_cost_s`;
        pass ``cost`` where it is already computed); the network adds the discounted value of what follows.
        """
        return known_accept_q(ctx, self.tau_s, self.priority_weight, self.energy_weight, cost)

    def selection_values(self, q_refuse: np.ndarray, q_accept: np.ndarray) -> np.ndarray:
        """What the selection ranks pairs by (float64): ``Q(accept)`` if work-conserving, else ``A``."""
        if self.training.work_conserving:
            return np.asarray(q_accept, dtype=np.float64)
        return (q_accept - q_refuse).astype(np.float64)

    def _q_values(self, flat: np.ndarray) -> np.ndarray:
        """Q (refuse, accept) of a flat ``(P, D)`` batch of observations, shape (P, 2)."""
        if self.training.inference == "numpy":
            return self.online.numpy_q_values(flat)
        return self.online.q_values(flat)

    # ------------------------------------------------------------------------------ acting
    def act(self, ctx: DecisionContext, explore: bool = False) -> Decision:
        """Choose the joint accept/refuse action of an epoch.

        Args:
            ctx: The decision epoch.
            explore: Explore with probability ``1 - greedy_prob`` per robot (training); False is greedy
                inference.

        Returns:
            The decision; ``scores`` is the advantage matrix, ``info`` holds ``q_accept``, ``q_refuse``,
            ``advantage``, ``assignment``, ``explored`` and ``forced`` robot rows, ``greedy_prob``.
        """
        greedy = not (explore or self.learning)
        sparse = None  # the sparse route builds the pair features of schema version 2 only
        if greedy and self.obs_features == PAIR_FEATURES:
            sparse = sparse_pairs(ctx, self.sparse_min_pairs, self.sparse_max_share)
        obs = None  # the sparse route (greedy, large pruned epoch) needs no dense observations
        wc = self.training.work_conserving
        if sparse is not None:
            known = self.known_q(ctx)[sparse] if self.training.q_residual else None
            q_refuse, q_accept, adv, accepts = sparse_decision(
                self._q_values, ctx, *sparse, self.utilitarian, work_conserving=wc, accept_known=known
            )
            sel = q_accept if wc else adv
        else:
            obs, q_refuse, q_accept = self.q_matrices(ctx)
            adv = (q_accept - q_refuse).astype(np.float64)
            sel = self.selection_values(q_refuse, q_accept)
        feas = ctx.feasible
        explored = np.zeros(ctx.n_robots, dtype=bool)
        if explore:
            explored = self.rng.random(ctx.n_robots) >= self.greedy_prob
        if sparse is not None:
            pass
        elif explore and self.episodes < self.training.warm_start_episodes:  # demonstrations: queue_aware
            accepts = _DEMONSTRATOR.decide(ctx).accepts
            explored[:] = False
        elif self.utilitarian:
            noisy = sel
            if explored.any():  # exploration stays feasible: perturb A, still solve Eq. 12
                scale = float(np.abs(sel[feas]).max(initial=0.0)) + 1e-6
                noisy = sel.copy()
                noisy[explored] = self.rng.uniform(-scale, scale, size=(int(explored.sum()), ctx.n_tasks))
            accepts = utilitarian_assignment(work_conserving_scores(noisy, feas) if wc else noisy, feas)
        else:
            if wc:  # each robot its best feasible task
                accepts = independent_argmax(work_conserving_scores(sel, feas), np.zeros(sel.shape), feas)
            else:
                accepts = independent_argmax(q_accept, q_refuse, feas)
            accepts = [p for p in accepts if not explored[p[0]]]
            for i in np.flatnonzero(explored):  # uniform over {refuse (unless work-conserving), each task}
                options = np.flatnonzero(feas[i])
                if wc and len(options) == 0:
                    continue
                choice = int(self.rng.integers(len(options) + (0 if wc else 1)))
                if choice < len(options):
                    accepts.append((int(i), int(options[choice])))
            accepts.sort()
        forced = self._idle_guard(ctx, sel, accepts)
        self._cache = None if obs is None else (ctx, obs, sel)
        return Decision(
            accepts=accepts,
            scores=adv,
            info={
                "q_accept": q_accept,
                "q_refuse": q_refuse,
                "advantage": adv,
                "assignment": list(accepts),
                "explored": np.flatnonzero(explored).tolist(),
                "forced": forced,
                "greedy_prob": self.greedy_prob if explore else 1.0,
                "demonstrated": bool(explore and self.episodes < self.training.warm_start_episodes),
            },
        )

    def decide(self, ctx: DecisionContext) -> Decision:
        """The policy protocol: explore while learning, greedy otherwise."""
        return self.act(ctx, explore=self.learning)

    def _idle_guard(self, ctx: DecisionContext, adv: np.ndarray, accepts: list[tuple[int, int]]) -> list[int]:
        """Make robots that refused for ``idle_patience`` epochs accept their best untaken task (in place).

        ``adv`` is what the selection ranks pairs by (the advantage, or ``Q(accept)`` if work-conserving).
        """
        if self.idle_patience <= 0:
            return []
        chosen_rows = {i for i, _ in accepts}
        taken = np.zeros(ctx.n_tasks, dtype=bool)
        taken[[k for _, k in accepts]] = True
        forced = []
        has_feasible = ctx.feasible.any(axis=1)
        for i in range(ctx.n_robots):
            rid = int(ctx.robot_ids[i])
            if i in chosen_rows or not has_feasible[i]:
                self._idle[rid] = 0
                continue
            self._idle[rid] = self._idle.get(rid, 0) + 1
            if self._idle[rid] >= self.idle_patience:
                row = adv[i] if isinstance(adv, np.ndarray) else adv[[i]].toarray()[0]  # sparse route
                options = np.where(ctx.feasible[i] & ~taken, row, -np.inf)
                k = int(np.argmax(options))
                if np.isfinite(options[k]):
                    accepts.append((i, k))
                    taken[k] = True
                    forced.append(i)
                    self._idle[rid] = 0
        accepts.sort()
        return forced

    # ------------------------------------------------------------------------------ episodes
    def reset(self, scenario: ScenarioView) -> None:
        """Refuse a scenario whose reward (the units of Q) differs from the checkpoint's; clear state."""
        if self.scenario is not None and not self.learning:
            mine = self.scenario.get("reward", {})
            if not isinstance(mine, dict):
                raise CheckpointError(
                    f"{self.name}: checkpoint {self.checkpoint_path!r}: scenario.reward = {mine!r}, expected "
                    "a mapping"
                )
            theirs = scenario.config.reward.model_dump()
            for key in (*_REWARD_KEYS, "tau_s") if self.training.q_residual else _REWARD_KEYS:
                if key in mine and (isinstance(mine[key], bool) or not isinstance(mine[key], int | float)):
                    raise CheckpointError(
                        f"{self.name}: checkpoint {self.checkpoint_path!r}: scenario.reward.{key} = "
                        f"{mine[key]!r}, expected a number"
                    )
                if key in mine and float(mine[key]) != float(theirs[key]):
                    raise ValueError(
                        f"{self.name}: checkpoint {self.checkpoint_path!r} was trained with reward.{key}="
                        f"{mine[key]}, but this scenario has reward.{key}={theirs[key]} (Eq. 7 units differ)"
                    )
        self._idle.clear()
        reward = scenario.config.reward
        self.objective, self.tau_s = reward.objective, float(reward.tau_s)
        self.priority_weight = float(reward.priority_weight)
        self.energy_weight = float(reward.energy_weight)
        if self.training.q_residual and self.objective != "time":
            raise ConfigError(
                f"training.q_residual = true needs reward.objective = 'time' (the known part of Q(accept) is "
                f"the time cost), got reward.objective = {self.objective!r}"
            )

    def end_episode(self) -> None:
        """Forget the per-episode acting state (the idle counts, the cached epoch)."""
        self._idle.clear()
        self._cache = None

    # ------------------------------------------------------------------------------ checkpoints
    def load_state_dict(self, state: dict[str, Any], source: str = "checkpoint") -> None:
        """Restore a checkpoint's fields (checked by :func:`check_checkpoint` first).

        Every part is checked against this policy before anything is changed: the networks' shapes, the
        learner's training state (:meth:`_check_training_state`) and the generator state. Then the online
        weights, the counters, the learner's training state (:meth:`_load_training_state`) and the
        generator are restored, in that order.

        Args:
            state: A checkpoint's fields.
            source: How to name the checkpoint in an error message.

        Raises:
            CheckpointError: A part does not fit this policy; the message names the field.
        """
        check_checkpoint(state, source)
        shapes = {k: tuple(v.shape) for k, v in self.online.state_dict().items()}
        for name in ("online", "target"):
            got = {k: tuple(v.shape) for k, v in state[name].items()}
            if got != shapes:
                raise CheckpointError(
                    f"{source}: {name} weights have shapes {got}, this learner's network has {shapes} "
                    f"(training.hidden {list(self.training.hidden)})"
                )
        self._check_training_state(state, source)
        rng = generator_from_state(state["rng"], source, "rng") if "rng" in state else None
        self.online.load_state_dict(state["online"])
        self.online.mark_stale()
        counters = state["counters"]
        self.steps, self.updates, self.episodes = (int(counters[k]) for k in ("steps", "updates", "episodes"))
        self._load_training_state(state, source)
        if rng is not None:
            self.rng.bit_generator.state = rng.bit_generator.state

    def _check_training_state(self, state: dict[str, Any], source: str) -> None:
        """Refuse a checkpoint's training state that does not fit (nothing to check for acting only)."""

    def _load_training_state(self, state: dict[str, Any], source: str) -> None:
        """Restore a checkpoint's training state (a policy that only acts ignores it)."""
