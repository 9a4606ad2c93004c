"""Tests for fast training: actor processes, the held-out greedy evaluation, updates per step, devices."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import torch

from policies.learning.dqn import load_checkpoint
from rmfs_agents.config import build_config
from rmfs_agents.experiments import training as training_module
from rmfs_agents.experiments.training import EVAL_FIELDS, episode_seed, heldout_seeds, train, train_main

torch.set_num_threads(1)

TINY = {"n_robots": 3, "n_tasks": 15, "block_rows": 2, "block_cols": 3, "n_stations": 2}
FAST = {"training.learning_starts": 16, "training.batch_size": 16, "training.target_update": 20}


def tiny_config(**extra):
    return build_config(None, **{**TINY, **FAST, **extra})


def rows_without_wall(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]


def same_weights(a: Path, b: Path) -> bool:
    wa, wb = load_checkpoint(a)["online"], load_checkpoint(b)["online"]
    return wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)


def test_actors_same_seed_and_count_give_identical_runs_and_resume_matches(tmp_path):
    cfg = tiny_config(**{"training.actors": 2})
    one = train(cfg, "improved_dqn", 4, tmp_path / "one", progress=False, checkpoint_every=2)
    two = train(cfg, "improved_dqn", 4, tmp_path / "two", progress=False, checkpoint_every=2)
    assert one["updates"] == two["updates"] > 0
    history = rows_without_wall(tmp_path / "one" / "history.csv")
    assert [int(r["episode"]) for r in history] == list(range(4))
    assert history == rows_without_wall(tmp_path / "two" / "history.csv")
    assert same_weights(tmp_path / "one" / "checkpoint.pt", tmp_path / "two" / "checkpoint.pt")
    # stopped after 2 episodes (the episodes then in flight are in the checkpoint) and resumed
    train(cfg, "improved_dqn", 2, tmp_path / "split", progress=False)
    assert len(load_checkpoint(tmp_path / "split" / "checkpoint.pt")["actor_snapshots"]) == 3
    train(cfg, "improved_dqn", 4, tmp_path / "split", resume=True, progress=False)
    assert same_weights(tmp_path / "one" / "checkpoint.pt", tmp_path / "split" / "checkpoint.pt")
    assert rows_without_wall(tmp_path / "split" / "history.csv") == history


def test_a_run_resumes_with_another_actor_count_deterministically(tmp_path):
    """In process -> 2 actors and 2 actors -> 1: the run continues, the same way every time."""
    import shutil

    serial = tiny_config()
    two, one = tiny_config(**{"training.actors": 2}), tiny_config(**{"training.actors": 1})
    train(serial, "improved_dqn", 2, tmp_path / "base", progress=False)
    histories, checkpoints = [], []
    for copy in ("a", "b"):
        shutil.copytree(tmp_path / "base", tmp_path / copy)
        train(two, "improved_dqn", 4, tmp_path / copy, resume=True, progress=False)  # in process -> 2 actors
        assert len(load_checkpoint(tmp_path / copy / "checkpoint.pt")["actor_snapshots"]) == 3
        train(one, "improved_dqn", 5, tmp_path / copy, resume=True, progress=False)  # 2 actors -> 1
        histories.append(rows_without_wall(tmp_path / copy / "history.csv"))
        checkpoints.append(tmp_path / copy / "checkpoint.pt")
    assert [int(r["episode"]) for r in histories[0]] == list(range(5))
    assert histories[0][:2] == rows_without_wall(tmp_path / "base" / "history.csv")
    assert histories[0] == histories[1]
    assert same_weights(*checkpoints)
    assert int(load_checkpoint(checkpoints[0])["counters"]["updates"]) > int(
        load_checkpoint(tmp_path / "base" / "checkpoint.pt")["counters"]["updates"]
    )


def test_heldout_seeds_never_equal_a_training_episode_seed(monkeypatch):
    seeds = heldout_seeds(0, 5, 6000)
    assert len(set(seeds)) == 5 and not set(seeds) & {episode_seed(0, e) for e in range(6000)}
    assert heldout_seeds(0, 5, 6000) == seeds and heldout_seeds(1, 5, 6000) != seeds
    # a collision (forced here) is skipped: the next candidate takes its place
    monkeypatch.setattr(training_module, "episode_seed", lambda s, e: seeds[0] if e == 3 else -1)
    assert heldout_seeds(0, 5, 6000) == [*seeds[1:], heldout_seeds(0, 6, 0)[5]]


def test_eval_every_writes_eval_csv_and_plot_and_leaves_training_unchanged(tmp_path):
    plain = train(tiny_config(), "dqn", 4, tmp_path / "plain", progress=False)
    cfg = tiny_config(**{"training.eval_every": 2, "training.eval_seeds": 2})
    out = train(cfg, "dqn", 4, tmp_path / "eval", progress=False)
    with open(tmp_path / "eval" / "eval.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        assert tuple(reader.fieldnames) == EVAL_FIELDS
        rows = list(reader)
    assert [int(r["episode"]) for r in rows] == [2, 4]
    for r in rows:
        assert int(r["seeds"]) == 2 and 0 <= int(r["complete"]) <= 2
        assert (
            float(r["return"]) == -float(r["energy_neutral_makespan_s"]) < 0 and float(r["total_revenue"]) > 0
        )
        assert float(r["energy_neutral_makespan_s"]) >= float(r["makespan_s"]) > 0
    assert "eval.png" in {Path(p).name for p in out["plots"]}
    assert plain["eval_csv"] is None and not (tmp_path / "plain" / "eval.csv").exists()
    assert same_weights(tmp_path / "plain" / "checkpoint.pt", tmp_path / "eval" / "checkpoint.pt")
    assert rows_without_wall(tmp_path / "plain" / "history.csv") == rows_without_wall(
        tmp_path / "eval" / "history.csv"
    )


def test_updates_per_step_multiplies_the_gradient_steps(tmp_path):
    one = train(tiny_config(), "dqn", 2, tmp_path / "one", progress=False)
    cfg = tiny_config(**{"training.updates_per_step": 3})
    three = train(cfg, "dqn", 2, tmp_path / "three", progress=False)
    assert three["updates"] > 2 * one["updates"] > 0


def test_cuda_asked_without_a_gpu_is_exit_2_in_one_paragraph(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    args = ["--algo", "dqn", "--episodes", "1", "--device", "cuda", "--out", str(tmp_path / "o")]
    assert train_main(args) == 2
    err = capsys.readouterr().err
    assert "training.device = 'cuda'" in err and "no CUDA GPU" in err and "Traceback" not in err
    assert "\n\n" not in err.strip()  # one paragraph
    assert not (tmp_path / "o").exists()


def test_cli_refuses_a_negative_actor_count(tmp_path, capsys):
    assert train_main(["--algo", "dqn", "--actors", "-1", "--out", str(tmp_path / "o")]) == 2
    assert "training.actors = -1" in capsys.readouterr().err


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
def test_training_on_cuda_matches_the_cpu_schedule(tmp_path):
    out = train(tiny_config(**{"training.device": "cuda"}), "dqn", 2, tmp_path / "gpu", progress=False)
    cpu = train(tiny_config(), "dqn", 2, tmp_path / "cpu", progress=False)
    assert out["updates"] > 0 and abs(out["updates"] - cpu["updates"]) <= cpu["updates"]
    state = load_checkpoint(tmp_path / "gpu" / "checkpoint.pt")
    assert all(t.device.type == "cpu" for t in state["online"].values())  # loads on any machine
