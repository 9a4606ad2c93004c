"""The Gymnasium and PettingZoo environments over the one RMFS model (``rmfs_agents.envs``)."""

from __future__ import annotations

import importlib.util
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

from rmfs_agents import RMFSModel
from rmfs_agents.config import ConfigError
from rmfs_agents.decision import Decision
from rmfs_agents.envs import DISPATCH_ID, ExternalPolicy, RMFSDispatchEnv, RMFSParallelEnv
from rmfs_agents.envs.core import decision_from_choices, encode
from rmfs_agents.mdp import OBS_FEATURES, semi_mdp_discount, time_cost_s

SMALL = {"n_robots": 4, "n_tasks": 30, "block_rows": 3, "block_cols": 4, "n_stations": 3}
WALL = {"decision_ms_per_epoch", "wall_s"}


def _first_choices(mask: np.ndarray) -> np.ndarray:
    """Every robot accepts its first candidate if it has one (a fixed rule, to compare runs)."""
    return mask[:, 1].astype(np.int64)


def _masked_random(rng: np.random.Generator, mask: np.ndarray) -> np.ndarray:
    return np.array([rng.choice(np.flatnonzero(row)) for row in mask], dtype=np.int64)


def _episode(env: RMFSDispatchEnv, seed: int, rng_seed: int) -> tuple[list, dict]:
    rng = np.random.default_rng(rng_seed)
    obs, _ = env.reset(seed=seed)
    trace, done = [obs], False
    while not done:
        action = _masked_random(rng, env.action_masks().reshape(env.driver.n_robots, -1))
        obs, reward, terminated, truncated, _ = env.step(action)
        trace += [action, obs, reward]
        done = terminated or truncated
    return trace, env.model.summary()


def test_dispatch_env_passes_gymnasium_checker() -> None:
    env = RMFSDispatchEnv(**SMALL)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a checker warning is a failure
        check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=0)
    n, k = SMALL["n_robots"], 4
    assert obs.shape == (n, k, len(OBS_FEATURES)) and env.action_space.nvec.tolist() == [k + 1] * n
    assert env.action_masks().shape == (n * (k + 1),)
    assert info["action_mask"].tolist() == env.action_masks().tolist()


def test_parallel_env_passes_pettingzoo_api_test() -> None:
    env = RMFSParallelEnv(**SMALL, k=3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(env, num_cycles=1000)
    obs, infos = env.reset(seed=2)
    assert env.agents == ["R0", "R1", "R2", "R3"]
    assert obs["R0"]["observation"].shape == (3, len(OBS_FEATURES)) and obs["R0"]["action_mask"][0] == 1
    assert any(info["in_epoch"] for info in infos.values())


def test_registered_with_gymnasium() -> None:
    env = gymnasium.make(DISPATCH_ID, k=2, **SMALL)
    assert isinstance(env.unwrapped, RMFSDispatchEnv)
    obs, _ = env.reset(seed=1)
    assert obs.shape == (SMALL["n_robots"], 2, len(OBS_FEATURES))
    env.close()


def test_same_seed_same_episode_and_seed_matters() -> None:
    env = RMFSDispatchEnv(**SMALL)
    a, sa = _episode(env, seed=3, rng_seed=7)
    b, sb = _episode(RMFSDispatchEnv(**SMALL), seed=3, rng_seed=7)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert {k: v for k, v in sa.items() if k not in WALL} == {k: v for k, v in sb.items() if k not in WALL}
    c, _ = _episode(env, seed=4, rng_seed=7)
    assert len(c) != len(a) or not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))
    # no seed: the config's seed first, then one more per episode
    env = RMFSDispatchEnv(**SMALL, seed=3)
    env.reset()
    assert env.driver.episode_seed == 3
    env.reset()
    assert env.driver.episode_seed == 4


class _FirstCandidate:
    """The same rule as ``_first_choices``, as an ordinary policy inside an ordinary run."""

    name = "first_candidate"

    def decide(self, ctx):
        epoch = encode(ctx, SMALL["n_robots"], 4)
        return decision_from_choices(epoch, _first_choices(epoch.mask))[0]


def test_env_is_the_model_paused_not_a_second_simulator() -> None:
    env = RMFSDispatchEnv(**SMALL)
    env.reset(seed=5)
    done, epochs = False, 0
    while not done:
        mask = env.action_masks().reshape(SMALL["n_robots"], -1)
        _, _, terminated, truncated, _ = env.step(_first_choices(mask))
        done, epochs = terminated or truncated, epochs + 1
    assert terminated and not truncated
    through_env = env.model.summary()
    plain = RMFSModel(policy=_FirstCandidate(), seed=5, **SMALL).run()
    assert through_env["complete"] and through_env["decision_epochs"] == epochs
    assert {k: v for k, v in through_env.items() if k not in WALL | {"policy"}} == {
        k: v for k, v in plain.items() if k not in WALL | {"policy"}
    }
    assert through_env["invariant_violations"] == 0


def test_paused_model_refuses_to_step_and_resume_needs_a_pause() -> None:
    model = RMFSModel(policy=ExternalPolicy(), seed=1, **SMALL)
    with pytest.raises(RuntimeError, match="no decision epoch is waiting"):
        model.resume(Decision([]))
    while model.picking.pending is None:
        model.step()
    with pytest.raises(RuntimeError, match="call resume"):
        model.step()
    record = model.resume(Decision([]))  # refuse everything: nothing assigned, the tick goes on
    assert record.assigned == [] and model.picking.pending is None
    model.step()
    model.close()


@pytest.mark.parametrize("objective", ["paper", "time"])
def test_rewards_follow_the_configured_objective(objective: str) -> None:
    env = RMFSDispatchEnv(**SMALL, objective=objective, tau_s=50.0)
    penv = RMFSParallelEnv(**SMALL, objective=objective, tau_s=50.0)
    env.reset(seed=1)
    penv.reset(seed=1)
    rng = np.random.default_rng(0)
    done, steps = False, 0
    while not done and steps < 12:
        ctx = env.model.picking.pending
        t0 = ctx.time_s
        action = _masked_random(rng, env.action_masks().reshape(SMALL["n_robots"], -1))
        _, reward, terminated, truncated, info = env.step(action)
        _, prew, _, _, _ = penv.step({f"R{r}": int(a) for r, a in enumerate(action)})
        record = env.model.decisions[-1]
        assert record.context is ctx
        dt = env.model.time_s - t0
        if objective == "paper":  # Eq. 7, what the scheduler paid for the executed joint action
            expected = record.total_reward
            assert info["discount"] == env.driver.gamma
        else:  # minus the empty drive and station wait of each assignment, the idling of each refusal
            cost = time_cost_s(ctx)
            idle = int(ctx.feasible.any(axis=1).sum()) - len(record.assigned)
            expected = -(sum(cost[i, k] for i, k in record.assigned) + idle * dt) / 50.0
            assert info["discount"] == pytest.approx(float(semi_mdp_discount(env.driver.gamma, dt, 50.0)))
        assert info["dt_s"] == pytest.approx(dt)
        assert reward == pytest.approx(expected)
        assert sum(prew.values()) == pytest.approx(reward)  # the robots' rewards add up to the dispatcher's
        done, steps = terminated or truncated, steps + 1
    assert steps == 12


def test_scheduler_still_enforces_constraints_and_counts_conflicts() -> None:
    env = RMFSParallelEnv(**SMALL)
    obs, _ = env.reset(seed=1)
    driver = env.driver
    for _ in range(200):  # find an epoch where two robots share their first candidate
        cand = driver.epoch.candidates
        first = cand[:, 0]
        rows = [r for r in range(len(first)) if first[r] >= 0]
        shared = [(a, b) for a in rows for b in rows if a < b and first[a] == first[b]]
        if shared:
            break
        obs, *_ = env.step({a: int(o["action_mask"][1]) for a, o in obs.items()})
    else:
        pytest.fail("no epoch with a shared candidate")
    a, b = shared[0]
    before = env.model.picking.conflicts
    actions = {f"R{r}": 0 for r in range(len(first))} | {f"R{a}": 1, f"R{b}": 1}
    ctx = driver.epoch.ctx
    _, _, _, _, infos = env.step(actions)
    record = env.model.decisions[-1]
    assert infos["R0"]["conflicts"] == 1 and env.model.picking.conflicts == before + 1
    assigned_rows = [int(ctx.robot_rows[i]) for i, _ in record.assigned]
    assert len(assigned_rows) == 1 and assigned_rows[0] in (a, b)
    cost = time_cost_s(ctx)  # the task goes to the robot it costs least
    task = int(first[a])
    i_a, i_b = (int(np.flatnonzero(ctx.robot_rows == r)[0]) for r in (a, b))
    cheaper = a if (cost[i_a, task], i_a) < (cost[i_b, task], i_b) else b
    assert assigned_rows == [cheaper]


def test_a_masked_choice_is_a_counted_refusal() -> None:
    env = RMFSDispatchEnv(**SMALL, k=31)  # more candidates than the 30 tasks
    env.reset(seed=1)
    mask = env.action_masks().reshape(SMALL["n_robots"], -1)
    robot = int(np.flatnonzero(~mask[:, -1])[0])  # no robot has a 31st candidate
    action = np.zeros(SMALL["n_robots"], dtype=np.int64)
    action[robot] = 31
    _, _, _, _, info = env.step(action)
    record = env.model.decisions[-1]
    assert info["invalid"] == 1 and record.assigned == [] and record.decision.accepts == []


def test_bad_input_names_the_field() -> None:
    with pytest.raises(ValueError, match="k = 0"):
        RMFSDispatchEnv(**SMALL, k=0)
    with pytest.raises(ValueError, match="max_epochs = -1"):
        RMFSParallelEnv(**SMALL, max_epochs=-1)
    with pytest.raises(ConfigError, match="n_robots"):
        RMFSDispatchEnv(n_robot=3)
    with pytest.raises(ValueError, match="render_mode = 'human'"):
        RMFSDispatchEnv(**SMALL, render_mode="human")
    env = RMFSParallelEnv(**SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="unknown agent 'R9'"):
        env.step({"R9": 1})


def test_max_epochs_truncates() -> None:
    env = RMFSDispatchEnv(**SMALL, max_epochs=3)
    env.reset(seed=0)
    flags = [env.step(np.zeros(SMALL["n_robots"], dtype=np.int64))[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]


def _example():
    path = Path(__file__).resolve().parents[1] / "examples" / "sb3_maskable_ppo.py"
    spec = importlib.util.spec_from_file_location("sb3_maskable_ppo", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_maskable_ppo_trains_on_the_dispatch_env_and_is_compared() -> None:
    example = _example()
    policy = example.train(64, n_steps=32, overrides=SMALL)
    assert policy.num_timesteps == 64
    rows = example.evaluate(policy, [7], overrides=SMALL)
    assert [r["seed"] for r in rows] == [7]
    for name in ("maskable_ppo", "cheapest_candidate", *example.BASELINES):
        assert rows[0][name] is not None and rows[0][name] > 0
    assert rows[0]["queue_aware"] == RMFSModel(policy="queue_aware", seed=7, **SMALL).run()["makespan_s"]
    assert example.means(rows)["maskable_ppo"] == rows[0]["maskable_ppo"]


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--seeds", "x"], "--seeds = 'x'"),
        (["--timesteps", "0"], "--timesteps = 0"),
        (["--k", "0"], "k = 0"),
        (["--set", "n_robot=3"], "n_robot"),
        (["--load", "no/such/policy.zip"], "--load = 'no/such/policy.zip'"),
    ],
)
def test_example_bad_input_exits_2(argv: list[str], named: str, capsys) -> None:
    assert _example().main(argv) == 2
    err = capsys.readouterr().err
    assert named in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
