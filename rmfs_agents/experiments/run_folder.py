"""The run folder of a training: its files, its lock, its CSV files and the checks before a resume.

A training (:func:`rmfs_agents.experiments.training.train`) writes into one folder ``DIR``:

* ``history.csv``: one row per episode (:data:`CSV_FIELDS`), appended and flushed as the run goes;
* ``checkpoint.pt``: the full training state, written atomically (tmp file + ``os.replace``) every
  ``--checkpoint-every`` episodes and at the end: scenario config, observation schema, format version,
  a SHA-256 checksum, networks, optimizer, replay buffer, RNG states (numpy, torch, python) and the
  episode counter (see :mod:`policies.learning.checkpoint`);
* ``policy.pt``: the same without optimizer and replay (small; what ``RMFSModel(checkpoint=...)`` needs);
* ``loss.png`` and ``revenue.png``: the curves of the paper's Figures 5/6 (loss) and 7 (total revenue);
* with ``training.eval_every = k``, ``eval.csv`` (:data:`EVAL_FIELDS`) and ``eval.png``: the greedy
  evaluations on the held-out seeds.

:class:`RunFolder` is the one place that knows these files. Before any episode runs everything is checked
and nothing already in ``DIR`` is touched if a check fails: ``DIR`` is a folder (or can be made one); a
``checkpoint.pt`` there needs ``--resume``; results without a checkpoint (``history.csv``, ``policy.pt``,
the plots of another run) are never overwritten; the checkpoint's training state, scenario and RNG states
must fit this run (:meth:`RunFolder.check_resume`); the CSV files must have this version's columns. While
a training writes ``DIR`` it holds the lock file ``DIR/.rmfs-train.lock`` (its PID and host): a second
training on the same folder is refused while that process lives, and the lock of a dead process is taken
over. A resumed run drops the CSV rows written after its checkpoint (:meth:`RunFolder.write_rows`).

A training killed before its first checkpoint (``kill -9``, a power cut) leaves its lock, ``history.csv``
and maybe ``eval.csv``, but no checkpoint. Such a folder (the stale lock of a dead process on this host,
no ``checkpoint.pt``, no other result file) is recognised as that unfinished run's start, not as results
of another run: a plain rerun and ``--resume`` both start it again from episode 0 and say so on stderr
(:data:`UNFINISHED_START_FILES`).
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import random
import socket
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from policies.learning.checkpoint import CheckpointError
from rmfs_agents.config import ScenarioConfig, TrainingConfig
from rmfs_agents.files import write_csv_atomic
from rmfs_agents.overrides import UsageError, check_output_dir

__all__ = [
    "CSV_FIELDS",
    "EVAL_FIELDS",
    "ADDED_COLUMNS",
    "LOCK_NAME",
    "RESULT_FILES",
    "UNFINISHED_START_FILES",
    "RunFolder",
    "check_compatible",
    "check_rng_states",
    "restore_rng_states",
    "rng_states",
]

#: Columns of ``history.csv``: one row per training episode.
CSV_FIELDS = (
    "episode",
    "total_revenue",
    "mean_loss",
    "greedy_prob",
    "makespan_s",
    "energy_neutral_makespan_s",
    "conflicts",
    "wall_s",
    "complete",
    "decision_epochs",
    "updates",
)
#: Columns of ``eval.csv``: one row per greedy evaluation on the held-out seeds (``return`` is minus the
#: mean energy-neutral makespan; in files written before that column existed, minus the plain makespan).
EVAL_FIELDS = (
    "episode",
    "return",
    "makespan_s",
    "energy_neutral_makespan_s",
    "energy_borrowed_pct",
    "total_revenue",
    "complete",
    "seeds",
    "conflicts",
    "wall_s",
)
#: Columns of ``history.csv`` renamed since earlier versions, old -> new: a resumed run renames them.
_RENAMED_COLUMNS = {"epsilon": "greedy_prob"}
#: Columns added since earlier versions: a file without them is read (their cells empty) and a resumed run
#: rewrites it with them; readers of such a file fall back to the plain makespan and say so.
ADDED_COLUMNS = frozenset({"energy_neutral_makespan_s", "energy_borrowed_pct"})
#: The lock file a training holds in its output folder.
LOCK_NAME = ".rmfs-train.lock"
#: Files of a run that a new training (one without a checkpoint to resume) would overwrite.
#: (``eval_baselines.csv``: the baselines ``rmfs figures`` ran on this run's held-out seeds, a cache.)
RESULT_FILES = (
    "history.csv",
    "policy.pt",
    "loss.png",
    "revenue.png",
    "eval.csv",
    "eval.png",
    "eval_baselines.csv",
)
#: The files a training writes before its first checkpoint: with its stale lock and nothing else of a run,
#: they are the start of a run killed early, which a rerun starts again (not results of another run).
UNFINISHED_START_FILES = ("history.csv", "eval.csv")
#: Fields a checkpoint needs to be resumed (a slim ``policy.pt`` lacks them).
_TRAINING_STATE = ("episode", "rng_states", "optimizer", "replay")
#: Config keys that may differ between a checkpoint and the run resuming it.
_RESUMABLE = {
    "training.episodes",
    "policy",
    "policy_kwargs",
    "training.device",
    "training.eval_every",
    "training.eval_early_every",
    "training.eval_early_until",
    "training.eval_seeds",
    # Another actor count continues the run deterministically for (checkpoint, new count); the episodes in
    # flight at the checkpoint that have no stored weights act with the checkpoint's.
    "training.actors",
}
#: Training settings added after checkpoints were first written: a checkpoint without one is compatible
#: with its default.
_TRAINING_DEFAULTS = {f"training.{k}": v for k, v in TrainingConfig().model_dump(mode="json").items()}


# ---------------------------------------------------------------------------------- resume checks
def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and key != "policy_kwargs":
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def check_compatible(saved: dict[str, Any], config: ScenarioConfig, algo: str, source: str) -> None:
    """Raise a ValueError naming every setting in which ``config``/``algo`` differ from a checkpoint's.

    Raises:
        ValueError: The algorithm or any scenario/training setting (except the episode count) differs.
    """
    if saved.get("algo") != algo:
        raise CheckpointError(f"{source}: was trained with --algo {saved.get('algo')!r}, not {algo!r}")
    old, new = _flatten(saved.get("scenario") or {}), _flatten(config.to_dict())
    diffs = [
        f"{k}: checkpoint {old.get(k)!r} != now {new.get(k)!r}"
        for k in sorted(set(old) | set(new))
        if k not in _RESUMABLE and old.get(k, _TRAINING_DEFAULTS.get(k)) != new.get(k)
    ]
    if diffs:
        raise CheckpointError(f"{source}: incompatible scenario: " + "; ".join(diffs))


# ---------------------------------------------------------------------------------- RNG states
def rng_states() -> dict[str, Any]:
    """The states of the global numpy, torch and python generators (what a checkpoint stores)."""
    return {
        "numpy": np.random.get_state(legacy=False),
        "torch": torch.get_rng_state(),
        "python": random.getstate(),
    }


def _python_state(py: Any) -> tuple:
    return (py[0], tuple(int(x) for x in py[1]), py[2])


def check_rng_states(states: Any, source: str) -> None:
    """Refuse RNG states that cannot be restored (tried on scratch generators, the global ones untouched).

    Raises:
        CheckpointError: ``states`` lacks a generator, or one of its states is not a valid one.
    """
    if not isinstance(states, dict) or not {"numpy", "torch", "python"} <= states.keys():
        raise CheckpointError(f"{source}: rng_states must hold the numpy, torch and python generator states")
    try:
        np.random.RandomState().set_state(states["numpy"])
    except (TypeError, ValueError, KeyError, IndexError) as exc:
        raise CheckpointError(f"{source}: rng_states.numpy is not a valid generator state ({exc})") from None
    t, mine = states["torch"], torch.get_rng_state()
    if not isinstance(t, torch.Tensor) or t.dtype != mine.dtype or t.shape != mine.shape:
        got = f"{t.dtype}{list(t.shape)}" if isinstance(t, torch.Tensor) else type(t).__name__
        raise CheckpointError(f"{source}: rng_states.torch is {got}, expected {mine.dtype}{list(mine.shape)}")
    try:
        random.Random().setstate(_python_state(states["python"]))
    except (TypeError, ValueError, IndexError) as exc:
        raise CheckpointError(f"{source}: rng_states.python is not a valid generator state ({exc})") from None


def restore_rng_states(states: dict[str, Any]) -> None:
    """Set the global numpy, torch and python generators to ``states`` (see :func:`check_rng_states`)."""
    np.random.set_state(states["numpy"])
    torch.set_rng_state(states["torch"])
    random.setstate(_python_state(states["python"]))


# ---------------------------------------------------------------------------------- lock
def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, OverflowError):
        return False
    except PermissionError:  # a process of another user
        return True
    return True


def _read_lock(lock: Path) -> dict[str, Any] | None:
    try:
        holder = json.loads(lock.read_text())
    except (OSError, ValueError):
        return None
    return holder if isinstance(holder, dict) and isinstance(holder.get("pid"), int) else None


def _acquire_lock(out_dir: Path, option: str) -> Path:
    """Create ``out_dir/LOCK_NAME`` with this process's PID, or refuse if a live process holds it.

    A lock whose process is dead (or whose file is unreadable) is stale and taken over.

    Raises:
        UsageError: Another live process (on this host, or on another host, which cannot be checked)
            holds the lock; the message names the folder, the lock file and the PID.
    """
    lock = out_dir / LOCK_NAME
    me = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.strftime("%Y-%m-%dT%H:%M:%S")}
    for _ in range(5):
        try:
            fd = os.open(lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            holder = _read_lock(lock)
            if holder is not None:
                other_host = holder.get("host") not in (None, me["host"])
                if other_host or _pid_alive(holder["pid"]):
                    where = f" on host {holder['host']!r}" if other_host else ""
                    raise UsageError(
                        f"{option} {str(out_dir)!r} is being written by another training (PID {holder['pid']}"
                        f"{where}, lock file {str(lock)!r}); wait for it to finish or use another {option}. "
                        f"If no such training runs, delete the lock file"
                    ) from None
            with contextlib.suppress(FileNotFoundError):  # stale: its process is gone
                lock.unlink()
            continue
        with os.fdopen(fd, "w") as fh:
            json.dump(me, fh)
        return lock
    raise UsageError(f"{option} {str(out_dir)!r}: could not take the lock file {str(lock)!r} (contended)")


def _release_lock(lock: Path) -> None:
    holder = _read_lock(lock)
    if holder is not None and holder.get("pid") == os.getpid():
        with contextlib.suppress(FileNotFoundError):
            lock.unlink()


def _known_header(fieldnames: Sequence[str], fields: tuple[str, ...]) -> bool:
    """Whether a CSV header is ``fields``, or an earlier version's (renamed or without added columns)."""
    current = tuple(_RENAMED_COLUMNS.get(f, f) for f in fieldnames)
    return current == fields or current == tuple(f for f in fields if f not in ADDED_COLUMNS)


# ---------------------------------------------------------------------------------- the folder
def finished_run(out_dir: str | Path, episodes: int) -> bool:
    """Whether ``out_dir`` holds a finished training of ``episodes`` episodes (a sweep skips it).

    Finished: ``policy.pt`` exists and ``history.csv`` has exactly the rows of episodes ``0 .. episodes-1``.
    """
    out_dir = Path(out_dir)
    hist = out_dir / "history.csv"
    if not (out_dir / "policy.pt").is_file() or not hist.is_file():
        return False
    try:
        with hist.open(newline="") as f:
            eps = [int(r["episode"]) for r in csv.DictReader(f)]
    except (KeyError, TypeError, ValueError, OSError):
        return False
    return eps == list(range(episodes))


class RunFolder:
    """The output folder of one training: its files, its lock, its CSV files and its resume checks.

    Constructing one checks the path (:func:`~rmfs_agents.overrides.check_output_dir`) and writes nothing;
    :meth:`lock` creates the folder and takes its lock.

    Attributes:
        path: The folder.
        option: How to name the folder in messages (the CLI's ``"--out"``).
        checkpoint: ``checkpoint.pt``, the full training state.
        policy: ``policy.pt``, the weights only.
        history: ``history.csv``, one row per episode (:data:`CSV_FIELDS`).
        eval_csv: ``eval.csv``, one row per greedy evaluation (:data:`EVAL_FIELDS`).
        source: How to name the checkpoint in messages.
    """

    def __init__(self, path: str | os.PathLike[str], option: str = "out_dir") -> None:
        """Check ``path`` as an output folder (see :func:`~rmfs_agents.overrides.check_output_dir`).

        Raises:
            UsageError: ``path`` is empty, a file, under a file, or not writable.
        """
        self.path = check_output_dir(path, option)
        self.option = option
        self.checkpoint = self.path / "checkpoint.pt"
        self.policy = self.path / "policy.pt"
        self.history = self.path / "history.csv"
        self.eval_csv = self.path / "eval.csv"
        self.source = f"checkpoint {str(self.checkpoint)!r}"
        self._lock: Path | None = None
        self._created: list[Path] = []
        #: The stale lock found by :meth:`lock` (a dead training's PID and host), or None.
        self.stale_lock: dict[str, Any] | None = None
        self._restart = False

    # ------------------------------------------------------------------------------ lock
    def lock(self) -> None:
        """Create the folder (and missing parents) and take its lock file :data:`LOCK_NAME`.

        Raises:
            UsageError: Another live training holds the lock.
        """
        self._created = [p for p in (self.path, *self.path.parents) if not p.exists()]
        self.path.mkdir(parents=True, exist_ok=True)
        holder = _read_lock(self.path / LOCK_NAME)
        here = holder is not None and holder.get("host") in (None, socket.gethostname())
        if here and not _pid_alive(holder["pid"]):
            self.stale_lock = holder  # a training that died here; taken over below
        self._lock = _acquire_lock(self.path, self.option)

    def unlock(self, refused: bool = False) -> None:
        """Release the lock; with ``refused``, also remove the folders :meth:`lock` created (if empty).

        A run refused before its first episode so leaves no trace.
        """
        if self._lock is not None:
            _release_lock(self._lock)
            self._lock = None
        if refused:
            for folder in self._created:
                with contextlib.suppress(OSError):
                    folder.rmdir()

    # ------------------------------------------------------------------------------ checks (write nothing)
    def refuse_foreign_results(self, resume: bool) -> None:
        """Refuse a checkpoint without ``resume``, and results of another run without a checkpoint.

        Raises:
            UsageError: ``checkpoint.pt`` exists and ``resume`` is False, or any of :data:`RESULT_FILES`
                exists without a ``checkpoint.pt``.
        """
        option = self.option
        if self.checkpoint.exists() and not resume:
            raise UsageError(
                f"train: {str(self.checkpoint)!r} exists; pass resume=True (--resume) to continue it or use "
                f"a new {option}"
            )
        if not self.checkpoint.exists():
            results = [name for name in RESULT_FILES if (self.path / name).exists()]
            if results and self.unfinished_start(results):
                import sys

                print(
                    f"train: {option} {str(self.path)!r} holds the start of a training that was killed "
                    f"before its first checkpoint (PID {self.stale_lock['pid']}, {', '.join(results)}); it "
                    "is started again from episode 0",
                    file=sys.stderr,
                )
                self._restart = True  # its rows are dropped, not read
                return
            if results:
                raise UsageError(
                    f"train: {option} {str(self.path)!r} holds results of another run ({', '.join(results)}) "
                    f"but no checkpoint.pt to resume; they are left as they are: use a new {option} or move "
                    "them away"
                )

    def unfinished_start(self, results: Sequence[str]) -> bool:
        """Whether ``results`` (result files found, no checkpoint) are the start of a run killed early.

        True when :meth:`lock` took over the stale lock of a dead training on this host and every file is
        one a training writes before its first checkpoint (:data:`UNFINISHED_START_FILES`).
        """
        return self.stale_lock is not None and set(results) <= set(UNFINISHED_START_FILES)

    def check_resume(
        self, state: dict[str, Any], config: ScenarioConfig, algo: str, episodes: int
    ) -> tuple[int, float]:
        """Check that the loaded checkpoint ``state`` can be continued by this run.

        Args:
            state: The checkpoint, as :func:`policies.learning.dqn.load_checkpoint` returns it.
            config: The scenario of the run resuming it.
            algo: The algorithm of the run.
            episodes: The total episodes of the run.

        Returns:
            The first episode to run and the wall seconds of the run so far.

        Raises:
            CheckpointError: ``state`` is a policy checkpoint (no training state), was trained with another
                algorithm or an incompatible scenario, or holds RNG states that cannot be restored.
            UsageError: ``state`` already holds more than ``episodes`` episodes.
        """
        lacking = [k for k in _TRAINING_STATE if k not in state]
        if lacking:
            raise CheckpointError(
                f"{self.source} lacks the training state ({', '.join(lacking)}): it is a policy checkpoint, "
                f"which can be run but not resumed"
            )
        check_compatible(state, config, algo, self.source)
        check_rng_states(state["rng_states"], self.source)
        start, prior_wall = int(state["episode"]), float(state.get("wall_s", 0.0))
        if start > episodes:
            raise UsageError(
                f"train: episodes = {episodes} is fewer than the {start} episodes {self.source} already "
                f"holds; ask for at least {start}"
            )
        return start, prior_wall

    # ------------------------------------------------------------------------------ history.csv
    def read_rows(self, upto: int) -> list[dict[str, str]]:
        """The rows of ``history.csv`` for the episodes before ``upto``, checked (header, episode numbers).

        A file of an earlier version, with a renamed column (``epsilon``, now ``greedy_prob``) or without a
        column added since (:data:`ADDED_COLUMNS`, read as empty cells), is read with the current names;
        :meth:`write_rows` then rewrites it with them.

        Raises:
            UsageError: The file has other columns, or a row's episode is not a whole number; the file is
                left as it is.
        """
        csv_path = self.history
        if self._restart or not csv_path.is_file():
            return []
        with open(csv_path, newline="") as fh:
            reader = csv.DictReader(fh)
            if reader.fieldnames is None:
                return []
            if not _known_header(reader.fieldnames, CSV_FIELDS):
                raise UsageError(
                    f"{str(csv_path)!r} has the columns {reader.fieldnames}, not those of this version "
                    f"({', '.join(CSV_FIELDS)}); it is left as it is: move it away or use a new --out"
                )
            rows = []
            for line, row in enumerate(reader, start=2):
                episode = row.get("episode")
                if episode is None or not episode.strip().isdigit():
                    raise UsageError(
                        f"{str(csv_path)!r} line {line}: episode = {episode!r} is not a whole number; "
                        f"the file is left as it is: repair it or use a new --out"
                    )
                if int(episode) < upto:
                    rows.append(
                        {f: "" for f in CSV_FIELDS} | {_RENAMED_COLUMNS.get(k, k): v for k, v in row.items()}
                    )
        return rows

    def write_rows(self, rows: Sequence[Mapping[str, Any]]) -> None:
        """Rewrite ``history.csv`` with ``rows`` atomically (a resume drops the rows after its checkpoint)."""
        write_csv_atomic(self.history, CSV_FIELDS, rows)

    @contextlib.contextmanager
    def appending_rows(self) -> Iterator[Callable[[Mapping[str, Any]], None]]:
        """Open ``history.csv`` for appending: yields a function that writes one row and flushes it."""
        with open(self.history, "a", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=CSV_FIELDS)

            def append(row: Mapping[str, Any]) -> None:
                writer.writerow(row)
                fh.flush()

            yield append

    # ------------------------------------------------------------------------------ eval.csv
    def read_eval_rows(self, upto: int) -> list[dict[str, str]]:
        """The rows of ``eval.csv`` up to episode ``upto`` (those after a resumed checkpoint are dropped).

        A file without the columns added since (:data:`ADDED_COLUMNS`) is read with those cells empty.

        Raises:
            UsageError: The file has other columns; it is left as it is.
        """
        path = self.eval_csv
        if self._restart or not path.is_file():
            return []
        with open(path, newline="") as fh:
            reader = csv.DictReader(fh)
            if reader.fieldnames is not None and not _known_header(reader.fieldnames, EVAL_FIELDS):
                raise UsageError(
                    f"{str(path)!r} has the columns {reader.fieldnames}, not those of this version "
                    f"({', '.join(EVAL_FIELDS)}); it is left as it is: move it away or use a new --out"
                )
            return [
                {f: "" for f in EVAL_FIELDS} | r
                for r in reader
                if str(r.get("episode", "")).isdigit() and int(r["episode"]) <= upto
            ]

    def write_eval_rows(self, rows: Sequence[Mapping[str, Any]]) -> None:
        """Rewrite ``eval.csv`` with ``rows`` atomically."""
        write_csv_atomic(self.eval_csv, EVAL_FIELDS, rows)

    def append_eval_row(self, row: Mapping[str, Any]) -> None:
        """Append one evaluation row to ``eval.csv``."""
        with open(self.eval_csv, "a", newline="") as fh:
            csv.DictWriter(fh, fieldnames=EVAL_FIELDS).writerow(row)
