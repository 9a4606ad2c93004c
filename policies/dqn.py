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

**Acting.** One forward pass of the shared :class:`~policies.networks.QNetwork` over every (robot, task)
observation of the epoch (:func:`rmfs_agents.mdp.observation`) gives ``Q(refuse)`` and ``Q(accept)``; the
advantage ``A = Q(accept) - Q(refuse)`` is what both selections work on. Exploration follows the paper's
epsilon, which is the *greedy* probability (0.7 rising by 1e-5 per decision epoch to 0.9995): each robot
explores with probability ``1 - epsilon``. An exploring DQN robot picks uniformly among "refuse" and its
feasible tasks; an exploring improved-DQN robot has its row of ``A`` replaced by noise, and the assignment
is still solved, so exploration never breaks Eq. 2-4.

**Transitions** (see ``docs/learning.md``). For robot ``i`` in epoch ``t``: ``s`` is the observation of the
pair it chose (the pair it accepted, or, when it refused everything, its refused pair with the largest
advantage), ``a`` its action, ``r`` the Eq. 7 reward the scheduler paid for that pair
(``record.rewards``; an accept lost to a conflict earns 0), ``s'`` the ``max_next`` candidate pairs of the
same robot at its next decision epoch with the largest online advantage, ``done`` at the end of the episode.

**Learning.** ``y = r + gamma * max_{k in s'} max_a Q_target(s'_k, a)`` (the paper's line 18 with the sign
fixed); for the improved DQN this max over the stored candidates stands in for the value of the
utilitarian joint action ``a*(s')`` for that robot, which depends on the other robots present at that
epoch and cannot be recomputed from a stored transition. The loss is the importance-weighted squared TD
error (uniform weights without PER), the TD errors become the new priorities (Eq. 13), the target network
is copied every ``target_update`` gradient steps.

**Idle guard.** Eq. 7 pays nothing for finishing the cycle, so a converged greedy policy refuses a task
with negative reward forever and the cycle never completes. A robot that refused all its feasible tasks for
``idle_patience`` consecutive epochs therefore accepts its best untaken task (recorded in
``Decision.info["forced"]``); set ``idle_patience=0`` to disable.

The learner can be driven without the simulation: call :meth:`DQNLearner.decide` on a hand-built
:class:`~rmfs_agents.decision.DecisionContext`, :meth:`~DQNLearner.observe` on a record of it and
:meth:`~DQNLearner.end_episode` to close the episode (the assignment-bandit test does that).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import torch

from policies.base import BasePolicy, register_policy
from policies.networks import QNetwork, hard_update
from policies.replay import PrioritizedReplayBuffer, UniformReplayBuffer
from policies.selection import independent_argmax, utilitarian_assignment
from rmfs_agents.config import TrainingConfig
from rmfs_agents.decision import Decision, DecisionContext, DecisionRecord
from rmfs_agents.mdp import OBS_FEATURES, observation, observation_schema

__all__ = [
    "CHECKPOINT_KIND",
    "FORMAT_VERSION",
    "PRETRAINED_DIR",
    "DQNLearner",
    "DQNPolicy",
    "ImprovedDQNPolicy",
    "load_checkpoint",
    "pack",
    "save_atomic",
    "unpack",
]

log = logging.getLogger(__name__)

#: Version of the checkpoint layout; a checkpoint with another version is refused.
FORMAT_VERSION = 1
CHECKPOINT_KIND = "rmfs-dqn"
#: Where the shipped pretrained checkpoints live.
PRETRAINED_DIR = Path(__file__).resolve().parent.parent / "rmfs_agents" / "data"

_REWARD_KEYS = ("alpha", "beta")  # Q-values are in units of the Eq. 7 reward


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
        steps: Decision epochs seen in training mode (drives epsilon).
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
        if checkpoint is None and not learning and self.pretrained_file:
            pretrained = PRETRAINED_DIR / self.pretrained_file
            if pretrained.is_file():
                checkpoint = pretrained
        if checkpoint is not None:
            state = load_checkpoint(checkpoint)
            training = state["training"]
            utilitarian = state["utilitarian"] if utilitarian is None else utilitarian
            prioritized = state["prioritized"] if prioritized is None else prioritized
            scenario = state.get("scenario")
            idle_patience = int(state.get("idle_patience", idle_patience))
        elif not learning and type(self).pretrained_file:
            log.warning(
                "%s: no checkpoint and no pretrained file; acting with an untrained network", self.name
            )
        cfg = (
            training
            if isinstance(training, TrainingConfig)
            else TrainingConfig.model_validate(training or {})
        )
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
        self.rng = np.random.default_rng(seed)
        with torch.random.fork_rng():  # seeded init without touching the global torch stream
            torch.manual_seed(seed)
            self.online = QNetwork(self.obs_dim, cfg.hidden)
        self.target = QNetwork(self.obs_dim, cfg.hidden)
        hard_update(self.target, self.online)
        self.target.requires_grad_(False)
        self.optimizer = torch.optim.Adam(self.online.parameters(), lr=cfg.learning_rate)
        self.buffer = self._make_buffer()
        self.steps = 0
        self.updates = 0
        self.episodes = 0
        self.losses: list[float] = []
        self._pending: dict[int, tuple[np.ndarray, int, float]] = {}  # robot id -> (s, a, r) awaiting s'
        self._idle: dict[int, int] = {}  # robot id -> consecutive epochs refusing everything
        self._cache: tuple[DecisionContext, np.ndarray, np.ndarray] | None = None  # (ctx, obs, advantage)
        if state is not None:
            self.load_state_dict(state)

    # ------------------------------------------------------------------------------ acting
    @property
    def greedy_prob(self) -> float:
        """The paper's epsilon: probability of the greedy action, rising linearly per decision epoch."""
        t = self.training
        return min(t.epsilon_end, t.epsilon_start + t.epsilon_increment * self.steps)

    def q_matrices(self, ctx: DecisionContext) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Observations ``(R, T, D)`` and ``Q(refuse)``, ``Q(accept)`` ``(R, T)`` in one forward pass."""
        obs = observation(ctx)
        q = self.online.q_values(obs.reshape(-1, self.obs_dim)).reshape(ctx.n_robots, ctx.n_tasks, 2)
        return obs, q[..., 0], q[..., 1]

    def act(self, ctx: DecisionContext, explore: bool = False) -> Decision:
        """Choose the joint accept/refuse action of an epoch.

        Args:
            ctx: The decision epoch.
            explore: Epsilon-greedy exploration (training); False is greedy inference.

        Returns:
            The decision; ``scores`` is the advantage matrix, ``info`` holds ``q_accept``, ``q_refuse``,
            ``advantage``, ``assignment``, ``explored`` and ``forced`` robot rows, ``greedy_prob``.
        """
        obs, q_refuse, q_accept = self.q_matrices(ctx)
        adv = (q_accept - q_refuse).astype(np.float64)
        feas = ctx.feasible
        explored = np.zeros(ctx.n_robots, dtype=bool)
        if explore:
            explored = self.rng.random(ctx.n_robots) >= self.greedy_prob
        if self.utilitarian:
            noisy = adv
            if explored.any():  # exploration stays feasible: perturb A, still solve Eq. 12
                scale = float(np.abs(adv[feas]).max(initial=0.0)) + 1e-6
                noisy = adv.copy()
                noisy[explored] = self.rng.uniform(-scale, scale, size=(int(explored.sum()), ctx.n_tasks))
            accepts = utilitarian_assignment(noisy, feas)
        else:
            accepts = [p for p in independent_argmax(q_accept, q_refuse, feas) if not explored[p[0]]]
            for i in np.flatnonzero(explored):  # uniform over {refuse, each feasible task}
                options = np.flatnonzero(feas[i])
                choice = int(self.rng.integers(len(options) + 1))
                if choice < len(options):
                    accepts.append((int(i), int(options[choice])))
            accepts.sort()
        forced = self._idle_guard(ctx, adv, accepts)
        self._cache = (ctx, obs, adv)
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
            },
        )

    def decide(self, ctx: DecisionContext) -> Decision:
        """The policy protocol: explore while learning, greedy otherwise."""
        return self.act(ctx, explore=self.learning)

    def _idle_guard(self, ctx: DecisionContext, adv: np.ndarray, accepts: list[tuple[int, int]]) -> list[int]:
        """Make robots that refused for ``idle_patience`` epochs accept their best untaken task (in place)."""
        if self.idle_patience <= 0:
            return []
        chosen_rows = {i for i, _ in accepts}
        taken = np.zeros(ctx.n_tasks, dtype=bool)
        taken[[k for _, k in accepts]] = True
        forced = []
        for i in range(ctx.n_robots):
            rid = int(ctx.robot_ids[i])
            if i in chosen_rows or not ctx.feasible[i].any():
                self._idle[rid] = 0
                continue
            self._idle[rid] = self._idle.get(rid, 0) + 1
            if self._idle[rid] >= self.idle_patience:
                options = np.where(ctx.feasible[i] & ~taken, adv[i], -np.inf)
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
            _, obs, adv = self._cache
        else:
            obs, q_refuse, q_accept = self.q_matrices(ctx)
            adv = (q_accept - q_refuse).astype(np.float64)
        self._cache = None
        chosen = {}
        for i, k in record.decision.accepts:  # the robot's own choice (first accept of its row)
            chosen.setdefault(int(i), int(k))
        k_max = self.training.max_next
        batch: list[tuple[np.ndarray, int, float, np.ndarray, bool]] = []
        for i in range(ctx.n_robots):
            cand = np.flatnonzero(ctx.feasible[i])
            if len(cand) == 0:
                continue  # no choice this epoch: the robot keeps waiting for its s'
            rid = int(ctx.robot_ids[i])
            if rid in self._pending:
                if len(cand) > k_max:  # s' = the max_next candidates with the largest advantage
                    cand = cand[np.argpartition(-adv[i, cand], k_max - 1)[:k_max]]
                batch.append((*self._pending.pop(rid), obs[i, cand], False))
            if i in chosen:
                k, action = chosen[i], 1
            else:  # refused everything: the refused pair it valued most
                k, action = int(cand[np.argmax(adv[i, cand])]), 0
            self._pending[rid] = (obs[i, k].copy(), action, float(record.rewards[i, k]))
        self._store(batch)
        self.steps += 1
        t = self.training
        if len(self.buffer) >= max(1, t.learning_starts) and self.steps % t.train_every == 0:
            self.losses.append(self.update())

    def end_episode(self, model: Any = None) -> None:
        """Close every pending transition as terminal (``y = r``) and forget per-episode state."""
        empty = np.zeros((0, self.obs_dim), dtype=np.float32)
        self._store([(*p, empty, True) for p in self._pending.values()])
        self._pending.clear()
        self._idle.clear()
        self._cache = None
        if self.learning:
            self.episodes += 1

    def reset(self, model: Any) -> None:
        """Refuse a scenario whose reward (the units of Q) differs from the checkpoint's; clear state."""
        if self.scenario is not None and not self.learning:
            mine = self.scenario.get("reward", {})
            theirs = model.config.reward.model_dump()
            for key in _REWARD_KEYS:
                if key in mine and float(mine[key]) != float(theirs[key]):
                    raise ValueError(
                        f"{self.name}: checkpoint {self.checkpoint_path!r} was trained with reward.{key}="
                        f"{mine[key]}, but this scenario has reward.{key}={theirs[key]} (Eq. 7 units differ)"
                    )
        self._pending.clear()
        self._idle.clear()

    def _store(self, batch: list[tuple[np.ndarray, int, float, np.ndarray, bool]]) -> None:
        if not batch:
            return
        k_max, n = self.training.max_next, len(batch)
        next_obs = np.zeros((n, k_max, self.obs_dim), dtype=np.float32)
        next_mask = np.zeros((n, k_max), dtype=bool)
        for j, (_, _, _, nxt, _) in enumerate(batch):
            next_obs[j, : len(nxt)] = nxt
            next_mask[j, : len(nxt)] = True
        self.buffer.add(
            np.stack([b[0] for b in batch]),
            np.array([b[1] for b in batch]),
            np.array([b[2] for b in batch]),
            next_obs,
            next_mask,
            np.array([b[4] for b in batch]),
        )

    def update(self) -> float:
        """One gradient step on a replay minibatch; returns the loss."""
        t = self.training
        b = self.buffer.sample(t.batch_size)
        obs = torch.from_numpy(b.obs)
        next_obs = torch.from_numpy(b.next_obs)
        # Padding candidates get a large negative offset; rows that are terminal or have no next
        # candidate get factor 0 (prepared in numpy: fewer small torch ops on the hot path).
        offset = torch.from_numpy(np.where(b.next_mask, np.float32(0), np.float32(-1e9)))
        factor = torch.from_numpy((~b.done & b.next_mask.any(axis=1)).astype(np.float32))
        with torch.no_grad():
            q_next = self.target(next_obs).amax(dim=-1) + offset
            best = q_next.amax(dim=-1)  # max over s' candidates ~ a*(s'), see module docstring
            y = torch.from_numpy(b.reward) + t.gamma * factor * best  # line 18, sign fixed
        q = self.online(obs).gather(1, torch.from_numpy(b.action)[:, None]).squeeze(1)
        td = y - q  # Eq. 13 delta
        loss = (torch.from_numpy(b.weights) * td.pow(2)).mean()
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.buffer.update_priorities(b.indices, td.detach().numpy())  # Eq. 13-14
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
            )
        return UniformReplayBuffer(t.replay_size, self.obs_dim, max_next=t.max_next, rng=self.rng)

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
            "online": self.online.state_dict(),
            "target": self.target.state_dict(),
            "counters": {"steps": self.steps, "updates": self.updates, "episodes": self.episodes},
        }
        if include_replay:
            state["optimizer"] = self.optimizer.state_dict()
            state["replay"] = self.buffer.state_dict()
            state["rng"] = self.rng.bit_generator.state
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` (checked by :func:`check_checkpoint`)."""
        check_checkpoint(state)
        self.online.load_state_dict(state["online"])
        self.target.load_state_dict(state["target"])
        counters = state["counters"]
        self.steps, self.updates, self.episodes = (int(counters[k]) for k in ("steps", "updates", "episodes"))
        if "optimizer" in state:
            self.optimizer.load_state_dict(state["optimizer"])
        if "replay" in state:
            self.buffer.load_state_dict(unpack(state["replay"]))
        if "rng" in state:
            self.rng.bit_generator.state = state["rng"]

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


# ---------------------------------------------------------------------------------- checkpoint files
def pack(obj: Any) -> Any:
    """Turn numpy arrays (recursively) into tensors so that ``torch.load(weights_only=True)`` reads them."""
    if isinstance(obj, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(obj).copy())
    if isinstance(obj, dict):
        return {k: pack(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return type(obj)(pack(v) for v in obj)
    return obj


def unpack(obj: Any) -> Any:
    """Inverse of :func:`pack`: tensors back to numpy arrays (recursively)."""
    if isinstance(obj, torch.Tensor):
        return obj.numpy()
    if isinstance(obj, dict):
        return {k: unpack(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return type(obj)(unpack(v) for v in obj)
    return obj


def save_atomic(state: dict[str, Any], path: str | Path) -> Path:
    """``torch.save`` to ``path.tmp`` then ``os.replace``: a kill never leaves a half-written file."""
    import os

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        torch.save(pack(state), fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


def check_checkpoint(state: dict[str, Any], source: str = "checkpoint") -> None:
    """Raise a ValueError naming what makes ``state`` unusable with this code.

    Raises:
        ValueError: Not a DQN checkpoint, another format version, or another observation schema.
    """
    if not isinstance(state, dict) or state.get("kind") != CHECKPOINT_KIND:
        raise ValueError(f"{source}: not an rmfs DQN checkpoint (kind {state.get('kind')!r})")
    if state.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"{source}: checkpoint format version {state.get('format_version')!r} is not supported "
            f"(this code reads version {FORMAT_VERSION})"
        )
    schema, mine = state.get("observation_schema"), observation_schema()
    if schema != mine:
        raise ValueError(
            f"{source}: observation schema mismatch: checkpoint has {schema}, this code has {mine}"
        )


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read and check a checkpoint file (``torch.load`` with ``weights_only=True``).

    Raises:
        ValueError: The file is missing, unreadable or incompatible; the message names why.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"checkpoint {str(path)!r} does not exist")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means "not our checkpoint"
        raise ValueError(f"checkpoint {str(path)!r} cannot be read: {exc}") from None
    check_checkpoint(state, f"checkpoint {str(path)!r}")
    return state
