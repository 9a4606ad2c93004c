"""Ctrl-C during ``rmfs train --actors N``: one paragraph saying how to resume, no traceback, exit 130."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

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
