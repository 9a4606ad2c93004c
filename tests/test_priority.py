"""Order priority and due times (``orders.priority_classes``, ``orders.due_s``, ``reward.priority_weight``).

Properties: off by default and, with the reward weight at 0, turning classes on changes no allocation; with
it on every order, line and task carries its class's weight and due time; late lines in the summary equal
an independent recount from the picks seen on the bus; the weighted rewards equal the equations of
``docs/learning.md``; bad values are refused naming the field and the value.
"""

from __future__ import annotations

import numpy as np
import pytest

from rmfs_agents.bus import Topic
from rmfs_agents.cli import main
from rmfs_agents.config import ConfigError, ScenarioConfig, build_config
from rmfs_agents.mdp import (
    eq7_reward,
    predicted_lateness_s,
    priority_eq7_reward,
    priority_time_cost_s,
    time_cost_s,
)
from rmfs_agents.measures.metrics import lateness_kpis
from rmfs_agents.model import RMFSModel

SMALL = {"n_robots": 4, "n_tasks": 30, "block_rows": 3, "block_cols": 4, "n_stations": 3}
CLASSES = [
    {"name": "express", "share": 0.3, "weight": 4.0, "due_s": 150.0},
    {"name": "standard", "share": 0.5, "weight": 1.0, "due_s": 600.0},
    {"name": "bulk", "share": 0.2, "weight": 0.5},  # due: orders.due_s
]
PRIORITY = {"orders.priority_classes": CLASSES, "orders.due_s": 900.0}


def _records(model: RMFSModel) -> list[tuple]:
    """Everything the allocation and the execution decided about each task, and its lines."""
    return [
        (t.id, t.shelf, t.station, t.revenue, t.created_s, t.robot, t.assigned_s, t.picked_s, t.done_s,
         tuple((ln.order, ln.sku, ln.qty, ln.shelf) for ln in t.lines))
        for t in model.info.tasks.values()
    ]  # fmt: skip


def _slack(name: str) -> float:
    """The due-time slack of a class, read from the test's own table (not from the model)."""
    c = next(c for c in CLASSES if c["name"] == name)
    return c.get("due_s", PRIORITY["orders.due_s"])


@pytest.mark.parametrize(
    ("policy", "extra"),
    [("greedy", {}), ("queue_aware", {"arrival": "poisson", "arrival_rate_per_h": 400.0})],
)
def test_classes_with_reward_weight_zero_change_no_allocation(policy: str, extra: dict) -> None:
    plain = RMFSModel(policy=policy, seed=5, **SMALL, **extra)
    s0 = plain.run()
    prio = RMFSModel(policy=policy, seed=5, **SMALL, **extra, **PRIORITY)
    s1 = prio.run()
    assert s0["complete"] and s1["complete"]
    assert _records(plain) == _records(prio)  # the class draws moved no other random draw
    assert s0["makespan_s"] == s1["makespan_s"]
    assert s0["total_revenue"] == s1["total_revenue"]
    # off by default: weight 1, no due time, nothing late, no classes
    assert all(t.priority == 1.0 and t.due_s is None for t in plain.info.tasks.values())
    assert all(o.priority_class == "" and o.due_s is None for o in plain.order_processing.orders)
    assert (s0["lines_with_due"], s0["late_lines"], s0["late_share"]) == (0, 0, None)
    assert s0["cycle_time_by_class_s"] == {} and s0["late_lines_by_class"] == {}
    assert s1["lines_with_due"] == s1["n_order_lines"] > 0


def test_every_order_line_and_task_carries_its_class_weight_and_due_time() -> None:
    model = RMFSModel(policy="greedy", seed=3, **{**SMALL, "n_tasks": 400}, **PRIORITY)
    model.step()  # batch arrivals: every order and task exists after the first tick
    weight = {c["name"]: c["weight"] for c in CLASSES}
    orders = model.order_processing.orders
    names = [o.priority_class for o in orders]
    assert set(names) == set(weight)
    for c in CLASSES:  # shares (about 250 orders: 4 standard deviations of a binomial share)
        share = names.count(c["name"]) / len(orders)
        assert abs(share - c["share"]) < 4 * np.sqrt(c["share"] * (1 - c["share"]) / len(orders))
    for o in orders:
        assert o.priority == weight[o.priority_class]
        assert o.due_s == o.arrival_s + _slack(o.priority_class)
        assert all(ln.priority == o.priority and ln.due_s == o.due_s for ln in o.lines)
    tasks = list(model.info.tasks.values())
    assert any(len(t.lines) > 1 for t in tasks)  # merged lines: the task takes the most urgent line
    for t in tasks:
        assert t.priority == max(ln.priority for ln in t.lines)
        assert t.due_s == min(ln.due_s for ln in t.lines)
    ctx = model.decisions[-1].context  # the first epoch: every task open
    by_id = model.info.tasks
    assert ctx.n_tasks == len(by_id)
    np.testing.assert_array_equal(ctx.task_priority, [by_id[int(k)].priority for k in ctx.task_ids])
    np.testing.assert_array_equal(ctx.task_due_s, [by_id[int(k)].due_s for k in ctx.task_ids])
    # the same seed draws the same classes; another seed draws others
    again = RMFSModel(policy="greedy", seed=3, **{**SMALL, "n_tasks": 400}, **PRIORITY)
    again.step()
    other = RMFSModel(policy="greedy", seed=4, **{**SMALL, "n_tasks": 400}, **PRIORITY)
    other.step()
    assert [o.priority_class for o in again.order_processing.orders] == names
    assert [o.priority_class for o in other.order_processing.orders] != names


def test_a_context_without_priority_says_so() -> None:
    model = RMFSModel(policy="greedy", seed=1, **SMALL)
    model.step()
    ctx = model.decisions[-1].context
    np.testing.assert_array_equal(ctx.task_priority, np.ones(ctx.n_tasks))
    assert np.isposinf(ctx.task_due_s).all()
    np.testing.assert_array_equal(predicted_lateness_s(ctx), np.zeros((ctx.n_robots, ctx.n_tasks)))


def test_late_lines_equal_a_recount_from_the_picks_on_the_bus() -> None:
    model = RMFSModel(policy="hungarian", seed=2, **SMALL, **PRIORITY)
    picked_at: dict[int, float] = {}
    model.bus.subscribe(Topic.PICK_DONE, lambda msg: picked_at.setdefault(msg.payload["task"], model.time_s))
    summary = model.run()
    assert summary["complete"]
    late = dict.fromkeys((c["name"] for c in CLASSES), 0)
    cycle: dict[str, list[float]] = {c["name"]: [] for c in CLASSES}
    lateness, n_lines = [], 0
    for task in model.info.tasks.values():
        for line in task.lines:
            order = model.info.orders[line.order]
            due = order.arrival_s + _slack(order.priority_class)
            pick = picked_at[task.id]
            n_lines += 1
            late[order.priority_class] += pick > due
            lateness.append(pick - due)
            cycle[order.priority_class].append(pick - order.arrival_s)
    assert 0 < sum(late.values()) < n_lines  # the scenario has both late and punctual lines
    assert summary["lines_with_due"] == n_lines
    assert summary["late_lines"] == sum(late.values())
    assert summary["late_lines_by_class"] == late
    assert summary["late_share"] == pytest.approx(sum(late.values()) / n_lines)
    assert summary["lateness_mean_s"] == pytest.approx(np.mean(lateness))
    assert summary["tardiness_mean_s"] == pytest.approx(np.mean(np.maximum(lateness, 0)))
    for name, values in cycle.items():
        assert summary["cycle_time_by_class_s"][name] == pytest.approx(np.mean(values))


def test_unpicked_lines_past_their_due_time_are_late() -> None:
    model = RMFSModel(policy="greedy", seed=1, **SMALL, **{"orders.due_s": 60.0})
    for _ in range(100):
        model.step()
    kpi = lateness_kpis(model)
    tasks = list(model.info.tasks.values())
    picked = [ln for t in tasks if t.picked_s is not None for ln in t.lines]
    unpicked = [ln for t in tasks if t.picked_s is None for ln in t.lines]
    assert picked and unpicked
    expected = sum(ln.due_s < model.time_s for ln in unpicked) + sum(
        t.picked_s > ln.due_s for t in tasks if t.picked_s is not None for ln in t.lines
    )
    assert kpi["late_lines"] == expected >= len(unpicked)
    assert kpi["lines_with_due"] == len(picked) + len(unpicked)


def _context_of(**overrides):
    """A model and the context of its first decision epoch after tick 40 (stations busy: waits, lateness)."""
    model = RMFSModel(policy="greedy", seed=4, **{**SMALL, "n_tasks": 60}, **{**PRIORITY, **overrides})
    seen = []
    decide = model.policy.decide

    def watch(ctx):
        if model.steps >= 40 and not seen:
            ctx.wait_s  # noqa: B018  # the station forecast of this epoch, cached in the context
            seen.append(ctx)
        return decide(ctx)

    model.policy.decide = watch
    while not seen:
        model.step()
    return model, seen[0]


def test_paper_reward_with_priority_weight_is_the_documented_equation() -> None:
    lam = 1.5
    model, ctx = _context_of(**{"reward.objective": "paper", "reward.priority_weight": lam})
    rw = model.config.reward
    w = np.array([model.info.tasks[int(k)].priority for k in ctx.task_ids])
    omega = ctx.task_revenue[None, :]
    expected = np.where(
        ctx.feasible, omega * w[None, :] ** lam * rw.alpha - ctx.energy / omega * rw.beta, 0.0
    )
    np.testing.assert_allclose(ctx.reward, expected, rtol=1e-12, atol=1e-12)
    plain = eq7_reward(omega, ctx.energy, ctx.feasible, rw.alpha, rw.beta)
    assert not np.array_equal(ctx.reward, plain)  # the weight does something here
    # lambda = 0 is Eq. 7, bit for bit
    same = priority_eq7_reward(omega, ctx.energy, ctx.feasible, rw.alpha, rw.beta, w[None, :], 0.0)
    assert np.array_equal(same, plain)


def test_paper_rewards_with_weight_zero_are_todays_rewards() -> None:
    base = {**SMALL, "reward.objective": "paper"}
    plain = RMFSModel(policy="hungarian", seed=6, **base)
    plain.run()
    prio = RMFSModel(policy="hungarian", seed=6, **base, **PRIORITY, **{"reward.priority_weight": 0.0})
    prio.run()
    a, b = list(plain.decisions), list(prio.decisions)
    assert len(a) == len(b) > 0
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.context.reward, y.context.reward)
        assert np.array_equal(x.rewards, y.rewards)
    assert plain.picking.total_reward == prio.picking.total_reward


def test_time_cost_with_priority_weight_is_the_documented_equation() -> None:
    lam = 2.0
    model, ctx = _context_of(**{"orders.due_s": 30.0})
    cost = priority_time_cost_s(ctx, lam)
    w = ctx.task_priority[None, :]
    end = ctx.time_s + ctx.to_station_s + ctx.wait_s + ctx.task_pick_s[None, :]
    late = np.maximum(0.0, end - ctx.task_due_s[None, :])
    np.testing.assert_allclose(cost, ctx.to_shelf_s + ctx.wait_s + lam * w * late, rtol=1e-12)
    assert (late > 0).any() and (cost > time_cost_s(ctx)).any()
    assert np.array_equal(priority_time_cost_s(ctx, 0.0), time_cost_s(ctx))
    assert model.config.reward.priority_weight == 0.0 == ctx.info["priority_weight"]


@pytest.mark.parametrize(
    ("overrides", "names"),
    [
        ({"orders.priority_classes": [{"name": "a", "share": 0.3}, {"name": "b", "share": 0.6}]},
         ["priority_classes", "0.9"]),
        ({"orders.priority_classes": [{"name": "a", "share": 0.5}, {"name": "a", "share": 0.5}]},
         ["priority_classes", "'a'", "twice"]),
        ({"orders.priority_classes": [{"name": "a", "share": 1.0, "weight": -1}]},
         ["orders.priority_classes.0.weight", "-1"]),
        ({"orders.priority_classes": [{"name": "a", "share": 1.0, "due_s": -3}]},
         ["orders.priority_classes.0.due_s", "-3"]),
        ({"orders.priority_classes": [{"name": "a", "share": 1.0, "colour": "red"}]},
         ["colour", "red"]),
        ({"orders.due_s": -5}, ["orders.due_s", "-5"]),
        ({"orders.due_s": "soon"}, ["orders.due_s", "soon"]),
        ({"reward.priority_weight": -0.5}, ["reward.priority_weight", "-0.5"]),
    ],
)  # fmt: skip
def test_bad_priority_settings_name_the_field_and_the_value(overrides: dict, names: list[str]) -> None:
    with pytest.raises(ConfigError) as err:
        build_config(**overrides)
    for name in names:
        assert name in str(err.value)


def test_cli_refuses_a_bad_due_time_in_one_paragraph(capsys) -> None:
    assert main(["run", "--policy", "greedy", "--set", "orders.due_s=-5"]) == 2
    err = capsys.readouterr().err
    assert "orders.due_s" in err and "-5" in err and "Traceback" not in err


def test_priority_settings_round_trip_through_files(tmp_path) -> None:
    cfg = build_config(**PRIORITY, **{"reward.priority_weight": 0.5})
    for name in ("c.toml", "c.yaml", "c.json"):
        cfg.save(tmp_path / name)
        assert ScenarioConfig.load(tmp_path / name) == cfg
    cfg.save(tmp_path / "commented.toml", commented=True)
    assert ScenarioConfig.load(tmp_path / "commented.toml") == cfg


def _contexts(model: RMFSModel, limit: int) -> list:
    """The decision contexts of a run as the policy saw them (waits built during their epoch)."""
    seen = []
    decide = model.policy.decide

    def spy(ctx):
        ctx.wait_s  # noqa: B018  # the station forecast of this epoch, cached in the context
        seen.append(ctx)
        return decide(ctx)

    model.policy.decide = spy
    while model.running and model.steps < limit:
        model.step()
    return seen


def test_queue_aware_due_weight_matches_its_equation_and_is_off_by_default() -> None:
    from scipy.optimize import linear_sum_assignment

    from policies.queue_aware import QueueAwarePolicy

    model = RMFSModel(policy="queue_aware", seed=2, **SMALL, **PRIORITY)
    contexts = _contexts(model, limit=300)
    lam, changed = 0.5, 0
    for ctx in contexts:
        slack = np.maximum(0.0, ctx.task_due_s - ctx.time_s)
        horizon = slack[np.isfinite(slack)].max(initial=0.0)
        slack = np.minimum(slack, horizon)
        cost = ctx.to_shelf_s + ctx.wait_s + lam * slack[None, :] / ctx.task_priority[None, :]
        cost = np.where(ctx.feasible, cost, 1e12)
        rows, cols = linear_sum_assignment(cost)
        best = sum(cost[i, k] for i, k in zip(rows, cols, strict=True) if ctx.feasible[i, k])
        got = QueueAwarePolicy(due_weight=lam).decide(ctx)
        assert sum(cost[i, k] for i, k in got.accepts) == pytest.approx(best)
        plain = QueueAwarePolicy().decide(ctx)
        assert plain.accepts == QueueAwarePolicy(due_weight=0.0).decide(ctx).accepts
        changed += sorted(plain.accepts) != sorted(got.accepts)
    assert changed > 0  # the option does choose other tasks here
    with pytest.raises(ValueError, match="due_weight"):
        QueueAwarePolicy(due_weight=-1.0)


def test_batch_run_rows_report_late_lines_at_the_end_of_the_run() -> None:
    from mesa import batch_run

    params = {
        "policy": "greedy",
        "seed": 2,
        **SMALL,
        "orders.priority_classes": [CLASSES],
        "orders.due_s": 900.0,
    }
    (row,) = batch_run(
        RMFSModel,
        parameters=params,
        iterations=1,
        max_steps=20_000,
        number_processes=1,
        display_progress=False,
    )
    summary = RMFSModel(policy="greedy", seed=2, **SMALL, **PRIORITY).run()
    assert row["complete"] and row["late_lines"] == summary["late_lines"] > 0
    assert row["late_share"] == pytest.approx(summary["late_share"])
    model = RMFSModel(policy="greedy", seed=2, **SMALL, **PRIORITY)
    model.run()
    frame = model.datacollector.get_model_vars_dataframe()
    assert frame["late_lines"].iloc[:-1].isna().all()  # not scanned while the run goes on
    assert frame["late_lines"].iloc[-1] == summary["late_lines"]
