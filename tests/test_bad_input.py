"""Checkpoint checksums, the output-folder lock, memory of finished models, matplotlib's backend.

The corpus of malformed inputs (each refused cleanly, before any work, nothing written touched) lives in
``tests/test_bad_input_cli.py`` (options, ``--set``, bounds, ``train``, ``compare``, plugin failures),
``tests/test_bad_input_files.py`` (scenario files, checkpoints, output paths) and
``tests/test_bad_input_python.py`` (the Python API); their shared helpers in ``test_bad_input_common.py``.
"""

from __future__ import annotations

import gc
import json
import os
import weakref
from pathlib import Path

import numpy as np
import pytest
from test_bad_input_common import TINY, TRAIN
from test_bad_input_common import make_checkpoint as _make_checkpoint
from test_bad_input_common import make_run as _make_run

from policies.learning.checkpoint import MAGIC, CheckpointError, load_checkpoint, upgrade_legacy


# ------------------------------------------------------------------------------------------ checksums
def test_every_flipped_bit_is_refused(assets, tmp_path) -> None:
    data = (assets / "run" / "policy.pt").read_bytes()
    assert data.startswith(MAGIC)
    positions = sorted({*range(0, 200, 7), *np.linspace(200, len(data) - 1, 25).astype(int).tolist()})
    for at in positions:
        for bit in (0x01, 0x80):
            b = bytearray(data)
            b[at] ^= bit
            (tmp_path / "f.pt").write_bytes(bytes(b))
            with pytest.raises(CheckpointError):
                load_checkpoint(tmp_path / "f.pt")


def test_legacy_files_are_refused_until_upgraded_and_shipped_files_carry_a_checksum(assets, tmp_path) -> None:
    from policies.learning.dqn import PRETRAINED_DIR

    for name in ("dqn_wc600.pt", "improved_dqn_wc300.pt"):
        assert (PRETRAINED_DIR / name).read_bytes().startswith(MAGIC)
        assert load_checkpoint(PRETRAINED_DIR / name)["format_version"] == 2
    _make_checkpoint("legacy", tmp_path / "old.pt", assets)
    with pytest.raises(CheckpointError, match="no checksum"):
        load_checkpoint(tmp_path / "old.pt")
    upgrade_legacy(tmp_path / "old.pt", tmp_path / "new.pt")
    assert (tmp_path / "new.pt").read_bytes().startswith(MAGIC)
    assert load_checkpoint(tmp_path / "new.pt")["format_version"] == 2


# ------------------------------------------------------------------------------------------ lock
def test_stale_lock_of_a_dead_process_is_taken_over_and_released(assets, tmp_path) -> None:
    from rmfs_agents.experiments.training import LOCK_NAME, train_main

    run = tmp_path / "run"
    _make_run("ok", run, assets)
    (run / LOCK_NAME).write_text(json.dumps({"pid": 99_999_999, "host": os.uname().nodename}))
    assert train_main([*TRAIN[1:], "--episodes", "2", "--out", str(run), "--resume"]) == 0
    assert not (run / LOCK_NAME).exists()
    assert load_checkpoint(run / "checkpoint.pt")["episode"] == 2


# ------------------------------------------------------------------------------------------ memory
def test_finished_models_are_freed_without_close() -> None:
    import tracemalloc

    from mesa import batch_run

    from rmfs_agents.model import RMFSModel

    model = RMFSModel(policy="greedy", seed=0, **TINY)
    summary = model.run()
    assert model.summary()["completed_tasks"] == summary["completed_tasks"]  # still inspectable
    assert len(model.datacollector.get_model_vars_dataframe()) > 0 and model.decisions
    ref = weakref.ref(model)
    del model
    gc.collect()
    assert ref() is None, "a finished model is kept alive"

    RMFSModel(policy="greedy", seed=99, **TINY).run()  # warm caches
    gc.collect()
    tracemalloc.start()
    try:
        gc.collect()
        before = tracemalloc.get_traced_memory()[0]
        for seed in range(30):
            RMFSModel(policy="greedy", seed=seed, **TINY).run()
        gc.collect()
        growth = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert growth < 2_000_000, f"30 finished models kept {growth / 1e6:.1f} MB"

    gc.collect()
    alive_before = {id(o) for o in gc.get_objects() if type(o) is RMFSModel}  # other tests' unfinished models
    rows = batch_run(
        RMFSModel,
        parameters={"policy": "greedy", "seed": list(range(4)), **TINY},
        iterations=1,
        max_steps=50_000,
        number_processes=1,
        data_collection_period=-1,
        display_progress=False,
    )
    assert len(rows) == 4 and all(r["complete"] and r["makespan_s"] > 0 for r in rows)
    gc.collect()
    assert not [o for o in gc.get_objects() if type(o) is RMFSModel and id(o) not in alive_before]


# ----------------------------------------------------------------------------------------- matplotlib backend
def test_plots_leave_the_matplotlib_backend_alone(assets, tmp_path) -> None:
    import matplotlib

    from rmfs_agents.experiments.compare import plot_figure8
    from rmfs_agents.experiments.training import plot_history

    old = matplotlib.get_backend()
    matplotlib.use("svg")  # a notebook's backend stands in: any non-Agg one
    try:
        paths = plot_history(assets / "run" / "history.csv", tmp_path, "dqn")
        row = {
            "policy": "greedy",
            "n_tasks": 5,
            "makespan_mean": 10.0,
            "makespan_ci95": 1.0,
            "bound_mean": 8.0,
        }
        fig8 = plot_figure8([row, {**row, "n_tasks": 10, "makespan_mean": 20.0}], tmp_path / "f8.png")
        assert matplotlib.get_backend() == "svg"
        for p in [*paths, fig8]:
            assert Path(p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    finally:
        matplotlib.use(old)
