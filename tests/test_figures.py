"""Figures 5-7 and the convergence protocol: ``rmfs protocol`` and ``rmfs figures`` on a tiny sweep."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from rmfs_agents.cli import main
from rmfs_agents.experiments.figures import convergence_episode, load_sweep, plot_protocol, run_baselines
from rmfs_agents.experiments.training import heldout_seeds
from rmfs_agents.model import RMFSModel

TINY = [
    "--set", "n_robots=3", "--set", "n_tasks=12", "--set", "block_rows=2", "--set", "block_cols=3",
    "--set", "n_stations=2", "--set", "training.learning_starts=8", "--set", "training.batch_size=8",
    "--set", "training.eval_seeds=1",
]  # fmt: skip


def test_converged_is_where_the_mean_enters_the_band_for_good() -> None:
    x = np.arange(10) * 10.0
    base = np.array([-10, -8, -6, -5, -4.2, -3.9, -4.1, -4.0, -3.95, -4.0])
    curves = np.stack([base + 0.1, base - 0.1])  # between-seed std of the final value: 0.141
    at, final, band = convergence_episode(curves, x, window=1)
    assert final == pytest.approx(-4.0) and band == pytest.approx(np.std([-3.9, -4.1], ddof=1))
    assert at == 50.0  # -3.9 is the first point after which every point stays within 0.141 of -4.0
    late = np.stack([np.r_[base[:-1], -1.0], np.r_[base[:-1], -1.2]])  # jumps at the very end
    at_late, _, _ = convergence_episode(late, x, window=1)
    assert at_late == 90.0
    flat = np.full((3, 5), -2.0)
    assert convergence_episode(flat, np.arange(5.0), window=2)[0] == 0.0


def test_protocol_trains_evaluates_draws_and_resumes(tmp_path, capsys) -> None:
    out = tmp_path / "proto"
    argv = ["protocol", "--episodes", "4", "--seeds", "0,1", "--algos", "improved_dqn,dqn",
            "--eval-every", "2", "--window", "2", "--out", str(out), *TINY]  # fmt: skip
    assert main(argv) == 0
    runs = load_sweep(out)
    assert set(runs) == {"improved_dqn", "dqn"} and all(set(s) == {0, 1} for s in runs.values())
    for seeds in runs.values():
        for run in seeds.values():
            assert list(run["eval"]["episode"]) == [2.0, 4.0]
            assert (run["eval"]["return"] < 0).all()  # minus a makespan
    for name in ("fig5_dqn_loss.png", "fig6_improved_dqn_loss.png", "fig7_return.png"):
        assert (out / name).stat().st_size > 5_000
    with (out / "convergence.csv").open() as fh:
        rows = {r["variant"]: r for r in csv.DictReader(fh)}
    assert set(rows) == {"improved_dqn", "dqn"}
    for variant, row in rows.items():
        finals = [runs[variant][s]["eval"]["return"][-1] for s in (0, 1)]
        assert row["basis"] == "held-out" and int(row["seeds"]) == 2 and int(row["episodes"]) == 4
        assert float(row["final_return"]) == pytest.approx(np.mean(finals), abs=1e-3)
    _check_baselines(out, runs, rows)
    first = capsys.readouterr().out
    assert "converged at" in first
    before = {p: p.stat().st_mtime_ns for p in out.glob("*_s*/policy.pt")}
    assert main(argv) == 0  # finished runs are skipped, the figures drawn again
    assert {p: p.stat().st_mtime_ns for p in out.glob("*_s*/policy.pt")} == before
    figs = tmp_path / "figs"
    assert main(["figures", str(out), "--figures", str(figs), "--window", "2"]) == 0
    assert (figs / "fig7_return.png").stat().st_size > 5_000
    bare = plot_protocol(out, tmp_path / "bare", window=2, baselines=())
    assert not bare["baselines"] and "vs_market_pct" not in bare["convergence"][0]
    drawn = plot_protocol(out, tmp_path / "again", window=2)["points"]
    assert drawn["fig7_return.png"] == {"improved_dqn": 2, "dqn": 2}  # two evaluations each
    assert drawn["fig7_revenue"] == {"improved_dqn": 4, "dqn": 4}  # four episodes each
    assert drawn["fig5_dqn_loss.png"]["dqn"] > 0 and drawn["fig6_improved_dqn_loss.png"]["improved_dqn"] > 0


def _check_baselines(out, runs, rows) -> None:
    """Each run's held-out cycles were run by market and queue_aware; the table compares on them."""
    overrides = {a.split("=")[0]: int(a.split("=")[1]) for a in TINY[1::2] if not a.startswith("training.")}
    for variant, seeds in runs.items():
        gains = {"market": [], "queue_aware": []}
        for seed, run in seeds.items():
            with (out / f"{variant}_s{seed}" / "eval_baselines.csv").open() as fh:
                base = {(r["policy"], int(r["seed"])): float(r["makespan_s"]) for r in csv.DictReader(fh)}
            held = heldout_seeds(seed, 1, 4)
            assert set(base) == {(p, s) for p in gains for s in held}
            for p in gains:
                made = RMFSModel(policy=p, seed=held[0], **overrides).run()["makespan_s"]
                assert base[(p, held[0])] == made  # the same cycle as a run of its own
                gains[p].append((made + run["eval"]["return"][-1]) / made * 100)  # window 1: last eval
        for p, g in gains.items():
            assert float(rows[variant][f"vs_{p}_pct"]) == pytest.approx(np.mean(g), abs=0.01)
    run = out / "dqn_s0"  # the cache is read, not rerun; without it the same cycles are run again
    cache = run / "eval_baselines.csv"
    text = cache.read_text()
    first = run_baselines(run, ("market",))["market"]
    cache.write_text(text.replace(f",{first},", f",{first + 1000},", 1))
    assert run_baselines(run, ("market",))["market"] == first + 1000
    cache.unlink()
    assert run_baselines(run, ("market",))["market"] == first


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["figures", "/no/such/sweep"], ["/no/such/sweep", "no training runs"]),
        (["protocol", "--out", "x", "--seeds", "a,b"], ["--seeds", "a,b"]),
        (["protocol", "--out", "x", "--algos", "ppo"], ["ppo"]),
        (["protocol", "--out", "x", "--episodes", "0"], ["--episodes", "0"]),
        (["protocol", "--out", "x", "--baselines", "market,nosuch"], ["--baselines", "nosuch"]),
    ],
)
def test_bad_input_exits_2_with_one_paragraph(argv, words, capsys, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words) and "Traceback" not in err


def test_a_curve_in_its_band_from_the_first_point_is_reported_as_converged_by_not_at_it() -> None:
    from rmfs_agents.experiments.figures import _md_cell

    x = np.arange(5) * 25.0 + 25.0
    flat = np.full((3, 5), -2.0)
    at, _, _ = convergence_episode(flat, x, window=1)
    assert at == 25.0  # the first evaluation point
    row = {"converged_at": int(at), "at_first_point": at == float(x[0])}
    assert _md_cell(row, "converged_at") == "<= 25"
    assert _md_cell({"converged_at": 50, "at_first_point": False}, "converged_at") == "50"
    assert _md_cell({"converged_at": "", "at_first_point": False}, "converged_at") == "not yet"
