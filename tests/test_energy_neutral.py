"""Energy-neutral results: comparisons and Figure 8 cannot be won by draining the fleet (issue 24, item 1)."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from mesa.batchrunner import batch_run

from rmfs_agents.experiments.compare import run_compare
from rmfs_agents.experiments.compare_stats import summarise
from rmfs_agents.measures.metrics import MODEL_REPORTERS
from rmfs_agents.model import RMFSModel

SMALL = {"n_robots": 3, "block_rows": 2, "block_cols": 3, "n_stations": 2}
#: Energy use high enough that robots charge inside a short cycle.
HUNGRY = {"energy.move_pct": 0.1, "energy.move_loaded_pct": 0.15, "energy.initial_min_pct": 40.0}


def _row(policy: str, seed: int, t: float, t_en: float, borrowed: float) -> dict:
    return {
        "policy": policy,
        "n_tasks": 10,
        "seed": seed,
        "makespan_s": t,
        "energy_neutral_makespan_s": t_en,
        "energy_borrowed_pct": borrowed,
        "bound_s": 50.0,
        "gap": t / 50 - 1,
        "throughput_tasks_per_h": 1.0,
        "revenue": 1.0,
        "utilisation": 1.0,
        "conflicts": 0,
    }


def test_a_policy_that_drains_the_fleet_wins_the_plain_makespan_but_not_the_energy_neutral_one() -> None:
    runs = [
        _row("market", 0, 100.0, 110.0, 20.0),
        _row("market", 1, 200.0, 210.0, 20.0),
        _row("drain", 0, 90.0, 140.0, 300.0),  # faster, but 300 battery-%-points short at the end
        _row("drain", 1, 180.0, 250.0, 350.0),
    ]
    rows = {r["policy"]: r for r in summarise(runs)}
    drain = rows["drain"]
    assert drain["improvement_mean"] == pytest.approx((0.10 + 0.10) / 2)  # plain: 10 % faster
    assert drain["en_improvement_mean"] == pytest.approx(((110 - 140) / 110 + (210 - 250) / 210) / 2)
    assert drain["en_improvement_mean"] < 0 < drain["improvement_mean"]
    assert drain["en_diff_mean"] == pytest.approx(-35.0)
    assert drain["en_makespan_mean"] == pytest.approx(195.0)
    assert drain["borrowed_mean"] == pytest.approx(325.0)
    assert rows["market"]["en_improvement_mean"] == 0.0


def test_rows_of_an_older_version_give_nan_energy_figures_not_an_error() -> None:
    old = [
        {k: v for k, v in _row(p, s, 100.0 + s, 0, 0).items() if not k.startswith("energy")}
        for p, s in [("market", 0), ("market", 1), ("x", 0), ("x", 1)]
    ]
    rows = summarise(old)
    assert all(np.isnan(r["en_makespan_mean"]) and np.isnan(r["en_improvement_mean"]) for r in rows)
    assert all(np.isfinite(r["makespan_mean"]) for r in rows)


def test_batch_run_reports_the_energy_neutral_makespan_of_the_summary() -> None:
    params = {"policy": "greedy", "seed": [1, 2], "n_tasks": 12, **SMALL, **HUNGRY}
    rows = batch_run(
        RMFSModel, params, iterations=1, max_steps=20_000, number_processes=1, display_progress=False
    )
    assert len(rows) == 2
    for row in rows:
        model = RMFSModel(policy="greedy", seed=row["seed"], n_tasks=12, **SMALL, **HUNGRY)
        s = model.run()
        assert row["energy_neutral_makespan_s"] == pytest.approx(s["energy_neutral_makespan_s"])
        assert row["energy_borrowed_pct"] == pytest.approx(s["energy_borrowed_pct"])
        assert s["energy_neutral_makespan_s"] >= s["makespan_s"]
    assert "energy_neutral_makespan_s" in MODEL_REPORTERS


def test_compare_writes_energy_neutral_columns_first_and_draws_them(tmp_path) -> None:
    res = run_compare(
        ["market", "greedy"],
        [10],
        range(3),
        tmp_path / "cmp",
        base_overrides={**SMALL, **HUNGRY},
        progress=False,
    )
    with res["files"]["runs"].open() as fh:
        runs = list(csv.DictReader(fh))
    assert len(runs) == 6
    for r in runs:
        assert float(r["energy_neutral_makespan_s"]) >= float(r["makespan_s"]) > 0
    assert any(float(r["energy_borrowed_pct"]) > 0 for r in runs)  # the scenario does borrow energy
    md = res["files"]["markdown"].read_text()
    header = md.splitlines()[0]
    assert header.index("energy-neutral makespan") < header.index("| makespan s")
    summary = {r["policy"]: r for r in res["summary"]}
    assert all(np.isfinite(summary[p]["en_makespan_mean"]) for p in ("market", "greedy"))
    png = tmp_path / "cmp" / "figure8.png"
    assert png.stat().st_size > 10_000
    from matplotlib.image import imread

    img = imread(png)
    assert img[..., :3].std() > 0.05  # lines and bands are drawn, not an empty canvas


def test_the_energy_price_is_the_charger_time_of_the_energy_in_robot_seconds(first_epoch) -> None:
    from policies.queue_aware import QueueAwarePolicy
    from rmfs_agents.mdp import energy_price_s, priority_time_cost_s, time_cost_s

    model = RMFSModel(policy="queue_aware", seed=4, n_tasks=20, **SMALL)
    first_epoch(model)
    ctx = model.picking.pending
    per_pct = len(model.robots) / (model.config.energy.charge_pct_per_s * len(model.chargers))
    assert ctx.info["payback_robot_s_per_pct"] == pytest.approx(per_pct)
    np.testing.assert_allclose(energy_price_s(ctx), ctx.energy * per_pct)
    np.testing.assert_array_equal(priority_time_cost_s(ctx, 0.0), time_cost_s(ctx))  # off: as before
    np.testing.assert_allclose(
        priority_time_cost_s(ctx, 0.0, 0.5), time_cost_s(ctx) + 0.5 * ctx.energy * per_pct
    )
    plain, priced = QueueAwarePolicy().costs(ctx), QueueAwarePolicy(energy_weight=2.0).costs(ctx)
    ok = ctx.feasible
    np.testing.assert_allclose(priced[ok] - plain[ok], 2.0 * (ctx.energy * per_pct)[ok])
    rows, cols = np.nonzero(ok)  # the sparse route (candidate pairs) prices them the same
    np.testing.assert_allclose(QueueAwarePolicy(energy_weight=2.0).pair_costs(ctx, rows, cols), priced[ok])
    model.close()


def test_the_learner_pays_the_energy_price_under_the_time_objective() -> None:
    pytest.importorskip("torch")
    from policies.learning.dqn import ImprovedDQNPolicy

    rewards = {}
    for weight in (0.0, 1.0):
        policy = ImprovedDQNPolicy(learning=True, seed=0)
        model = RMFSModel(policy=policy, seed=3, n_tasks=12, **SMALL, **{"reward.energy_weight": weight})
        seen: list[float] = []

        def spy(pending, *args, _seen=seen, _close=policy._close, **kwargs):  # noqa: ANN001, ANN202
            if pending.action == 1:  # accepts: their reward is the time cost (+ the energy price)
                _seen.append(pending.reward)
            return _close(pending, *args, **kwargs)

        policy._close = spy
        model.run()
        rewards[weight] = seen
    assert rewards[0.0] and rewards[1.0]
    assert np.mean(rewards[1.0]) < np.mean(rewards[0.0])  # every accept also pays for its energy
