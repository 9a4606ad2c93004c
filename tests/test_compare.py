"""The comparison runner on mesa.batch_run: tidy CSV, summary table, Figure-8 PNG, serial == parallel."""

from __future__ import annotations

import csv

import pytest

from rmfs_agents.experiments.compare import RUN_COLUMNS, compare_main, run_compare
from rmfs_agents.experiments.compare_stats import summarise, t_interval

SMALL = {"n_robots": 3, "block_rows": 2, "block_cols": 3, "n_stations": 2}


def test_t_interval():
    mean, half = t_interval([1.0, 2.0, 3.0])
    assert mean == 2.0 and half == pytest.approx(4.302653 / 3**0.5, rel=1e-5)
    assert t_interval([5.0])[1] != t_interval([5.0])[1]  # NaN half-width for one value


def test_paired_improvement():
    runs = [
        {
            "policy": p,
            "n_tasks": 10,
            "seed": s,
            "makespan_s": t,
            "bound_s": 50.0,
            "gap": t / 50 - 1,
            "throughput_tasks_per_h": 1.0,
            "revenue": 1.0,
            "utilisation": 1.0,
            "conflicts": 0,
        }
        for p, s, t in [("market", 0, 100.0), ("market", 1, 200.0), ("x", 0, 80.0), ("x", 1, 150.0)]
    ]
    rows = {r["policy"]: r for r in summarise(runs)}
    assert rows["x"]["improvement_mean"] == pytest.approx((0.2 + 0.25) / 2)
    assert rows["x"]["improvement_of_means"] == pytest.approx((150 - 115) / 150)
    assert rows["x"]["diff_mean"] == pytest.approx(35.0)
    assert rows["market"]["improvement_mean"] == 0.0


def test_compare_tiny_grid_serial_equals_parallel(tmp_path):
    args = (["market", "greedy"], [8, 12], range(2))
    serial = run_compare(*args, tmp_path / "serial", jobs=1, base_overrides=SMALL, progress=False)
    parallel = run_compare(*args, tmp_path / "parallel", jobs=2, base_overrides=SMALL, progress=False)
    strip = [{k: v for k, v in r.items() if k != "wall_s"} for r in serial["runs"]]
    assert strip == [{k: v for k, v in r.items() if k != "wall_s"} for r in parallel["runs"]]
    runs = serial["runs"]
    assert [(r["policy"], r["n_tasks"], r["seed"]) for r in runs] == [
        (p, n, s) for p in ("market", "greedy") for n in (8, 12) for s in (0, 1)
    ]
    assert all(r["complete"] and r["invariant_violations"] == 0 for r in runs)
    assert all(0 < r["bound_s"] <= r["makespan_s"] and r["gap"] >= 0 for r in runs)
    files = serial["files"]
    with files["runs"].open() as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == RUN_COLUMNS and len(rows) == 8
    with files["summary"].open() as f:
        summary = list(csv.DictReader(f))
    assert {(r["policy"], r["n_tasks"]) for r in summary} == {
        (p, str(n)) for p in ("market", "greedy") for n in (8, 12)
    }
    assert all(r["reference"] == "market" for r in summary)
    md = files["markdown"].read_text()
    assert "| market | 8 |" in md and "| greedy | 12 |" in md and "improvement vs market" in md
    assert files["figure"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_compare_main_and_errors(tmp_path, capsys):
    out = tmp_path / "cli"
    assert (
        compare_main(
            [
                "--policies",
                "greedy,hungarian",
                "--tasks",
                "8",
                "--seeds",
                "1",
                "--out",
                str(out),
                "--no-progress",
                "--set",
                "n_robots=2",
                "--set",
                "block_rows=2",
                "--set",
                "block_cols=3",
                "--set",
                "n_stations=1",
            ]
        )
        == 0
    )
    assert "| greedy | 8 |" in capsys.readouterr().out
    assert (out / "figure8.png").is_file()
    with pytest.raises(ValueError, match="unknown policies"):
        run_compare(["nope"], [8], [0], None, progress=False)
    with pytest.raises(ValueError, match="swept"):
        run_compare(["greedy"], [8], [0], None, base_overrides={"seed": 1}, progress=False)
