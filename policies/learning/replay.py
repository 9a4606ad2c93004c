"""Experience replay for the DQN learners: a uniform buffer and a prioritized one (Eq. 13-14).

A transition in this project is not a plain ``(s, a, r, s')``: the next state of a robot is the *set* of
(robot, task) observations it will choose from at its next decision epoch. A transition therefore stores

* ``obs``        float32 ``[obs_dim]``     the observation of the (robot, task) pair that was decided,
* ``action``     int64                     0 = refuse, 1 = accept (Eq. 5),
* ``reward``     float32                   the reward of the configured objective (Eq. 7, or the time cost),
* ``next_obs``   float32 ``[K, obs_dim]``  the next epoch's candidate observations, zero padded,
* ``next_mask``  bool ``[K]``              which rows of ``next_obs`` are real candidates,
* ``done``       bool                      whether the trajectory ended (then the target is ``y = r``),
* ``discount``   float32                   the factor of the bootstrap term: ``gamma`` per decision (the
                                           paper's MDP) or ``gamma ** (dt / tau)`` over the seconds ``dt``
                                           to the next decision (the semi-MDP of ``objective = "time"``),
* ``next_known`` float32 ``[K]``           only in a buffer made with ``known=True``
                                           (``training.q_residual``): the known part of
                                           ``Q(accept)`` of each next candidate, its own time cost,

with ``K = max_next``. The learner builds the target ``y = r + discount * max Q_target(s', a)`` (the
paper's pseudo-code line 18 has a sign typo) over the masked candidates.

All arrays are preallocated numpy arrays written as a ring buffer; ``add`` and ``sample`` are batched and
vectorised. All randomness comes from one :class:`numpy.random.Generator`, and ``state_dict`` /
``load_state_dict`` capture it, so training can be checkpointed and resumed bit-exactly.

:class:`PrioritizedReplayBuffer` keeps the priorities in a :class:`SumTree`, so that sampling and priority
updates cost O(log N) per item.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "PrioritizedReplayBuffer",
    "ReplaySample",
    "SumTree",
    "UniformReplayBuffer",
]


_SCAN_NODES = 16_384  # tree levels up to this size are searched with one prefix sum (see SumTree.find)


def _default_arity(capacity: int) -> int:
    """Branching factor in 8..16 with the fewest padded leaves (10 for 10,000: exactly 4 levels)."""

    def padded(k: int) -> int:
        n = k
        while n < capacity:
            n *= k
        return n

    return min(range(8, 17), key=lambda k: (padded(k), -k))


class SumTree:
    """A vectorised sum tree over ``capacity`` non-negative priorities.

    The tree has branching factor ``arity`` (by default the one in 8..16 with the least padding: 10 for
    the paper's 10,000 samples, 4 levels, so a batched search or update is a handful of numpy operations
    per level instead of one per binary level). It is one float64 array ``tree`` holding the levels
    from the root down: level ``l`` has ``arity**l`` nodes starting at offset
    ``(arity**l - 1) / (arity - 1)``, node ``j`` of level ``l`` has the children
    ``arity*j ... arity*j + arity - 1`` on level ``l + 1``, and the last level holds the leaves (the
    priorities themselves) from :attr:`leaf_offset` on. Leaves past ``capacity`` stay 0.
    Search and update cost O(arity * log_arity N) per item; a batched search scans the top of the tree
    (a level of at most 16,384 nodes: all of the paper's 10,000 leaves) with one prefix sum, then descends the
    levels below.

    Args:
        capacity: Number of leaves (at least 1).
        arity: Children per node (at least 2).
        scan_nodes: Largest tree level searched with one prefix sum in :meth:`find` (1: pure descent).
    """

    def __init__(self, capacity: int, arity: int | None = None, scan_nodes: int = _SCAN_NODES) -> None:
        if capacity < 1:
            raise ValueError(f"SumTree: capacity must be >= 1, got {capacity}")
        if arity is None:
            arity = _default_arity(int(capacity))
        if arity < 2:
            raise ValueError(f"SumTree: arity must be >= 2, got {arity}")
        self.capacity = int(capacity)
        self.arity = int(arity)
        depth = 1
        while self.arity**depth < self.capacity:
            depth += 1
        self._depth = depth
        sizes = [self.arity**level for level in range(depth + 1)]
        offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        self.tree = np.zeros(int(offsets[-1]), dtype=np.float64)
        #: Views of ``tree`` per level (root first), each reshaped as (parents, arity) below the root.
        self._levels = [self.tree[offsets[lv] : offsets[lv + 1]] for lv in range(depth + 1)]
        self._blocks = [lv.reshape(-1, self.arity) for lv in self._levels[1:]]
        self.leaf_offset = int(offsets[depth])
        self._leaves = self._levels[-1]
        self._scan_level = max(lv for lv in range(depth + 1) if sizes[lv] <= max(1, scan_nodes))
        #: Running maximum of every priority ever written (0 before the first write).
        self.max_priority = 0.0

    @property
    def total(self) -> float:
        """Sum of all priorities (the root)."""
        return float(self.tree[0])

    def __len__(self) -> int:
        return self.capacity

    def __getitem__(self, indices: np.ndarray | int) -> np.ndarray:
        return self.priorities(indices)

    def priorities(self, indices: np.ndarray | int) -> np.ndarray:
        """Return the priorities stored at leaf ``indices``."""
        return self._leaves[self._check_indices(indices)]

    def update(self, indices: np.ndarray, priorities: np.ndarray) -> None:
        """Set leaf ``indices`` to ``priorities`` and refresh the sums above them.

        Duplicate indices are allowed; the last write wins, as in a plain ``array[indices] = values``.

        Args:
            indices: Leaf indices in ``[0, capacity)``, any shape.
            priorities: Finite, non-negative values, broadcastable to ``indices``.
        """
        indices = self._check_indices(indices).ravel()
        priorities = np.broadcast_to(np.asarray(priorities, dtype=np.float64), indices.shape)
        if indices.size == 0:
            return
        if not np.all(np.isfinite(priorities)) or np.any(priorities < 0):
            raise ValueError("SumTree: priorities must be finite and >= 0")
        self._update(indices, priorities)

    def _update(self, indices: np.ndarray, priorities: np.ndarray) -> None:
        """:meth:`update` without the checks, for callers that guarantee valid input (the replay buffer)."""
        # Last write wins: a stable sort keeps equal indices in write order; keep the last of each run.
        # (Indices from a stratified sample are already sorted, which skips the sort.)
        if np.all(indices[1:] >= indices[:-1]):
            nodes, values = indices, priorities
        else:
            order = np.argsort(indices, kind="stable")
            nodes, values = indices[order], priorities[order]
        last = np.ones(nodes.size, dtype=bool)
        last[:-1] = nodes[1:] != nodes[:-1]
        nodes = nodes[last]
        values = values[last]
        self._leaves[nodes] = values
        self.max_priority = max(self.max_priority, float(values.max()))
        # Recompute every ancestor as the sum of its children, level by level (duplicates agree).
        for level in range(self._depth, 0, -1):
            nodes = nodes // self.arity
            self._levels[level - 1][nodes] = self._blocks[level - 1][nodes].sum(axis=1)

    def find(self, values: np.ndarray) -> np.ndarray:
        """Prefix-sum search: for each value ``v`` the leaf ``i`` with ``sum(p[:i]) <= v < sum(p[:i+1])``.

        Values are clamped to ``[0, total)``, and the descent never enters a zero-sum subtree, so the
        result is always a leaf with a positive priority (hence never an unused slot), even under float
        round-off.

        Args:
            values: Query values, any shape.

        Returns:
            int64 leaf indices, same shape as ``values``.

        Raises:
            ValueError: The tree is empty (total 0) or a value is not finite.
        """
        total = self.tree[0]
        if not total > 0:
            raise ValueError("SumTree: cannot search a tree whose total priority is 0")
        values = np.asarray(values, dtype=np.float64)
        if not np.all(np.isfinite(values)):
            raise ValueError("SumTree: query values must be finite")
        return self._find(values)

    def _find(self, values: np.ndarray) -> np.ndarray:
        """:meth:`find` without the checks (finite values, a positive total)."""
        shape = values.shape
        # The top of the tree, down to the deepest level of at most _SCAN_NODES nodes (a constant), is
        # searched at once with one prefix sum and a binary search; the levels below are descended.
        start = self._scan_level
        prefix_top = np.cumsum(self._levels[start])
        v = np.clip(values.ravel(), 0.0, np.nextafter(prefix_top[-1], 0.0))
        node = np.searchsorted(prefix_top, v, side="right")  # first node whose prefix sum exceeds v
        v -= np.where(node > 0, prefix_top[np.maximum(node - 1, 0)], 0.0)
        np.maximum(v, 0.0, out=v)
        rows = np.arange(v.size)
        k = self.arity
        for block in self._blocks[start:]:
            children = block[node]  # (B, arity)
            prefix = np.cumsum(children, axis=1)
            # The first child whose prefix sum exceeds v; it is positive by construction.
            j = (prefix <= v[:, None]).sum(axis=1)
            over = j >= k  # float round-off left v at or past the node's children: take its last
            if over.any():  # positive child (the node has a positive sum, so one exists)
                last_pos = k - 1 - np.argmax(children[over, ::-1] > 0, axis=1)
                j[over] = last_pos
                v[over] = np.minimum(v[over], np.nextafter(prefix[over, last_pos], 0.0))
            v -= np.where(j > 0, prefix[rows, np.maximum(j - 1, 0)], 0.0)
            np.maximum(v, 0.0, out=v)
            node = node * k + j
        return node.reshape(shape)

    def state_dict(self) -> dict[str, Any]:
        """Return a copy of the tree's state."""
        return {
            "capacity": self.capacity,
            "arity": self.arity,
            "tree": self.tree.copy(),
            "max_priority": self.max_priority,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a state produced by :meth:`state_dict` of a tree with the same capacity."""
        if int(state["capacity"]) != self.capacity:
            raise ValueError(f"SumTree: capacity mismatch ({state['capacity']} != {self.capacity})")
        if int(state.get("arity", 2)) != self.arity or len(state["tree"]) != len(self.tree):
            raise ValueError("SumTree: tree layout mismatch (arity or size)")
        self.tree[:] = state["tree"]
        self.max_priority = float(state["max_priority"])

    def _check_indices(self, indices: np.ndarray | int) -> np.ndarray:
        indices = np.asarray(indices, dtype=np.int64)
        if indices.size and (indices.min() < 0 or indices.max() >= self.capacity):
            raise IndexError(f"SumTree: indices must lie in [0, {self.capacity})")
        return indices


@dataclass
class ReplaySample:
    """A sampled minibatch; every field has the batch size as its leading dimension.

    Attributes:
        obs: float32 ``[B, obs_dim]``.
        action: int64 ``[B]`` (0 = refuse, 1 = accept).
        reward: float32 ``[B]``.
        next_obs: float32 ``[B, K, obs_dim]``, zero padded.
        next_mask: bool ``[B, K]``, True for real next candidates.
        done: bool ``[B]``.
        discount: float32 ``[B]``, the bootstrap factor.
        weights: float32 ``[B]`` importance-sampling weights (all ones for uniform replay).
        indices: int64 ``[B]`` buffer slots, to pass back to ``update_priorities``.
        next_known: float32 ``[B, K]``, the known part of the next candidates' ``Q(accept)`` (``None``
            in a buffer without it).
    """

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    next_mask: np.ndarray
    done: np.ndarray
    discount: np.ndarray
    weights: np.ndarray
    indices: np.ndarray
    next_known: np.ndarray | None = None


_FIELDS = ("obs", "action", "reward", "next_obs", "next_mask", "done", "discount")


class UniformReplayBuffer:
    """Ring buffer of transitions with uniform sampling (the original DQN's experience replay).

    Args:
        capacity: Maximum number of stored transitions; the oldest are overwritten when full.
        obs_dim: Length of one (robot, task) observation.
        max_next: ``K``, the most next-epoch candidates a transition can hold.
        rng: A numpy Generator (shared with the caller) or a seed; all sampling randomness comes from it.
        known: Also store ``next_known`` per transition (``training.q_residual``).
    """

    def __init__(
        self,
        capacity: int,
        obs_dim: int,
        *,
        max_next: int = 16,
        rng: np.random.Generator | int | None = None,
        known: bool = False,
    ) -> None:
        if capacity < 1 or obs_dim < 1 or max_next < 1:
            raise ValueError("replay: capacity, obs_dim and max_next must be >= 1")
        self.capacity = int(capacity)
        self.obs_dim = int(obs_dim)
        self.max_next = int(max_next)
        self.rng = np.random.default_rng(rng)
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.action = np.zeros(capacity, dtype=np.int64)
        self.reward = np.zeros(capacity, dtype=np.float32)
        self.next_obs = np.zeros((capacity, max_next, obs_dim), dtype=np.float32)
        self.next_mask = np.zeros((capacity, max_next), dtype=bool)
        self.done = np.zeros(capacity, dtype=bool)
        self.discount = np.zeros(capacity, dtype=np.float32)
        self.next_known = np.zeros((capacity, max_next), dtype=np.float32) if known else None
        self._fields = (*_FIELDS, "next_known") if known else _FIELDS
        self.pos = 0  # next slot to write
        self.size = 0  # number of stored transitions

    def __len__(self) -> int:
        return self.size

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        next_obs: np.ndarray,
        next_mask: np.ndarray,
        done: np.ndarray,
        discount: np.ndarray | float = 1.0,
        next_known: np.ndarray | None = None,
    ) -> np.ndarray:
        """Store a batch of ``B`` transitions.

        Args:
            obs: ``[B, obs_dim]``.
            action: ``[B]`` in {0, 1}.
            reward: ``[B]``.
            next_obs: ``[B, K', obs_dim]`` with ``K' <= max_next``; padded with zeros up to ``max_next``.
            next_mask: ``[B, K']`` bool; padded with False.
            done: ``[B]`` bool.
            discount: ``[B]`` (or one number for all): the bootstrap factor of each transition.
            next_known: ``[B, K']``, padded with zeros (a buffer made with ``known=True``; None: zeros).

        Returns:
            The int64 slots written. If ``B > capacity`` only the last ``capacity`` transitions are kept.
        """
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim)
        batch = obs.shape[0]
        action = np.asarray(action, dtype=np.int64).reshape(batch)
        reward = np.asarray(reward, dtype=np.float32).reshape(batch)
        done = np.asarray(done, dtype=bool).reshape(batch)
        discount = np.broadcast_to(np.asarray(discount, dtype=np.float32), (batch,))
        next_obs = np.asarray(next_obs, dtype=np.float32).reshape(batch, -1, self.obs_dim)
        next_mask = np.asarray(next_mask, dtype=bool).reshape(batch, -1)
        k = next_obs.shape[1]
        if self.next_known is not None:
            next_known = (
                np.zeros((batch, k), dtype=np.float32)
                if next_known is None
                else np.asarray(next_known, dtype=np.float32).reshape(batch, k)
            )
        if k > self.max_next or next_mask.shape[1] != k:
            raise ValueError(
                f"replay: next_obs has {k} candidates and next_mask {next_mask.shape[1]}; "
                f"both must match and be <= max_next={self.max_next}"
            )
        if np.any((action != 0) & (action != 1)):
            raise ValueError("replay: actions must be 0 (refuse) or 1 (accept)")
        if batch > self.capacity:  # only the newest `capacity` survive a ring write
            drop = batch - self.capacity
            self.pos = (self.pos + drop) % self.capacity
            obs, action, reward, done = obs[drop:], action[drop:], reward[drop:], done[drop:]
            discount = discount[drop:]
            next_obs, next_mask = next_obs[drop:], next_mask[drop:]
            if self.next_known is not None:
                next_known = next_known[drop:]
            batch = self.capacity
        slots = (self.pos + np.arange(batch, dtype=np.int64)) % self.capacity
        self.obs[slots] = obs
        self.action[slots] = action
        self.reward[slots] = reward
        self.done[slots] = done
        self.discount[slots] = discount
        self.next_obs[slots] = 0.0
        self.next_obs[slots, :k] = next_obs
        self.next_mask[slots] = False
        self.next_mask[slots, :k] = next_mask
        if self.next_known is not None:
            self.next_known[slots] = 0.0
            self.next_known[slots, :k] = next_known
        self.pos = int((self.pos + batch) % self.capacity)
        self.size = min(self.size + batch, self.capacity)
        self._on_add(slots)
        return slots

    def sample(self, batch_size: int) -> ReplaySample:
        """Draw ``batch_size`` transitions uniformly with replacement; the weights are all ones."""
        self._check_can_sample(batch_size)
        indices = self.rng.integers(0, self.size, size=batch_size, dtype=np.int64)
        return self._gather(indices, np.ones(batch_size, dtype=np.float32))

    def update_priorities(self, indices: np.ndarray, td_errors: np.ndarray) -> None:
        """No-op, so that a learner can treat both buffers alike."""

    def state_dict(self) -> dict[str, Any]:
        """Return a deep copy of the buffer: arrays, counters and the generator's state."""
        state: dict[str, Any] = {name: getattr(self, name).copy() for name in self._fields}
        state.update(
            capacity=self.capacity,
            obs_dim=self.obs_dim,
            max_next=self.max_next,
            pos=self.pos,
            size=self.size,
            rng_state=self.rng.bit_generator.state,
        )
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a state from :meth:`state_dict` of a buffer with the same shapes."""
        for key in ("capacity", "obs_dim", "max_next"):
            if int(state[key]) != getattr(self, key):
                raise ValueError(f"replay: {key} mismatch ({state[key]} != {getattr(self, key)})")
        for name in self._fields:
            getattr(self, name)[:] = state[name]
        self.pos = int(state["pos"])
        self.size = int(state["size"])
        self.rng.bit_generator.state = state["rng_state"]

    def _on_add(self, slots: np.ndarray) -> None:
        """Let subclasses react to the slots that were just written (a no-op here)."""

    def _check_can_sample(self, batch_size: int) -> None:
        if self.size == 0:
            raise ValueError("replay: cannot sample from an empty buffer")
        if batch_size < 1:
            raise ValueError(f"replay: batch_size must be >= 1, got {batch_size}")

    def _gather(self, indices: np.ndarray, weights: np.ndarray) -> ReplaySample:
        return ReplaySample(
            obs=self.obs[indices],
            action=self.action[indices],
            reward=self.reward[indices],
            next_obs=self.next_obs[indices],
            next_mask=self.next_mask[indices],
            done=self.done[indices],
            discount=self.discount[indices],
            weights=weights,
            indices=indices,
            next_known=None if self.next_known is None else self.next_known[indices],
        )


class PrioritizedReplayBuffer(UniformReplayBuffer):
    """Proportional prioritized replay (Eq. 13-14) on a :class:`SumTree`.

    * priority ``p_j = |delta_j| + eps`` (Eq. 13, the TD error),
    * sampling probability ``P(j) = p_j^alpha / sum_k p_k^alpha`` (Eq. 14 is ``alpha = 1``),
    * stratified sampling: the total is cut into ``batch_size`` equal segments, one draw per segment,
    * importance weights ``w_j = (N P(j))^-beta / max_batch w``, with ``beta`` annealed linearly from
      ``beta0`` to 1 over ``beta_steps`` calls of :meth:`sample`,
    * new transitions enter at the largest priority seen so far (initially 1.0).

    Args:
        capacity: Maximum number of stored transitions.
        obs_dim: Length of one (robot, task) observation.
        max_next: ``K``, the most next-epoch candidates a transition can hold.
        alpha: Priority exponent; 0 is uniform sampling, 1 the paper's Eq. 14.
        beta0: Initial importance-sampling exponent.
        beta_steps: Number of :meth:`sample` calls over which ``beta`` reaches 1 (0: 1 at once).
        eps: Added to ``|delta|`` so no transition gets probability 0.
        rng: A numpy Generator or a seed.
        known: Also store ``next_known`` per transition (``training.q_residual``).
    """

    def __init__(
        self,
        capacity: int,
        obs_dim: int,
        *,
        max_next: int = 16,
        alpha: float = 1.0,
        beta0: float = 0.4,
        beta_steps: int = 100_000,
        eps: float = 1e-6,
        rng: np.random.Generator | int | None = None,
        known: bool = False,
    ) -> None:
        super().__init__(capacity, obs_dim, max_next=max_next, rng=rng, known=known)
        if alpha < 0 or not 0 <= beta0 <= 1 or beta_steps < 0 or eps <= 0:
            raise ValueError("replay: need alpha >= 0, 0 <= beta0 <= 1, beta_steps >= 0, eps > 0")
        self.alpha = float(alpha)
        self.beta0 = float(beta0)
        self.beta_steps = int(beta_steps)
        self.eps = float(eps)
        self.tree = SumTree(capacity)
        #: Largest raw priority |delta| + eps seen so far; new transitions enter with it.
        self.max_priority = 1.0
        self.sample_calls = 0

    @property
    def beta(self) -> float:
        """The importance-sampling exponent the next :meth:`sample` call uses."""
        if self.beta_steps == 0:
            return 1.0
        return self.beta0 + (1.0 - self.beta0) * min(1.0, self.sample_calls / self.beta_steps)

    def sample(self, batch_size: int) -> ReplaySample:
        """Draw ``batch_size`` transitions by stratified proportional sampling, with IS weights."""
        self._check_can_sample(batch_size)
        total = self.tree.total
        segment = total / batch_size
        values = (np.arange(batch_size) + self.rng.random(batch_size)) * segment
        indices = self.tree._find(values)  # values are finite and total > 0 (checked above)
        prob = self.tree._leaves[indices] / total  # Eq. 14
        weights = (self.size * prob) ** (-self.beta)
        weights /= weights.max()
        self.sample_calls += 1
        return self._gather(indices, weights.astype(np.float32))

    def update_priorities(self, indices: np.ndarray, td_errors: np.ndarray) -> None:
        """Set the priorities of sampled ``indices`` from their TD errors (Eq. 13).

        Args:
            indices: Slots returned in :attr:`ReplaySample.indices`.
            td_errors: ``delta_j = y_j - Q(s_j, a_j)``, same length; only ``|delta|`` matters.
        """
        indices = np.asarray(indices, dtype=np.int64).ravel()
        if indices.size == 0:
            return
        if indices.max() >= self.size or indices.min() < 0:
            raise IndexError("replay: update_priorities got an index of an empty slot")
        priorities = np.abs(np.asarray(td_errors, dtype=np.float64)).ravel() + self.eps  # Eq. 13
        if priorities.shape != indices.shape or not np.all(np.isfinite(priorities)):
            raise ValueError("replay: td_errors must be finite and match indices")
        self.max_priority = max(self.max_priority, float(priorities.max()))
        powered = priorities if self.alpha == 1.0 else priorities**self.alpha  # numerator of Eq. 14
        self.tree._update(indices, powered)

    def state_dict(self) -> dict[str, Any]:
        """Return a deep copy of the buffer, including the sum tree and the annealing counter."""
        state = super().state_dict()
        state.update(
            tree=self.tree.state_dict(),
            max_priority=self.max_priority,
            sample_calls=self.sample_calls,
            alpha=self.alpha,
            beta0=self.beta0,
            beta_steps=self.beta_steps,
            eps=self.eps,
        )
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a state from :meth:`state_dict`, hyper-parameters included."""
        super().load_state_dict(state)
        self.tree.load_state_dict(state["tree"])
        self.max_priority = float(state["max_priority"])
        self.sample_calls = int(state["sample_calls"])
        self.alpha = float(state["alpha"])
        self.beta0 = float(state["beta0"])
        self.beta_steps = int(state["beta_steps"])
        self.eps = float(state["eps"])

    def _on_add(self, slots: np.ndarray) -> None:
        self.tree.update(slots, self.max_priority**self.alpha)  # new samples at the maximum priority
