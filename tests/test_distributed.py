"""Backends (rmfs_agents.experiments.backends): Ray gives the local backend's CSVs and weights; resume; clear
errors.

One local Ray with 2 CPUs serves the whole module (starting one costs seconds) and is shut down at the end.
"""

from __future__ import annotations

import csv
import sys

import pytest
import ray  # the 'distributed' extra (scripts/setup.sh installs it)

from rmfs_agents.cli import main
from rmfs_agents.experiments.backends import LocalBackend, RayBackend, check_address
from rmfs_agents.experiments.compare import PARTIAL_NAME, RUN_COLUMNS, run_compare
from rmfs_agents.experiments.sweep import finished_run, sweep
from rmfs_agents.overrides import UsageError

SMALL = {"n_robots": 3, "block_rows": 2, "block_cols": 3, "n_stations": 2}
GRID = (["greedy", "market"], [8])
TINY_TRAINING = {**SMALL, "n_tasks": 8, "training.learning_starts": 8, "training.batch_size": 8}


@pytest.fixture(scope="module")
def ray_cluster():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield
    ray.shutdown()


def _rows(path, drop=("wall_s",)):
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(f)]


def test_ray_map_keeps_job_order(ray_cluster):
    def slow_first(x):  # a nested function: Ray ships it by value
        import time

        time.sleep(1.0 if x == 0 else 0.05)
        return 10 * x

    seen = []
    backend = RayBackend()
    out = backend.map(slow_first, [0, 1, 2], on_result=lambda i, r: seen.append(i))
    assert out == [0, 10, 20]
    assert sorted(seen) == [0, 1, 2] and seen[-1] == 0  # job 0 finished last, its result is still first
    backend.close()
    assert ray.is_initialized()  # a backend never shuts down a Ray it did not start
    assert LocalBackend().map(abs, [-2, 3, -1]) == [2, 3, 1]


def test_ray_workers_freeze_their_collector_before_their_first_model(ray_cluster):
    def freezes(seed):  # a nested function: Ray ships it by value
        import gc

        from rmfs_agents.model import RMFSModel

        RMFSModel(policy="greedy", seed=seed, n_tasks=3, **SMALL).close()
        return gc.get_freeze_count() > 0

    assert RayBackend().map(freezes, [0, 1]) == [True, True]


def test_compare_on_ray_equals_local_and_resumes(ray_cluster, tmp_path):
    local = run_compare(*GRID, range(2), tmp_path / "local", base_overrides=SMALL, progress=False)
    assert local["ran"] == [(p, 8, s) for p in GRID[0] for s in (0, 1)] and local["kept"] == []
    # Ray, interrupted: seed 0 only, then the full grid with resume: only seed 1 runs
    part = run_compare(*GRID, [0], tmp_path / "ray", base_overrides=SMALL, progress=False, backend="ray")
    full = run_compare(
        *GRID, range(2), tmp_path / "ray", base_overrides=SMALL, progress=False, backend="ray", resume=True
    )
    assert full["ran"] == [("greedy", 8, 1), ("market", 8, 1)]
    assert full["kept"] == [("greedy", 8, 0), ("market", 8, 0)]
    kept_wall = {(r["policy"], r["seed"]): r["wall_s"] for r in full["runs"] if r["seed"] == 0}
    assert kept_wall == {(r["policy"], r["seed"]): r["wall_s"] for r in part["runs"]}  # not run again

    strip = [{k: v for k, v in r.items() if k != "wall_s"} for r in local["runs"]]
    assert [{k: v for k, v in r.items() if k != "wall_s"} for r in full["runs"]] == strip
    assert list(_rows(tmp_path / "ray" / "runs.csv", ())[0]) == RUN_COLUMNS
    assert _rows(tmp_path / "ray" / "runs.csv") == _rows(tmp_path / "local" / "runs.csv")
    for name in ("summary.csv", "summary.md"):
        assert (tmp_path / "ray" / name).read_bytes() == (tmp_path / "local" / name).read_bytes()
    assert not (tmp_path / "ray" / PARTIAL_NAME).exists()
    again = run_compare(
        *GRID, range(2), tmp_path / "ray", base_overrides=SMALL, progress=False, backend="ray", resume=True
    )
    assert again["ran"] == [] and again["runs"] == full["runs"]  # all finished: nothing runs

    # a comparison killed midway: two complete rows in the partial file, one cut off; a row of another
    # config (its hash changed) in runs.csv. Only the complete rows of the same config are kept.
    killed = tmp_path / "killed"
    killed.mkdir()
    lines = (tmp_path / "local" / "runs.csv").read_text().splitlines(keepends=True)
    (killed / PARTIAL_NAME).write_text(lines[0] + lines[1] + lines[3] + lines[2][:40])
    other = lines[4].rstrip("\n").rsplit(",", 1)[0] + ",0123456789abcdef\n"
    (killed / "runs.csv").write_text(lines[0] + other)
    res = run_compare(*GRID, range(2), killed, base_overrides=SMALL, progress=False, resume=True)
    assert res["kept"] == [("greedy", 8, 0), ("market", 8, 0)]
    assert res["ran"] == [("greedy", 8, 1), ("market", 8, 1)]
    assert _rows(killed / "runs.csv") == _rows(tmp_path / "local" / "runs.csv")
    assert res["runs"][0]["wall_s"] == local["runs"][0]["wall_s"]  # read back exactly, not re-run
    assert (killed / "summary.csv").read_bytes() == (tmp_path / "local" / "summary.csv").read_bytes()


def test_sweep_on_ray_equals_local_and_skips_finished(ray_cluster, tmp_path):
    import torch

    from policies.learning.checkpoint import load_checkpoint

    args = (["improved_dqn"], [0], 2)
    local = sweep(*args, tmp_path / "local", TINY_TRAINING)
    on_ray = sweep(*args, tmp_path / "ray", TINY_TRAINING, backend=RayBackend())
    assert [r["skipped"] for r in local + on_ray] == [False, False]
    a, b = tmp_path / "local" / "improved_dqn_s0", tmp_path / "ray" / "improved_dqn_s0"
    hist = _rows(a / "history.csv")
    assert len(hist) == 2 and int(hist[-1]["updates"]) > 0  # it really trained
    assert _rows(a / "history.csv") == _rows(b / "history.csv")
    wa, wb = load_checkpoint(a / "policy.pt"), load_checkpoint(b / "policy.pt")
    for net in ("online", "target"):
        assert wa[net].keys() == wb[net].keys()
        assert all(torch.equal(wa[net][k], wb[net][k]) for k in wa[net])
    assert finished_run(b, 2) and not finished_run(b, 3)

    stamp = (b / "history.csv").stat().st_mtime_ns
    again = sweep(*args, tmp_path / "ray", TINY_TRAINING, backend=RayBackend())
    assert again[0]["skipped"] and (b / "history.csv").stat().st_mtime_ns == stamp

    # one episode more: the Ray worker resumes from the shipped checkpoint, as a 3-episode run from scratch
    longer = sweep(["improved_dqn"], [0], 3, tmp_path / "ray", TINY_TRAINING, backend=RayBackend())
    fresh = sweep(["improved_dqn"], [0], 3, tmp_path / "local3", TINY_TRAINING)
    assert not longer[0]["skipped"] and not fresh[0]["skipped"]
    c = tmp_path / "local3" / "improved_dqn_s0"
    assert len(_rows(b / "history.csv")) == 3 and _rows(b / "history.csv") == _rows(c / "history.csv")
    wb, wc = load_checkpoint(b / "policy.pt"), load_checkpoint(c / "policy.pt")
    assert all(torch.equal(wb["online"][k], wc["online"][k]) for k in wc["online"])
    with pytest.raises(UsageError, match="nope"):
        sweep(["nope"], [0], 2, tmp_path / "x")


def test_bad_address_and_missing_ray(ray_cluster, tmp_path, capsys, monkeypatch):
    with pytest.raises(UsageError, match="no Ray head node answers"):
        check_address("127.0.0.1:1")
    base = ["compare", "--policies", "greedy", "--tasks", "8", "--seeds", "1", "--out", str(tmp_path / "o")]
    for address, words in (("127.0.0.1:1", "no Ray head node answers"), ("nonsense", "HOST:PORT")):
        assert main([*base, "--backend", "ray", "--address", address]) == 2
        err = capsys.readouterr().err
        assert address in err and words in err and "Traceback" not in err and err.count("\n") == 1
    assert main([*base, "--address", "127.0.0.1:6379"]) == 2  # an address needs --backend ray
    assert "needs --backend ray" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # refused before any run

    monkeypatch.setitem(sys.modules, "ray", None)  # as if the extra were not installed
    with pytest.raises(UsageError, match=r"pip install -e '\.\[distributed\]'"):
        RayBackend()
    sweep_args = ["train-sweep", "--episodes", "1", "--out", str(tmp_path / "s"), "--backend", "ray"]
    assert main(sweep_args) == 2
    assert "pip install -e '.[distributed]'" in capsys.readouterr().err
