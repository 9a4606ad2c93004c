"""How the DQN policies learn: transitions into replay, the TD target, gradient steps, actors, checkpoints.

:class:`DQNLearner` is a :class:`~policies.learning.acting.QPolicy` that, built with ``learning=True``, also
holds a target network, an Adam optimizer and a replay buffer (uniform, or prioritized: Eq. 13-14). Built
with ``learning=False`` it only acts, and allocates none of them.

**Transitions** (:mod:`policies.learning.transitions`, ``docs/learning.md``). For robot ``i`` in epoch
``t``: ``s`` is the observation of the pair it chose (the pair it accepted, or, when it refused everything,
its refused pair with the largest advantage), ``a`` its action, ``r`` the reward of the objective (Eq. 7 as
the scheduler paid it for that pair, ``record.rewards``, an accept lost to a conflict earning 0; or the time
cost), ``s'`` the ``max_next`` candidate pairs of the same robot at its next decision epoch with the largest
online advantage, ``done`` at the end of the episode. With ``training.n_step > 1`` a robot's transitions are
chained and stored as n-step ones (:func:`~policies.learning.transitions.n_step_transition`), cut short at
the episode's end.

**Learning.** :func:`td_target` is ``y = r + discount * max_{k in s'} max_a Q_target(s'_k, a)`` (the paper's
line 18 with the sign fixed); for the improved DQN this max over the stored candidates stands in for the
value of the utilitarian joint action ``a*(s')`` for that robot, which depends on the other robots present
at that epoch and cannot be recomputed from a stored transition. Work-conserving learners bootstrap from
``Q(accept)`` of the next candidates only. The loss is the importance-weighted squared TD error (uniform
weights without PER), the TD errors become the new priorities (Eq. 13), the target network is copied every
``target_update`` gradient steps.

**Actors.** :meth:`DQNLearner.start_actor` makes a learner act for one episode with frozen weights and
collect its transitions in :attr:`~DQNLearner.outbox`; :meth:`~DQNLearner.ingest` replays them on the
learner decision step by decision step, as online learning would have (``rmfs train --actors``).

**Checkpoints.** :meth:`DQNLearner.state_dict` / :meth:`~DQNLearner.load_state_dict` are the learner's
state; the files (atomic write, format version, SHA-256 checksum, schema and size checks) are
:mod:`policies.learning.checkpoint`.

The learner can be driven without the simulation: call :meth:`~policies.learning.acting.QPolicy.decide` on a
hand-built :class:`~rmfs_agents.decision.DecisionContext`, :meth:`~DQNLearner.observe` on a record of it and
:meth:`~DQNLearner.end_episode` to close the episode (the assignment-bandit test does that).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from policies.learning.acting import QPolicy
from policies.learning.checkpoint import (
    CHECKPOINT_KIND,
    FORMAT_VERSION,
    CheckpointError,
    check_optimizer_state,
    check_replay_state,
    save_atomic,
    to_cpu,
    unpack,
)
from policies.learning.networks import ACCEPT, REFUSE, QNetwork, hard_update
from policies.learning.replay import PrioritizedReplayBuffer, ReplaySample, UniformReplayBuffer
from policies.learning.selection import utilitarian_assignment, work_conserving_scores
from policies.learning.transitions import (
    Pending,
    ReplayArrays,
    Transition,
    chosen_tasks,
    close_transition,
    n_step_transition,
    next_candidates,
    stack_transitions,
)
from rmfs_agents.config import ConfigError
from rmfs_agents.decision import DecisionContext, DecisionRecord
from rmfs_agents.fleet import ScenarioView
from rmfs_agents.mdp import observation_schema, priority_time_cost_s

__all__ = ["DQNLearner", "td_target"]


def td_target(
    target: QNetwork,
    batch: ReplaySample,
    tensor: Callable[[np.ndarray], torch.Tensor],
    *,
    work_conserving: bool,
    q_residual: bool,
) -> torch.Tensor:
    """The TD target ``y`` of a replay minibatch (no gradient).

    ``y = r + discount * max_{k in s'} max_a Q_target(s'_k, a)`` (Algorithm 1, line 18, sign fixed; the TD
    error ``delta = y - Q(s, a)`` of Eq. 13). Padding candidates are masked out; a terminal row, or one with
    no next candidate, has ``y = r``. Work-conserving: ``max_a`` is ``Q_target(s'_k, accept)``.
    ``q_residual``: ``Q(accept)`` of each next candidate adds its known part (``batch.next_known``).

    Args:
        target: The target network.
        batch: The minibatch.
        tensor: Puts a numpy array on the learner's device (on the CPU it shares the array's memory).
        work_conserving: ``training.work_conserving``.
        q_residual: ``training.q_residual``.

    Returns:
        ``y``, shape ``[B]``; on the CPU it is written into ``batch.reward``'s memory (read what you need of
        the rewards first).
    """
    # Padding candidates get a large negative offset; rows that are terminal or have no next candidate get
    # factor 0; reward and discount * factor are folded in numpy (fewer small torch ops on the hot path).
    offset = tensor(np.where(batch.next_mask, np.float32(0), np.float32(-1e9)))
    factor = (~batch.done & batch.next_mask.any(axis=1)).astype(np.float32)
    factor *= batch.discount
    with torch.no_grad():
        q_next = target(tensor(batch.next_obs))
        if q_residual:  # Q(accept) of each next candidate = its known part + the network's
            q_next[..., 1] += tensor(batch.next_known)
        # work-conserving: the robot will accept one of its next candidates, so Q(accept) values it
        q_next = (q_next[..., 1] if work_conserving else q_next.amax(dim=-1)) + offset
        best = q_next.amax(dim=-1)  # max over s' candidates ~ a*(s'), see the module docstring
        return tensor(batch.reward).addcmul_(tensor(factor), best)  # line 18, sign fixed


class DQNLearner(QPolicy):
    """Shared-Q-network learner and policy for DQN, improved DQN and their ablations.

    Takes :class:`~policies.learning.acting.QPolicy`'s arguments; with ``learning=True`` it builds the target
    network, the optimizer and the replay buffer (:attr:`trainable`), learns in :meth:`observe` and writes
    full checkpoints. With ``learning=False`` it only acts.

    Attributes:
        trainable: Whether it was built with ``learning=True`` and holds :attr:`target`, :attr:`optimizer`
            and :attr:`buffer` (which exist only then).
        losses: Losses of the gradient steps since the last :meth:`pop_losses`.
        outbox: Actor mode (:meth:`start_actor`): the transitions of each decision step, else ``None``.
    """

    name = "dqn_learner"

    def _init_learning(self) -> None:
        """The target network, optimizer and replay buffer (learning only) and the open transitions."""
        self.trainable = self.learning
        if self.trainable:
            self.target = QNetwork(self.obs_dim, self.training.hidden)  # draws from the global torch stream
            hard_update(self.target, self.online)
            self.target.to(self.device)
            self.target.requires_grad_(False)
            # foreach: one multi-tensor Adam step, not a loop over the six tensors (the same numbers)
            self.optimizer = torch.optim.Adam(
                self.online.parameters(), lr=self.training.learning_rate, foreach=True
            )
            self.buffer = self._make_buffer()
        self.losses: list[float] = []
        self._pending: dict[int, Pending] = {}  # robot id -> its open transition
        #: ``reward.refusal_until = "next_accept"``: robot id -> its refusals since its last accept.
        self._refusals: dict[int, list[Pending]] = {}
        #: ``training.n_step > 1``: robot id -> its closed transitions not yet stored (at most n - 1).
        self._chains: dict[int, list[Transition]] = {}
        self.refusal_until = "next_epoch"  # set from the scenario in reset()
        self.outbox: list[ReplayArrays | None] | None = None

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

    # ------------------------------------------------------------------------------ transitions
    def observe(self, record: DecisionRecord) -> None:
        """Close the pending transitions of the epoch's robots, open new ones, and train."""
        if not self.trainable:
            raise RuntimeError(
                f"{self.name}: built with learning=False, it only acts (no replay buffer, no optimizer); "
                "build it with learning=True to learn"
            )
        ctx = record.context
        if self._cache is not None and self._cache[0] is ctx:
            _, obs, values = self._cache  # what the selection ranked pairs by
        else:
            obs, q_refuse, q_accept = self.q_matrices(ctx)
            values = self.selection_values(q_refuse, q_accept)
        self._cache = None
        chosen = chosen_tasks(record.decision.accepts)  # the robot's own choice (first accept of its row)
        cost = None
        if self.objective == "time":
            cost = priority_time_cost_s(ctx, self.priority_weight, self.energy_weight)
        known = self.known_q(ctx, cost) if self.training.q_residual else None
        joint = self._greedy_joint(ctx, values) if self.training.joint_target and self.utilitarian else {}
        batch: list[Transition] = []
        for i in range(ctx.n_robots):
            cand = np.flatnonzero(ctx.feasible[i])
            if len(cand) == 0:
                continue  # no choice this epoch: the robot keeps waiting for its s'
            rid = int(ctx.robot_ids[i])
            nxt = next_candidates(cand, values[i], self.training.max_next, joint.get(i))
            nxt_obs, nxt_known = obs[i, nxt], None if known is None else known[i, nxt]
            if rid in self._pending:
                closed = self._close(self._pending.pop(rid), ctx.time_s, nxt_obs, False, nxt_known)
                batch.extend(self._n_step(rid, closed))
            if i in chosen:
                k, action = chosen[i], ACCEPT
                for p in self._refusals.pop(rid, ()):  # the chain of refusals ends in this accept's state
                    batch.append(self._close(p, ctx.time_s, nxt_obs, False, nxt_known))
            else:  # refused everything: the refused pair it valued most
                k, action = int(cand[np.argmax(values[i, cand])]), REFUSE
            if self.objective == "time":  # an accept pays for the time it costs; a refusal at close
                r = -float(cost[i, k]) / self.tau_s if action == ACCEPT else 0.0
            else:
                r = float(record.rewards[i, k])  # Eq. 7
            step = Pending(obs[i, k].copy(), action, r, ctx.time_s)
            if action == REFUSE and self.objective == "time" and self.refusal_until == "next_accept":
                self._refusals.setdefault(rid, []).append(step)
            else:
                self._pending[rid] = step
        self.learn_step(self._stack(batch))

    def _greedy_joint(self, ctx: DecisionContext, sel: np.ndarray) -> dict[int, int]:
        """The greedy (noise-free) work-conserving utilitarian joint action on ``sel``: robot row -> task."""
        pairs = utilitarian_assignment(work_conserving_scores(sel, ctx.feasible), ctx.feasible)
        return dict(pairs)

    def _close(
        self,
        pending: Pending,
        now_s: float,
        next_obs: np.ndarray,
        done: bool,
        next_known: np.ndarray | None = None,
    ) -> Transition:
        """``pending`` closed at ``now_s`` under this scenario's objective (:func:`close_transition`)."""
        return close_transition(
            pending,
            now_s,
            next_obs,
            done,
            next_known,
            objective=self.objective,
            gamma=self.training.gamma,
            tau_s=self.tau_s,
        )

    def _n_step(self, rid: int, closed: Transition) -> list[Transition]:
        """What to store of robot ``rid``'s transition just closed (``training.n_step``).

        With ``n_step = 1`` the transition itself. Else it joins the robot's chain, and once the chain holds
        ``n`` transitions its first one is stored as the n-step transition (:func:`n_step_transition`); at
        the episode's end (``closed.done``) every transition of the chain is stored, cut short there.
        """
        n = self.training.n_step
        if n == 1:
            return [closed]
        chain = self._chains.setdefault(rid, [])
        chain.append(closed)
        residual = self.training.q_residual
        if closed.done:
            del self._chains[rid]
            return [n_step_transition(chain[j:], residual) for j in range(len(chain))]
        if len(chain) < n:
            return []
        out = n_step_transition(chain, residual)
        del chain[0]
        return [out]

    def _stack(self, batch: list[Transition]) -> ReplayArrays | None:
        return stack_transitions(batch, self.training.max_next, self.obs_dim, self.training.q_residual)

    # ------------------------------------------------------------------------------ learning
    def learn_step(self, arrays: ReplayArrays | None) -> None:
        """One decision step's learning: store its transitions, count the step, train on schedule.

        In actor mode (:meth:`start_actor`) the transitions go to :attr:`outbox` instead and nothing is
        trained; :meth:`ingest` later replays the steps on the learner in the same order.

        Args:
            arrays: The step's transitions, stacked (``None``: none this step).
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

    def update(self) -> float:
        """One gradient step on a replay minibatch; returns the loss."""
        t = self.training
        b = self.buffer.sample(t.batch_size)
        dev = self.device

        def tensor(a: np.ndarray) -> torch.Tensor:
            x = torch.from_numpy(a)
            return x if dev.type == "cpu" else x.to(dev, non_blocking=True)

        # an accept's known part is its reward (the time cost, exactly as paid); read before y reuses
        # b.reward. An n-step transition's stored reward leaves its known part out already.
        known_s = np.where(b.action == 1, b.reward, np.float32(0)) if t.q_residual and t.n_step == 1 else None
        y = td_target(self.target, b, tensor, work_conserving=t.work_conserving, q_residual=t.q_residual)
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

    # ------------------------------------------------------------------------------ episodes
    def reset(self, scenario: ScenarioView) -> None:
        """Clear the open transitions, take the refusal rule of ``scenario``, then reset the acting side."""
        self._pending.clear()
        self._refusals.clear()
        self._chains.clear()
        self.refusal_until = scenario.config.reward.refusal_until
        if self.training.n_step > 1 and self.refusal_until == "next_accept":
            raise ConfigError(
                f"training.n_step = {self.training.n_step} needs reward.refusal_until = 'next_epoch' (a "
                "chain of refusals closed at the next accept is a multi-step target already), got "
                "'next_accept'"
            )
        super().reset(scenario)

    def end_episode(self) -> None:
        """Close every pending transition as terminal (``y = r``) and forget per-episode state."""
        empty = np.zeros((0, self.obs_dim), dtype=np.float32)
        ends = [self._n_step(rid, self._close(p, p.time_s, empty, True)) for rid, p in self._pending.items()]
        residual = self.training.q_residual  # a chain without an open transition: cut short, bootstrapped
        ends += [[n_step_transition(c[j:], residual) for j in range(len(c))] for c in self._chains.values()]
        ends += [[self._close(p, p.time_s, empty, True)] for chain in self._refusals.values() for p in chain]
        final = self._stack([t for group in ends for t in group])
        if self.outbox is not None:
            self.outbox.append(final)
        elif final is not None:
            self.buffer.add(*final)
        self._pending.clear()
        self._refusals.clear()
        self._chains.clear()
        super().end_episode()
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

    def finish_actor(self) -> list[ReplayArrays | None]:
        """End actor mode; returns the outbox: one entry per decision step, then the episode's last one."""
        out, self.outbox = self.outbox or [], None
        return out

    def ingest(self, outbox: list[ReplayArrays | None]) -> None:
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

    # ------------------------------------------------------------------------------ checkpoints
    def state_dict(self, include_replay: bool = True) -> dict[str, Any]:
        """Everything needed to act (and, with ``include_replay``, to resume training bit-exactly).

        A learner built with ``learning=False`` has no target network, optimizer or replay buffer: its
        ``target`` is its online network, and ``include_replay`` adds only the generator state.
        """
        state = {
            "kind": CHECKPOINT_KIND,
            "format_version": FORMAT_VERSION,
            "algo": self.name,
            "utilitarian": self.utilitarian,
            "prioritized": self.prioritized,
            "training": self.training.model_dump(mode="json"),
            "scenario": self.scenario,
            "observation_schema": observation_schema(self.obs_version),
            "obs_dim": self.obs_dim,
            "idle_patience": self.idle_patience,
            "seed": self.seed,
            "online": to_cpu(self.online.state_dict()),
            "target": to_cpu((self.target if self.trainable else self.online).state_dict()),
            "counters": {"steps": self.steps, "updates": self.updates, "episodes": self.episodes},
        }
        if include_replay:
            if self.trainable:
                state["optimizer"] = to_cpu(self.optimizer.state_dict())
                state["replay"] = self.buffer.state_dict()
            state["rng"] = self.rng.bit_generator.state
        return state

    def _check_training_state(self, state: dict[str, Any], source: str) -> None:
        """Refuse a replay or optimizer state that does not fit this learner's (learning only)."""
        if not self.trainable:
            return
        if "replay" in state:
            check_replay_state(unpack(state["replay"]), self.buffer.state_dict(), self.training, source)
        if "optimizer" in state:
            check_optimizer_state(state["optimizer"], list(self.online.parameters()), source)

    def _load_training_state(self, state: dict[str, Any], source: str) -> None:
        """Restore the target network, the optimizer and the replay buffer (learning only)."""
        if not self.trainable:
            return
        self.target.load_state_dict(state["target"])
        if "optimizer" in state:
            try:
                self.optimizer.load_state_dict(state["optimizer"])
            except (KeyError, TypeError, ValueError, RuntimeError) as exc:
                raise CheckpointError(
                    f"{source}: optimizer state does not fit this learner ({exc})"
                ) from None
            for group in self.optimizer.param_groups:  # a checkpoint written before foreach keeps it fast
                group["foreach"] = True
        if "replay" in state:
            try:
                self.buffer.load_state_dict(unpack(state["replay"]))
            except (KeyError, TypeError, ValueError, IndexError) as exc:
                raise CheckpointError(f"{source}: replay: {exc}") from None

    def save(self, path: str | Path, include_replay: bool = True, **extra: Any) -> Path:
        """Write a checkpoint atomically (:func:`save_atomic`); ``extra`` keys are stored too."""
        return save_atomic({**self.state_dict(include_replay), **extra}, path)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(name={self.name!r}, utilitarian={self.utilitarian}, "
            f"prioritized={self.prioritized}, learning={self.learning}, steps={self.steps}, "
            f"updates={self.updates}, replay={len(self.buffer) if self.trainable else 0})"
        )
