"""Tests for the training loop: CSV, plots, checkpoints, resume determinism, incompatibility, use in the
model.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.optimize import linear_sum_assignment

from policies.learning.dqn import PRETRAINED_DIR, load_checkpoint, save_atomic
from rmfs_agents.config import build_config
from rmfs_agents.experiments.training import CSV_FIELDS, train, train_main
from rmfs_agents.model import RMFSModel

torch.set_num_threads(1)

TINY = {"n_robots": 3, "n_tasks": 15, "block_rows": 2, "block_cols": 3, "n_stations": 2}
FAST = {"training.learning_starts": 16, "training.batch_size": 16, "training.target_update": 20}
ROOT = Path(__file__).resolve().parent.parent


def tiny_config(**extra):
    return build_config(None, **{**TINY, **FAST, **extra})


def weights(path: Path) -> dict:
    return load_checkpoint(path)["online"]


def same_weights(a: Path, b: Path) -> bool:
    wa, wb = weights(a), weights(b)
    return wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)


def test_train_writes_csv_plots_and_checkpoints(tmp_path):
    out = train(tiny_config(), "dqn", 4, tmp_path, progress=False, checkpoint_every=2)
    lines = (tmp_path / "history.csv").read_text().splitlines()
    assert lines[0].split(",") == list(CSV_FIELDS) and len(lines) == 5
    assert "greedy_prob" in CSV_FIELDS
    greedy = [float(row.split(",")[CSV_FIELDS.index("greedy_prob")]) for row in lines[1:]]
    assert 0.7 < greedy[0] <= greedy[-1] <= 0.9995  # rises from training.greedy_prob_start
    assert {Path(p).name for p in out["plots"]} == {"loss.png", "revenue.png"}
    full, slim = load_checkpoint(tmp_path / "checkpoint.pt"), load_checkpoint(tmp_path / "policy.pt")
    assert full["episode"] == 4 and {"replay", "optimizer", "rng_states"} <= full.keys()
    assert "replay" not in slim and slim["scenario"]["fleet"]["n_robots"] == 3
    assert out["updates"] > 0 and not list(tmp_path.glob("*.tmp"))


def test_resume_after_stop_matches_straight_run(tmp_path):
    cfg = tiny_config()
    train(cfg, "improved_dqn", 6, tmp_path / "straight", progress=False, checkpoint_every=3)
    train(cfg, "improved_dqn", 3, tmp_path / "split", progress=False)
    out = train(cfg, "improved_dqn", 6, tmp_path / "split", resume=True, progress=False)
    assert out["resumed_from"] == 3
    assert same_weights(tmp_path / "straight" / "checkpoint.pt", tmp_path / "split" / "checkpoint.pt")
    assert (tmp_path / "split" / "history.csv").read_text().count("\n") == 7


def test_resume_after_sigkill_matches_straight_run(tmp_path):
    args = ["--algo", "improved_dqn", "--episodes", "30", "--checkpoint-every", "1", "--no-progress"]
    for k, v in {**TINY, **FAST}.items():
        args += ["--set", f"{k}={v}"]
    killed = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "rmfs_agents.experiments.training", *args, "--out", str(killed)],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.time() + 60
        while not (killed / "checkpoint.pt").exists() and time.time() < deadline and proc.poll() is None:
            time.sleep(0.05)
        time.sleep(0.3)  # let it run on past the checkpoint, then kill it mid-episode
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert load_checkpoint(killed / "checkpoint.pt")["episode"] >= 1
    assert train_main([*args, "--out", str(killed), "--resume"]) == 0
    assert train_main([*args, "--out", str(tmp_path / "straight")]) == 0
    assert same_weights(killed / "checkpoint.pt", tmp_path / "straight" / "checkpoint.pt")
    rows = (killed / "history.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in rows] == list(range(30))


def test_incompatible_resume_names_the_mismatch(tmp_path):
    train(tiny_config(), "dqn", 1, tmp_path, progress=False)
    with pytest.raises(ValueError, match="exists; pass resume"):
        train(tiny_config(), "dqn", 2, tmp_path, progress=False)
    with pytest.raises(ValueError, match=r"fleet\.n_robots: checkpoint 3 != now 4"):
        train(tiny_config(n_robots=4), "dqn", 2, tmp_path, resume=True, progress=False)
    with pytest.raises(ValueError, match="--algo 'dqn', not 'improved_dqn'"):
        train(tiny_config(), "improved_dqn", 2, tmp_path, resume=True, progress=False)
    with pytest.raises(ValueError, match=r"reward\.alpha=1\.0, but this scenario has reward\.alpha=2\.0"):
        RMFSModel(policy="dqn", checkpoint=tmp_path / "policy.pt", alpha=2.0, **TINY)


def test_checkpoint_runs_as_policy_in_the_model(tmp_path):
    train(tiny_config(), "improved_dqn", 3, tmp_path, progress=False)
    model = RMFSModel(policy="improved_dqn", checkpoint=tmp_path / "policy.pt", seed=7, **TINY)
    assert not model.policy.learning
    summary = model.run()
    assert summary["complete"] and summary["invariant_violations"] == 0 and summary["conflicts"] == 0
    record = model.decisions[-1]
    assert {"q_accept", "q_refuse", "advantage", "assignment"} <= record.decision.info.keys()
    model.close()


@pytest.mark.parametrize(
    ("algo", "file"), [("improved_dqn", "improved_dqn_wc300.pt"), ("dqn", "dqn_wc600.pt")]
)
def test_shipped_pretrained_checkpoint_loads_by_default(algo, file):
    assert (PRETRAINED_DIR / file).is_file(), f"the package must ship {file}"
    model = RMFSModel(policy=algo, seed=1, **TINY)
    assert model.policy.checkpoint_path.endswith(file)
    summary = model.run()
    assert summary["complete"] and summary["invariant_violations"] == 0
    # the shipped learners are work-conserving (rmfs_agents/data/README.md): none refuses a task it can get
    assert model.policy.training.work_conserving
    records = list(model.decisions)
    assert records
    for record in records:
        feasible = record.context.feasible
        if algo == "dqn":  # every robot with a feasible task accepts one
            assert {i for i, _ in record.decision.accepts} == set(np.flatnonzero(feasible.any(axis=1)))
        else:  # a largest matching of the feasible pairs
            r, c = linear_sum_assignment(feasible.astype(float), maximize=True)
            assert len(record.decision.accepts) == int(feasible[r, c].sum())
    model.close()


def test_checkpoint_with_old_epsilon_keys_loads_under_the_new_names(tmp_path):
    """Checkpoints written before the rename (``epsilon_*``) load under the new names, values kept."""
    train(tiny_config(), "dqn", 1, tmp_path, progress=False)
    state = load_checkpoint(tmp_path / "policy.pt")
    renames = {f"greedy_prob_{s}": f"epsilon_{s}" for s in ("start", "end", "increment")}
    values = [state["training"][k] for k in renames]
    for part in (state["training"], state["scenario"]["training"]):
        for new, old in renames.items():
            part[old] = part.pop(new)
    save_atomic(state, tmp_path / "old.pt")
    assert b"epsilon_start" in (tmp_path / "old.pt").read_bytes()  # the file as written, not migrated
    migrated = load_checkpoint(tmp_path / "old.pt")
    for training in (migrated["training"], migrated["scenario"]["training"]):
        assert not {k for k in training if k.startswith("epsilon")}
        assert [training[k] for k in renames] == values == [0.7, 0.9995, 1e-5]
    policy = RMFSModel(policy="dqn", checkpoint=tmp_path / "old.pt", seed=1, **TINY).policy
    assert policy.training.greedy_prob_start == 0.7


def test_resume_of_a_run_saved_with_the_old_epsilon_names(tmp_path):
    train(tiny_config(), "dqn", 1, tmp_path, progress=False)
    state = load_checkpoint(tmp_path / "checkpoint.pt")
    renames = {"greedy_prob_start": "epsilon_start", "greedy_prob_end": "epsilon_end"}
    renames["greedy_prob_increment"] = "epsilon_increment"

    def old_names(training: dict) -> dict:
        return {renames.get(k, k): v for k, v in training.items()}

    state["training"] = old_names(state["training"])
    state["scenario"]["training"] = old_names(state["scenario"]["training"])
    save_atomic(state, tmp_path / "checkpoint.pt")  # as an earlier version wrote it
    csv_path = tmp_path / "history.csv"
    csv_path.write_text(csv_path.read_text().replace("greedy_prob", "epsilon", 1))
    out = train(tiny_config(), "dqn", 2, tmp_path, resume=True, progress=False)
    assert out["resumed_from"] == 1
    lines = csv_path.read_text().splitlines()
    assert lines[0].split(",") == list(CSV_FIELDS) and len(lines) == 3


def test_cli_refuses_an_old_epsilon_key_naming_the_new_one(tmp_path, capsys):
    args = ["--algo", "dqn", "--episodes", "1", "--set", "training.epsilon_end=0.9", "--out", str(tmp_path)]
    assert train_main(args) == 2
    err = capsys.readouterr().err
    assert "training.epsilon_end = 0.9: unknown key (did you mean 'training.greedy_prob_end'?)" in err
    assert not (tmp_path / "history.csv").exists()


def test_cli_reports_bad_settings(tmp_path, capsys):
    assert (
        train_main(["--algo", "dqn", "--episodes", "1", "--set", "training.gamma=7", "--out", str(tmp_path)])
        == 2
    )
    assert "training.gamma" in capsys.readouterr().err


def _csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_early_evaluations_then_every_eval_every_on_the_energy_neutral_makespan(tmp_path):
    cfg = tiny_config(
        **{
            "training.eval_every": 4,
            "training.eval_early_every": 1,
            "training.eval_early_until": 2,
            "training.eval_seeds": 1,
        }
    )
    train(cfg, "dqn", 4, tmp_path, progress=False)
    rows = _csv(tmp_path / "eval.csv")
    assert [int(r["episode"]) for r in rows] == [1, 2, 4]  # every episode up to 2, then every 4
    for r in rows:
        neutral, plain = float(r["energy_neutral_makespan_s"]), float(r["makespan_s"])
        assert float(r["return"]) == -neutral and neutral >= plain > 0  # the payback is never negative
        assert float(r["energy_borrowed_pct"]) == pytest.approx(
            (neutral - plain) * _payback_rate(cfg), abs=1e-4
        )
    for r in _csv(tmp_path / "history.csv"):  # every training episode too, the plain makespan beside it
        assert float(r["energy_neutral_makespan_s"]) >= float(r["makespan_s"]) > 0


def _payback_rate(cfg) -> float:
    """Battery %-points the chargers give back per second (the energy-neutral makespan's rate)."""
    model = RMFSModel(cfg, policy="greedy", seed=0)
    rate = cfg.energy.charge_pct_per_s * len(model.chargers)
    model.close()
    return rate


@pytest.mark.parametrize(
    ("sets", "words"),
    [
        ({"training.eval_early_every": 5}, ["eval_early_every = 5", "eval_early_until = 0"]),
        ({"training.eval_early_until": 50}, ["eval_early_every = 0", "eval_early_until = 50"]),
        (
            {"training.eval_early_every": 60, "training.eval_early_until": 50},
            ["eval_early_every = 60", "more than eval_early_until = 50"],
        ),
        ({"training.eval_early_every": -1, "training.eval_early_until": 5}, ["eval_early_every", "-1"]),
    ],
)
def test_a_bad_evaluation_schedule_is_refused_naming_the_fields(sets, words):
    with pytest.raises(ValueError) as err:
        tiny_config(**sets)
    assert all(w in str(err.value) for w in words)


def test_a_run_folder_of_an_earlier_version_resumes_and_is_rewritten_with_the_new_columns(tmp_path):
    from rmfs_agents.experiments.run_folder import ADDED_COLUMNS, EVAL_FIELDS

    cfg = tiny_config(**{"training.eval_every": 1, "training.eval_seeds": 1})
    train(cfg, "dqn", 2, tmp_path / "straight", progress=False)
    train(cfg, "dqn", 1, tmp_path / "old", progress=False)
    for name in ("history.csv", "eval.csv"):  # as an earlier version wrote them: no energy-neutral column
        rows = _csv(tmp_path / "old" / name)
        keep = [f for f in rows[0] if f not in ADDED_COLUMNS]
        with open(tmp_path / "old" / name, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=keep, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(rows)
    out = train(cfg, "dqn", 2, tmp_path / "old", resume=True, progress=False)
    assert out["resumed_from"] == 1
    hist, evals = _csv(tmp_path / "old" / "history.csv"), _csv(tmp_path / "old" / "eval.csv")
    assert list(hist[0]) == list(CSV_FIELDS) and list(evals[0]) == list(EVAL_FIELDS)
    assert hist[0]["energy_neutral_makespan_s"] == "" and float(hist[1]["energy_neutral_makespan_s"]) > 0
    assert evals[0]["energy_neutral_makespan_s"] == "" and float(evals[1]["energy_neutral_makespan_s"]) > 0
    straight = _csv(tmp_path / "straight" / "history.csv")
    assert hist[1]["mean_loss"] == straight[1]["mean_loss"]  # the same run, only the old cells are empty
