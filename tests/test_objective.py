"""The two objectives: Eq. 7 per decision ("paper") and the semi-MDP of the time a decision costs ("time")."""

from __future__ import annotations

import numpy as np
import pytest

from policies.learning.dqn import ImprovedDQNPolicy
from rmfs_agents.config import ConfigError, build_config
from rmfs_agents.mdp import semi_mdp_discount, time_cost_s
from rmfs_agents.model import RMFSModel

SMALL = {"block_rows": 2, "block_cols": 3, "n_stations": 2, "n_robots": 5, "n_tasks": 30}
FAST = {"learning_starts": 10_000, "replay_size": 4000, "hidden": [16]}  # fill the buffer, never train


def _trained_buffer(objective: str, seed: int = 0):
    policy = ImprovedDQNPolicy(learning=True, training=FAST, seed=seed)
    model = RMFSModel(policy=policy, seed=seed, objective=objective, **SMALL)
    summary = model.run()
    assert summary["complete"]
    buf = policy.buffer
    n = len(buf)
    return policy, model, {f: getattr(buf, f)[:n] for f in ("action", "reward", "done", "discount")}


def test_the_default_objective_is_time_and_bad_values_are_refused() -> None:
    assert build_config().reward.objective == "time" and build_config().reward.tau_s == 100.0
    with pytest.raises(ConfigError, match=r"reward.objective.*'money'"):
        build_config(objective="money")
    with pytest.raises(ConfigError, match=r"reward.tau_s.*-1"):
        build_config(tau_s=-1)


def test_semi_mdp_discount_is_gamma_per_tau_seconds() -> None:
    assert semi_mdp_discount(0.9, 100.0, 100.0) == pytest.approx(0.9)
    assert semi_mdp_discount(0.9, 0.0, 100.0) == 1.0
    assert semi_mdp_discount(0.9, 250.0, 100.0) == pytest.approx(0.9**2.5)
    dts = np.array([1.0, 10.0, 100.0, 1000.0])
    assert np.all(np.diff(semi_mdp_discount(0.9, dts, 100.0)) < 0)


def test_paper_objective_stores_eq7_and_gamma_per_decision() -> None:
    policy, model, b = _trained_buffer("paper")
    assert len(b["action"]) > 50
    assert np.allclose(b["discount"], policy.training.gamma)
    assert (b["reward"][b["action"] == 0] == 0).all()  # Eq. 7 "otherwise"
    assert (b["reward"][b["action"] == 1] > 0).any()


def test_time_objective_pays_the_seconds_and_discounts_by_them() -> None:
    policy, model, b = _trained_buffer("time")
    tau, gamma = model.config.reward.tau_s, policy.training.gamma
    assert (b["reward"] <= 0).all()
    refused = (b["action"] == 0) & ~b["done"]
    assert refused.any() and (b["action"] == 1).any()
    # a refusal pays -dt / tau for the dt seconds it waited, and is discounted by gamma ** (dt / tau)
    dt = -b["reward"][refused] * tau
    assert np.allclose(b["discount"][refused], gamma ** (dt / tau), rtol=1e-5)
    assert (dt >= model.config.tick_s - 1e-6).all()
    # an accept that is not the last of the cycle is discounted over the whole task (tens of seconds)
    accepted = (b["action"] == 1) & ~b["done"]
    assert (b["discount"][accepted] < gamma ** (10 / tau)).all()
    assert np.allclose(b["discount"][b["done"]], 1.0)


def test_time_cost_is_the_empty_drive_plus_the_predicted_wait() -> None:
    model = RMFSModel(policy="greedy", seed=1, **SMALL)
    seen = 0
    while model.running and model.steps < 600:
        model.step()
        if model.decisions and model.decisions[-1].context.step == model.steps - 1:
            ctx = model.decisions[-1].context
            cost = time_cost_s(ctx)
            assert np.allclose(cost, ctx.to_shelf_s + ctx.wait_s) and (cost >= ctx.to_shelf_s).all()
            seen += 1
    assert seen > 5


def test_eq7_is_reported_whatever_the_objective() -> None:
    """The objective changes what a learner is paid, not the run of a policy that does not learn."""
    runs = [RMFSModel(policy="hungarian", seed=4, objective=o, **SMALL).run() for o in ("paper", "time")]
    assert runs[0]["total_revenue"] == runs[1]["total_revenue"] > 0
    assert runs[0]["makespan_s"] == runs[1]["makespan_s"]


def test_warm_start_demonstrates_queue_aware_then_acts_on_its_own() -> None:
    from policies.queue_aware import QueueAwarePolicy

    policy = ImprovedDQNPolicy(learning=True, training={**FAST, "warm_start_episodes": 1}, seed=2)
    demo = QueueAwarePolicy()
    model = RMFSModel(policy=policy, seed=2, **SMALL)
    model.run()
    records = list(model.decisions)
    assert records and all(r.decision.info["demonstrated"] for r in records)
    for r in records:
        expected = sorted(demo.decide(r.context).accepts)
        forced = set(r.decision.info["forced"])
        assert sorted(p for p in r.decision.accepts if p[0] not in forced) == expected
    assert policy.episodes == 1 and len(policy.buffer) > 0
    second = RMFSModel(policy=policy, seed=3, **SMALL)
    second.run()
    assert not any(r.decision.info["demonstrated"] for r in second.decisions)


def test_refusal_chains_close_at_the_robots_next_accept() -> None:
    """``reward.refusal_until = "next_accept"``: one transition per refusal, closed when the robot accepts."""
    policy = ImprovedDQNPolicy(learning=True, training=FAST, seed=1)
    model = RMFSModel(policy=policy, seed=1, **{**SMALL, "reward.refusal_until": "next_accept"})
    closes: list[tuple[int, float, float, float]] = []
    close, observe = policy._close, policy.observe

    def spy_close(pending, now_s, next_obs, done, next_known=None):
        out = close(pending, now_s, next_obs, done, next_known)
        closes.append((pending[1], pending[3], now_s, out[2]))
        return out

    checked = {"accepts": 0, "chained": 0}

    def spy_observe(record):
        ctx = record.context
        before = {rid: len(chain) for rid, chain in policy._refusals.items()}
        closes.clear()
        observe(record)
        chosen = {}
        for i, k in record.decision.accepts:
            chosen.setdefault(int(i), int(k))
        offered = [i for i in range(ctx.n_robots) if ctx.feasible[i].any()]
        want = sum(before.get(int(ctx.robot_ids[i]), 0) for i in offered if i in chosen)
        refusals = [c for c in closes if c[0] == 0]
        assert len(refusals) == want  # only an accept closes the robot's chain, all of it
        for _, t0, now, reward in refusals:
            assert now == ctx.time_s and reward == pytest.approx(-(now - t0) / model.config.reward.tau_s)
        for i in offered:
            rid = int(ctx.robot_ids[i])
            if i in chosen:
                assert rid not in policy._refusals
                checked["accepts"] += 1
            else:
                assert len(policy._refusals[rid]) == before.get(rid, 0) + 1
                checked["chained"] += want > 0

    policy._close, policy.observe = spy_close, spy_observe
    assert model.run()["complete"]
    assert checked["accepts"] > 10
    assert not policy._refusals  # the episode's end closed what was left


def test_refusals_close_one_step_later_by_default() -> None:
    policy, model, b = _trained_buffer("time")
    assert model.config.reward.refusal_until == "next_epoch" and not policy._refusals


def test_the_learner_pays_the_priority_weighted_time_cost_when_asked() -> None:
    from rmfs_agents.mdp import priority_time_cost_s

    policy = ImprovedDQNPolicy(learning=True, training=FAST, seed=2)
    over = {**SMALL, "orders.due_s": 60, "reward.priority_weight": 1.0}
    model = RMFSModel(policy=policy, seed=2, **over)
    observe, seen = policy.observe, []

    def spy(record):
        observe(record)
        ctx = record.context
        cost = priority_time_cost_s(ctx, 1.0)
        chosen = {}
        for i, k in record.decision.accepts:
            chosen.setdefault(int(i), int(k))
        for i, k in chosen.items():
            pending = policy._pending.get(int(ctx.robot_ids[i]))
            if pending is not None and pending[1] == 1 and pending[3] == ctx.time_s:
                assert pending[2] == pytest.approx(-cost[i, k] / model.config.reward.tau_s)
                seen.append(cost[i, k] - time_cost_s(ctx)[i, k])

    policy.observe = spy
    assert model.run()["complete"]
    assert seen and max(seen) > 0  # some accepts paid a lateness penalty on top of the time cost
