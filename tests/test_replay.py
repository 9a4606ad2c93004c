"""Tests for the sum tree and the uniform / prioritized replay buffers (Eq. 13-14)."""

from __future__ import annotations

import numpy as np
import pytest

from policies.learning.replay import PrioritizedReplayBuffer, SumTree, UniformReplayBuffer

OBS_DIM = 3
MAX_NEXT = 4


def reference_tree(leaves: np.ndarray, tree: SumTree) -> np.ndarray:
    """Bottom-up sums of a plain leaf array, laid out like SumTree.tree (levels from the root down)."""
    k = tree.arity
    level = np.zeros(len(tree.tree) - tree.leaf_offset)
    level[: len(leaves)] = leaves
    levels = [level]
    while len(levels[0]) > 1:
        levels.insert(0, levels[0].reshape(-1, k).sum(axis=1))
    return np.concatenate(levels)


def make_batch(rng: np.random.Generator, batch: int, start: float = 0.0, k: int = MAX_NEXT):
    """A batch of transitions whose obs[:, 0] is a running id (start, start + 1, ...)."""
    obs = rng.normal(size=(batch, OBS_DIM)).astype(np.float32)
    obs[:, 0] = start + np.arange(batch)
    return dict(
        obs=obs,
        action=rng.integers(0, 2, size=batch),
        reward=rng.normal(size=batch),
        next_obs=rng.normal(size=(batch, k, OBS_DIM)),
        next_mask=rng.random((batch, k)) < 0.5,
        done=rng.random(batch) < 0.2,
    )


def filled_prioritized(n: int = 10, capacity: int = 16, seed: int = 0, **kwargs) -> PrioritizedReplayBuffer:
    buf = PrioritizedReplayBuffer(capacity, OBS_DIM, max_next=MAX_NEXT, rng=seed, **kwargs)
    buf.add(**make_batch(np.random.default_rng(seed + 100), n))
    return buf


# ---------------------------------------------------------------------------------------------- sum tree


@pytest.mark.parametrize("scan_nodes", [1, 16, 4096])  # pure descent, mixed, one prefix-sum scan
@pytest.mark.parametrize("arity", [2, 3, 16])
@pytest.mark.parametrize("capacity", [1, 2, 5, 8, 13, 64, 300])
def test_sum_tree_matches_plain_array_after_batched_updates(capacity, arity, scan_nodes):
    rng = np.random.default_rng(capacity)
    tree = SumTree(capacity, arity=arity, scan_nodes=scan_nodes)
    plain = np.zeros(capacity)
    for _ in range(200):
        idx = rng.integers(0, capacity, size=rng.integers(1, 2 * capacity + 2))  # many duplicates
        # integer-valued priorities keep every sum exact; about a third are zero
        prio = rng.integers(0, 3, size=idx.size) * rng.integers(1, 6, size=idx.size)
        tree.update(idx, prio.astype(float))
        plain[idx] = prio  # the semantics SumTree must reproduce: last write wins
        np.testing.assert_array_equal(tree.priorities(np.arange(capacity)), plain)
        np.testing.assert_array_equal(tree.tree, reference_tree(plain, tree))
        assert tree.total == plain.sum()
        if plain.sum() == 0:
            continue
        values = rng.uniform(0, plain.sum(), size=64)
        boundaries = np.concatenate([[0.0], np.cumsum(plain)[:-1]])  # exact prefix sums, may be hit
        values = np.concatenate([values, boundaries, [plain.sum()]])
        found = tree.find(values)
        cumsum = np.cumsum(plain)
        expected = np.searchsorted(cumsum, np.minimum(values, np.nextafter(plain.sum(), 0)), side="right")
        np.testing.assert_array_equal(found, expected)
        assert np.all(plain[found] > 0)


def test_sum_tree_last_write_wins_with_duplicates():
    tree = SumTree(4)
    tree.update(np.array([2, 2, 2, 0]), np.array([5.0, 0.0, 7.0, 1.0]))
    np.testing.assert_array_equal(tree[np.arange(4)], [1.0, 0.0, 7.0, 0.0])
    assert tree.total == 8.0
    tree.update(np.array([2, 2]), np.array([3.0, 0.0]))
    assert tree[2] == 0.0 and tree.total == 1.0
    assert tree.max_priority == 7.0  # running maximum of everything written


def test_sum_tree_find_never_returns_zero_or_empty_leaves_at_edges():
    rng = np.random.default_rng(7)
    for trial in range(300):
        capacity = int(rng.integers(1, 40))
        stored = int(rng.integers(1, capacity + 1))
        tree = SumTree(capacity)
        prio = rng.random(stored) * (rng.random(stored) < 0.6) * 10.0 ** rng.integers(-8, 8, size=stored)
        prio[rng.integers(stored)] = max(prio.max(), 1e-300)  # at least one positive leaf
        tree.update(np.arange(stored), prio)
        total = tree.total
        edges = [
            0.0,
            -1.0,
            np.nextafter(0.0, 1.0),
            np.nextafter(total, 0.0),
            total,
            np.nextafter(total, 2 * total),
            2 * total,
        ]
        cumsum = np.cumsum(prio)
        values = np.concatenate(
            [
                edges,
                cumsum,
                np.nextafter(cumsum, 0.0),
                np.nextafter(cumsum, np.inf),
                rng.uniform(0, total, 50),
            ]
        )
        found = tree.find(values)
        assert found.min() >= 0 and found.max() < stored, trial
        assert np.all(prio[found] > 0), trial


def test_sum_tree_find_float_priorities_is_a_prefix_search():
    rng = np.random.default_rng(3)
    prio = rng.random(1000) * (rng.random(1000) < 0.7)
    tree = SumTree(1000)
    tree.update(np.arange(1000), prio)
    values = rng.uniform(0, tree.total, size=5000)
    found = tree.find(values)
    cumsum = np.cumsum(prio)
    before = cumsum[found] - prio[found]
    tol = 1e-9 * tree.total
    assert np.all(before <= values + tol) and np.all(values < cumsum[found] + tol)
    assert np.all(prio[found] > 0)


def test_sum_tree_rejects_bad_input():
    tree = SumTree(4)
    with pytest.raises(ValueError):
        tree.find(np.array([0.0]))  # empty tree
    with pytest.raises(ValueError):
        tree.update(np.array([0]), np.array([-1.0]))
    with pytest.raises(ValueError):
        tree.update(np.array([0]), np.array([np.nan]))
    with pytest.raises(IndexError):
        tree.update(np.array([4]), np.array([1.0]))


def test_sum_tree_find_frequencies():
    prio = np.array([0.0, 1.0, 2.0, 0.0, 4.0, 3.0])
    tree = SumTree(6)
    tree.update(np.arange(6), prio)
    n = 200_000
    counts = np.bincount(tree.find(np.random.default_rng(0).uniform(0, tree.total, n)), minlength=6)
    p = prio / prio.sum()
    sigma = np.sqrt(n * p * (1 - p))
    assert np.all(np.abs(counts - n * p) <= 4 * sigma + 1e-9)


# ------------------------------------------------------------------------------------------- uniform buffer


def test_uniform_add_sample_shapes_and_padding():
    buf = UniformReplayBuffer(8, OBS_DIM, max_next=MAX_NEXT, rng=0)
    batch = make_batch(np.random.default_rng(1), 5, k=2)  # fewer candidates than max_next
    slots = buf.add(**batch)
    np.testing.assert_array_equal(slots, np.arange(5))
    assert len(buf) == 5
    np.testing.assert_array_equal(buf.next_obs[:5, :2], batch["next_obs"].astype(np.float32))
    assert np.all(buf.next_obs[:5, 2:] == 0) and not buf.next_mask[:5, 2:].any()
    s = buf.sample(32)
    assert s.obs.shape == (32, OBS_DIM) and s.obs.dtype == np.float32
    assert s.action.shape == (32,) and s.action.dtype == np.int64
    assert s.reward.dtype == np.float32 and s.done.dtype == bool
    assert s.next_obs.shape == (32, MAX_NEXT, OBS_DIM) and s.next_mask.shape == (32, MAX_NEXT)
    np.testing.assert_array_equal(s.weights, np.ones(32, dtype=np.float32))
    assert s.indices.max() < 5
    np.testing.assert_array_equal(s.obs, buf.obs[s.indices])


def test_uniform_ring_overwrite():
    buf = UniformReplayBuffer(4, OBS_DIM, max_next=MAX_NEXT, rng=0)
    rng = np.random.default_rng(0)
    buf.add(**make_batch(rng, 3, start=0))
    slots = buf.add(**make_batch(rng, 3, start=3))
    np.testing.assert_array_equal(slots, [3, 0, 1])
    assert len(buf) == 4 and buf.pos == 2
    np.testing.assert_array_equal(buf.obs[:, 0], [4, 5, 2, 3])
    slots = buf.add(**make_batch(rng, 6, start=6))  # bigger than capacity: the newest 4 survive
    np.testing.assert_array_equal(np.sort(buf.obs[:, 0]), [8, 9, 10, 11])
    np.testing.assert_array_equal(buf.obs[slots, 0], [8, 9, 10, 11])
    assert buf.pos == 0


def test_uniform_sampling_is_uniform():
    buf = UniformReplayBuffer(10, OBS_DIM, max_next=MAX_NEXT, rng=1)
    buf.add(**make_batch(np.random.default_rng(0), 10))
    n = 200_000
    counts = np.bincount(buf.sample(n).indices, minlength=10)
    sigma = np.sqrt(n * 0.1 * 0.9)
    assert np.all(np.abs(counts - n / 10) <= 4 * sigma)


def test_add_rejects_bad_shapes_and_actions():
    buf = UniformReplayBuffer(8, OBS_DIM, max_next=2, rng=0)
    with pytest.raises(ValueError):
        buf.add(**make_batch(np.random.default_rng(0), 2, k=3))
    bad = make_batch(np.random.default_rng(0), 2, k=2)
    bad["action"] = np.array([0, 2])
    with pytest.raises(ValueError):
        buf.add(**bad)
    with pytest.raises(ValueError):
        buf.sample(4)  # empty


# --------------------------------------------------------------------------------------- prioritized buffer


def test_new_items_enter_at_max_priority():
    buf = filled_prioritized(n=4, capacity=8)
    np.testing.assert_array_equal(buf.tree[np.arange(4)], np.ones(4))
    buf.update_priorities(np.array([0, 1]), np.array([-3.0, 0.5]))
    assert buf.max_priority == pytest.approx(3.0 + buf.eps)
    slots = buf.add(**make_batch(np.random.default_rng(9), 2))
    np.testing.assert_allclose(buf.tree[slots], 3.0 + buf.eps)
    # the maximum is a running one: lowering every priority does not lower it
    buf.update_priorities(np.arange(6), np.zeros(6))
    slots = buf.add(**make_batch(np.random.default_rng(9), 1))
    np.testing.assert_allclose(buf.tree[slots], 3.0 + buf.eps)


def test_ring_overwrite_resets_priority_and_never_samples_empty_slots():
    buf = filled_prioritized(n=3, capacity=5)
    for _ in range(20):
        s = buf.sample(16)
        assert s.indices.max() < len(buf)
    buf.update_priorities(np.arange(3), np.array([0.0, 10.0, 0.0]))
    buf.add(**make_batch(np.random.default_rng(1), 4))  # wraps: slots 3, 4, 0, 1
    assert len(buf) == 5
    np.testing.assert_allclose(
        buf.tree[np.arange(5)], [10 + buf.eps, 10 + buf.eps, buf.eps, 10 + buf.eps, 10 + buf.eps]
    )


@pytest.mark.parametrize("alpha", [1.0, 0.6])
def test_prioritized_sampling_frequencies(alpha):
    buf = filled_prioritized(n=8, capacity=8, alpha=alpha)
    td = np.array([0.0, 1.0, 2.0, 3.0, 0.5, 8.0, 0.25, 4.0])
    buf.update_priorities(np.arange(8), td)
    p = (np.abs(td) + buf.eps) ** alpha
    p /= p.sum()  # Eq. 14
    calls, batch = 200, 1000
    counts = np.zeros(8)
    for _ in range(calls):
        counts += np.bincount(buf.sample(batch).indices, minlength=8)
    n = calls * batch
    sigma = np.sqrt(n * p * (1 - p))  # multinomial bound; stratified sampling only lowers the variance
    assert np.all(np.abs(counts - n * p) <= 4 * sigma + 1)


def test_importance_weights_formula():
    buf = filled_prioritized(n=5, capacity=8, alpha=0.5, beta0=0.3, beta_steps=1000, seed=4)
    td = np.array([0.1, 2.0, -1.0, 5.0, 0.0])
    buf.update_priorities(np.arange(5), td)
    beta = buf.beta
    assert beta == pytest.approx(0.3)
    s = buf.sample(6)
    pa = (np.abs(td) + buf.eps) ** 0.5
    prob = pa / pa.sum()
    w = (5 * prob[s.indices]) ** -beta
    np.testing.assert_allclose(s.weights, w / w.max(), rtol=1e-6)
    assert s.weights.max() == pytest.approx(1.0) and s.weights.dtype == np.float32


def test_importance_weights_all_ones_when_beta_or_alpha_is_zero():
    td = np.array([0.1, 2.0, -1.0, 5.0, 0.0, 3.3])
    # beta = 0 (the first call with beta0 = 0): no correction at all
    buf = filled_prioritized(n=6, capacity=8, beta0=0.0, beta_steps=100)
    buf.update_priorities(np.arange(6), td)
    assert buf.beta == 0.0
    np.testing.assert_array_equal(buf.sample(16).weights, np.ones(16, dtype=np.float32))
    # alpha = 0: sampling is uniform, so every weight is 1 whatever beta is
    buf = filled_prioritized(n=6, capacity=8, alpha=0.0, beta_steps=5)
    buf.update_priorities(np.arange(6), td)
    for _ in range(10):
        np.testing.assert_array_equal(buf.sample(16).weights, np.ones(16, dtype=np.float32))


def test_beta_anneals_linearly_to_one():
    buf = filled_prioritized(n=4, beta0=0.4, beta_steps=10)
    betas = []
    for _ in range(15):
        betas.append(buf.beta)
        buf.sample(2)
    np.testing.assert_allclose(betas[:11], 0.4 + 0.06 * np.arange(11))
    assert betas[10:] == [1.0] * 5
    assert filled_prioritized(n=4, beta_steps=0).beta == 1.0


def test_update_priorities_rejects_empty_slots():
    buf = filled_prioritized(n=3, capacity=8)
    with pytest.raises(IndexError):
        buf.update_priorities(np.array([5]), np.array([1.0]))


# ------------------------------------------------------------------------------------------ checkpointing


def _run(buf, rng: np.random.Generator, steps: int) -> list:
    """Interleave adds, samples and priority updates; return everything sampled."""
    out = []
    for step in range(steps):
        buf.add(**make_batch(rng, 3, start=100 * step))
        s = buf.sample(8)
        buf.update_priorities(s.indices, rng.normal(size=8))
        out.append(s)
    return out


@pytest.mark.parametrize("cls", [UniformReplayBuffer, PrioritizedReplayBuffer])
def test_state_dict_round_trip_reproduces_next_samples(cls):
    buf = cls(16, OBS_DIM, max_next=MAX_NEXT, rng=np.random.default_rng(5))
    data_rng = np.random.default_rng(6)
    _run(buf, data_rng, 10)  # wraps the ring
    state = buf.state_dict()
    data_state = data_rng.bit_generator.state
    expected = _run(buf, data_rng, 10)

    restored = cls(16, OBS_DIM, max_next=MAX_NEXT, rng=123)  # different seed: must be overwritten
    restored.load_state_dict(state)
    data_rng.bit_generator.state = data_state
    got = _run(restored, data_rng, 10)
    for a, b in zip(expected, got, strict=True):
        for field in ("obs", "action", "reward", "next_obs", "next_mask", "done", "weights", "indices"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    if cls is PrioritizedReplayBuffer:
        np.testing.assert_array_equal(buf.tree.tree, restored.tree.tree)
        assert buf.beta == restored.beta and buf.max_priority == restored.max_priority


def test_state_dict_is_a_copy():
    buf = filled_prioritized(n=4)
    state = buf.state_dict()
    buf.add(**make_batch(np.random.default_rng(0), 4))
    buf.update_priorities(np.arange(4), np.full(4, 9.0))
    assert state["size"] == 4 and state["tree"]["tree"][buf.tree.leaf_offset] == 1.0
    with pytest.raises(ValueError):
        UniformReplayBuffer(32, OBS_DIM, max_next=MAX_NEXT).load_state_dict(state)


@pytest.mark.parametrize("cls", [UniformReplayBuffer, PrioritizedReplayBuffer])
def test_known_parts_of_next_q_are_stored_padded_sampled_and_restored(cls):
    buf = cls(5, 3, max_next=4, rng=0, known=True)
    nxt = np.ones((2, 3, 3), dtype=np.float32)
    known = np.array([[-1.0, -2.0, -3.0], [-4.0, -5.0, -6.0]], dtype=np.float32)
    slots = buf.add(
        np.zeros((2, 3)), [1, 0], [0.5, -0.1], nxt, np.ones((2, 3), bool), [False, True], 0.9, known
    )
    np.testing.assert_array_equal(buf.next_known[slots], [[-1, -2, -3, 0], [-4, -5, -6, 0]])  # padded with 0
    sample = buf.sample(16)
    np.testing.assert_array_equal(sample.next_known, buf.next_known[sample.indices])
    state = buf.state_dict()
    other = cls(5, 3, max_next=4, rng=1, known=True)
    other.load_state_dict(state)
    np.testing.assert_array_equal(other.next_known, buf.next_known)
    buf.add(np.zeros((6, 3)), [1] * 6, [0.0] * 6, np.ones((6, 2, 3)), np.ones((6, 2), bool), [False] * 6)
    assert np.all(buf.next_known == 0)  # a wrap-around write without known parts stores zeros
    plain = cls(5, 3, max_next=4, rng=0)  # without known parts nothing changes: no field, none sampled
    plain.add(np.zeros((1, 3)), [1], [0.0], nxt[:1], np.ones((1, 3), bool), [False])
    assert plain.next_known is None and "next_known" not in plain.state_dict()
    assert plain.sample(2).next_known is None
