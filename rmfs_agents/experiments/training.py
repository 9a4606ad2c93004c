"""The training loop: episodes of the real :class:`~rmfs_agents.model.RMFSModel` with a learning policy.

``rmfs train --algo improved_dqn|dqn [--episodes N] [--seed S] [--config FILE] [--set key=value ...]
--out DIR [--resume]`` (entry point :func:`train_main`; Python: :func:`train`) writes into ``DIR``:

* ``history.csv``: one row per episode (episode, total revenue, mean loss, greedy probability, makespan,
  conflicts, wall seconds, ...), appended and flushed as the run goes;
* ``checkpoint.pt``: the full training state, written atomically (tmp file + ``os.replace``) every
  ``--checkpoint-every`` episodes and at the end: scenario config, observation schema, format version,
  a SHA-256 checksum, networks, optimizer, replay buffer, RNG states (numpy, torch, python) and the
  episode counter (see :mod:`policies.learning.checkpoint`);
* ``policy.pt``: the same without optimizer and replay (small; what ``RMFSModel(checkpoint=...)`` needs);
* ``loss.png`` and ``revenue.png``: the curves of the paper's Figures 5/6 (loss) and 7 (total revenue);
* with ``training.eval_every = k`` (off by default), ``eval.csv`` and ``eval.png``: every ``k`` episodes a
  greedy evaluation of the current network on ``training.eval_seeds`` held-out seeds
  (:func:`heldout_seeds`, never a training episode's seed); its return is minus the mean makespan (an
  incomplete cycle counts with its elapsed time), the mean Eq. 7 revenue beside it. The evaluation draws
  on no generator of the training, so a run's weights are the same with or without it.

**Actors** (``--actors N``, ``training.actors``; 0 by default, the paper's loop). With ``N >= 1``, ``N``
worker processes simulate episodes side by side, each with a frozen copy of the weights, and ship their
transitions to the learner, which replays every decision step in episode order (store, count, train on
schedule: the same updates as online learning). Episode ``e`` acts with the weights the learner had after
episode ``e - N - 1`` (a window of ``N + 1`` episodes in flight keeps the workers and the learner busy at
once), so a run is a pure function of ``(config, algo, episodes, N)``: the same seed and actor count give
the same weights and CSV (but for ``wall_s``), whatever the timing. An actor explores with its own stream
``SeedSequence([seed, episode, 1])`` and its greedy probability starts from the learner's step count of
its weights. ``--device cuda`` puts the learner on a GPU (acting stays in numpy on the CPU).

Episode ``e`` simulates the scenario with seed ``SeedSequence([seed, e])``, so every episode is a new
allocation cycle and a run is a pure function of ``(config, algo, episodes)``. ``--resume`` after a crash
or ``kill -9`` restarts from the last checkpoint, drops the CSV rows written after it and replays the
lost episodes; the final weights are identical to an uninterrupted run's.

Before any episode runs, everything is checked and nothing already in ``DIR`` is touched if a check
fails: ``DIR`` is a folder (or can be made one); a ``checkpoint.pt`` there needs ``--resume``; results
without a checkpoint (``history.csv``, ``policy.pt``, the plots of another run) are never overwritten;
the checkpoint's checksum, schema and scenario must match; the network and replay sizes are bounded
(:func:`policies.learning.dqn.check_sizes`). While a training writes ``DIR`` it holds the lock file
``DIR/.rmfs-train.lock`` (its PID and host): a second training on the same folder is refused while that
process lives, and the lock of a dead process is taken over.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import os
import random
import socket
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from policies.learning.checkpoint import CheckpointError, pack, unpack
from policies.learning.dqn import DQNLearner, DQNPolicy, ImprovedDQNPolicy, load_checkpoint
from policies.learning.networks import limit_blas_threads
from rmfs_agents.config import ConfigError, ScenarioConfig, TrainingConfig, build_config
from rmfs_agents.model import RMFSModel
from rmfs_agents.overrides import (
    CLIError,
    CommandParser,
    UsageError,
    check_output_dir,
    paragraph,
    parse_overrides,
    positive_int,
)

__all__ = [
    "ALGOS",
    "CSV_FIELDS",
    "EVAL_FIELDS",
    "LOCK_NAME",
    "RESULT_FILES",
    "check_compatible",
    "episode_seed",
    "heldout_seeds",
    "plot_history",
    "train",
    "train_main",
]

ALGOS: dict[str, type[DQNLearner]] = {"improved_dqn": ImprovedDQNPolicy, "dqn": DQNPolicy}
CSV_FIELDS = (
    "episode",
    "total_revenue",
    "mean_loss",
    "greedy_prob",
    "makespan_s",
    "conflicts",
    "wall_s",
    "complete",
    "decision_epochs",
    "updates",
)
#: Columns of ``eval.csv``: one row per greedy evaluation on the held-out seeds.
EVAL_FIELDS = (
    "episode",
    "return",
    "makespan_s",
    "total_revenue",
    "complete",
    "seeds",
    "conflicts",
    "wall_s",
)
#: Columns of ``history.csv`` renamed since earlier versions, old -> new: a resumed run renames them.
_RENAMED_COLUMNS = {"epsilon": "greedy_prob"}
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
#: Fields a checkpoint needs to be resumed (a slim ``policy.pt`` lacks them).
_TRAINING_STATE = ("episode", "rng_states", "optimizer", "replay")
#: Config keys that may differ between a checkpoint and the run resuming it.
_RESUMABLE = {
    "training.episodes",
    "policy",
    "policy_kwargs",
    "training.device",
    "training.eval_every",
    "training.eval_seeds",
    # Another actor count continues the run deterministically for (checkpoint, new count); the episodes in
    # flight at the checkpoint that have no stored weights act with the checkpoint's.
    "training.actors",
}
#: Training settings added after checkpoints were first written: a checkpoint without one is compatible
#: with its default.
_TRAINING_DEFAULTS = {f"training.{k}": v for k, v in TrainingConfig().model_dump(mode="json").items()}


def episode_seed(seed: int, episode: int) -> int:
    """The simulation seed of ``episode`` in a run seeded ``seed``."""
    return int(np.random.SeedSequence([seed, episode]).generate_state(1, dtype=np.uint32)[0])


def heldout_seeds(seed: int, n: int, episodes: int) -> list[int]:
    """The ``n`` simulation seeds of the greedy evaluations of a run seeded ``seed``.

    They come from ``SeedSequence([seed, 2**32 + j])`` (an entropy no training episode uses), and any that
    equals the seed of one of the run's ``episodes`` training episodes (:func:`episode_seed`) is skipped,
    so an evaluation never replays a training cycle.
    """
    taken = {episode_seed(seed, e) for e in range(episodes)}
    out: list[int] = []
    j = 0
    while len(out) < n:
        s = int(np.random.SeedSequence([seed, 2**32 + j]).generate_state(1, dtype=np.uint32)[0])
        if s not in taken and s not in out:
            out.append(s)
        j += 1
    return out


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


def _rng_states() -> dict[str, Any]:
    return {
        "numpy": np.random.get_state(legacy=False),
        "torch": torch.get_rng_state(),
        "python": random.getstate(),
    }


def _python_state(py: Any) -> tuple:
    return (py[0], tuple(int(x) for x in py[1]), py[2])


def _check_rng_states(states: Any, source: str) -> None:
    """Refuse RNG states that cannot be restored (tried on scratch generators, the global ones untouched)."""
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


def _set_rng_states(states: dict[str, Any]) -> None:
    np.random.set_state(states["numpy"])
    torch.set_rng_state(states["torch"])
    random.setstate(_python_state(states["python"]))


def _read_rows(csv_path: Path, upto: int) -> list[dict[str, str]]:
    """The rows of ``history.csv`` for the episodes before ``upto``, checked (header, episode numbers).

    A file of an earlier version, with a renamed column (``epsilon``, now ``greedy_prob``), is read with the
    current names; :func:`_write_rows` then rewrites it with them.
    """
    if not csv_path.is_file():
        return []
    with open(csv_path, newline="") as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames is None:
            return []
        if tuple(_RENAMED_COLUMNS.get(f, f) for f in reader.fieldnames) != CSV_FIELDS:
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
                rows.append({_RENAMED_COLUMNS.get(k, k): v for k, v in row.items()})
    return rows


def _write_rows(csv_path: Path, rows: list[dict[str, str]]) -> None:
    """Rewrite ``history.csv`` with ``rows`` atomically (a kill never leaves it half-written)."""
    tmp = csv_path.with_name(csv_path.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CSV_FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, csv_path)


# ---------------------------------------------------------------------------------- output folder lock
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


# ---------------------------------------------------------------------------------- training
def _whole(value: Any, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ConfigError(f"{name} = {value!r}: expected a whole number >= {minimum}")
    if value < minimum:
        raise ConfigError(f"{name} = {value!r}: expected a whole number >= {minimum}")
    return int(value)


def _prepare(
    config: ScenarioConfig, algo: str, episodes: int, out_dir: Path, resume: bool, option: str
) -> tuple[DQNLearner, int, float, list[dict[str, str]], dict[int, Any]]:
    """Every check and load before the first episode; writes nothing.

    Returns:
        The learner, the first episode to run, the wall seconds so far, the CSV rows to keep, and (with
        actors) the weights each episode in flight at the checkpoint acts with.
    """
    ckpt_path, csv_path = out_dir / "checkpoint.pt", out_dir / "history.csv"
    source = f"checkpoint {str(ckpt_path)!r}"
    if ckpt_path.exists() and not resume:
        raise UsageError(
            f"train: {str(ckpt_path)!r} exists; pass resume=True (--resume) to continue it or use a new "
            f"{option}"
        )
    if not ckpt_path.exists():
        results = [name for name in RESULT_FILES if (out_dir / name).exists()]
        if results:
            raise UsageError(
                f"train: {option} {str(out_dir)!r} holds results of another run ({', '.join(results)}) but "
                "no "
                f"checkpoint.pt to resume; they are left as they are: use a new {option} or move them away"
            )
    learner = ALGOS[algo](
        learning=True, training=config.training, seed=config.seed, scenario=config.to_dict()
    )
    start, prior_wall, snapshots = 0, 0.0, {}
    if ckpt_path.exists():
        state = load_checkpoint(ckpt_path)
        lacking = [k for k in _TRAINING_STATE if k not in state]
        if lacking:
            raise CheckpointError(
                f"{source} lacks the training state ({', '.join(lacking)}): it is a policy checkpoint, "
                f"which can be run but not resumed"
            )
        check_compatible(state, config, algo, source)
        _check_rng_states(state["rng_states"], source)
        start, prior_wall = int(state["episode"]), float(state.get("wall_s", 0.0))
        if start > episodes:
            raise UsageError(
                f"train: episodes = {episodes} is fewer than the {start} episodes {source} already holds; "
                f"ask for at least {start}"
            )
        saved_actors = int(((state.get("scenario") or {}).get("training") or {}).get("actors", 0))
        if config.training.actors and start < episodes and saved_actors:
            if "actor_snapshots" not in state:
                raise CheckpointError(f"{source} lacks actor_snapshots, which training.actors > 0 needs")
            snapshots = {int(e): (w, int(st)) for e, w, st in unpack(state["actor_snapshots"])}
            window = min(saved_actors, config.training.actors) + 1  # the episodes the saved run had in flight
            lacking = sorted(set(range(start, start + window)) - set(snapshots))
            if lacking:
                raise CheckpointError(f"{source}: actor_snapshots lacks the weights of episode(s) {lacking}")
        learner.load_state_dict(state, source)
        _set_rng_states(state["rng_states"])
    rows = _read_rows(csv_path, start)
    return learner, start, prior_wall, rows, snapshots


def train(
    config: ScenarioConfig | dict[str, Any] | None,
    algo: str,
    episodes: int,
    out_dir: str | Path,
    resume: bool = False,
    progress: bool = True,
    *,
    checkpoint_every: int = 10,
    option: str = "out_dir",
) -> dict[str, Any]:
    """Train ``algo`` on ``config`` for ``episodes`` episodes (in total, counting resumed ones).

    Args:
        config: The scenario (a config, a dict, or ``None``: the paper's); ``config.training`` holds the
            hyperparameters (Table 1 by default).
        algo: ``"improved_dqn"`` or ``"dqn"``.
        episodes: Total episodes of the run (a whole number >= 1).
        out_dir: Output folder (CSV, checkpoints, plots); locked while the training writes it.
        resume: Continue from ``out_dir/checkpoint.pt`` if it exists.
        progress: Show a progress bar (episode, revenue, loss, greedy probability, ETA).
        checkpoint_every: Episodes between checkpoints (the final one is always written).
        option: How to name ``out_dir`` in messages (the CLI passes ``"--out"``).

    Returns:
        A summary: paths, episodes run, updates, wall seconds and the last CSV row.

    Raises:
        ValueError: Raised before any episode, with ``out_dir`` left as it was: unknown ``algo``; a bad
            ``episodes``/``checkpoint_every``/``config``; ``out_dir`` is a file or under one; it holds a
            checkpoint and ``resume`` is False, or results without a checkpoint; another live training
            holds its lock; the checkpoint is corrupted or incompatible with ``config``/``algo``; the
            network or replay buffer is too large (the message names the field and value).
    """
    if algo not in ALGOS:
        raise UsageError(f"train: unknown algo {algo!r}; choose one of {', '.join(ALGOS)}")
    episodes = _whole(episodes, "episodes", 1)
    checkpoint_every = _whole(checkpoint_every, "checkpoint_every", 1)
    if config is not None and not isinstance(config, ScenarioConfig | dict):
        raise ConfigError(f"config = {config!r}: expected a ScenarioConfig, a dict or None")
    config = build_config(config, **{"training.episodes": episodes})
    if config.training.device == "cuda" and not torch.cuda.is_available():
        raise UsageError(
            "train: training.device = 'cuda' (--device cuda), but torch sees no CUDA GPU on this machine "
            f"(torch {torch.__version__}, torch.cuda.is_available() is False); use --device cpu"
        )
    out_dir = check_output_dir(out_dir, option)
    created = [p for p in (out_dir, *out_dir.parents) if not p.exists()]
    out_dir.mkdir(parents=True, exist_ok=True)
    lock = _acquire_lock(out_dir, option)
    try:
        learner, start, prior_wall, rows, snapshots = _prepare(
            config, algo, episodes, out_dir, resume, option
        )
    except BaseException:
        _release_lock(lock)
        for folder in created:  # leave no trace of a refused run
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise
    try:
        return _run(
            config,
            algo,
            episodes,
            out_dir,
            learner,
            start,
            prior_wall,
            rows,
            progress,
            checkpoint_every,
            snapshots,
        )
    finally:
        _release_lock(lock)


def _row(
    episode: int, summary: dict[str, Any], losses: list[float], greedy_prob: float, wall: float, updates: int
) -> dict[str, Any]:
    return {
        "episode": episode,
        "total_revenue": round(summary["total_revenue"], 6),
        "mean_loss": round(float(np.mean(losses)), 8) if losses else "",
        "greedy_prob": round(greedy_prob, 6),
        "makespan_s": summary["makespan_s"],
        "conflicts": summary["conflicts"],
        "wall_s": round(wall, 4),
        "complete": int(summary["complete"]),
        "decision_epochs": summary["decision_epochs"],
        "updates": updates,
    }


_SUMMARY_KEYS = ("total_revenue", "makespan_s", "conflicts", "complete", "decision_epochs", "elapsed_s")

#: How actor processes start: forked where the platform can (no second import of torch; the workers only
#: run numpy inference, as PyTorch's own DataLoader workers do), spawned elsewhere.
_START_METHOD = "fork" if sys.platform.startswith("linux") else "spawn"

#: The actor of a worker process (set by :func:`_actor_init`).
_ACTOR: dict[str, Any] = {}


def _actor_init(config: ScenarioConfig, algo: str) -> None:
    """Worker-process set-up: one torch thread and a learner in actor mode (CPU, no replay use).

    A worker ignores Ctrl-C: the main process stops the pool (and says how to resume), so an interrupt
    prints no traceback per worker.
    """
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    torch.set_num_threads(config.training.torch_threads)
    limit_blas_threads(config.training.torch_threads)
    training = config.training.model_copy(update={"device": "cpu"})
    _ACTOR["config"] = config
    _ACTOR["learner"] = ALGOS[algo](learning=True, training=training, seed=config.seed, scenario=None)


def _actor_episode(
    episode: int, weights: dict[str, np.ndarray], steps: int
) -> tuple[list[Any], dict[str, Any], float, float]:
    """Run training episode ``episode`` in a worker with frozen ``weights``: (outbox, summary, p, wall)."""
    t0 = time.perf_counter()
    config, learner = _ACTOR["config"], _ACTOR["learner"]
    learner.start_actor(weights, steps, episode, config.seed)
    summary = RMFSModel(config, policy=learner, seed=episode_seed(config.seed, episode)).run()
    greedy_prob = learner.greedy_prob
    outbox = learner.finish_actor()
    return outbox, {k: summary[k] for k in _SUMMARY_KEYS}, greedy_prob, time.perf_counter() - t0


class _Evaluator:
    """Greedy evaluations of the learner's current network on the held-out seeds (``eval.csv``)."""

    def __init__(self, config: ScenarioConfig, algo: str, episodes: int, out_dir: Path, start: int) -> None:
        t = config.training
        self.every, self.config = t.eval_every, config
        self.path = out_dir / "eval.csv"
        self.rows = _read_eval_rows(self.path, start) if self.every else []
        if not self.every:
            return
        self.seeds = heldout_seeds(config.seed, t.eval_seeds, episodes)
        training = t.model_copy(update={"device": "cpu"})
        self.policy = ALGOS[algo](learning=True, training=training, seed=0)
        self.policy.learning = False  # greedy; no pretrained file is loaded for a learning=True build
        _write_csv(self.path, EVAL_FIELDS, self.rows)

    def __call__(self, done: int, learner: DQNLearner) -> None:
        if not self.every or done % self.every:
            return
        t0 = time.perf_counter()
        with torch.no_grad():
            self.policy.online.load_state_dict(learner.online.state_dict())
        self.policy.online.mark_stale()
        spans, revenue, complete, conflicts = [], [], 0, []
        for s in self.seeds:
            summary = RMFSModel(self.config, policy=self.policy, seed=s).run()
            complete += int(summary["complete"])
            spans.append(summary["makespan_s"] if summary["complete"] else summary["elapsed_s"])
            revenue.append(summary["total_revenue"])
            conflicts.append(summary["conflicts"])
        row = {
            "episode": done,
            "return": round(-float(np.mean(spans)), 6),
            "makespan_s": round(float(np.mean(spans)), 6),
            "total_revenue": round(float(np.mean(revenue)), 6),
            "complete": complete,
            "seeds": len(self.seeds),
            "conflicts": round(float(np.mean(conflicts)), 6),
            "wall_s": round(time.perf_counter() - t0, 4),
        }
        self.rows.append(row)
        with open(self.path, "a", newline="") as fh:
            csv.DictWriter(fh, fieldnames=EVAL_FIELDS).writerow(row)


def _read_eval_rows(path: Path, upto: int) -> list[dict[str, str]]:
    """The rows of ``eval.csv`` up to episode ``upto`` (those after a resumed checkpoint are dropped)."""
    if not path.is_file():
        return []
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames is not None and tuple(reader.fieldnames) != EVAL_FIELDS:
            raise UsageError(
                f"{str(path)!r} has the columns {reader.fieldnames}, not those of this version "
                f"({', '.join(EVAL_FIELDS)}); it is left as it is: move it away or use a new --out"
            )
        return [r for r in reader if str(r.get("episode", "")).isdigit() and int(r["episode"]) <= upto]


def _write_csv(path: Path, fields: tuple[str, ...], rows: list[dict[str, Any]]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)


def _episodes_serial(
    config: ScenarioConfig, learner: DQNLearner, start: int, episodes: int, _snapshots: dict
) -> Any:
    """Episodes in this process, learning online (the paper's loop): yields (episode, row) in order."""
    for episode in range(start, episodes):
        t0 = time.perf_counter()
        summary = RMFSModel(config, policy=learner, seed=episode_seed(config.seed, episode)).run()
        row = _row(
            episode,
            summary,
            learner.pop_losses(),
            learner.greedy_prob,
            time.perf_counter() - t0,
            learner.updates,
        )
        yield episode, row


def _episodes_actors(
    config: ScenarioConfig, learner: DQNLearner, start: int, episodes: int, snapshots: dict, algo: str
) -> Any:
    """Episodes in ``training.actors`` worker processes; yields (episode, row) in episode order.

    ``snapshots`` maps each episode in flight to the weights and step count it acts with; it is kept up to
    date (a checkpoint stores it, so a resumed run acts exactly as the straight one).
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    n = config.training.actors
    window = n + 1
    # The first window acts with the weights at the start; a run resumed with the same actor count has its
    # snapshots, one resumed with more actors (or from an in-process run) lacks some: those act with these.
    current = (learner.acting_weights(), learner.steps)
    for e in range(start, start + window):
        snapshots.setdefault(e, current)
    with ProcessPoolExecutor(
        n,
        mp_context=multiprocessing.get_context(_START_METHOD),
        initializer=_actor_init,
        initargs=(config, algo),
    ) as pool:
        futures = {
            e: pool.submit(_actor_episode, e, *snapshots[e])
            for e in range(start, min(start + window, episodes))
        }
        for episode in range(start, episodes):
            outbox, summary, greedy_prob, wall = futures.pop(episode).result()
            t0 = time.perf_counter()
            learner.ingest(outbox)
            snapshots.pop(episode, None)
            nxt = episode + window  # recorded even past the end: a resumed longer run acts with it
            snapshots[nxt] = (learner.acting_weights(), learner.steps)
            if nxt < episodes:
                futures[nxt] = pool.submit(_actor_episode, nxt, *snapshots[nxt])
            row = _row(
                episode,
                summary,
                learner.pop_losses(),
                greedy_prob,
                wall + time.perf_counter() - t0,
                learner.updates,
            )
            yield episode, row


def _run(
    config: ScenarioConfig,
    algo: str,
    episodes: int,
    out_dir: Path,
    learner: DQNLearner,
    start: int,
    prior_wall: float,
    rows: list[dict[str, str]],
    progress: bool,
    checkpoint_every: int,
    snapshots: dict[int, tuple[dict[str, np.ndarray], int]],
) -> dict[str, Any]:
    torch.set_num_threads(config.training.torch_threads)
    limit_blas_threads(config.training.torch_threads)
    ckpt_path, policy_path, csv_path = (
        out_dir / "checkpoint.pt",
        out_dir / "policy.pt",
        out_dir / "history.csv",
    )
    _write_rows(csv_path, rows)  # drop rows of episodes lost after the checkpoint
    evaluate = _Evaluator(config, algo, episodes, out_dir, start)

    def checkpoint(episode: int, wall: float) -> None:
        extra: dict[str, Any] = {"episode": episode, "wall_s": wall}
        if config.training.actors:
            extra["actor_snapshots"] = pack(
                [[e, w, s] for e, (w, s) in sorted(snapshots.items()) if e >= episode]
            )
        learner.save(ckpt_path, include_replay=True, rng_states=_rng_states(), **extra)
        learner.save(policy_path, include_replay=False, episode=episode, wall_s=wall)

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=episodes, initial=start, desc=f"train {algo}", unit="ep", dynamic_ncols=True)
    t_run = time.perf_counter()
    last: dict[str, Any] = {}
    if config.training.actors:
        stream = _episodes_actors(config, learner, start, episodes, snapshots, algo)
    else:
        stream = _episodes_serial(config, learner, start, episodes, snapshots)

    with open(csv_path, "a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CSV_FIELDS)
        for episode, last in stream:
            writer.writerow(last)
            fh.flush()
            done = episode + 1
            evaluate(done, learner)
            if done % checkpoint_every == 0 or done == episodes:
                checkpoint(done, prior_wall + time.perf_counter() - t_run)
            if bar is not None:
                bar.set_postfix(
                    revenue=f"{last['total_revenue']:.1f}",
                    loss=last["mean_loss"] or "-",
                    greedy_prob=f"{last['greedy_prob']:.4f}",
                    refresh=False,
                )
                bar.update(1)
    if bar is not None:
        bar.close()
    plots = plot_history(csv_path, out_dir, algo)
    if evaluate.rows:
        plots.append(plot_eval(evaluate.path, out_dir, algo))
    return {
        "algo": algo,
        "episodes": episodes,
        "resumed_from": start,
        "updates": learner.updates,
        "wall_s": prior_wall + time.perf_counter() - t_run,
        "checkpoint": str(ckpt_path),
        "policy": str(policy_path),
        "csv": str(csv_path),
        "eval_csv": str(evaluate.path) if evaluate.every else None,
        "plots": [str(p) for p in plots],
        "last": last,
    }


def plot_eval(csv_path: Path, out_dir: Path, algo: str) -> Path:
    """Write ``eval.png``: the held-out greedy return (minus makespan) and the Eq. 7 revenue beside it."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    with open(csv_path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    ep = np.array([int(r["episode"]) for r in rows])
    fig = Figure(figsize=(7, 4))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.plot(ep, [float(r["return"]) for r in rows], marker="o", lw=1.2, label="return = - makespan (s)")
    ax.set_xlabel("training episodes")
    ax.set_ylabel("greedy return on held-out seeds (- s)")
    ax2 = ax.twinx()
    ax2.plot(
        ep,
        [float(r["total_revenue"]) for r in rows],
        color="tab:orange",
        lw=1,
        ls="--",
        label="Eq. 7 revenue",
    )
    ax2.set_ylabel("total revenue (sum of Eq. 7)")
    ax.set_title(f"{algo}: greedy evaluation on {rows[0]['seeds']} held-out seeds")
    lines = ax.get_lines() + ax2.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], loc="lower right")
    fig.tight_layout()
    path = Path(out_dir) / "eval.png"
    fig.savefig(path, dpi=90)
    return path


def plot_history(csv_path: Path, out_dir: Path, algo: str, window: int = 100) -> list[Path]:
    """Write ``loss.png`` (Figure 5 for DQN, 6 for improved DQN) and ``revenue.png`` (Figure 7).

    The figures are drawn on their own Agg canvas (``matplotlib.figure.Figure``), not through pyplot:
    matplotlib's global backend, and so the plots of a notebook, are left alone.

    Args:
        csv_path: A ``history.csv`` of :func:`train`.
        out_dir: Where the PNGs go.
        algo: Algorithm name for the titles.
        window: Moving-average window drawn over the raw curves.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    with open(csv_path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return []
    ep = np.array([int(r["episode"]) for r in rows])
    curves = {
        "loss": np.array([float(r["mean_loss"]) if r["mean_loss"] else np.nan for r in rows]),
        "revenue": np.array([float(r["total_revenue"]) for r in rows]),
    }
    figure = {"loss": "Figure 6" if algo == "improved_dqn" else "Figure 5", "revenue": "Figure 7"}
    label = {"loss": "mean loss per episode", "revenue": "total revenue (sum of Eq. 7)"}
    paths = []
    for key, y in curves.items():
        fig = Figure(figsize=(7, 4))
        FigureCanvasAgg(fig)
        ax = fig.subplots()
        ax.plot(ep, y, lw=0.6, alpha=0.5, label="per episode")
        w = min(window, len(y))
        if w > 1:
            valid = np.nan_to_num(y)
            ma = np.convolve(valid, np.ones(w) / w, mode="valid")
            ax.plot(ep[w - 1 :], ma, lw=1.5, label=f"{w}-episode moving average")
        ax.set_xlabel("episode")
        ax.set_ylabel(label[key])
        ax.set_title(f"{figure[key]}-style: {label[key]} of {algo}")
        ax.legend()
        fig.tight_layout()
        path = Path(out_dir) / f"{key}.png"
        fig.savefig(path, dpi=90)
        paths.append(path)
    return paths


def build_parser() -> argparse.ArgumentParser:
    """The ``rmfs train`` argument parser (errors are one paragraph, exit status 2)."""
    p = CommandParser(prog="rmfs train", description="Train DQN / improved DQN inside the RMFS model.")
    p.add_argument("--algo", required=True, choices=sorted(ALGOS), help="learning policy")
    p.add_argument(
        "--episodes", type=positive_int, default=None, help="total episodes (default: training.episodes)"
    )
    p.add_argument("--seed", type=int, default=None, help="run seed (default: the config's)")
    p.add_argument("--config", type=Path, default=None, help="scenario file (TOML, YAML or JSON)")
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a setting, e.g. training.learning_rate=0.0005 or n_robots=20",
    )
    p.add_argument(
        "--out", type=Path, required=True, help="output folder (locked while the training writes it)"
    )
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    p.add_argument("--checkpoint-every", type=positive_int, default=10, help="episodes between checkpoints")
    p.add_argument(
        "--actors",
        type=int,
        default=None,
        metavar="N",
        help="worker processes simulating episodes side by side (default: training.actors, 0: in process)",
    )
    p.add_argument(
        "--device",
        choices=("cpu", "cuda"),
        default=None,
        help="where the learner trains (default: training.device, cpu)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def train_main(argv: list[str] | None = None) -> int:
    """``rmfs train`` entry point; returns the exit status (2 on a usage or config error, one paragraph)."""
    try:
        args = build_parser().parse_args(argv)
        check_output_dir(args.out, "--out")
        overrides = parse_overrides(args.sets)
        if args.seed is not None:
            overrides["seed"] = args.seed
        if args.actors is not None:
            overrides["training.actors"] = args.actors
        if args.device is not None:
            overrides["training.device"] = args.device
        config = (
            ScenarioConfig.load(args.config, **overrides) if args.config else build_config(None, **overrides)
        )
        episodes = args.episodes if args.episodes is not None else config.training.episodes
        result = train(
            config,
            args.algo,
            episodes,
            args.out,
            resume=args.resume,
            progress=not args.no_progress,
            checkpoint_every=args.checkpoint_every,
            option="--out",
        )
    except ValueError as exc:
        text = (
            str(exc)
            if isinstance(exc, CLIError)
            else f"rmfs train: error: {str(exc).removeprefix('train: ')}"
        )
        print(paragraph(text), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            paragraph(
                "rmfs train: interrupted; the last checkpoint in the output folder is kept: run the same "
                "command with --resume to continue from it."
            ),
            file=sys.stderr,
        )
        return 130
    last = result["last"]
    print(
        f"trained {args.algo} for {result['episodes']} episodes ({result['updates']} updates, "
        f"{result['wall_s']:.1f} s); last revenue {last.get('total_revenue', '-')}; policy: "
        f"{result['policy']}"
    )
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(train_main())
