"""Charging as a decision (``energy.charge_options_pct``) and the fixed rules heuristics get instead."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from policies.base import make_policy
from rmfs_agents.bus import Topic
from rmfs_agents.cli import main
from rmfs_agents.config import ConfigError, build_config
from rmfs_agents.decision import Decision
from rmfs_agents.experiments.charging_rules import CHARGING_RULES, best_rules, charging_rules
from rmfs_agents.model import RMFSModel

TINY = {"n_robots": 4, "n_tasks": 24, "block_rows": 2, "block_cols": 3, "n_stations": 2}
OPTIONS = {"energy.charge_options_pct": [50.0, 80.0, 95.0]}


class ChargeBelow:
    """``queue_aware``, and every free robot below ``below`` % is ordered to charge to ``target``."""

    name = "charge_below"

    def __init__(self, below: float, target: float, extra: list[tuple[int, float]] | None = None) -> None:
        self.base = make_policy("queue_aware")
        self.below, self.target, self.extra = below, target, extra or []
        self.seen: list = []

    def reset(self, scenario) -> None:
        self.base.reset(scenario)

    def decide(self, ctx) -> Decision:
        d = self.base.decide(ctx)
        low = ctx.may_charge(self.target) & (ctx.robot_battery < self.below)
        charge = [int(i) for i in np.flatnonzero(low)]
        self.seen.append((ctx.robot_battery.copy(), ctx.robot_shelf.copy(), charge))
        accepts = [p for p in d.accepts if p[0] not in charge]
        return Decision(accepts, scores=d.scores, charges=[(i, self.target) for i in charge] + self.extra)


def _model(policy, seed: int = 0, **over) -> RMFSModel:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return RMFSModel(policy=policy, seed=seed, **{**TINY, **OPTIONS, **over})


def test_charge_options_are_validated_naming_the_field_and_value() -> None:
    with pytest.raises(ConfigError, match=r"charge_options_pct.*10"):
        build_config(None, **{"energy.charge_options_pct": [10.0]})  # below the 15 % threshold
    with pytest.raises(ConfigError, match="charge_options_pct"):
        build_config(None, **{"energy.charge_options_pct": [80.0, 80.0]})
    with pytest.raises(ConfigError, match="charge_options_pct"):
        build_config(None, **{"energy.charge_options_pct": [50, 60, 70, 80, 90, 95]})  # at most 5
    assert build_config(None, **OPTIONS).energy.charge_options_pct == [50.0, 80.0, 95.0]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_an_ordered_charge_ends_at_its_target_and_breaks_no_invariant(seed: int) -> None:
    policy = ChargeBelow(below=70.0, target=80.0)
    model = _model(policy, seed, **{"energy.initial_min_pct": 30.0, "energy.initial_max_pct": 60.0})
    s = model.run()
    assert s["complete"] and model.violations == []
    assert s["charge_orders"] > 0
    ordered = model.bus.history(topic=Topic.CHARGE_ORDERED)
    assert len(ordered) == s["charge_orders"]
    ends = [m.payload["battery"] for m in model.bus.history(topic=Topic.CHARGING_DONE)]
    # a charge ordered to 80 % ends there, not at charge_target_pct (95 %)
    assert any(79.9 <= b < 81.0 for b in ends)
    assert min(r.battery for r in model.robots) > 0
    default = model.config.energy.charge_target_pct
    assert all(r.charge_target == default for r in model.robots if r.charger < 0)


def test_orders_the_context_does_not_allow_are_dropped_and_counted() -> None:
    # a target not offered, a robot index out of range, a second order for one robot: infeasible
    class Orders(ChargeBelow):
        def decide(self, ctx):
            return Decision([], charges=[(0, 60.0), (99, 80.0), (1, 95.0), (1, 80.0)])

    model = _model(Orders(0, 80.0), 0, **{"energy.initial_max_pct": 60.0})
    model.step()
    rec = model.picking.decisions[-1]
    assert rec.charged == [(1, 95.0)] and rec.infeasible == 3
    sent = [m.recipient for m in model.bus.history(topic=Topic.CHARGE_ORDERED)]
    assert sent == [int(rec.context.robot_ids[1])]


def test_a_robot_accepted_for_a_task_keeps_it_and_is_not_sent_to_charge() -> None:
    class Both(ChargeBelow):
        def decide(self, ctx):
            d = self.base.decide(ctx)
            return Decision(d.accepts, scores=d.scores, charges=[(i, 95.0) for i, _ in d.accepts])

    model = _model(Both(0, 95.0), 0, **{"energy.initial_max_pct": 60.0})
    model.step()
    rec = model.picking.decisions[-1]
    assert rec.assigned and rec.charged == []
    assert not model.bus.history(topic=Topic.CHARGE_ORDERED)


def test_may_charge_excludes_robots_holding_a_shelf_and_those_at_the_target() -> None:
    policy = ChargeBelow(below=101.0, target=80.0)
    model = _model(policy, 3, **{"n_tasks": 40})
    model.run()
    for battery, shelf, charged in policy.seen:
        for i in charged:
            assert shelf[i] < 0 and battery[i] < 80.0
    assert any((shelf >= 0).any() for _, shelf, _ in policy.seen)  # the case did occur


def test_without_options_no_decision_may_charge_and_the_run_is_unchanged() -> None:
    a = _model("queue_aware", 1, **{"energy.charge_options_pct": []}).run()
    b = _model(ChargeBelow(below=101.0, target=80.0), 1, **{"energy.charge_options_pct": []}).run()
    assert b["charge_orders"] == 0
    for key in ("makespan_s", "energy_neutral_makespan_s", "distance_cells", "charging_events"):
        assert a[key] == b[key]


def test_rollout_tries_charging_and_stays_never_worse_than_its_base() -> None:
    over = {"energy.initial_min_pct": 20.0, "energy.initial_max_pct": 45.0}
    base = _model("queue_aware", 2, **over).run()
    model = _model("rollout", 2, **over)
    plan = model.run()
    assert plan["complete"] and model.violations == []
    assert plan["energy_neutral_makespan_s"] <= base["energy_neutral_makespan_s"] + 1e-6
    # charge candidates were simulated: more copies than the task deviations alone would take
    no_charge = _model(make_policy("rollout", charge_robots=0), 2, **over)
    no_charge.run()
    assert model.policy.simulated > no_charge.policy.simulated


def test_best_rules_picks_the_lowest_complete_mean_by_policy() -> None:
    rows = [
        {"policy": "p", "rule": "paper", "energy_neutral_makespan_s": 100.0, "complete": True},
        {"policy": "p", "rule": "below 30 to 80", "energy_neutral_makespan_s": 90.0, "complete": True},
        {"policy": "p", "rule": "below 50 to 95", "energy_neutral_makespan_s": 50.0, "complete": False},
        {"policy": "q", "rule": "paper", "energy_neutral_makespan_s": 80.0, "complete": True},
        {"policy": "q", "rule": "below 15 to 80", "energy_neutral_makespan_s": 80.0, "complete": True},
    ]
    assert best_rules(rows) == {"p": "below 30 to 80", "q": "paper"}  # incomplete never; ties: first


def test_every_fixed_rule_is_a_valid_config() -> None:
    for rule, over in CHARGING_RULES.items():
        cfg = build_config(None, **{f"energy.{k}": v for k, v in over.items()})
        assert cfg.energy.charge_target_pct > cfg.energy.threshold_pct, rule


def test_charging_rules_chooses_on_validation_and_reports_market_under_the_paper_rule(tmp_path) -> None:
    base = {"orders.n_tasks": 12, "n_robots": 3, "block_rows": 2, "block_cols": 3, "n_stations": 2}
    res = charging_rules(["greedy", "market"], [100], [700, 701], tmp_path, 12, base, progress=False)
    assert set(res["rules"]) == {"greedy", "market"}
    assert len(res["validation"]) == 2 * len(CHARGING_RULES)
    lines = {r["line"] for r in res["runs"]}
    assert f"greedy ({res['rules']['greedy']})" in lines and "market (paper)" in lines
    assert json.loads((tmp_path / "rules.json").read_text())["rules"] == res["rules"]
    table = (tmp_path / "summary.md").read_text()
    assert "market (paper)" in table and "energy-neutral" in table
    assert all(r["seed"] in (700, 701) for r in res["runs"])


def test_the_cli_refuses_shared_seeds_and_unknown_policies(tmp_path, capsys) -> None:
    out = str(tmp_path / "o")
    assert main(["charging-rules", "--validation-seeds", "1-3", "--seeds", "3-5", "--out", out]) == 2
    assert "share [3]" in capsys.readouterr().err
    assert main(["charging-rules", "--policies", "nope", "--out", out]) == 2
    assert "nope" in capsys.readouterr().err
    assert main(["charging-rules", "--set", "energy.charge_options_pct=[5]", "--out", out]) == 2
    assert "charge_options_pct" in capsys.readouterr().err


def test_explain_names_a_robot_ordered_to_charge() -> None:
    class Orders(ChargeBelow):
        def decide(self, ctx):
            return Decision([], charges=[(0, 95.0)])

    model = _model(Orders(0, 95.0), 0, **{"energy.initial_max_pct": 60.0})
    model.step()
    text = model.explain()
    assert "CHARGES NOW to 95%" in text


class IdleCharger(ChargeBelow):
    """Decides charging: on a charge-only epoch (no task) every robot that may charge goes to 95 %."""

    decides_charging = True

    def decide(self, ctx):
        if ctx.n_tasks:
            return self.base.decide(ctx)
        self.seen.append(tuple(int(r) for r in ctx.robot_rows))
        return Decision([], charges=[(int(i), 95.0) for i in np.flatnonzero(ctx.may_charge(95.0))])


def test_a_policy_that_decides_charging_is_asked_when_free_robots_have_no_task() -> None:
    policy = IdleCharger(0, 95.0)
    model = _model(policy, 1, **{"energy.initial_max_pct": 70.0})
    s = model.run()
    assert s["complete"] and model.violations == []
    assert policy.seen, "no charge-only epoch was offered"
    # asked once per set of free robots, not every tick while the same robots wait
    assert len(policy.seen) < s["ticks"] / 10
    assert s["charge_orders"] > 0
    # no task was offered at those epochs: the bus has no offers without tasks
    assert all(m.payload["tasks"] for m in model.bus.history(topic=Topic.TASK_OFFERED))


def test_a_policy_that_does_not_decide_charging_never_sees_a_charge_only_epoch() -> None:
    seen = []

    class Plain(ChargeBelow):
        def decide(self, ctx):
            seen.append(ctx.n_tasks)
            return self.base.decide(ctx)

    _model(Plain(0, 95.0), 1, **{"energy.initial_max_pct": 70.0}).run()
    assert seen and min(seen) > 0


def test_the_cli_refuses_a_bad_checkpoint_before_any_run(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    out = tmp_path / "o"
    code = main(
        [
            "charging-rules",
            "--policies",
            "queue_aware,improved_dqn",
            "--checkpoint",
            str(bad),
            "--out",
            str(out),
        ]
    )
    assert code == 2
    assert "bad.pt" in capsys.readouterr().err
    assert not (out / "validation.csv").exists()
