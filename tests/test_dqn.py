"""Tests for the DQN / improved-DQN learner, driven directly on hand-built decision epochs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from scipy.optimize import linear_sum_assignment

from policies.learning.dqn import DQNLearner, DQNPolicy, ImprovedDQNPolicy, load_checkpoint, save_atomic
from policies.learning.selection import utilitarian_assignment, work_conserving_scores
from rmfs_agents.decision import DecisionContext, DecisionRecord
from rmfs_agents.mdp import OBS_FEATURES_V2, eq7_reward

torch.set_num_threads(1)

FAST = {
    "learning_starts": 64,
    "batch_size": 64,
    "greedy_prob_start": 0.3,
    "greedy_prob_increment": 2e-3,
    "target_update": 50,
    "replay_size": 2000,
    "hidden": [32, 32],
}


def bandit_context(rng: np.random.Generator, n_r: int = 3, n_t: int = 5) -> DecisionContext:
    """A random R x T assignment problem whose pair values are the Eq. 7 rewards."""
    revenue = rng.uniform(1, 10, n_t)
    energy = rng.uniform(0.2, 6.0, (n_r, n_t))
    feasible = rng.random((n_r, n_t)) < 0.9
    reward = eq7_reward(revenue[None, :], energy, feasible, 1.0, 1.0)
    travel = rng.uniform(10, 100, (n_r, n_t))
    return DecisionContext(
        step=0,
        time_s=0.0,
        robot_ids=np.arange(n_r),
        robot_rows=np.arange(n_r),
        robot_pos=np.zeros((n_r, 2), dtype=np.int64),
        robot_battery=rng.uniform(20, 100, n_r),
        robot_free=np.ones(n_r, dtype=np.int8),
        robot_shelf=np.full(n_r, -1),
        task_ids=np.arange(n_t),
        task_revenue=revenue,
        task_station=np.zeros(n_t, dtype=np.int64),
        task_shelf=np.arange(n_t),
        task_items=np.ones(n_t, dtype=np.int64),
        task_pick_s=np.full(n_t, 12.0),
        task_age_s=np.zeros(n_t),
        station_queue=np.zeros(n_t, dtype=np.int64),
        to_shelf_s=travel / 2,
        to_station_s=travel * 0.75,
        travel_s=travel,
        energy=energy,
        reward=reward,
        feasible=feasible,
        info={"time_scale_s": 100.0, "revenue_max": 10.0},
        forecast=lambda: (np.zeros(1), np.zeros(1)),
    )


def execute(ctx: DecisionContext, decision) -> DecisionRecord:
    """A minimal scheduler: first accept per robot and per task wins, Eq. 7 reward paid."""
    rewards = np.zeros((ctx.n_robots, ctx.n_tasks))
    rows, cols, assigned = set(), set(), []
    order = sorted(decision.accepts, key=lambda p: (-decision.scores[p], p))
    for i, k in order:
        if i in rows or k in cols or not ctx.feasible[i, k]:
            continue
        rows.add(i)
        cols.add(k)
        assigned.append((i, k))
        rewards[i, k] = ctx.reward[i, k]
    return DecisionRecord(
        ctx, decision, sorted(assigned), len(decision.accepts) - len(assigned), 0, rewards, "t", 0.0
    )


def optimal_value(ctx: DecisionContext) -> float:
    gain = np.maximum(np.where(ctx.feasible, ctx.reward, 0.0), 0.0)
    r, c = linear_sum_assignment(gain, maximize=True)
    return float(gain[r, c].sum())


def test_assignment_bandit_reaches_95_percent_of_optimum():
    agent = ImprovedDQNPolicy(learning=True, training=FAST, seed=0)
    rng = np.random.default_rng(1)
    for _ in range(1500):  # one-step episodes
        ctx = bandit_context(rng)
        agent.observe(execute(ctx, agent.decide(ctx)))
        agent.end_episode()
    assert agent.updates > 1000
    eval_rng = np.random.default_rng(99)
    got = best = 0.0
    for _ in range(200):
        ctx = bandit_context(eval_rng)
        record = execute(ctx, agent.act(ctx, explore=False))
        assert record.conflicts == 0  # utilitarian selection never conflicts
        got += record.total_reward
        best += optimal_value(ctx)
    assert got / best >= 0.95, got / best


def test_decision_is_inspectable_and_scores_are_advantages():
    agent = ImprovedDQNPolicy(learning=False, training=FAST, seed=0, checkpoint=None)
    ctx = bandit_context(np.random.default_rng(0))
    d = agent.decide(ctx)
    np.testing.assert_allclose(d.scores, d.info["q_accept"] - d.info["q_refuse"], rtol=1e-6)
    assert d.info["advantage"] is d.scores and d.info["assignment"] == d.accepts
    assert all(ctx.feasible[p] for p in d.accepts)
    assert len({k for _, k in d.accepts}) == len(d.accepts)


def test_independent_dqn_explores_and_may_conflict():
    agent = DQNPolicy(learning=True, training=FAST, seed=0)
    assert not agent.utilitarian and not agent.prioritized
    rng = np.random.default_rng(3)
    conflicts = 0
    for _ in range(100):
        ctx = bandit_context(rng, n_r=4, n_t=2)
        record = execute(ctx, agent.decide(ctx))
        conflicts += record.conflicts
        agent.observe(record)
        agent.end_episode()
    assert conflicts > 0  # independent argmax lets two robots accept one task
    assert agent.greedy_prob == pytest.approx(0.3 + 100 * 2e-3)


def test_transitions_chain_to_next_epoch_and_end_done():
    agent = ImprovedDQNPolicy(
        learning=True, training={**FAST, "learning_starts": 10_000, "max_next": 3}, seed=0
    )
    rng = np.random.default_rng(4)
    for _ in range(2):
        ctx = bandit_context(rng, n_r=2, n_t=6)
        ctx.feasible[:] = True
        agent.observe(execute(ctx, agent.decide(ctx)))
    buf = agent.buffer
    assert len(buf) == 2 and not buf.done[:2].any() and buf.next_mask[:2].sum() == 6  # K = 3 candidates each
    agent.end_episode()
    assert len(buf) == 4 and buf.done[2:4].all() and not buf.next_mask[2:4].any()


def test_target_network_unchanged_between_copies():
    agent = ImprovedDQNPolicy(learning=True, training={**FAST, "target_update": 40}, seed=0)
    rng = np.random.default_rng(5)
    copies = 0
    for _ in range(400):
        before = [p.detach().clone() for p in agent.target.parameters()]
        ctx = bandit_context(rng)
        agent.observe(execute(ctx, agent.decide(ctx)))  # at most one gradient step
        agent.end_episode()
        same = all(torch.equal(a, b) for a, b in zip(before, agent.target.parameters(), strict=True))
        if not same:  # the target moves only on a copy step, and then equals the online network
            copies += 1
            assert agent.updates % 40 == 0
            assert all(
                torch.equal(a, b)
                for a, b in zip(agent.online.parameters(), agent.target.parameters(), strict=True)
            )
    assert agent.updates > 200 and copies == agent.updates // 40
    assert not all(
        torch.equal(a, b) for a, b in zip(agent.online.parameters(), agent.target.parameters(), strict=True)
    )


def test_checkpoint_round_trip(tmp_path):
    agent = ImprovedDQNPolicy(learning=True, training=FAST, seed=0)
    rng = np.random.default_rng(6)
    for _ in range(120):
        ctx = bandit_context(rng)
        agent.observe(execute(ctx, agent.decide(ctx)))
        agent.end_episode()
    path = agent.save(tmp_path / "a.pt")
    clone = ImprovedDQNPolicy(path, learning=True)
    for a, b in zip(agent.online.parameters(), clone.online.parameters(), strict=True):
        assert torch.equal(a, b)
    assert (clone.steps, clone.updates, len(clone.buffer)) == (agent.steps, agent.updates, len(agent.buffer))
    np.testing.assert_array_equal(clone.buffer.tree.tree, agent.buffer.tree.tree)
    ctx = bandit_context(rng)  # identical future: same exploration draws, same replay samples
    assert agent.decide(ctx).accepts == clone.decide(ctx).accepts
    assert agent.update() == clone.update()
    greedy = ImprovedDQNPolicy(path)
    assert not greedy.learning and greedy.decide(ctx).accepts == agent.act(ctx).accepts


def test_incompatible_checkpoint_is_refused(tmp_path):
    agent = DQNLearner(training=FAST)
    state = agent.state_dict(include_replay=False)
    bad = dict(state, observation_schema={"version": 0, "features": ["f_i", "B_i"]})
    save_atomic(bad, tmp_path / "schema.pt")
    with pytest.raises(ValueError, match="observation schema version 0, this code observes versions 2, 3"):
        load_checkpoint(tmp_path / "schema.pt")
    v1 = {"version": 1, "features": list(OBS_FEATURES_V2[:10])}  # a checkpoint of the first feature set
    save_atomic(dict(state, observation_schema=v1), tmp_path / "v1.pt")
    with pytest.raises(ValueError, match=r"version 1, this code observes versions 2, 3.*train a new one"):
        ImprovedDQNPolicy(tmp_path / "v1.pt")
    save_atomic(dict(state, format_version=99), tmp_path / "v.pt")
    with pytest.raises(ValueError, match="format version 99"):
        ImprovedDQNPolicy(tmp_path / "v.pt")
    with pytest.raises(ValueError, match="does not exist"):
        ImprovedDQNPolicy(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="cannot be read"):
        ImprovedDQNPolicy(tmp_path / "junk.pt")


def test_actor_outbox_ingested_by_the_learner_equals_online_learning():
    """An actor with the learner's weights, replayed by ``ingest``, trains exactly as ``observe`` does."""
    cfg = {**FAST, "learning_starts": 8, "batch_size": 8, "updates_per_step": 2, "train_every": 2}
    online = ImprovedDQNPolicy(learning=True, training=cfg, seed=0)
    learner = ImprovedDQNPolicy(learning=True, training=cfg, seed=0)
    actor = ImprovedDQNPolicy(learning=True, training=cfg, seed=9)
    rng = np.random.default_rng(5)
    # two-step episodes trained after their second step (so online learning acts on the weights the
    # episode started with too), greedy acting (the exploration streams differ by design)
    for episode in range(30):
        contexts = [bandit_context(rng) for _ in range(2)]
        actor.start_actor(learner.acting_weights(), learner.steps, episode, seed=1)
        for ctx in contexts:
            online.observe(execute(ctx, online.act(ctx, explore=False)))
            actor.observe(execute(ctx, actor.act(ctx, explore=False)))
        online.end_episode()
        actor.end_episode()
        learner.ingest(actor.finish_actor())
    assert online.updates == learner.updates >= 50 and online.steps == learner.steps == 60
    assert online.episodes == learner.episodes == 30 and actor.outbox is None
    for name in ("obs", "action", "reward", "next_obs", "next_mask", "done", "discount"):
        np.testing.assert_array_equal(getattr(online.buffer, name), getattr(learner.buffer, name))
    for a, b in zip(online.online.parameters(), learner.online.parameters(), strict=True):
        assert torch.equal(a, b)


def test_numpy_and_torch_inference_choose_alike():
    torch_agent = ImprovedDQNPolicy(learning=False, training={**FAST, "inference": "torch"}, checkpoint=None)
    numpy_agent = ImprovedDQNPolicy(learning=False, training={**FAST, "inference": "numpy"}, checkpoint=None)
    numpy_agent.online.load_state_dict(torch_agent.online.state_dict())
    rng = np.random.default_rng(6)
    for _ in range(20):
        ctx = bandit_context(rng, n_r=4, n_t=7)
        a, b = torch_agent.decide(ctx), numpy_agent.decide(ctx)
        np.testing.assert_allclose(a.scores, b.scores, rtol=1e-5, atol=1e-6)
        assert a.accepts == b.accepts


def test_checkpoint_trained_on_a_gpu_acts_on_a_cpu_only_machine(tmp_path, monkeypatch):
    agent = ImprovedDQNPolicy(learning=True, training=FAST, seed=0)
    state = agent.state_dict()
    state["training"]["device"] = "cuda"  # as a GPU training writes it (tensors are saved on the CPU)
    save_atomic(state, tmp_path / "gpu.pt")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    policy = ImprovedDQNPolicy(tmp_path / "gpu.pt")
    assert policy.device.type == "cpu" and policy.training.device == "cpu"
    ctx = bandit_context(np.random.default_rng(8))
    assert policy.decide(ctx).accepts == agent.act(ctx).accepts
    with pytest.raises(ValueError, match="training.device = 'cuda': torch sees no CUDA GPU"):
        ImprovedDQNPolicy(learning=True, training={**FAST, "device": "cuda"})


@pytest.mark.parametrize("policy_cls", [ImprovedDQNPolicy, DQNPolicy])
def test_work_conserving_learner_never_refuses_a_task_it_can_get(policy_cls):
    agent = policy_cls(learning=True, training={**FAST, "work_conserving": True}, seed=0)
    rng = np.random.default_rng(11)
    for epoch in range(120):
        ctx = bandit_context(rng, n_r=int(rng.integers(1, 5)), n_t=int(rng.integers(1, 6)))
        decision = agent.act(ctx, explore=epoch % 2 == 0)  # exploring and greedy epochs alike
        rows = {i for i, _ in decision.accepts}
        assert all(ctx.feasible[p] for p in decision.accepts)
        if policy_cls is DQNPolicy:  # every robot with a feasible task accepts one
            assert rows == set(np.flatnonzero(ctx.feasible.any(axis=1)).tolist())
        else:  # a largest conflict-free matching of the feasible pairs
            r, c = linear_sum_assignment(ctx.feasible.astype(float), maximize=True)
            assert len(decision.accepts) == int(ctx.feasible[r, c].sum())
            assert len({k for _, k in decision.accepts}) == len(decision.accepts)
        agent.observe(execute(ctx, decision))
        agent.end_episode()
    assert agent.updates > 0


def test_work_conserving_target_bootstraps_from_q_accept_only():
    """A huge Q(refuse) in the next state moves the paper's target, not the work-conserving one."""
    losses = {}
    for wc in (False, True):
        agent = ImprovedDQNPolicy(
            learning=True,
            training={**FAST, "work_conserving": wc, "learning_starts": 10_000, "batch_size": 8},
            seed=0,
        )
        rng = np.random.default_rng(12)
        for _ in range(30):  # two-epoch episodes: every transition has a next state
            for _ in range(2):
                ctx = bandit_context(rng)
                agent.observe(execute(ctx, agent.decide(ctx)))
            agent.end_episode()
        with torch.no_grad():
            last = agent.target.net[-1]
            last.bias[0] += 1e4  # Q_target(s', refuse) = +10,000
        losses[wc] = agent.update()
    assert losses[False] > 1e6 and losses[True] < 1e3, losses


def with_queues(ctx: DecisionContext, rng: np.random.Generator, n_stations: int = 3) -> DecisionContext:
    """``ctx`` with its tasks spread over stations that are busy for a while (so waits are predicted)."""
    free = rng.uniform(0, 150, n_stations)
    return dataclasses.replace(
        ctx, task_station=rng.integers(0, n_stations, ctx.n_tasks), forecast=lambda: (free, free)
    )


def _time_objective(agent) -> None:
    """Point a hand-driven learner at the time objective (what reset() reads off a scenario)."""
    agent.objective, agent.tau_s = "time", 100.0


def test_residual_q_accept_is_the_known_time_cost_plus_the_network():
    agent = ImprovedDQNPolicy(
        learning=True, training={**FAST, "work_conserving": True, "q_residual": True}, seed=0
    )
    _time_objective(agent)
    ctx = with_queues(bandit_context(np.random.default_rng(13), n_r=4, n_t=6), np.random.default_rng(14))
    assert ctx.wait_s.max() > 0
    obs, _, q_accept = agent.q_matrices(ctx)
    net = agent.online.numpy_q_values(obs.reshape(-1, obs.shape[-1])).reshape(4, 6, 2)[..., 1]
    np.testing.assert_allclose(q_accept, net - (ctx.to_shelf_s + ctx.wait_s) / 100.0, rtol=1e-5, atol=1e-5)
    with torch.no_grad():  # a network that adds nothing: the work-conserving matching is queue_aware's
        agent.online.net[-1].weight.zero_()
        agent.online.net[-1].bias.zero_()
    from policies.queue_aware import QueueAwarePolicy

    rng = np.random.default_rng(15)
    for _ in range(50):
        ctx = with_queues(bandit_context(rng, n_r=int(rng.integers(1, 5)), n_t=int(rng.integers(1, 7))), rng)
        mine = agent.act(ctx, explore=False).accepts
        theirs = QueueAwarePolicy().decide(ctx).accepts
        cost = ctx.to_shelf_s + ctx.wait_s
        assert len(mine) == len(theirs)
        assert sum(cost[p] for p in mine) == pytest.approx(sum(cost[p] for p in theirs))


def test_residual_target_adds_the_next_candidates_known_parts():
    """Zero network: y = r + discount * max_k known_k and Q = r (an accept), so TD = discount * max known."""
    agent = ImprovedDQNPolicy(
        learning=True,
        training={**FAST, "work_conserving": True, "q_residual": True, "prioritized": False},
        seed=0,
    )
    with torch.no_grad():
        for net in (agent.online, agent.target):
            net.net[-1].weight.zero_()
            net.net[-1].bias.zero_()
    n, d = 64, agent.obs_dim
    known = np.tile(np.array([-0.7, -0.2, -0.5], dtype=np.float32), (n, 1))
    agent.buffer.add(
        np.zeros((n, d)),
        np.ones(n),
        np.full(n, -0.3),
        np.zeros((n, 3, d)),
        np.ones((n, 3), bool),
        np.zeros(n, bool),
        0.8,
        known,
    )
    assert agent.update() == pytest.approx((0.8 * -0.2) ** 2, rel=1e-5)


def test_joint_target_stores_the_robots_pair_of_the_greedy_joint_next_action():
    agent = ImprovedDQNPolicy(
        learning=True,
        training={**FAST, "work_conserving": True, "joint_target": True, "learning_starts": 10_000},
        seed=0,
    )
    rng = np.random.default_rng(21)
    first = bandit_context(rng, n_r=3, n_t=5)
    agent.observe(execute(first, agent.decide(first)))
    second = bandit_context(rng, n_r=3, n_t=5)
    obs, _, q_accept = agent.q_matrices(second)
    greedy = dict(utilitarian_assignment(work_conserving_scores(q_accept, second.feasible), second.feasible))
    agent.observe(execute(second, agent.decide(second)))  # closes the first epoch's transitions
    buf = agent.buffer
    closed = [j for j in range(len(buf)) if buf.next_mask[j].any()]
    assert len(closed) == len(greedy) > 0
    for j, i in zip(closed, sorted(greedy), strict=True):  # robots close in row order
        assert buf.next_mask[j].sum() == 1
        np.testing.assert_array_equal(buf.next_obs[j, 0], obs[i, greedy[i]])
    with pytest.raises(ValueError, match="joint_target = true needs work_conserving"):
        ImprovedDQNPolicy(learning=True, training={"joint_target": True})
