"""The learners' charge decision by approximate policy iteration on the rollout planner (``charge_q``)."""

from __future__ import annotations

import csv
import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from policies.base import make_policy
from policies.learning.charge_q import CHARGE_FEATURES, ChargeQ, charge_candidate
from rmfs_agents.cli import main
from rmfs_agents.experiments.charge_teacher import SAMPLE_FIELDS, collect_seed, fit
from rmfs_agents.model import RMFSModel

TINY = {"n_robots": 4, "n_tasks": 24, "block_rows": 2, "block_cols": 3, "n_stations": 2}
REGIME = {
    "energy.threshold_pct": 30.0,
    "energy.charge_target_pct": 80.0,
    "energy.charge_options_pct": [50.0, 80.0, 95.0],
}
#: Robots start low enough that charge decisions come up in a short cycle.
LOW = {"energy.initial_min_pct": 32.0, "energy.initial_max_pct": 55.0}


def _run(policy, seed: int = 0, **over) -> tuple[RMFSModel, dict]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        model = RMFSModel(policy=policy, seed=seed, **{**TINY, **REGIME, **LOW, **over})
        summary = model.run()
    return model, summary


def _constant_model(tmp_path: Path, dq_s: float, name: str = "q.json") -> Path:
    """A ChargeQ that predicts ``dq_s`` for every target whatever the features."""
    f = len(CHARGE_FEATURES)
    q = ChargeQ([50.0, 80.0, 95.0], np.zeros(f), np.ones(f), np.zeros((3, f)), np.full(3, dq_s))
    return q.save(tmp_path / name)


def test_the_fit_recovers_a_linear_q_factor_per_target_and_survives_a_round_trip(tmp_path) -> None:
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 1, size=(600, len(CHARGE_FEATURES)))
    target = rng.choice([50.0, 80.0, 95.0], size=600)
    slope = {50.0: -40.0, 80.0: 10.0, 95.0: 60.0}
    dq = np.array([slope[t] * row[0] + t / 10 for row, t in zip(x, target, strict=True)])
    dq += rng.normal(0, 0.5, size=600)
    q = ChargeQ.fit(x, target, dq, ridge=1e-6)
    probe = np.full(len(CHARGE_FEATURES), 0.5)
    probe[0] = 0.9
    want = [slope[t] * 0.9 + t / 10 for t in (50.0, 80.0, 95.0)]
    np.testing.assert_allclose(q.predict(probe), want, atol=0.3)
    assert q.samples == [int((target == t).sum()) for t in (50.0, 80.0, 95.0)]
    again = ChargeQ.load(q.save(tmp_path / "q.json"))
    np.testing.assert_array_equal(again.predict(x[:7]), q.predict(x[:7]))


def test_bad_models_are_refused_naming_the_file(tmp_path) -> None:
    with pytest.raises(ValueError, match="no samples"):
        ChargeQ.fit(np.zeros((0, len(CHARGE_FEATURES))), np.zeros(0), np.zeros(0))
    with pytest.raises(ValueError, match="target 95.0 % has 1 sample"):
        ChargeQ.fit(np.ones((3, len(CHARGE_FEATURES))), np.array([50.0, 50.0, 95.0]), np.zeros(3))
    (tmp_path / "x.json").write_text("{}")
    with pytest.raises(ValueError, match=r"x\.json.*not a charge-Q file"):
        ChargeQ.load(tmp_path / "x.json")
    data = json.loads(_constant_model(tmp_path, 0.0).read_text())
    data["features"] = ["battery"]
    (tmp_path / "old.json").write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"old\.json.*fitted on features"):
        ChargeQ.load(tmp_path / "old.json")
    with pytest.raises(ValueError, match="cannot be read"):
        ChargeQ.load(tmp_path / "missing.json")
    assert make_policy("charge_q").q.targets == [50.0, 80.0, 95.0]  # the shipped model
    with pytest.raises(ValueError, match="margin_s"):
        make_policy("charge_q", model=str(_constant_model(tmp_path, 0.0)), margin_s=-1)
    with pytest.raises(ValueError, match="decides charging"):
        make_policy("charge_q", model=str(_constant_model(tmp_path, 0.0)), base="rollout")


def test_a_model_that_never_charges_leaves_the_base_policy_as_it_was(tmp_path) -> None:
    never = str(_constant_model(tmp_path, 1e9))
    for seed in (0, 1):
        _, alone = _run("formula", seed)
        _, wrapped = _run(make_policy("charge_q", model=never, base="formula"), seed)
        assert wrapped["charge_orders"] == 0
        for key in ("makespan_s", "energy_neutral_makespan_s", "distance_cells", "charging_events"):
            assert wrapped[key] == alone[key], key


@pytest.mark.parametrize("base", ["formula", "improved_dqn"])
def test_a_model_that_always_charges_orders_charges_and_keeps_every_invariant(tmp_path, base) -> None:
    always = str(_constant_model(tmp_path, -1e9))
    for seed in (0, 2):
        policy = make_policy("charge_q", model=always, base=base)
        model, s = _run(policy, seed)
        assert s["complete"] and s["completed_tasks"] == TINY["n_tasks"]
        assert s["charge_orders"] > 0 and s["charge_orders"] == policy.orders
        assert s["invariant_violations"] == 0 and s["min_battery_pct"] >= 0.0
        done = [t for t in model.info.tasks.values() if t.state.name == "DONE"]
        assert len(done) == TINY["n_tasks"]  # every task executed exactly once


def test_the_candidate_is_the_lowest_battery_robot_that_may_charge(tmp_path) -> None:
    seen = []

    class Spy:
        name = "spy"
        decides_charging = True

        def __init__(self) -> None:
            self.base = make_policy("queue_aware")

        def reset(self, scenario) -> None:
            self.base.reset(scenario)

        def decide(self, ctx):
            i = charge_candidate(ctx)
            may = np.zeros(ctx.n_robots, dtype=bool)
            for t in ctx.charge_options_pct:
                may |= ctx.may_charge(t)
            seen.append((i, may.copy(), ctx.robot_battery.copy()))
            return self.base.decide(ctx) if ctx.n_tasks else make_policy("queue_aware").decide(ctx)

    _run(Spy(), 1)
    assert any(i >= 0 for i, _, _ in seen)
    for i, may, battery in seen:
        if not may.any():
            assert i == -1
        else:
            assert may[i] and battery[i] == battery[may].min()


def test_the_teacher_records_each_charge_candidate_and_decides_as_the_planner(tmp_path) -> None:
    over = {**TINY, **REGIME, **LOW, "n_tasks": 12}
    samples, summary = collect_seed((3, over))
    assert samples and summary["complete"]
    assert {s["target"] for s in samples} <= {50.0, 80.0, 95.0}
    assert all(set(s) == set(SAMPLE_FIELDS) for s in samples)
    assert all(np.isfinite(s["dq_s"]) for s in samples)
    # recording changes nothing: the plain planner on its charge candidates decides the same cycle
    plain = make_policy("rollout", max_candidates=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        alone = RMFSModel(policy=plain, seed=3, **over).run()
    for key in ("makespan_s", "energy_neutral_makespan_s", "charge_orders", "distance_cells"):
        assert alone[key] == summary[key], key
    q = fit(samples)
    assert q.targets == sorted({s["target"] for s in samples})


def test_the_command_collects_fits_and_evaluates_and_refuses_bad_input(tmp_path, capsys) -> None:
    out = tmp_path / "ct"
    small = ["--set", "n_tasks=10", "--set", "n_robots=4", "--set", "block_rows=2", "--set", "block_cols=3"]
    small += ["--set", "n_stations=2", "--set", "energy.initial_max_pct=45"]
    assert main(["charge-teacher", "collect", "--seeds", "0-1", "--out", str(out), *small]) == 0
    with (out / "samples.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert rows and list(rows[0]) == list(SAMPLE_FIELDS)
    assert main(["charge-teacher", "fit", "--out", str(out)]) == 0
    model = out / "charge_q.json"
    assert ChargeQ.load(model).samples
    ev = tmp_path / "ev"
    args = ["charge-teacher", "evaluate", "--model", str(model), "--seeds", "5", "--out", str(ev), *small]
    assert main(args) == 0
    text = (ev / "summary.md").read_text()
    assert "charge_q (improved_dqn)" in text and "charge_q (formula)" in text
    with (ev / "runs.csv").open() as fh:
        assert len(list(csv.DictReader(fh))) == 4  # four lines, one seed
    capsys.readouterr()
    assert main(["charge-teacher", "evaluate", "--out", str(ev)]) == 2
    assert "--model" in capsys.readouterr().err
    assert main(["charge-teacher", "fit", "--out", str(tmp_path / "none")]) == 2
    assert "samples" in capsys.readouterr().err
    assert main(["charge-teacher", "collect", "--set", "energy.bogus=1", "--out", str(out)]) == 2
    assert "bogus" in capsys.readouterr().err


def test_the_shipped_model_is_the_fit_of_the_shipped_samples() -> None:
    import gzip

    root = Path(__file__).resolve().parent.parent
    with gzip.open(root / "docs/data/charge-teacher-2026-12-24/samples.csv.gz", "rt", newline="") as fh:
        samples = list(csv.DictReader(fh))
    assert len(samples) > 1000 and {int(s["seed"]) for s in samples} == set(range(12))
    shipped = ChargeQ.load(root / "rmfs_agents/data/charge_q.json")
    again = fit(samples)
    assert again.targets == shipped.targets and again.samples == shipped.samples
    np.testing.assert_allclose(again.weights, shipped.weights, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(again.bias, shipped.bias, rtol=1e-9, atol=1e-9)


def test_rmfs_run_names_the_charges_the_policy_ordered(tmp_path, capsys) -> None:
    always = str(_constant_model(tmp_path, -1e9))
    args = ["run", "--policy", "charge_q", "--set", f"policy_kwargs.model={always}"]
    args += ["--set", "policy_kwargs.base=formula", "--set", "energy.charge_options_pct=[50,80,95]"]
    args += ["--set", "n_tasks=20", "--set", "energy.initial_max_pct=60"]
    assert main(args) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if "charging events" in x)
    ordered = int(line.split("(")[1].split()[0])
    assert ordered > 0 and "ordered by the policy" in line
    assert main(["run", "--policy", "formula", "--set", "n_tasks=20"]) == 0
    plain = next(x for x in capsys.readouterr().out.splitlines() if "charging events" in x)
    assert "ordered" not in plain


def _with_charge_q(overrides: dict, model_path: str) -> dict:
    """A scenario of the second generator, run by ``charge_q`` (formula base) with charge options."""
    threshold = float(overrides.get("energy.threshold_pct", 15.0))
    options = [t for t in (50.0, 80.0, 95.0) if t > threshold]
    policy = make_policy("charge_q", model=model_path, base="formula")
    return {**overrides, "policy": policy, "energy.charge_options_pct": options}


def test_charge_q_keeps_every_invariant_on_the_second_generators_warehouses(tmp_path) -> None:
    """Warehouses and hand-drawn maps we did not design, few chargers and low batteries, a model that
    orders a charge at every chance: no breach, no battery below 0 %, every cycle ends or says why."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from scenario_gen2 import draw, hand_drawn
    from test_second_generator import _watch

    always = str(_constant_model(tmp_path, -1e9))
    ordered, ran = 0, 0
    for k in range(4):
        over = draw(np.random.default_rng(2000 + k), ["greedy"])
        over["n_robots"] = min(int(over.get("n_robots", 10)), 40)
        over.update({"energy.initial_min_pct": 20.0, "energy.initial_max_pct": 60.0})
        over["energy.threshold_pct"] = min(float(over.get("energy.threshold_pct", 15.0)), 19.0)
        summary = _watch(_with_charge_q(over, always))
        if summary is not None:
            ran += 1
            ordered += summary["charge_orders"]
    for family in ("dead_end_station", "bottleneck"):
        summary = _watch(_with_charge_q(hand_drawn(np.random.default_rng(7), family, ["greedy"]), always))
        if summary is not None:
            ran += 1
            ordered += summary["charge_orders"]
    assert ran >= 3 and ordered > 0
