"""The paper's learning policies: DQN (baseline) and improved DQN, in one CleanRL-style learner.

One class, :class:`DQNLearner`, is both the learner and the policy the scheduling layer calls; two switches
make the variants of Section 4:

==================  =============  ============  =================================================
policy              utilitarian    prioritized   joint action / replay
==================  =============  ============  =================================================
``dqn``             False          False         independent argmax per robot (Eq. 8), uniform replay
``improved_dqn``    True           True          shared utilitarian selection (Eq. 10-12), PER (Eq. 13-14)
ablations           True / False   False / True  ``--set training.utilitarian=false`` etc.
==================  =============  ============  =================================================

**Acting.** One forward pass of the shared :class:`~policies.learning.networks.QNetwork` over every (robot,
task)
observation of the epoch (:func:`rmfs_agents.mdp.observation`) gives ``Q(refuse)`` and ``Q(accept)``; the
advantage ``A = Q(accept) - Q(refuse)`` is what both selections work on. Exploration follows the greedy
probability ``p`` (the probability of the greedy action, 0.7 rising by 1e-5 per decision epoch to 0.9995;
``training.greedy_prob_*``): each robot explores with probability ``1 - p``. An exploring DQN robot picks
uniformly among "refuse" and its feasible tasks; an exploring improved-DQN robot has its row of ``A``
replaced by noise, and the assignment is still solved, so exploration never breaks Eq. 2-4.

**Transitions** (see ``docs/learning.md``). For robot ``i`` in epoch ``t``: ``s`` is the observation of the
pair it chose (the pair it accepted, or, when it refused everything, its refused pair with the largest
advantage), ``a`` its action, ``r`` the Eq. 7 reward the scheduler paid for that pair
(``record.rewards``; an accept lost to a conflict earns 0), ``s'`` the ``max_next`` candidate pairs of the
same robot at its next decision epoch with the largest online advantage, ``done`` at the end of the episode.

**Objectives** (``reward.objective``, ``docs/learning.md``). ``"paper"``: ``r`` is the Eq. 7 reward and the
discount ``gamma`` per decision, as in the paper. ``"time"`` (the default): a semi-MDP; an accept earns
``-(empty drive + predicted station wait) / tau`` (:func:`rmfs_agents.mdp.time_cost_s`), a refusal
``-dt / tau`` for the ``dt`` seconds until the robot's next decision, and the discount is
``gamma ** (dt / tau)`` over those seconds (:func:`rmfs_agents.mdp.semi_mdp_discount`). Eq. 7 is still paid
and reported for every decision (``record.rewards``).

**Learning.** ``y = r + discount * max_{k in s'} max_a Q_target(s'_k, a)`` (the paper's line 18 with the sign
fixed); for the improved DQN this max over the stored candidates stands in for the value of the
utilitarian joint action ``a*(s')`` for that robot, which depends on the other robots present at that
epoch and cannot be recomputed from a stored transition. The loss is the importance-weighted squared TD
error (uniform weights without PER), the TD errors become the new priorities (Eq. 13), the target network
is copied every ``target_update`` gradient steps.

**Warm start** (beyond the paper, off by default): for the first ``training.warm_start_episodes`` training
episodes the learner acts like ``queue_aware`` (:mod:`policies.queue_aware`) and learns from those
demonstrations off-policy, as from its own actions (``Decision.info["demonstrated"]``).

**Work-conserving selection** (beyond the paper, ``training.work_conserving``, ``docs/learning.md``): a
robot never refuses a feasible task it can get; both selections rank pairs by ``Q(accept)`` through
:func:`~policies.learning.selection.work_conserving_scores`, and the target bootstraps from ``Q(accept)`` of
the
next candidates. It removes the one-second refusal self-loop along which the time objective's learners
drift to refusing.

**Idle guard.** Eq. 7 pays nothing for finishing the cycle, so a converged greedy policy refuses a task
with negative reward forever and the cycle never completes. A robot that refused all its feasible tasks for
``idle_patience`` consecutive epochs therefore accepts its best untaken task (recorded in
``Decision.info["forced"]``); set ``idle_patience=0`` to disable.

**Checkpoints.** :meth:`DQNLearner.state_dict` / :meth:`~DQNLearner.load_state_dict` are the learner's
state; the files (atomic write, format version, SHA-256 checksum, schema check) are
:mod:`policies.learning.checkpoint`, whose names are re-exported here. :func:`check_sizes` bounds the network
and
the replay buffer before anything is allocated.

The learner can be driven without the simulation: call :meth:`DQNLearner.decide` on a hand-built
:class:`~rmfs_agents.decision.DecisionContext`, :meth:`~DQNLearner.observe` on a record of it and
:meth:`~DQNLearner.end_episode` to close the episode (the assignment-bandit test does that).
"""

from __future__ import annotations

import importlib.resources
import logging
from pathlib import Path
from typing import Any

import numpy as np
import torch

from policies.base import BasePolicy, register_policy
from policies.learning.checkpoint import (
    CHECKPOINT_KIND,
    FORMAT_VERSION,
    CheckpointError,
    check_checkpoint,
    load_checkpoint,
    pack,
    save_atomic,
    unpack,
)
from policies.learning.networks import QNetwork, hard_update
from policies.learning.replay import PrioritizedReplayBuffer, UniformReplayBuffer
from policies.learning.selection import independent_argmax, utilitarian_assignment, work_conserving_scores
from policies.pruned import sparse_decision, sparse_pairs
from policies.queue_aware import QueueAwarePolicy
from rmfs_agents.config import ConfigError, TrainingConfig
from rmfs_agents.decision import Decision, DecisionContext, DecisionRecord
from rmfs_agents.fleet import ScenarioView
from rmfs_agents.mdp import (
    OBS_FEATURES,
    observation,
    observation_schema,
    priority_time_cost_s,
    semi_mdp_discount,
)

__all__ = [
    "CHECKPOINT_KIND",
    "FORMAT_VERSION",
    "MAX_HIDDEN_LAYERS",
    "MAX_HIDDEN_WIDTH",
    "MAX_REPLAY_BYTES",
    "PRETRAINED_DIR",
    "CheckpointError",
    "DQNLearner",
    "DQNPolicy",
    "ImprovedDQNPolicy",
    "check_checkpoint",
    "check_sizes",
    "load_checkpoint",
    "pack",
    "replay_bytes",
    "save_atomic",
    "unpack",
]

log = logging.getLogger(__name__)

#: The warm start's demonstrator (``training.warm_start_episodes``): the ``queue_aware`` matching.
_DEMONSTRATOR = QueueAwarePolicy()

#: Where the shipped pretrained checkpoints live: the package data of ``rmfs_agents`` (``data/``), found
#: through :mod:`importlib.resources` so that an installed wheel finds them too.
PRETRAINED_DIR = importlib.resources.files("rmfs_agents") / "data"

_REWARD_KEYS = ("alpha", "beta", "priority_weight")  # Q-values are in units of the reward

#: Upper bounds on what a training config (or a checkpoint) may ask the learner to allocate. The config
#: itself (``rmfs_agents.config.TrainingConfig``) bounds each number; these bound the memory they imply.
MAX_HIDDEN_LAYERS = 16
#: Widest hidden layer (units).
MAX_HIDDEN_WIDTH = 4096
#: Largest replay buffer, in bytes (its arrays are preallocated, see :func:`replay_bytes`).
MAX_REPLAY_BYTES = 4 * 2**30


def replay_bytes(
    replay_size: int, obs_dim: int, max_next: int, prioritized: bool, known: bool = False
) -> int:
    """Bytes the preallocated replay buffer takes: observations, next candidates, masks, the sum tree.

    Args:
        replay_size: Capacity (``training.replay_size``).
        obs_dim: Observation length.
        max_next: Next-state candidates per transition (``training.max_next``).
        prioritized: Whether a sum tree of priorities comes with it.
        known: Whether it stores the next candidates' known ``Q(accept)`` (``training.q_residual``).
    """
    per = 4 * obs_dim * (1 + max_next) + max_next + 8 + 4 + 1  # obs, next_obs, mask, action, reward, done
    per += 4 + 4 * max_next * known  # discount, next_known
    tree = 8 * 2 * replay_size if prioritized else 0  # leaves plus inner levels (arity >= 8: < 2x)
    return int(replay_size) * per + tree


def check_sizes(training: TrainingConfig, obs_dim: int, prioritized: bool) -> None:
    """Refuse a network or replay buffer too large to build (before anything is allocated).

    Args:
        training: The training config.
        obs_dim: Observation length.
        prioritized: Whether the buffer is prioritized.

    Raises:
        ConfigError: More than :data:`MAX_HIDDEN_LAYERS` hidden layers, a layer wider than
            :data:`MAX_HIDDEN_WIDTH`, or a replay buffer over :data:`MAX_REPLAY_BYTES`; the message names the
            field, its value and the bound.
    """
    hidden = list(training.hidden)
    if len(hidden) > MAX_HIDDEN_LAYERS:
        raise ConfigError(
            f"training.hidden = {hidden}: {len(hidden)} hidden layers, at most MAX_HIDDEN_LAYERS = "
            f"{MAX_HIDDEN_LAYERS}"
        )
    wide = [h for h in hidden if h > MAX_HIDDEN_WIDTH]
    if wide:
        raise ConfigError(
            f"training.hidden = {hidden}: layer width {wide[0]} exceeds MAX_HIDDEN_WIDTH = "
            f"{MAX_HIDDEN_WIDTH} units"
        )
    need = replay_bytes(training.replay_size, obs_dim, training.max_next, prioritized, training.q_residual)
    if need > MAX_REPLAY_BYTES:
        raise ConfigError(
            f"training.replay_size = {training.replay_size} with training.max_next = {training.max_next}: "
            "the replay "
            f"buffer would take {need / 2**30:.1f} GiB, more than MAX_REPLAY_BYTES = "
            f"{MAX_REPLAY_BYTES / 2**30:.0f} GiB; "
            f"lower replay_size or max_next"
        )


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
        parts = [
            f"training.{'.'.join(str(p) for p in e['loc'])} = {e.get('input')!r}: "
            + ("unknown key" if e["type"] == "extra_forbidden" else e["msg"].removeprefix("Value error, "))
            for e in exc.errors()
        ]
        raise ConfigError("invalid training config: " + "; ".join(parts) + ".") from None


def _cpu(obj: Any) -> Any:
    """``obj`` with every tensor in it (nested dicts and lists) on the CPU, so a checkpoint loads anywhere."""
    if isinstance(obj, torch.Tensor):
        return obj.detach().cpu() if obj.device.type != "cpu" else obj
    if isinstance(obj, dict):
        return {k: _cpu(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_cpu(v) for v in obj]
    return obj


def _whole(value: Any, name: str, minimum: int = 0) -> int:
    """``value`` as an int if it is a whole number >= ``minimum`` (bools and fractions refused)."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ConfigError(f"{name} = {value!r}: expected a whole number >= {minimum}")
    if value < minimum or value > 2**63 - 1:
        raise ConfigError(f"{name} = {value!r}: expected a whole number in [{minimum}, 2**63 - 1]")
    return int(value)


class DQNLearner(BasePolicy):
    """Shared-Q-network learner and policy for DQN, improved DQN and their ablations.

    Args:
        checkpoint: A checkpoint file (from :meth:`save` or ``rmfs train``) to load; the policy then acts
            greedily unless ``learning`` is True. ``None``: the class's pretrained checkpoint if there is
            one and ``learning`` is False, else a freshly initialised network.
        learning: Training mode: explore, build transitions in :meth:`observe` and train.
        training: Hyperparameters (default: ``TrainingConfig()``, the paper's Table 1); ignored when a
            checkpoint is loaded (its own are used).
        utilitarian: Override the ``training.utilitarian`` switch.
        prioritized: Override the ``training.prioritized`` switch.
        seed: Seed of network initialisation, exploration and replay sampling.
        idle_patience: Epochs of refusing everything after which a robot must accept (0: never).
        scenario: The scenario dict the learner is trained on, recorded in checkpoints.

    Attributes:
        steps: Decision epochs seen in training mode (drives the greedy probability).
        updates: Gradient steps taken.
        episodes: Episodes ended in training mode.
        losses: Losses of the gradient steps since the last :meth:`pop_losses`.
    """

    name = "dqn_learner"
    #: Forced switch values of a subclass (``None``: taken from the training config).
    default_switches: dict[str, bool] = {}
    #: Pretrained checkpoint file name in :data:`PRETRAINED_DIR`.
    pretrained_file: str | None = None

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
        seed = _whole(seed, "seed")
        idle_patience = _whole(idle_patience, "idle_patience")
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
        self.training = cfg.model_copy(update=switches)
        self.utilitarian = self.training.utilitarian
        self.prioritized = self.training.prioritized
        self.learning = bool(learning)
        self.idle_patience = int(idle_patience)
        self.scenario = scenario
        self.seed = int(seed)
        self.checkpoint_path = None if checkpoint is None else str(checkpoint)
        self.obs_dim = len(OBS_FEATURES)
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
        self.target = QNetwork(self.obs_dim, cfg.hidden)
        hard_update(self.target, self.online)
        self.online.to(self.device)
        self.target.to(self.device)
        self.target.requires_grad_(False)
        # foreach: one multi-tensor Adam step, not a loop over the six tensors (the same numbers, bit for bit)
        self.optimizer = torch.optim.Adam(self.online.parameters(), lr=cfg.learning_rate, foreach=True)
        self.buffer = self._make_buffer()
        self.steps = 0
        self.updates = 0
        self.episodes = 0
        self.losses: list[float] = []
        self._pending: dict[int, tuple[np.ndarray, int, float, float]] = {}  # robot id -> (s, a, r, t0)
        #: ``reward.refusal_until = "next_accept"``: robot id -> its refusals since its last accept.
        self._refusals: dict[int, list[tuple[np.ndarray, int, float, float]]] = {}
        self.refusal_until = "next_epoch"
        self.priority_weight = 0.0
        self.objective = "paper"  # set from the scenario in reset()
        self.tau_s = 100.0
        self._idle: dict[int, int] = {}  # robot id -> consecutive epochs refusing everything
        self._cache: tuple[DecisionContext, np.ndarray, np.ndarray] | None = None  # (ctx, obs, advantage)
        #: Actor mode (:meth:`start_actor`): the transitions of each decision step go here, not to the buffer.
        self.outbox: list[tuple[np.ndarray, ...] | None] | None = None
        if state is not None:
            self.load_state_dict(state, source)

    # ------------------------------------------------------------------------------ acting
    @property
    def greedy_prob(self) -> float:
        """Probability of the greedy action, rising linearly per decision epoch (``greedy_prob_*``)."""
        t = self.training
        return min(t.greedy_prob_end, t.greedy_prob_start + t.greedy_prob_increment * self.steps)

    def q_matrices(self, ctx: DecisionContext) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Observations ``(R, T, D)`` and ``Q(refuse)``, ``Q(accept)`` ``(R, T)`` in one forward pass.

        With ``training.q_residual`` ``Q(accept)`` includes its known part (:meth:`known_q`).
        """
        obs = observation(ctx)
        q = self._q_values(obs.reshape(-1, self.obs_dim)).reshape(ctx.n_robots, ctx.n_tasks, 2)
        if self.training.q_residual:
            return obs, q[..., 0], q[..., 1] + self.known_q(ctx)
        return obs, q[..., 0], q[..., 1]

    def known_q(self, ctx: DecisionContext, cost: np.ndarray | None = None) -> np.ndarray:
        """The known part of ``Q(accept)`` (``training.q_residual``): the accept's reward, ``(R, T)`` float32.

        Under the time objective an accept earns ``-cost / tau_s`` at once (:func:`priority_time_cost_s`;
        pass ``cost`` where it is already computed); the network adds the discounted value of what follows.
        """
        if cost is None:
            cost = priority_time_cost_s(ctx, self.priority_weight)
        return (-cost / self.tau_s).astype(np.float32)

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

    #: Greedy acting on an epoch of at least ``sparse_min_pairs`` pairs with at most ``sparse_max_share``
    #: of them feasible (``max_candidates_per_robot`` set) computes Q of the feasible pairs only and solves
    #: the sparse matching (:mod:`policies.pruned`); smaller or denser epochs act as before.
    sparse_min_pairs = 100_000
    sparse_max_share = 0.1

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
        sparse = sparse_pairs(ctx, self.sparse_min_pairs, self.sparse_max_share) if greedy else None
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

    # ------------------------------------------------------------------------------ learning
    def observe(self, record: DecisionRecord) -> None:
        """Close the pending transitions of the epoch's robots, open new ones, and train."""
        ctx = record.context
        if self._cache is not None and self._cache[0] is ctx:
            _, obs, adv = self._cache  # what the selection ranked pairs by
        else:
            obs, q_refuse, q_accept = self.q_matrices(ctx)
            adv = self.selection_values(q_refuse, q_accept)
        self._cache = None
        chosen = {}
        for i, k in record.decision.accepts:  # the robot's own choice (first accept of its row)
            chosen.setdefault(int(i), int(k))
        k_max = self.training.max_next
        cost = priority_time_cost_s(ctx, self.priority_weight) if self.objective == "time" else None
        known = self.known_q(ctx, cost) if self.training.q_residual else None
        joint = self._greedy_joint(ctx, adv) if self.training.joint_target and self.utilitarian else {}
        batch: list[tuple[Any, ...]] = []
        for i in range(ctx.n_robots):
            cand = np.flatnonzero(ctx.feasible[i])
            if len(cand) == 0:
                continue  # no choice this epoch: the robot keeps waiting for its s'
            rid = int(ctx.robot_ids[i])
            nxt = cand
            if i in joint:  # s' = the robot's pair in the greedy joint action a*(s') (training.joint_target)
                nxt = np.array([joint[i]])
            elif len(cand) > k_max:  # s' = the max_next candidates the selection values most
                nxt = cand[np.argpartition(-adv[i, cand], k_max - 1)[:k_max]]
            nxt_known = None if known is None else known[i, nxt]
            if rid in self._pending:
                batch.append(self._close(self._pending.pop(rid), ctx.time_s, obs[i, nxt], False, nxt_known))
            if i in chosen:
                k, action = chosen[i], 1
                for p in self._refusals.pop(rid, ()):  # the chain of refusals ends in this accept's state
                    batch.append(self._close(p, ctx.time_s, obs[i, nxt], False, nxt_known))
            else:  # refused everything: the refused pair it valued most
                k, action = int(cand[np.argmax(adv[i, cand])]), 0
            if self.objective == "time":  # an accept pays for the time it costs; a refusal at close
                r = -float(cost[i, k]) / self.tau_s if action == 1 else 0.0
            else:
                r = float(record.rewards[i, k])  # Eq. 7
            step = (obs[i, k].copy(), action, r, ctx.time_s)
            if action == 0 and self.objective == "time" and self.refusal_until == "next_accept":
                self._refusals.setdefault(rid, []).append(step)
            else:
                self._pending[rid] = step
        self.learn_step(self._pack(batch))

    def _greedy_joint(self, ctx: DecisionContext, sel: np.ndarray) -> dict[int, int]:
        """The greedy (noise-free) work-conserving utilitarian joint action on ``sel``: robot row -> task."""
        pairs = utilitarian_assignment(work_conserving_scores(sel, ctx.feasible), ctx.feasible)
        return dict(pairs)

    def learn_step(self, arrays: tuple[np.ndarray, ...] | None) -> None:
        """One decision step's learning: store its transitions, count the step, train on schedule.

        In actor mode (:meth:`start_actor`) the transitions go to :attr:`outbox` instead and nothing is
        trained; :meth:`ingest` later replays the steps on the learner in the same order.

        Args:
            arrays: The step's transitions as packed by :meth:`_pack` (``None``: none this step).
        """
        self.steps += 1
        if self.outbox is not None:
            self.outbox.append(arrays)
            return
        if arrays is not None:
            self.buffer.add(*arrays)
        t = self.training
        if len(self.buffer) >= max(1, t.learning_starts) and self.steps % t.train_every == 0:
            for _ in range(t.updates_per_step):
                self.losses.append(self.update())

    def end_episode(self) -> None:
        """Close every pending transition as terminal (``y = r``) and forget per-episode state."""
        empty = np.zeros((0, self.obs_dim), dtype=np.float32)
        ends = [*self._pending.values(), *(p for chain in self._refusals.values() for p in chain)]
        final = self._pack([self._close(p, p[3], empty, True) for p in ends])
        if self.outbox is not None:
            self.outbox.append(final)
        elif final is not None:
            self.buffer.add(*final)
        self._pending.clear()
        self._refusals.clear()
        self._idle.clear()
        self._cache = None
        if self.learning and self.outbox is None:
            self.episodes += 1

    # ------------------------------------------------------------------------------ actors
    def acting_weights(self) -> dict[str, np.ndarray]:
        """A frozen copy of the online network's weights (numpy, CPU) for an actor."""
        return {k: v.detach().cpu().numpy().copy() for k, v in self.online.state_dict().items()}

    def start_actor(self, weights: dict[str, np.ndarray], steps: int, episode: int, seed: int) -> None:
        """Act in one episode as an actor: frozen ``weights``, transitions to :attr:`outbox`, no training.

        Args:
            weights: From :meth:`acting_weights` of the learner.
            steps: The learner's decision-step count when the weights were taken (the greedy probability
                rises from there with this actor's own steps).
            episode: The training episode about to run (the warm start and the exploration stream depend
                on it).
            seed: The run seed; exploration draws from ``SeedSequence([seed, episode, 1])``.
        """
        with torch.no_grad():
            self.online.load_state_dict({k: torch.from_numpy(np.asarray(v)) for k, v in weights.items()})
        self.steps, self.episodes = int(steps), int(episode)
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(episode), 1]))
        self.outbox = []

    def finish_actor(self) -> list[tuple[np.ndarray, ...] | None]:
        """End actor mode; returns the outbox: one entry per decision step, then the episode's last one."""
        out, self.outbox = self.outbox or [], None
        return out

    def ingest(self, outbox: list[tuple[np.ndarray, ...] | None]) -> None:
        """Learn from an actor's episode as if it had run here: each step stored and trained in order.

        Args:
            outbox: :meth:`finish_actor`'s list (the last entry is the episode's terminal transitions).
        """
        *steps, final = outbox
        for arrays in steps:
            self.learn_step(arrays)
        if final is not None:
            self.buffer.add(*final)
        self.episodes += 1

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
                        f"{mine[key]!r}, "
                        f"expected a number"
                    )
                if key in mine and float(mine[key]) != float(theirs[key]):
                    raise ValueError(
                        f"{self.name}: checkpoint {self.checkpoint_path!r} was trained with reward.{key}="
                        f"{mine[key]}, but this scenario has reward.{key}={theirs[key]} (Eq. 7 units differ)"
                    )
        self._pending.clear()
        self._refusals.clear()
        self._idle.clear()
        reward = scenario.config.reward
        self.objective, self.tau_s = reward.objective, float(reward.tau_s)
        self.refusal_until = reward.refusal_until
        self.priority_weight = float(reward.priority_weight)
        if self.training.q_residual and self.objective != "time":
            raise ConfigError(
                f"training.q_residual = true needs reward.objective = 'time' (the known part of Q(accept) is "
                f"the time cost), got reward.objective = {self.objective!r}"
            )

    def _close(
        self,
        pending: tuple[np.ndarray, int, float, float],
        now_s: float,
        next_obs: np.ndarray,
        done: bool,
        next_known: np.ndarray | None = None,
    ) -> tuple[np.ndarray, int, float, np.ndarray, bool, float, np.ndarray | None]:
        """A pending ``(s, a, r, t0)`` closed at ``now_s``: the transition with its reward and discount.

        Under the time objective a refusal pays ``-dt / tau`` for the ``dt`` seconds it waited and the
        discount is ``gamma ** (dt / tau)``; under the paper's, the discount is ``gamma`` per decision.
        An episode's end closes every transition with ``dt = 0`` (the target is then ``y = r``).
        """
        obs, action, reward, t0 = pending
        gamma = self.training.gamma
        if self.objective != "time":
            return obs, action, reward, next_obs, done, gamma, next_known
        dt = max(0.0, now_s - t0)
        if action == 0:
            reward = -dt / self.tau_s
        discount = float(semi_mdp_discount(gamma, dt, self.tau_s))
        return obs, action, reward, next_obs, done, discount, next_known

    def _pack(self, batch: list[tuple[Any, ...]]) -> tuple[np.ndarray, ...] | None:
        """Transitions as the replay buffer's ``add`` arrays (``None`` for none)."""
        if not batch:
            return None
        k_max, n = self.training.max_next, len(batch)
        next_obs = np.zeros((n, k_max, self.obs_dim), dtype=np.float32)
        next_mask = np.zeros((n, k_max), dtype=bool)
        next_known = np.zeros((n, k_max), dtype=np.float32) if self.training.q_residual else None
        for j, (_, _, _, nxt, _, _, nxt_known) in enumerate(batch):
            next_obs[j, : len(nxt)] = nxt
            next_mask[j, : len(nxt)] = True
            if next_known is not None and nxt_known is not None:
                next_known[j, : len(nxt)] = nxt_known
        extra = () if next_known is None else (next_known,)
        return (
            np.stack([b[0] for b in batch]).astype(np.float32, copy=False),
            np.array([b[1] for b in batch]),
            np.array([b[2] for b in batch]),
            next_obs,
            next_mask,
            np.array([b[4] for b in batch]),
            np.array([b[5] for b in batch]),
            *extra,
        )

    def _store(self, batch: list[tuple[Any, ...]]) -> None:
        arrays = self._pack(batch)
        if arrays is not None:
            self.buffer.add(*arrays)

    def update(self) -> float:
        """One gradient step on a replay minibatch; returns the loss."""
        t = self.training
        b = self.buffer.sample(t.batch_size)
        dev = self.device

        def tensor(a: np.ndarray) -> torch.Tensor:
            x = torch.from_numpy(a)
            return x if dev.type == "cpu" else x.to(dev, non_blocking=True)

        # Padding candidates get a large negative offset; rows that are terminal or have no next
        # candidate get factor 0; reward and discount * factor are folded in numpy (fewer small torch
        # ops on the hot path).
        offset = tensor(np.where(b.next_mask, np.float32(0), np.float32(-1e9)))
        factor = (~b.done & b.next_mask.any(axis=1)).astype(np.float32)
        factor *= b.discount
        # an accept's known part is its reward (the time cost, exactly as paid); read before y reuses b.reward
        known_s = np.where(b.action == 1, b.reward, np.float32(0)) if t.q_residual else None
        with torch.no_grad():
            q_next = self.target(tensor(b.next_obs))
            if t.q_residual:  # Q(accept) of each next candidate = its known part + the network's
                q_next[..., 1] += tensor(b.next_known)
            # work-conserving: the robot will accept one of its next candidates, so Q(accept) values it
            q_next = (q_next[..., 1] if t.work_conserving else q_next.amax(dim=-1)) + offset
            best = q_next.amax(dim=-1)  # max over s' candidates ~ a*(s'), see module docstring
            y = tensor(b.reward).addcmul_(tensor(factor), best)  # line 18, sign fixed
        q = self.online(tensor(b.obs)).gather(1, tensor(b.action)[:, None]).squeeze(1)
        if known_s is not None:
            q = q + tensor(known_s)
        td = y - q  # Eq. 13 delta
        loss = (tensor(b.weights) * td.pow(2)).mean()
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        if dev.type != "cpu":  # on the CPU the numpy weights are views of the parameters
            self.online.mark_stale()
        if self.prioritized:
            self.buffer.update_priorities(b.indices, td.detach().cpu().numpy())  # Eq. 13-14
        self.updates += 1
        if self.updates % t.target_update == 0:
            hard_update(self.target, self.online)
        return float(loss.item())

    def pop_losses(self) -> list[float]:
        """Return and clear the losses recorded since the last call."""
        out, self.losses = self.losses, []
        return out

    def _make_buffer(self) -> UniformReplayBuffer:
        t = self.training
        if self.prioritized:
            return PrioritizedReplayBuffer(
                t.replay_size,
                self.obs_dim,
                max_next=t.max_next,
                alpha=t.per_alpha,
                beta0=t.per_beta0,
                eps=t.per_eps,
                rng=self.rng,
                known=t.q_residual,
            )
        return UniformReplayBuffer(
            t.replay_size, self.obs_dim, max_next=t.max_next, rng=self.rng, known=t.q_residual
        )

    # ------------------------------------------------------------------------------ checkpoints
    def state_dict(self, include_replay: bool = True) -> dict[str, Any]:
        """Everything needed to act (and, with ``include_replay``, to resume training bit-exactly)."""
        state = {
            "kind": CHECKPOINT_KIND,
            "format_version": FORMAT_VERSION,
            "algo": self.name,
            "utilitarian": self.utilitarian,
            "prioritized": self.prioritized,
            "training": self.training.model_dump(mode="json"),
            "scenario": self.scenario,
            "observation_schema": observation_schema(),
            "obs_dim": self.obs_dim,
            "idle_patience": self.idle_patience,
            "seed": self.seed,
            "online": _cpu(self.online.state_dict()),
            "target": _cpu(self.target.state_dict()),
            "counters": {"steps": self.steps, "updates": self.updates, "episodes": self.episodes},
        }
        if include_replay:
            state["optimizer"] = _cpu(self.optimizer.state_dict())
            state["replay"] = self.buffer.state_dict()
            state["rng"] = self.rng.bit_generator.state
        return state

    def load_state_dict(self, state: dict[str, Any], source: str = "checkpoint") -> None:
        """Restore :meth:`state_dict` (checked by :func:`check_checkpoint` first).

        Every part is checked against this learner before anything is changed: the networks' shapes, the
        optimizer's state shapes, the replay buffer's arrays (names, shapes, dtypes) and the generator state.

        Args:
            state: A checkpoint's fields.
            source: How to name the checkpoint in an error message.

        Raises:
            CheckpointError: A part does not fit this learner; the message names the field.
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
        replay = unpack(state["replay"]) if "replay" in state else None
        if replay is not None:
            self._check_replay(replay, source)
        if "optimizer" in state:
            self._check_optimizer(state["optimizer"], source)
        rng = None
        if "rng" in state:
            rng = np.random.default_rng()
            try:
                rng.bit_generator.state = state["rng"]
            except (TypeError, ValueError, KeyError) as exc:
                raise CheckpointError(f"{source}: rng is not a valid generator state ({exc})") from None
        self.online.load_state_dict(state["online"])
        self.target.load_state_dict(state["target"])
        self.online.mark_stale()
        counters = state["counters"]
        self.steps, self.updates, self.episodes = (int(counters[k]) for k in ("steps", "updates", "episodes"))
        if "optimizer" in state:
            try:
                self.optimizer.load_state_dict(state["optimizer"])
            except (KeyError, TypeError, ValueError, RuntimeError) as exc:
                raise CheckpointError(
                    f"{source}: optimizer state does not fit this learner ({exc})"
                ) from None
            for group in self.optimizer.param_groups:  # a checkpoint written before foreach keeps it fast
                group["foreach"] = True
        if replay is not None:
            try:
                self.buffer.load_state_dict(replay)
            except (KeyError, TypeError, ValueError, IndexError) as exc:
                raise CheckpointError(f"{source}: replay: {exc}") from None
        if rng is not None:
            self.rng.bit_generator.state = rng.bit_generator.state

    def _check_replay(self, replay: dict[str, Any], source: str) -> None:
        """Refuse a replay state whose fields differ in name, type, shape or dtype from this buffer's."""
        mine = self.buffer.state_dict()
        missing = sorted(set(mine) - set(replay))
        if missing:
            raise CheckpointError(f"{source}: replay lacks field(s) {', '.join(missing)}")

        def walk(a: Any, b: Any, name: str) -> None:
            if isinstance(a, np.ndarray):
                if not isinstance(b, np.ndarray) or b.shape != a.shape or b.dtype != a.dtype:
                    what = f"{b.dtype}{list(b.shape)}" if isinstance(b, np.ndarray) else type(b).__name__
                    raise CheckpointError(
                        f"{source}: replay.{name} is {what}, this learner's buffer has "
                        f"{a.dtype}{list(a.shape)} "
                        f"(training.replay_size {self.training.replay_size}, max_next "
                        f"{self.training.max_next})"
                    )
                if a.dtype.kind == "f" and not np.isfinite(b).all():
                    raise CheckpointError(f"{source}: replay.{name} holds non-finite values")
            elif isinstance(a, dict) and name != "rng_state":
                if not isinstance(b, dict):
                    raise CheckpointError(
                        f"{source}: replay.{name} must be a mapping, got {type(b).__name__}"
                    )
                for k in a:
                    if k not in b:
                        raise CheckpointError(f"{source}: replay.{name}.{k} is missing")
                    walk(a[k], b[k], f"{name}.{k}")
            elif (isinstance(a, int | float) and not isinstance(a, bool)) and (
                isinstance(b, bool) or not isinstance(b, int | float) or not np.isfinite(b)
            ):
                raise CheckpointError(f"{source}: replay.{name} = {b!r}, expected a number")

        for key in mine:
            walk(mine[key], replay[key], key)
        size, pos, cap = replay["size"], replay["pos"], mine["capacity"]
        if not (0 <= size <= cap and 0 <= pos < cap) or int(size) != size or int(pos) != pos:
            raise CheckpointError(
                f"{source}: replay size = {size!r}, pos = {pos!r} do not fit capacity {cap}"
            )
        try:
            np.random.default_rng().bit_generator.state = replay["rng_state"]
        except (TypeError, ValueError, KeyError) as exc:
            raise CheckpointError(
                f"{source}: replay.rng_state is not a valid generator state ({exc})"
            ) from None

    def _check_optimizer(self, opt: dict[str, Any], source: str) -> None:
        """Refuse an optimizer state whose moment tensors do not match this learner's parameters."""
        params = list(self.online.parameters())
        groups, per_param = opt.get("param_groups"), opt.get("state")
        if not isinstance(groups, list) or not isinstance(per_param, dict):
            raise CheckpointError(
                f"{source}: optimizer must hold param_groups (a list) and state (a mapping)"
            )
        n = sum(len(g.get("params", [])) for g in groups if isinstance(g, dict))
        if n != len(params):
            raise CheckpointError(
                f"{source}: optimizer covers {n} parameter tensors, this network has {len(params)}"
            )
        for idx, st in per_param.items():
            if not isinstance(idx, int) or not 0 <= idx < len(params) or not isinstance(st, dict):
                raise CheckpointError(
                    f"{source}: optimizer.state has an entry {idx!r} that is not a parameter index"
                )
            for key in ("exp_avg", "exp_avg_sq"):
                t = st.get(key)
                if t is not None and (not isinstance(t, torch.Tensor) or t.shape != params[idx].shape):
                    got = tuple(t.shape) if isinstance(t, torch.Tensor) else type(t).__name__
                    raise CheckpointError(
                        f"{source}: optimizer.state[{idx}].{key} has shape {got}, the parameter has "
                        f"{tuple(params[idx].shape)}"
                    )

    def save(self, path: str | Path, include_replay: bool = True, **extra: Any) -> Path:
        """Write a checkpoint atomically (tmp file + ``os.replace``); ``extra`` keys are stored too."""
        return save_atomic({**self.state_dict(include_replay), **extra}, path)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(name={self.name!r}, utilitarian={self.utilitarian}, "
            f"prioritized={self.prioritized}, learning={self.learning}, steps={self.steps}, "
            f"updates={self.updates}, replay={len(self.buffer)})"
        )


@register_policy("improved_dqn")
class ImprovedDQNPolicy(DQNLearner):
    """Improved DQN: shared utilitarian selection + prioritized replay (ablations via the training config).

    Without a checkpoint it loads the shipped pretrained one (``rmfs_agents/data/improved_dqn_paper.pt``).
    """

    pretrained_file = "improved_dqn_paper.pt"


@register_policy("dqn")
class DQNPolicy(DQNLearner):
    """Original DQN: each robot takes its own argmax (conflicts happen), uniform replay."""

    default_switches = {"utilitarian": False, "prioritized": False}
    pretrained_file = "dqn_paper.pt"
