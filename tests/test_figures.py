"""Figures 5-7 and the convergence protocol: ``rmfs protocol`` and ``rmfs figures`` on a tiny sweep."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from policies.learning.dqn import load_checkpoint
from rmfs_agents.cli import main
from rmfs_agents.experiments.figures import (
    EN,
    PLAIN,
    convergence_episode,
    load_sweep,
    plot_protocol,
    run_baselines,
    separation,
)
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
    at, final, band, status = convergence_episode(curves, x, window=1)
    assert final == pytest.approx(-4.0) and band == pytest.approx(np.std([-3.9, -4.1], ddof=1))
    assert at == 50.0 and status == "converged"  # -3.9: from here on every point is within 0.141 of -4.0
    late = np.stack([np.r_[base[:-1], -1.0], np.r_[base[:-1], -1.2]])  # jumps at the very end
    assert convergence_episode(late, x, window=1)[::3] == (None, "not converged")  # in its band there only
    # by episode: the same curve on an irregular schedule (every 5 up to 20, then every 50)
    xs = np.array([5.0, 10, 15, 20, 70, 120, 170])
    ys = np.stack(
        [np.array([-9.0, -7, -5, -4.5, -4.1, -4.0, -3.9]), np.array([-9.0, -7, -5, -4.5, -3.9, -4.0, -4.1])]
    )
    assert convergence_episode(ys, xs, window=1, by_episode=True)[::3] == (70.0, "converged")


def test_protocol_trains_evaluates_draws_and_resumes(tmp_path, capsys) -> None:
    out = tmp_path / "proto"
    argv = ["protocol", "--episodes", "4", "--seeds", "0,1", "--algos", "improved_dqn,dqn",
            "--eval-every", "2", "--window", "2", "--out", str(out), *TINY]  # fmt: skip
    assert main(argv) == 0
    runs = load_sweep(out)
    assert set(runs) == {"improved_dqn", "dqn"} and all(set(s) == {0, 1} for s in runs.values())
    stored = load_checkpoint(out / "dqn_s0" / "policy.pt")["scenario"]["training"]
    assert (stored["eval_every"], stored["eval_early_every"], stored["eval_early_until"]) == (2, 5, 50)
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
        ends = [runs[variant][s]["eval"][EN][-1] for s in (0, 1)]  # the return is minus the energy-neutral
        assert float(row["final_return"]) == pytest.approx(-np.mean(ends), abs=1e-3)
        plain = [runs[variant][s]["eval"][PLAIN][-1] for s in (0, 1)]
        assert float(row["final_plain_return"]) == pytest.approx(-np.mean(plain), abs=1e-3)
        assert all(e >= p for e, p in zip(ends, plain, strict=True))  # payback >= 0
        assert row["convergence"] in ("converged", "not converged", "cannot be told")
    _check_baselines(out, runs, rows)
    first = capsys.readouterr().out
    assert "basis: held-out makespan" in first and "convergence: " in first
    assert "dqn - improved_dqn: " in first  # the pair, with its numbers and verdict
    with (out / "separation.csv").open() as fh:
        pair = next(csv.DictReader(fh))
    diffs = [
        -runs["dqn"][s]["eval"]["return"][-1] + runs["improved_dqn"][s]["eval"]["return"][-1] for s in (0, 1)
    ]
    assert (pair["a"], pair["b"], int(pair["seeds"])) == ("dqn", "improved_dqn", 2)
    assert float(pair["a_minus_b_s"]) == pytest.approx(np.mean(diffs), abs=0.01)
    assert pair["verdict"] in ("told apart", "cannot be told apart")
    assert pair["verdict"] in (out / "convergence.md").read_text()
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
        gains = {(p, col): [] for p in ("market", "queue_aware") for col in (EN, PLAIN)}
        for seed, run in seeds.items():
            with (out / f"{variant}_s{seed}" / "eval_baselines.csv").open() as fh:
                base = {(r["policy"], int(r["seed"])): r for r in csv.DictReader(fh)}
            held = heldout_seeds(seed, 1, 4)
            assert set(base) == {(p, s) for p in ("market", "queue_aware") for s in held}
            for p, col in gains:
                made = RMFSModel(policy=p, seed=held[0], **overrides).run()
                assert made["complete"]
                assert float(base[(p, held[0])][col]) == made[col]  # the same cycle as a run of its own
                gains[(p, col)].append((made[col] - run["eval"][col][-1]) / made[col] * 100)  # window 1
        for (p, col), g in gains.items():
            name = f"vs_{p}_pct" if col == EN else f"vs_{p}_plain_pct"
            assert float(rows[variant][name]) == pytest.approx(np.mean(g), abs=0.01)
    run = out / "dqn_s0"  # the cache is read, not rerun; without it the same cycles are run again
    cache = run / "eval_baselines.csv"
    text = cache.read_text()
    first = run_baselines(run, ("market",))["market"][EN]
    cache.write_text(text.replace(f",{first},", f",{first + 1000},", 1))
    assert run_baselines(run, ("market",))["market"][EN] == first + 1000
    cache.unlink()
    assert run_baselines(run, ("market",))["market"][EN] == first
    cache.write_text(text.replace(f",{first},", ",,", 1))  # an older cache without the column: run again
    assert run_baselines(run, ("market",))["market"][EN] == first


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["figures", "/no/such/sweep"], ["/no/such/sweep", "no training runs"]),
        (["protocol", "--out", "x", "--seeds", "a,b"], ["--seeds", "a,b"]),
        (["protocol", "--out", "x", "--algos", "ppo"], ["ppo"]),
        (["protocol", "--out", "x", "--episodes", "0"], ["--episodes", "0"]),
        (["protocol", "--out", "x", "--baselines", "market,nosuch"], ["--baselines", "nosuch"]),
        (
            ["protocol", "--out", "x", "--eval-early-every", "60"],
            ["eval_early_every = 60", "eval_early_until = 50"],
        ),
    ],
)
def test_bad_input_exits_2_with_one_paragraph(argv, words, capsys, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words) and "Traceback" not in err


def test_a_curve_in_its_band_from_the_first_point_is_not_converged_there_but_cannot_be_told() -> None:
    from rmfs_agents.experiments.figures import _md_cell

    x = np.arange(5) * 25.0 + 25.0
    flat = np.full((3, 5), -2.0)
    conv = convergence_episode(flat, x, window=1)
    assert conv.episode is None and conv.status == "cannot be told"  # never at the first point
    # the seeds end 0.4 apart (band 0.28); their mean wanders by 0.05 only: in its band throughout
    noisy = np.array([[-2.0, -2.1, -1.9, -2.0, -2.2], [-2.1, -2.0, -2.0, -1.95, -1.8]])
    assert convergence_episode(noisy, x, window=1).status == "cannot be told"
    away = np.stack([np.r_[-2.0, -2, -2, -2, -5], np.r_[-2.0, -2, -2, -2, -5.01]])  # jumps off at the end
    assert convergence_episode(away, x, window=1)[::3] == (None, "not converged")
    settles = np.stack([np.r_[-3.0, -2.5, -2, -2, -2], np.r_[-3.0, -2.5, -2.1, -2.1, -2.1]])
    assert convergence_episode(settles, x, window=1)[::3] == (75.0, "converged")
    assert _md_cell({"converged_at": "", "convergence": "cannot be told"}, "converged_at") == "-"
    assert _md_cell({"converged_at": 50, "convergence": "converged"}, "converged_at") == "50"
    assert _md_cell({"converged_at": "", "convergence": "cannot be told"}, "convergence") == "cannot be told"


def test_not_converged_when_the_curve_enters_its_band_at_its_last_point_only() -> None:
    x = np.arange(4.0)
    one_seed = np.array([[-1.0, -2.0, -3.0, -4.0]])  # one seed: the band is the std of its last 2 points
    conv = convergence_episode(one_seed, x, window=1)
    assert conv.band == pytest.approx(np.std([-3.0, -4.0], ddof=1)) and conv[::3] == (None, "not converged")
    two = np.array([[-1.0, -2.0, -3.0, -4.0], [-1.0, -2.0, -3.0, -4.2]])
    conv = convergence_episode(two, x, window=2)  # smoothed over 2 points: -3.5 and -3.6 at the end
    assert conv.final == pytest.approx(-3.55) and conv[::3] == (None, "not converged")


def test_separation_pairs_the_seeds_and_says_when_the_variants_cannot_be_told_apart() -> None:
    from scipy import stats

    finals = {
        "dqn": {0: 1900.0, 1: 1950.0, 2: 1920.0},
        "improved_dqn": {0: 1901.0, 1: 1951.0, 2: 1919.0},  # differences -1, -1, +1
        "per_only": {0: 1950.0, 1: 2001.0, 2: 1969.0},  # 50, 51, 49 slower than dqn
        "lonely": {7: 1900.0},
    }
    rows = {(r["a"], r["b"]): r for r in separation(finals)}
    close = rows[("dqn", "improved_dqn")]
    half = stats.t.ppf(0.975, 2) * np.std([-1, -1, 1], ddof=1) / np.sqrt(3)
    assert close["a_minus_b_s"] == pytest.approx(-1 / 3, abs=0.01) and close["ci95_s"] == pytest.approx(
        half, abs=0.01
    )
    assert close["verdict"] == "cannot be told apart" and close["seeds"] == 3
    far = rows[("dqn", "per_only")]
    assert far["a_minus_b_s"] == pytest.approx(-50.0) and far["verdict"] == "told apart"
    alone = rows[("dqn", "lonely")]
    assert alone["seeds"] == 0 and alone["ci95_s"] == "" and alone["verdict"] == "cannot be told apart"


def test_an_old_sweep_without_the_energy_neutral_column_is_drawn_on_the_plain_makespan(
    tmp_path, capsys
) -> None:
    out = tmp_path / "old"
    argv = ["protocol", "--episodes", "2", "--seeds", "0,1", "--algos", "dqn", "--eval-every", "1",
            "--eval-early-every", "0", "--window", "1", "--out", str(out), "--baselines", "",
            *TINY]  # fmt: skip
    assert main(argv) == 0
    new = plot_protocol(out, tmp_path / "new", window=1, baselines=())
    assert new["basis"] == "held-out"
    for run in out.glob("dqn_s*"):  # as an earlier version wrote them: no energy-neutral columns
        for name, drop in (("eval.csv", (EN, "energy_borrowed_pct")), ("history.csv", (EN,))):
            with (run / name).open(newline="") as fh:
                table = list(csv.DictReader(fh))
            keep = [f for f in table[0] if f not in drop]
            with (run / name).open("w", newline="") as fh:
                w = csv.DictWriter(fh, fieldnames=keep, extrasaction="ignore")
                w.writeheader()
                w.writerows(table)
    capsys.readouterr()
    old = plot_protocol(out, tmp_path / "plain", window=1, baselines=())
    assert old["basis"] == "held-out, plain (no energy-neutral column)"
    runs = load_sweep(out)
    row = old["convergence"][0]
    assert row["final_return"] == pytest.approx(
        -np.mean([runs["dqn"][s]["eval"][PLAIN][-1] for s in (0, 1)]), abs=1e-3
    )
    assert row["final_en_makespan_s"] == ""
    assert "plain (no energy-neutral column)" in (tmp_path / "plain" / "convergence.md").read_text()
    assert new["convergence"][0]["final_return"] < row["final_return"]  # the payback is counted when known


def test_an_incomplete_episode_does_not_turn_a_sweep_plain() -> None:
    from rmfs_agents.experiments.figures import _has

    nan = np.nan
    assert _has({PLAIN: np.array([nan, 400.0]), EN: np.array([nan, 440.0])}, EN)  # episode 0 incomplete
    assert not _has({PLAIN: np.array([390.0, 400.0]), EN: np.array([nan, 440.0])}, EN)  # an old row
    assert not _has({PLAIN: np.array([390.0, 400.0])}, EN)  # a file without the column
