"""Reproducible shipping: a shipped checkpoint's recipe, retrained for a prefix, gives the same history.

The shipped checkpoints store their recipe (algorithm, scenario and training config, seed) and ship with
their logs (``<name>.history.csv``, ``<name>.eval.csv``). The prefix of the shipped improved DQN's recipe is
trained here on today's code (the ``reference`` fixture); a second run must reproduce it bit for bit while
another seed must not, and every shipped checkpoint's history must equal its retrained prefix.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from policies.learning.dqn import PRETRAINED_DIR, load_checkpoint
from rmfs_agents.experiments.reproduce import (
    LOGS_NOT_SHIPPED,
    compare_logs,
    main,
    recipe,
    retrain_prefix,
    shipped_logs,
)
from rmfs_agents.experiments.run_folder import CSV_FIELDS

torch.set_num_threads(1)

#: Episodes of the retrained prefix (with the recipe's 50 warm-start episodes: demonstrations, while the
#: learner takes about 165 gradient steps per episode).
PREFIX = 20
SHIPPED = PRETRAINED_DIR / "improved_dqn_wc300.pt"
ROOT = Path(__file__).resolve().parent.parent
_PREFIXES: dict[Path, Path] = {}


def _prefix(checkpoint: Path, factory) -> Path:
    """The retrained prefix of ``checkpoint``'s recipe, trained once per test session."""
    if checkpoint not in _PREFIXES:
        _PREFIXES[checkpoint] = retrain_prefix(checkpoint, PREFIX, factory.mktemp("prefix") / checkpoint.stem)
    return _PREFIXES[checkpoint]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The shipped improved DQN's recipe, its first PREFIX episodes on today's code (history.csv)."""
    return _prefix(SHIPPED, tmp_path_factory) / "history.csv"


def test_the_recipe_is_read_from_the_checkpoint() -> None:
    config, algo, episodes = recipe(SHIPPED)
    stored = load_checkpoint(SHIPPED)
    assert algo == stored["algo"] == "improved_dqn" and episodes == 300 and config.seed == 0
    for section in ("fleet", "reward", "training"):  # every stored setting is the recipe's
        assert stored["scenario"][section].items() <= config.to_dict()[section].items(), section
    assert config.training.warm_start_episodes == 50 and config.training.work_conserving


def test_a_retrained_prefix_reproduces_the_history_bit_for_bit_and_another_seed_does_not(
    reference, tmp_path
) -> None:
    with reference.open() as fh:
        lines = fh.read().splitlines()
    assert lines[0].split(",") == list(CSV_FIELDS) and len(lines) == PREFIX + 1
    updates = [int(line.split(",")[CSV_FIELDS.index("updates")]) for line in lines[1:]]
    assert updates[0] > 0 and all(b > a for a, b in zip(updates, updates[1:], strict=False))  # it learns
    # a second run, in a fresh interpreter, through the command: the reference shipped next to a copy
    shutil.copy(SHIPPED, tmp_path / "x.pt")
    shutil.copy(reference, tmp_path / "x.history.csv")
    args = ["-m", "rmfs_agents.experiments.reproduce", str(tmp_path / "x.pt"), "--episodes", str(PREFIX)]
    again = subprocess.run(
        [sys.executable, *args, "--out", str(tmp_path / "again")], cwd=ROOT, capture_output=True, text=True
    )
    assert again.returncode == 0, again.stdout + again.stderr
    assert f"first {PREFIX} episodes: identical" in again.stdout
    assert compare_logs(reference, tmp_path / "again" / "history.csv", PREFIX) == []
    other = retrain_prefix(SHIPPED, 2, tmp_path / "seed1", seed=1)
    diffs = compare_logs(reference, other / "history.csv", 2)
    assert any(d.startswith("episode 0: makespan_s ") for d in diffs), diffs
    assert any(d.startswith("episode 0: mean_loss ") for d in diffs), diffs


def test_every_shipped_checkpoint_ships_its_logs_and_they_match_a_retrained_prefix(tmp_path_factory) -> None:
    shipped = sorted(PRETRAINED_DIR.glob("*.pt"))
    assert shipped and {p.name for p in shipped} >= LOGS_NOT_SHIPPED
    for checkpoint in shipped:
        logs = shipped_logs(checkpoint)
        if checkpoint.name in LOGS_NOT_SHIPPED:  # trained before these logs were kept; retrain to ship them
            assert logs == {"history": None, "eval": None}, f"{checkpoint.name} ships logs: leave the set"
            continue
        assert logs["history"] is not None, f"{checkpoint.name} ships without {checkpoint.stem}.history.csv"
        prefix = _prefix(checkpoint, tmp_path_factory)
        assert compare_logs(logs["history"], prefix / "history.csv", PREFIX) == []
        if logs["eval"] is not None and (prefix / "eval.csv").is_file():
            assert compare_logs(logs["eval"], prefix / "eval.csv", PREFIX) == []


def test_the_command_compares_with_the_history_next_to_the_checkpoint(reference, tmp_path, capsys) -> None:
    data = tmp_path / "data"
    data.mkdir()
    shutil.copy(SHIPPED, data / "x.pt")
    assert main([str(data / "x.pt"), "--episodes", "2"]) == 2  # nothing to compare with
    assert "x.history.csv" in capsys.readouterr().err
    text = reference.read_text().splitlines()
    (data / "x.history.csv").write_text("\n".join(text[:3]) + "\n")  # the reference's first 2 episodes
    assert main([str(data / "x.pt"), "--episodes", "2"]) == 0
    assert "first 2 episodes: identical" in capsys.readouterr().out
    loss = CSV_FIELDS.index("mean_loss")
    row = text[2].split(",")
    row[loss] = f"{float(row[loss]) * 2:.8f}"
    (data / "x.history.csv").write_text("\n".join([text[0], text[1], ",".join(row)]) + "\n")
    assert main([str(data / "x.pt"), "--episodes", "2"]) == 1
    out = capsys.readouterr().out
    assert f"episode 1: mean_loss {row[loss]} != " in out and "DIFFERENT" in out


def test_compare_logs_names_rows_columns_and_values_but_not_the_wall_time(tmp_path) -> None:
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    a.write_text("episode,mean_loss,makespan_s,wall_s\n0,0.1,100,1.0\n1,0.2,110,1.0\n2,0.3,120,1.0\n")
    b.write_text("episode,mean_loss,makespan_s,wall_s,extra\n0,0.1,100,9.0,x\n1,0.25,110,9.0,x\n")
    assert compare_logs(a, b, 1) == ["column extra: only in b.csv"]  # episode 0 alike but for wall_s
    assert compare_logs(a, b, 3) == [
        "column extra: only in b.csv",
        "episode 1: mean_loss 0.2 != 0.25",
        "episode 2: a row only in a.csv",
    ]
