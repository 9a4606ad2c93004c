"""Progress of long commands: step lines with counts and ETA in a log, nothing with --no-progress."""

from __future__ import annotations

import io
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rmfs_agents.experiments.progress import Progress, format_seconds

ROOT = Path(__file__).resolve().parents[1]
TINY = {"n_robots": 3, "n_tasks": 5, "block_rows": 2, "block_cols": 3, "n_stations": 2}
SET = [x for k, v in TINY.items() for x in ("--set", f"{k}={v}")]
CMP_SET = [x for k, v in TINY.items() if k != "n_tasks" for x in ("--set", f"{k}={v}")]
FAST = {"training.learning_starts": 16, "training.batch_size": 16, "training.target_update": 20}
TRAIN_SET = SET + [x for k, v in FAST.items() for x in ("--set", f"{k}={v}")]
LINE = re.compile(
    r"^(?P<desc>[^:]+): (?P<n>\d+)/(?P<total>\d+) (?P<unit>\w+) \((?P<pct>\d+) %\), elapsed \S+, "
)


class Log(io.StringIO):
    """A stream that is not a terminal (a log file)."""

    def isatty(self) -> bool:
        return False


def test_a_log_gets_one_line_per_step_with_counts_and_eta() -> None:
    log = Log()
    with Progress(4, "rmfs compare", "runs", stream=log, min_interval_s=0) as bar:
        for i in range(4):
            bar.update(1, last=f"greedy/5/s{i}")
    lines = log.getvalue().splitlines()
    assert len(lines) == 4
    for i, line in enumerate(lines, start=1):
        m = LINE.match(line)
        assert m, line
        assert (m["desc"], int(m["n"]), int(m["total"]), m["unit"]) == ("rmfs compare", i, 4, "runs")
        assert f"last=greedy/5/s{i - 1}" in line
    assert all("ETA " in line for line in lines[:-1]) and lines[-1].split(", ")[2] == "done"


def test_lines_are_throttled_by_time_and_share_of_the_work() -> None:
    log = Log()
    bar = Progress(1000, "rmfs train improved_dqn", "episodes", stream=log)  # 5 s and 1 % between lines
    for _ in range(999):
        bar.update(1)
    assert log.getvalue() == ""  # all within 5 s: no line yet
    bar.update(1)
    assert (
        log.getvalue().count("\n") == 1 and "1000/1000 episodes (100 %)" in log.getvalue()
    )  # the last always
    bar.close()
    assert log.getvalue().count("\n") == 1  # close adds nothing after the last step's line


def test_untimed_steps_of_a_resumed_run_are_left_out_of_the_eta() -> None:
    bar = Progress(100, "x", "episodes", stream=Log(), initial=50)
    assert bar.eta_s() is None  # nothing timed yet
    bar.update(10, timed=False)
    assert bar.eta_s() is None


def test_disabled_writes_nothing_and_a_terminal_gets_a_bar() -> None:
    log = Log()
    with Progress(3, "x", "runs", stream=log, enabled=False, min_interval_s=0) as bar:
        bar.update(3)
    assert log.getvalue() == ""

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty = Tty()
    with Progress(3, "rmfs run", "tasks", stream=tty) as bar:
        bar.set(2, t="12s")
    assert "rmfs run" in tty.getvalue() and "\r" in tty.getvalue()  # tqdm's bar


def test_format_seconds() -> None:
    assert [format_seconds(s) for s in (None, 5, 186, 7500)] == ["?", "5s", "3m06s", "2h05m"]


def _rmfs(*argv: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rmfs_agents.cli", *argv],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
        env={**__import__("os").environ, "PYTHONPATH": str(ROOT)},
    )


def test_compare_prints_step_lines_to_a_log_and_none_with_no_progress(tmp_path: Path) -> None:
    argv = ["compare", "--policies", "greedy,random", "--tasks", "5", "--seeds", "0,1", *CMP_SET]
    shown = _rmfs(*argv, "--out", str(tmp_path / "a"), cwd=tmp_path)
    quiet = _rmfs(*argv, "--out", str(tmp_path / "b"), "--no-progress", cwd=tmp_path)
    assert shown.returncode == 0 and quiet.returncode == 0, shown.stderr + quiet.stderr
    lines = [line for line in shown.stderr.splitlines() if line.startswith("rmfs compare: ")]
    assert lines and lines[-1].startswith("rmfs compare: 4/4 runs (100 %)"), shown.stderr
    assert quiet.stderr == ""
    assert shown.stdout.replace(str(tmp_path / "a"), "X") == quiet.stdout.replace(str(tmp_path / "b"), "X")


@pytest.mark.parametrize("command", ["train", "train-sweep", "protocol"])
def test_training_commands_print_step_lines_and_none_with_no_progress(tmp_path: Path, command: str) -> None:
    if command == "train":
        argv = ["train", "--algo", "dqn", "--episodes", "2", *TRAIN_SET]
        desc = "rmfs train dqn: 2/2 episodes (100 %)"
    elif command == "train-sweep":
        argv = ["train-sweep", "--algos", "dqn", "--seeds", "0-1", "--episodes", "1", *TRAIN_SET]
        desc = "rmfs train-sweep: 2/2 episodes (100 %)"
    else:
        argv = ["protocol", "--algos", "dqn", "--seeds", "0", "--episodes", "2", "--eval-every", "1"]
        argv += ["--window", "1", "--baselines", "greedy", *TRAIN_SET]
        desc = "rmfs protocol: 2/2 episodes (100 %)"
    shown = _rmfs(*argv, "--out", str(tmp_path / "a"), cwd=tmp_path)
    quiet = _rmfs(*argv, "--out", str(tmp_path / "b"), "--no-progress", cwd=tmp_path)
    assert shown.returncode == 0 and quiet.returncode == 0, shown.stderr + quiet.stderr
    assert desc in shown.stderr, shown.stderr
    assert "rmfs train" not in quiet.stderr, quiet.stderr
    norm = [
        re.sub(r"[\d.]+ s\b", "T s", out.replace(str(tmp_path / d), "X"))
        for out, d in ((shown.stdout, "a"), (quiet.stdout, "b"))
    ]
    assert norm[0] == norm[1]


def test_compare_on_two_processes_ends_without_a_leaked_semaphore(tmp_path: Path) -> None:
    """The worker pool is closed and joined (its workers import torch: terminating them leaked semaphores)."""
    argv = ["compare", "--policies", "greedy,improved_dqn", "--tasks", "5", "--seeds", "0-3", "--jobs", "2"]
    res = _rmfs(*argv, *CMP_SET, "--out", str(tmp_path / "cmp"), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "leaked semaphore" not in res.stderr and "resource_tracker" not in res.stderr, res.stderr
    assert "rmfs compare: 8/8 runs (100 %)" in res.stderr
