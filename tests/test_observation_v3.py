"""Observation schema version 3 (what the formula does not know); version-2 checkpoints act as they did."""

from __future__ import annotations

import collections
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from policies.base import BasePolicy
from policies.learning.dqn import DQNLearner, ImprovedDQNPolicy, load_checkpoint, save_atomic
from policies.pruned import PAIR_FEATURES, pair_observation
from policies.queue_aware import QueueAwarePolicy
from rmfs_agents.config import TrainingConfig
from rmfs_agents.decision import DecisionContext
from rmfs_agents.mdp import (
    CONGESTION_RADIUS,
    OBS_FEATURES,
    OBS_FEATURES_V2,
    OBS_SCHEMAS,
    OBS_VERSION,
    observation,
    observation_schema,
)
from rmfs_agents.model import RMFSModel

torch.set_num_threads(1)

DATA = Path(__file__).parent / "data"
SMALL = {"block_rows": 2, "block_cols": 3, "n_stations": 2, "n_robots": 5, "n_tasks": 30}


def hand_context() -> DecisionContext:
    """Two free robots of a fleet of five, three tasks, one charger owing 150 s and one owing 50 s."""
    n_r, n_t = 2, 3
    energy = np.array([[2.0, 4.0, 6.0], [3.0, 3.0, 9.0]])
    return DecisionContext(
        step=0,
        time_s=10.0,
        robot_ids=np.array([7, 9]),
        robot_rows=np.array([0, 1]),
        robot_pos=np.zeros((n_r, 2), dtype=np.int64),
        robot_battery=np.array([50.0, 26.0]),
        robot_free=np.ones(n_r, dtype=np.int8),
        robot_shelf=np.array([-1, 1]),
        task_ids=np.arange(n_t),
        task_revenue=np.array([1.0, 2.0, 4.0]),
        task_station=np.array([0, 1, 0]),
        task_shelf=np.array([0, 1, 2]),
        task_items=np.ones(n_t, dtype=np.int64),
        task_pick_s=np.full(n_t, 10.0),
        task_age_s=np.array([0.0, 50.0, 100.0]),
        station_queue=np.array([1, 0, 1]),
        to_shelf_s=np.array([[10.0, 20.0, 30.0], [5.0, 0.0, 40.0]]),
        to_station_s=np.array([[20.0, 30.0, 40.0], [15.0, 10.0, 50.0]]),
        travel_s=np.array([[60.0, 70.0, 80.0], [55.0, 50.0, 90.0]]),
        energy=energy,
        reward=np.zeros((n_r, n_t)),
        feasible=np.array([[True, True, True], [True, True, False]]),
        info={
            "time_scale_s": 100.0,
            "revenue_max": 4.0,
            "charger_free_s": np.array([150.0, 50.0]),
            # robots at (0,0), (1,1), (4,0), (9,9), (3,3); shelves at (0,0), (5,0), (9,6)
            "fleet_pos": np.array([[0, 0], [1, 1], [4, 0], [9, 9], [3, 3]]),
        },
        forecast=lambda: (np.array([25.0, 0.0]), np.zeros(2)),
        task_pos=np.array([[0, 0], [5, 0], [9, 6]]),
        battery_threshold_pct=20.0,
        fleet_size=5,
    )


def test_schema_3_replaces_f_i_and_adds_four_typed_features() -> None:
    assert OBS_VERSION == 3 and OBS_SCHEMAS[3] == OBS_FEATURES and OBS_SCHEMAS[2] == OBS_FEATURES_V2
    assert TrainingConfig().obs_version == OBS_VERSION  # a new training observes the newest schema
    assert OBS_FEATURES[0] == "busy_share" and "f_i" not in OBS_FEATURES
    assert OBS_FEATURES[1:12] == OBS_FEATURES_V2[1:]
    assert OBS_FEATURES[12:] == ("battery_vs_work", "charger_backlog", "open_work", "congestion")
    assert observation_schema(2) == {"version": 2, "features": list(OBS_FEATURES_V2)}
    with pytest.raises(ValueError, match="schema version 7"):
        observation(hand_context(), 7)


def test_v3_features_of_a_hand_made_context() -> None:
    ctx = hand_context()
    v3, v2 = observation(ctx), observation(ctx, 2)
    assert v3.shape == (2, 3, 16) and v2.shape == (2, 3, 12) and v3.dtype == np.float32
    np.testing.assert_array_equal(v3[..., 1:12], v2[..., 1:])
    np.testing.assert_array_equal(v2[..., 0], 1.0)  # f_i: only free robots are offered
    np.testing.assert_allclose(v3[..., 0], 1 - 2 / 5)  # three of the five robots are not offered
    # battery against remaining work: (B - 20) / median feasible G over open tasks per robot (3 / 5)
    x = np.array([(50 - 20) / 4.0, (26 - 20) / 3.0]) / (3 / 5)
    np.testing.assert_allclose(v3[..., 12], np.broadcast_to((x / (1 + x))[:, None], (2, 3)), rtol=1e-6)
    np.testing.assert_allclose(v3[..., 13], (150 + 50) / 2 / (10 * 100))  # mean owed seconds per bay
    np.testing.assert_allclose(v3[..., 14], 3 / 5 / 10)
    # robots within 3 cells: shelf (0,0): (0,0), (1,1); shelf (5,0): (4,0); shelf (9,6): (9,9)
    assert CONGESTION_RADIUS == 3
    np.testing.assert_allclose(v3[..., 15], np.broadcast_to(np.array([2, 1, 1]) / 10, (2, 3)))


def test_v3_features_without_the_extras_are_neutral() -> None:
    ctx = hand_context()
    ctx.info = {"time_scale_s": 100.0, "revenue_max": 4.0}
    ctx.fleet_size = 0  # unknown: the offered robots are the fleet
    v3 = observation(ctx)
    np.testing.assert_array_equal(v3[..., 0], 0.0)
    np.testing.assert_array_equal(v3[..., 13], 0.0)
    np.testing.assert_array_equal(v3[..., 15], 0.0)
    np.testing.assert_allclose(v3[..., 14], 3 / 2 / 10)


class _Recorder(BasePolicy):
    """``queue_aware`` that checks each context's v3 features against the model it reads (test only)."""

    name = "recorder"

    def __init__(self) -> None:
        self.inner = QueueAwarePolicy()
        self.model: RMFSModel | None = None
        self.checked = 0
        self.backlog_seen = False
        self.near_seen = False

    def decide(self, ctx):
        model = self.model
        obs = observation(ctx)
        robots = list(model.robots)
        np.testing.assert_allclose(obs[0, 0, 0], 1 - ctx.n_robots / len(robots), rtol=1e-6)
        width = model.layout.width
        cells = np.array([[r.c % width, r.c // width] for r in robots])
        near = (np.abs(ctx.task_pos[:, None, :] - cells[None]).sum(axis=2) <= CONGESTION_RADIUS).sum(axis=1)
        np.testing.assert_allclose(obs[0, :, 15], near / 10, rtol=1e-6)
        e = model.config.energy
        bound = [r for r in robots if r.charger >= 0]
        owed = sum(max(0.0, e.charge_target_pct - r.battery) / e.charge_pct_per_s for r in bound)
        bays = sum(ch.in_service for ch in model.chargers)
        np.testing.assert_allclose(obs[0, 0, 13], owed / bays / (10 * model.time_scale_s), rtol=1e-5)
        self.backlog_seen |= bool(owed > 0)
        self.near_seen |= bool(near.any())
        np.testing.assert_allclose(obs[0, 0, 14], ctx.n_tasks / len(robots) / 10, rtol=1e-6)
        assert ((obs[..., 12] >= 0) & (obs[..., 12] <= 1)).all()
        np.testing.assert_array_equal(obs[..., 1:12], observation(ctx, 2)[..., 1:])
        self.checked += 1
        return self.inner.decide(ctx)


def test_v3_features_of_real_contexts_match_the_model() -> None:
    policy = _Recorder()
    model = RMFSModel(policy=policy, seed=4, n_tasks=40, threshold_pct=60.0)
    policy.model = model
    assert model.run()["complete"]
    assert policy.checked > 20 and policy.near_seen
    assert policy.backlog_seen  # a high threshold: robots charged during the cycle


def test_v2_observation_equals_the_independent_pair_features_on_real_contexts() -> None:
    model = RMFSModel(policy="queue_aware", seed=2, **SMALL)
    model.picking.decisions = collections.deque(maxlen=10_000)
    model.run()
    assert PAIR_FEATURES == OBS_FEATURES_V2
    for record in list(model.picking.decisions)[::5]:
        ctx = record.context
        rows, cols = np.divmod(np.flatnonzero(ctx.feasible), ctx.n_tasks)
        np.testing.assert_array_equal(observation(ctx, 2)[rows, cols], pair_observation(ctx, rows, cols))


@pytest.mark.parametrize("policy", ["improved_dqn", "dqn"])
def test_shipped_v2_checkpoints_decide_as_before(policy: str) -> None:
    """The decisions recorded with the code before schema 3 existed (seed 3, 60 tasks), epoch by epoch."""
    before = json.loads((DATA / "v2_decisions.json").read_text())[policy]
    model = RMFSModel(policy=policy, seed=3, n_tasks=60)
    model.picking.decisions = collections.deque(maxlen=100_000)
    model.run()
    assert model.policy.obs_version == 2
    got = []
    for r in model.picking.decisions:
        ctx = r.context
        got.append([int(ctx.step), [[int(ctx.robot_ids[i]), int(ctx.task_ids[k])] for i, k in r.assigned]])
    assert got == before["decisions"] and float(model.time_s) == before["makespan"]


def test_a_v2_checkpoint_keeps_its_schema_and_a_new_learner_observes_v3(tmp_path: Path) -> None:
    shipped = ImprovedDQNPolicy()
    assert shipped.obs_version == 2 and shipped.obs_dim == 12 and shipped.training.obs_version == 2
    fresh = DQNLearner(learning=True, training={"hidden": [8], "replay_size": 100})
    assert fresh.obs_version == 3 and fresh.obs_dim == 16
    path = fresh.save(tmp_path / "v3.pt")
    assert load_checkpoint(path)["observation_schema"] == observation_schema(3)
    again = ImprovedDQNPolicy(path)
    assert again.obs_version == 3 and again.online.obs_dim == 16
    v2 = DQNLearner(learning=True, training={"hidden": [8], "replay_size": 100, "obs_version": 2})
    state = v2.state_dict(include_replay=False)
    assert state["observation_schema"] == observation_schema(2) and state["obs_dim"] == 12
    # a v2 schema with v3 weights (or the other way round) is refused by name
    save_atomic(dict(state, observation_schema=observation_schema(3)), tmp_path / "mixed.pt")
    with pytest.raises(ValueError, match="obs_dim = 12, observation schema version 3 has 16"):
        load_checkpoint(tmp_path / "mixed.pt")
    bad = dict(state, observation_schema={"version": 3, "features": list(OBS_FEATURES_V2)})
    save_atomic(bad, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="observation schema version 3"):
        load_checkpoint(tmp_path / "bad.pt")
