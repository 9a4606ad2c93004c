"""Honest incomplete runs: no makespan, no gap, a reason, exit status 3, and compare leaves them out."""

from __future__ import annotations

import csv
import json
import math

from mesa import batch_run

from rmfs_agents.cli import EXIT_INCOMPLETE, main, make_parser, scenario_label
from rmfs_agents.experiments.compare import incomplete_warning, run_compare, summarise
from rmfs_agents.measures.metrics import compute_summary
from rmfs_agents.model import RMFSModel

SMALL = {"n_robots": 3, "block_rows": 2, "block_cols": 3, "n_stations": 2, "n_tasks": 12}


def test_a_cycle_cut_by_max_ticks_reports_no_makespan_and_no_gap() -> None:
    model = RMFSModel(policy="greedy", seed=0, max_ticks=50)
    s = model.run()
    assert s["complete"] is False and s["open_tasks"] > 0
    assert s["makespan_s"] is None and s["gap"] is None
    assert "lower_bound_s" in s
    assert s["incomplete_reason"] == "hit max_ticks = 50"
    assert s["stalled"] is False and isinstance(s["livelocks"], int)
    assert s["elapsed_s"] == 50 * model.config.tick_s and s["throughput_over"] == "elapsed_s"
    expected = s["completed_tasks"] * 3600.0 / s["elapsed_s"]
    assert math.isclose(s["throughput_tasks_per_h"], expected)
    json.dumps(s)  # still serialisable with None values


def test_a_complete_cycle_keeps_its_makespan_and_gap() -> None:
    s = RMFSModel(policy="greedy", seed=1, **SMALL).run()
    assert s["complete"] is True and s["incomplete_reason"] is None and s["stalled"] is False
    assert s["makespan_s"] > 0 and s["gap"] >= 0 and s["throughput_over"] == "makespan_s"
    assert s["elapsed_s"] >= s["makespan_s"]


def test_a_stalled_cycle_says_so() -> None:
    model = RMFSModel(policy="greedy", seed=0, max_ticks=50)
    model.run()
    model.stalled = True  # what the motion layer sets when no task finished for traffic.stall_s
    s = compute_summary(model)
    assert s["stalled"] is True and s["complete"] is False and s["makespan_s"] is None
    assert s["incomplete_reason"].startswith("stalled: no task finished")


def test_batch_run_reporters_of_an_incomplete_run() -> None:
    rows = batch_run(
        RMFSModel,
        parameters={"policy": ["greedy"], "seed": [0], "max_ticks": [50]},
        iterations=1,
        max_steps=1000,
        number_processes=1,
        data_collection_period=-1,
        display_progress=False,
    )
    (row,) = rows
    assert row["complete"] is False and row["makespan_s"] is None
    assert row["incomplete_reason"] == "hit max_ticks = 50" and row["stalled"] is False
    assert row["open_tasks"] > 0 and row["throughput_tasks_per_h"] >= 0


def test_cli_run_incomplete_exits_3_with_one_paragraph(tmp_path, capsys) -> None:
    out = tmp_path / "s.json"
    assert main(["run", "--seed", "0", "--set", "max_ticks=50", "--json", str(out)]) == EXIT_INCOMPLETE == 3
    captured = capsys.readouterr()
    assert "makespan" in captured.out and "n/a (incomplete)" in captured.out
    assert "custom scenario (max_ticks=50)" in captured.out
    err = captured.err.strip()
    assert "Traceback" not in err and "\n" not in err
    assert err.startswith("rmfs run: incomplete cycle:") and "hit max_ticks = 50" in err
    data = json.loads(out.read_text())
    assert "tasks done" in err and f"{data['completed_tasks']} of {data['n_tasks']} tasks done" in err
    assert f"{data['open_tasks']} open" in err
    assert data["complete"] is False and data["makespan_s"] is None and data["gap"] is None


def test_cli_run_quiet_incomplete_still_says_so(tmp_path, capsys) -> None:
    out = tmp_path / "q.json"
    assert main(["run", "--quiet", "--set", "max_ticks=20", "--json", str(out)]) == 3
    captured = capsys.readouterr()
    assert captured.out == "" and "incomplete cycle" in captured.err
    assert json.loads(out.read_text())["complete"] is False


def test_cli_run_complete_exits_0_paper_header(capsys) -> None:
    assert main(["run", "--policy", "greedy", "--set", "seed=3"]) == 0  # seed and policy: same scenario
    captured = capsys.readouterr()
    header = captured.out.splitlines()[0]
    assert "paper scenario" in header and "greedy policy" in header and "seed 3" in header
    assert "incomplete" not in captured.out and captured.err == ""


def test_cli_run_with_overrides_is_a_custom_scenario(capsys) -> None:
    # the header is what this checks; whether the cycle completes is the motion layer's business
    assert main(["run", "--set", "n_robots=12"]) in (0, EXIT_INCOMPLETE)
    header = capsys.readouterr().out.splitlines()[0]
    assert "paper scenario" not in header and "custom scenario (n_robots=12)" in header


def test_scenario_label() -> None:
    parse = make_parser().parse_args
    assert scenario_label(parse(["run"])) == "paper scenario"
    assert scenario_label(
        parse(["run", "--seed", "4", "--policy", "hungarian", "--set", "policy=market"])
    ) == ("paper scenario")
    label = scenario_label(
        parse(["run", "--config", "/x/big.toml", "--set", "n_robots=40", "--set", "n_tasks= 200"])
    )
    assert label == "custom scenario (from big.toml, n_robots=40, n_tasks=200)"


def _run(policy: str, seed: int, t: float | None) -> dict:
    return {
        "policy": policy,
        "n_tasks": 10,
        "seed": seed,
        "makespan_s": t,
        "bound_s": 50.0,
        "gap": None if t is None else t / 50 - 1,
        "throughput_tasks_per_h": 1.0,
        "revenue": 1.0,
        "utilisation": 1.0,
        "conflicts": 0,
        "complete": t is not None,
        "incomplete_reason": None if t is not None else "hit max_ticks = 99",
    }


def test_summarise_leaves_incomplete_runs_out() -> None:
    runs = [
        _run("market", 0, 100.0),
        _run("market", 1, 200.0),
        _run("market", 2, 300.0),
        _run("x", 0, 80.0),
        _run("x", 1, None),
        _run("x", 2, 240.0),
    ]
    rows = {r["policy"]: r for r in summarise(runs)}
    assert rows["x"]["n"] == 3 and rows["x"]["incomplete"] == 1 and rows["market"]["incomplete"] == 0
    assert rows["x"]["makespan_mean"] == 160.0
    assert rows["x"]["diff_mean"] == 40.0  # seeds 0 and 2 only: (20 + 60) / 2
    warning = incomplete_warning(runs)
    assert warning.startswith("warning: 1 of 6 runs did not complete")
    assert "x, 10 tasks: 1 (seed 1: hit max_ticks = 99)" in warning
    assert incomplete_warning(runs[:3]) is None


def test_compare_counts_incomplete_runs(tmp_path, capsys) -> None:
    base = {k: v for k, v in SMALL.items() if k != "n_tasks"}
    res = run_compare(
        ["greedy"], [8], range(2), tmp_path, base_overrides={**base, "max_ticks": 20}, progress=False
    )
    assert all(not r["complete"] and r["makespan_s"] is None for r in res["runs"])
    (row,) = res["summary"]
    assert row["n"] == 2 and row["incomplete"] == 2 and math.isnan(row["makespan_mean"])
    assert res["warning"] and "2 of 2 runs did not complete" in res["warning"]
    assert res["warning"] in res["markdown"] and "| incomplete |" in res["markdown"]
    with res["files"]["runs"].open() as f:
        runs = list(csv.DictReader(f))
    assert [r["makespan_s"] for r in runs] == ["", ""] and all(r["complete"] == "False" for r in runs)
    assert all(r["incomplete_reason"] == "hit max_ticks = 20" for r in runs)
    with res["files"]["summary"].open() as f:
        assert next(csv.DictReader(f))["incomplete"] == "2"
