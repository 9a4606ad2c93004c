"""Interrupting ``rmfs train --actors N``.

Ctrl-C: one paragraph saying how to resume, no traceback, exit 130. ``kill -9``: the actor processes die
with their parent, and a folder killed before its first checkpoint can be trained again (plain or
``--resume``), while a finished run's results without a checkpoint stay refused.
"""

from __future__ import annotations

import contextlib
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TINY = ["n_robots=3", "n_tasks=15", "block_rows=2", "block_cols=3", "n_stations=2", "training.batch_size=16"]


def test_ctrl_c_stops_an_actor_training_cleanly(tmp_path) -> None:
    out = tmp_path / "run"
    sets = [a for kv in TINY for a in ("--set", kv)]
    argv = [
        *(sys.executable, "-m", "rmfs_agents.cli", "train", "--algo", "dqn", "--episodes", "500"),
        *("--actors", "1", "--checkpoint-every", "1", "--no-progress", "--out", str(out), *sets),
    ]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240
    while not (out / "checkpoint.pt").exists():  # interrupt once it is really training
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no checkpoint written in time"
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert "--resume" in err
    assert (out / "checkpoint.pt").exists()


def _children(pid: int) -> set[int]:
    """The PIDs of the child processes of ``pid`` (Linux ``/proc``)."""
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        with contextlib.suppress(OSError):
            out |= {int(c) for c in (task / "children").read_text().split()}
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"  # a zombie is dead, only not yet reaped


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc; PR_SET_PDEATHSIG is Linux's")
def test_kill_9_of_an_actor_training_ends_its_actors_and_the_folder_can_be_trained_again(tmp_path) -> None:
    """kill -9 before the first checkpoint: the actors die too; a rerun and --resume start it again."""
    out = tmp_path / "run"
    sets = [a for kv in TINY for a in ("--set", kv)]
    head = [sys.executable, "-m", "rmfs_agents.cli", "train", "--algo", "dqn", "--no-progress", *sets]
    argv = [*head, "--episodes", "500", "--actors", "2", "--checkpoint-every", "1000", "--out", str(out)]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240
    history = out / "history.csv"
    while not (history.exists() and len(history.read_text().splitlines()) >= 2):  # an episode is done
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no episode finished in time"
        time.sleep(0.2)
    actors = _children(proc.pid)
    assert len(actors) >= 2, actors
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    deadline = time.monotonic() + 20
    while any(_alive(a) for a in actors):
        left = sorted(a for a in actors if _alive(a))
        assert time.monotonic() < deadline, f"actors {left} outlived their parent"
        time.sleep(0.2)
    assert not (out / "checkpoint.pt").exists() and (out / ".rmfs-train.lock").exists()
    shutil.copytree(out, tmp_path / "again")  # what kill -9 left, for the --resume round

    for folder, extra in ((out, []), (tmp_path / "again", ["--resume"])):
        res = subprocess.run(
            [*head, "--episodes", "1", "--out", str(folder), *extra],
            cwd=ROOT, capture_output=True, text=True, timeout=240,
        )
        assert res.returncode == 0, res.stderr
        assert "killed before its first checkpoint" in res.stderr and "Traceback" not in res.stderr
        rows = (folder / "history.csv").read_text().splitlines()
        assert len(rows) == 2 and rows[1].startswith("0,"), rows  # episode 0 again, the old rows dropped
        assert (folder / "checkpoint.pt").exists() and not (folder / ".rmfs-train.lock").exists()

    # a finished run's results without a checkpoint (no stale lock) stay refused, untouched
    (out / "checkpoint.pt").unlink()
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    res = subprocess.run(
        [*head, "--episodes", "1", "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=240
    )
    assert res.returncode == 2 and "results of another run" in res.stderr, res.stderr
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
