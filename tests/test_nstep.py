"""n-step returns of the semi-MDP learner (``training.n_step``) on hand-made sequences."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from policies.learning.dqn import DQNLearner
from policies.learning.networks import ACCEPT, REFUSE
from policies.learning.transitions import Transition, n_step_transition
from rmfs_agents.config import ConfigError, ScenarioConfig
from rmfs_agents.decision import DecisionContext, DecisionRecord
from rmfs_agents.mdp import semi_mdp_discount
from rmfs_agents.model import RMFSModel

torch.set_num_threads(1)

GAMMA, TAU = 0.9, 100.0
#: One robot, one task per epoch: (time of the epoch, empty drive, station free in) -> it accepts each.
EPOCHS = [(0.0, 12.0, 0.0), (40.0, 30.0, 50.0), (100.0, 5.0, 0.0), (130.0, 20.0, 10.0)]


def _t(reward: float, discount: float, action: int = ACCEPT, done: bool = False, tag: int = 0) -> Transition:
    obs = np.full(3, tag, dtype=np.float32)
    return Transition(obs, action, reward, np.full((1, 3), tag + 1, dtype=np.float32), done, discount)


def test_n_step_transition_sums_the_discounted_rewards_of_a_hand_made_chain() -> None:
    chain = [_t(-0.5, 0.9, tag=0), _t(-0.2, 0.8, REFUSE, tag=1), _t(-0.3, 0.95, tag=2)]
    t = n_step_transition(chain)
    assert t.reward == pytest.approx(-0.5 + 0.9 * -0.2 + 0.9 * 0.8 * -0.3)
    assert t.discount == pytest.approx(0.9 * 0.8 * 0.95)
    assert t.action == ACCEPT and t.obs[0] == 0 and t.next_obs[0, 0] == 3 and not t.done
    # residual: the accept's own reward (its known part) is left out; a refusal keeps all of its return
    assert n_step_transition(chain, residual=True).reward == pytest.approx(0.9 * -0.2 + 0.9 * 0.8 * -0.3)
    assert n_step_transition(chain[1:], residual=True).reward == pytest.approx(-0.2 + 0.8 * -0.3)
    # one transition is itself; a chain that ends the episode is done
    assert n_step_transition(chain[:1]) == chain[0]
    end = n_step_transition([chain[0], _t(-0.1, 1.0, done=True)])
    assert end.done and end.reward == pytest.approx(-0.5 + 0.9 * -0.1)


def _context(time_s: float, to_shelf: float, free: float) -> DecisionContext:
    return DecisionContext(
        step=int(time_s),
        time_s=time_s,
        robot_ids=np.array([5]),
        robot_rows=np.array([0]),
        robot_pos=np.zeros((1, 2), dtype=np.int64),
        robot_battery=np.array([80.0]),
        robot_free=np.ones(1, dtype=np.int8),
        robot_shelf=np.full(1, -1),
        task_ids=np.array([int(time_s)]),
        task_revenue=np.array([2.0]),
        task_station=np.zeros(1, dtype=np.int64),
        task_shelf=np.array([int(time_s)]),
        task_items=np.ones(1, dtype=np.int64),
        task_pick_s=np.full(1, 10.0),
        task_age_s=np.zeros(1),
        station_queue=np.zeros(1, dtype=np.int64),
        to_shelf_s=np.array([[to_shelf]]),
        to_station_s=np.array([[to_shelf + 20.0]]),
        travel_s=np.array([[to_shelf + 60.0]]),
        energy=np.array([[3.0]]),
        reward=np.zeros((1, 1)),
        feasible=np.ones((1, 1), dtype=bool),
        info={"time_scale_s": 100.0, "revenue_max": 4.0},
        forecast=lambda f=free: (np.array([f]), np.zeros(1)),
    )


def _run_sequence(n_step: int, residual: bool = False) -> dict[str, np.ndarray]:
    """Drive a learner through :data:`EPOCHS` and end the episode; the buffer's fields, in order."""
    training = {
        "n_step": n_step,
        "work_conserving": True,
        "q_residual": residual,
        "learning_starts": 10_000,
        "hidden": [8],
        "replay_size": 100,
        "gamma": GAMMA,
    }
    agent = DQNLearner(learning=True, training=training, seed=0)
    agent.reset(SimpleNamespace(config=ScenarioConfig()))
    for time_s, to_shelf, free in EPOCHS:
        ctx = _context(time_s, to_shelf, free)
        decision = agent.decide(ctx)
        assert decision.accepts == [(0, 0)]
        agent.observe(DecisionRecord(ctx, decision, [(0, 0)], 0, 0, np.zeros((1, 1)), "t", 0.0))
    agent.end_episode()
    buf = agent.buffer
    n = len(buf)
    fields = ("obs", "action", "reward", "done", "discount", "next_mask")
    return {f: getattr(buf, f)[:n].copy() for f in fields}


def _one_step() -> tuple[np.ndarray, np.ndarray]:
    """Each accept's reward ``-(drive + wait) / tau`` and its discount to the next epoch (1 at the end)."""
    r = np.array([-(d + max(0.0, f - (d + 20.0))) / TAU for _, d, f in EPOCHS])
    times = np.array([t for t, _, _ in EPOCHS])
    d = np.append(semi_mdp_discount(GAMMA, np.diff(times), TAU), 1.0)
    return r, d


def test_one_step_is_todays_target() -> None:
    got = _run_sequence(1)
    r, d = _one_step()
    np.testing.assert_array_equal(got["reward"], r.astype(np.float32))
    np.testing.assert_array_equal(got["discount"], d.astype(np.float32))
    assert got["done"].tolist() == [False, False, False, True]


@pytest.mark.parametrize("residual", [False, True])
def test_two_step_returns_of_the_semi_mdp_discount_per_second_and_cut_at_the_end(residual: bool) -> None:
    got = _run_sequence(2, residual)
    one = _run_sequence(1, residual)
    r, d = _one_step()
    # stored as their first transition closes its chain: T0 (at epoch 2), T1, then T2 and T3 at the end
    expect_r = [r[0] + d[0] * r[1], r[1] + d[1] * r[2], r[2] + d[2] * r[3], r[3]]
    if residual:  # the accept's own known part is left out of its stored return
        expect_r = [x - r0 for x, r0 in zip(expect_r, r, strict=True)]
    expect_d = [d[0] * d[1], d[1] * d[2], d[2] * 1.0, 1.0]
    np.testing.assert_allclose(got["reward"], expect_r, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(got["discount"], expect_d, rtol=1e-6)
    # gamma ** ((t2 - t0) / tau): the discount runs per second of simulated time, over both steps
    assert got["discount"][0] == pytest.approx(GAMMA ** ((EPOCHS[2][0] - EPOCHS[0][0]) / TAU), rel=1e-6)
    assert got["done"].tolist() == [False, False, True, True]
    np.testing.assert_array_equal(got["obs"], one["obs"])  # each transition keeps its own state
    assert got["next_mask"].sum(axis=1).tolist() == [1, 1, 0, 0]


def test_a_long_n_is_the_monte_carlo_return() -> None:
    got = _run_sequence(1000)
    r, d = _one_step()
    disc = np.concatenate([[1.0], np.cumprod(d[:-1])])
    mc = [float((r[j:] * disc[j:] / disc[j]).sum()) for j in range(len(r))]
    np.testing.assert_allclose(got["reward"], mc, rtol=1e-6)
    assert got["done"].all()  # every return runs to the cycle's end: nothing is bootstrapped


def test_n_step_refuses_refusal_chains_and_trains_on_a_small_scenario() -> None:
    agent = DQNLearner(learning=True, training={"n_step": 3, "hidden": [8], "replay_size": 100})
    cfg = ScenarioConfig().model_copy(
        update={"reward": ScenarioConfig().reward.model_copy(update={"refusal_until": "next_accept"})}
    )
    with pytest.raises(ConfigError, match="n_step = 3 needs reward.refusal_until = 'next_epoch'"):
        agent.reset(SimpleNamespace(config=cfg))
    small = {"block_rows": 2, "block_cols": 3, "n_stations": 2, "n_robots": 5, "n_tasks": 30}
    # without training both act alike: every one-step transition is stored once as an n-step one
    stored = []
    for n in (1, 4):
        frozen = {"n_step": n, "work_conserving": True, "learning_starts": 10_000, "hidden": [16]}
        agent = DQNLearner(learning=True, training=frozen, seed=1)
        assert RMFSModel(policy=agent, seed=1, **small).run()["complete"]
        obs = agent.buffer.obs[: len(agent.buffer)]
        stored.append(obs[np.lexsort(obs.T[::-1])])
    np.testing.assert_array_equal(stored[0], stored[1])
    training = {"n_step": 4, "q_residual": True, "work_conserving": True, "learning_starts": 8}
    agent = DQNLearner(learning=True, training=training, seed=1)
    for seed in (1, 2):  # the second cycle trains on the first's transitions
        assert RMFSModel(policy=agent, seed=seed, **small).run()["complete"]
    losses = agent.pop_losses()
    assert agent.updates > 0 and np.isfinite(losses).all()
