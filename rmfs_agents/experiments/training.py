"""The training loop: episodes of the real :class:`~rmfs_agents.model.RMFSModel` with a learning policy.

``rmfs train --algo improved_dqn|dqn [--episodes N] [--seed S] [--config FILE] [--set key=value ...]
--out DIR [--resume]`` (entry point :func:`train_main`; Python: :func:`train`) writes ``history.csv``,
``checkpoint.pt``, ``policy.pt`` and the plots into ``DIR``; the files of a run, its lock and the checks
made before the first episode (nothing in ``DIR`` is touched if one fails) are described and kept in
:mod:`rmfs_agents.experiments.run_folder`, the plots are drawn by
:mod:`rmfs_agents.experiments.training_plots`.

With ``training.eval_every = k`` (off by default), every ``k`` episodes a greedy evaluation of the current
network runs on ``training.eval_seeds`` held-out seeds (:func:`heldout_seeds`, never a training episode's
seed) into ``eval.csv``; with ``training.eval_early_every = j`` and ``eval_early_until = m`` also every
``j`` episodes up to episode ``m`` (e.g. 5 up to 50: the early learning curve;
:meth:`~rmfs_agents.config.TrainingConfig.evaluates_after`). Its return is minus the mean
**energy-neutral makespan** (the makespan plus the charger time to give back what the cycle borrowed from
the batteries, ``docs/scenario.md``), the plain makespan, the energy borrowed and the mean Eq. 7 revenue
beside it; an incomplete cycle counts with its elapsed time (plus its payback). ``history.csv`` carries
each training episode's energy-neutral makespan beside its makespan. The evaluation draws on no generator
of the training, so a run's weights are the same with or without it.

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
lost episodes; the final weights are identical to an uninterrupted run's. The network and replay sizes
are bounded (:func:`policies.learning.checkpoint.check_sizes`).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from rmfs_agents.config import ConfigError, ScenarioConfig, build_config, whole_number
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
    "heldout_spans",
    "plot_history",
    "train",
    "train_main",
]

if TYPE_CHECKING:  # imported by _load() on first use, so that ``rmfs train --help`` starts in a blink
    import torch

    from policies.learning.checkpoint import CheckpointError, pack, unpack
    from policies.learning.dqn import DQNLearner, DQNPolicy, ImprovedDQNPolicy, load_checkpoint
    from policies.learning.networks import limit_blas_threads
    from rmfs_agents.experiments.run_folder import (
        CSV_FIELDS,
        EVAL_FIELDS,
        LOCK_NAME,
        RESULT_FILES,
        RunFolder,
        check_compatible,
        restore_rng_states,
        rng_states,
    )
    from rmfs_agents.experiments.training_plots import plot_eval, plot_history
    from rmfs_agents.model import RMFSModel

    #: The learning policies by algorithm name (set by :func:`_load`).
    ALGOS: dict[str, type[DQNLearner]] = {"improved_dqn": ImprovedDQNPolicy, "dqn": DQNPolicy}

#: The algorithms ``train`` takes (the keys of :data:`ALGOS`, known without importing torch).
ALGO_NAMES = ("dqn", "improved_dqn")
#: The names :func:`_load` puts into this module (torch, the learners, the model, the run folder).
_LAZY = frozenset(
    {
        "torch",
        "CheckpointError",
        "pack",
        "unpack",
        "DQNLearner",
        "DQNPolicy",
        "ImprovedDQNPolicy",
        "load_checkpoint",
        "limit_blas_threads",
        "CSV_FIELDS",
        "EVAL_FIELDS",
        "LOCK_NAME",
        "RESULT_FILES",
        "RunFolder",
        "check_compatible",
        "restore_rng_states",
        "rng_states",
        "plot_eval",
        "plot_history",
        "RMFSModel",
        "ALGOS",
    }
)


def _load() -> None:
    """Import what a training needs (torch, mesa, the learners) into this module, once.

    Importing this module stays cheap (``rmfs train --help``, bad flags refused at once); every entry point
    that trains calls this first.
    """
    if "ALGOS" in globals():
        return
    import torch

    from policies.learning.checkpoint import CheckpointError, pack, unpack
    from policies.learning.dqn import DQNLearner, DQNPolicy, ImprovedDQNPolicy, load_checkpoint
    from policies.learning.networks import limit_blas_threads
    from rmfs_agents.experiments import run_folder, training_plots
    from rmfs_agents.model import RMFSModel

    names = dict(
        torch=torch,
        CheckpointError=CheckpointError,
        pack=pack,
        unpack=unpack,
        DQNLearner=DQNLearner,
        DQNPolicy=DQNPolicy,
        ImprovedDQNPolicy=ImprovedDQNPolicy,
        load_checkpoint=load_checkpoint,
        limit_blas_threads=limit_blas_threads,
        plot_eval=training_plots.plot_eval,
        plot_history=training_plots.plot_history,
        RMFSModel=RMFSModel,
    )
    for name in ("CSV_FIELDS", "EVAL_FIELDS", "LOCK_NAME", "RESULT_FILES", "RunFolder", "check_compatible"):
        names[name] = getattr(run_folder, name)
    names["restore_rng_states"] = run_folder.restore_rng_states
    names["rng_states"] = run_folder.rng_states
    names["ALGOS"] = {"improved_dqn": ImprovedDQNPolicy, "dqn": DQNPolicy}
    globals().update(names)


def require_torch(command: str) -> None:
    """Load what a training needs, or refuse ``command`` with the install command of torch.

    Raises:
        CLIError: torch is not installed (one paragraph naming the ``learn`` extra and the CPU index).
    """
    try:
        _load()
    except ModuleNotFoundError as exc:
        if (exc.name or "").partition(".")[0] != "torch":
            raise
        from policies.base import TORCH_INSTALL

        raise CLIError(
            f"{command}: this command needs torch (the 'learn' extra), which is not installed. "
            f"Install it: {TORCH_INSTALL}"
        ) from None


def __getattr__(name: str) -> Any:
    """The lazily imported names (:data:`ALGOS`, :data:`CSV_FIELDS`, ...), loaded on first use."""
    if name in _LAZY:
        _load()
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


#: The weights and learner step count an episode in flight acts with (``--actors``), by episode.
Snapshots = dict[int, tuple[dict[str, np.ndarray], int]]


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


# ---------------------------------------------------------------------------------- the run
def train(
    config: ScenarioConfig | dict[str, Any] | None,
    algo: str,
    episodes: int,
    out_dir: str | Path,
    resume: bool = False,
    progress: bool | Any = True,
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
        progress: Show the progress on stderr (episode, revenue, loss, greedy probability, ETA): a bar on a
            terminal, a line every few seconds elsewhere (:mod:`rmfs_agents.experiments.progress`); or a
            :class:`~rmfs_agents.experiments.progress.Progress` of a caller to count the episodes with.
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
    if algo not in ALGO_NAMES:
        raise UsageError(f"train: unknown algo {algo!r}; choose one of {', '.join(ALGO_NAMES)}")
    _load()
    episodes = whole_number(episodes, "episodes", 1)
    checkpoint_every = whole_number(checkpoint_every, "checkpoint_every", 1)
    if config is not None and not isinstance(config, ScenarioConfig | dict):
        raise ConfigError(f"config = {config!r}: expected a ScenarioConfig, a dict or None")
    config = build_config(config, **{"training.episodes": episodes})
    if config.training.device == "cuda" and not torch.cuda.is_available():
        raise UsageError(
            "train: training.device = 'cuda' (--device cuda), but torch sees no CUDA GPU on this machine "
            f"(torch {torch.__version__}, torch.cuda.is_available() is False); use --device cpu"
        )
    folder = RunFolder(out_dir, option)
    folder.lock()
    try:
        begin = _prepare(config, algo, episodes, folder, resume)
    except BaseException:
        folder.unlock(refused=True)  # leave no trace of a refused run
        raise
    try:
        return _run(config, algo, episodes, folder, begin, progress, checkpoint_every)
    finally:
        folder.unlock()


class _Start(NamedTuple):
    """Where a run starts: what :func:`_prepare` loaded and :func:`_run` continues."""

    learner: DQNLearner
    #: The first episode to run.
    episode: int
    #: Wall seconds of the run so far.
    prior_wall: float
    #: The ``history.csv`` rows to keep.
    rows: list[dict[str, str]]
    #: With actors: the weights each episode in flight at the checkpoint acts with.
    snapshots: Snapshots


def _actor_snapshots(
    state: dict[str, Any], config: ScenarioConfig, start: int, episodes: int, source: str
) -> Snapshots:
    """The weights the episodes in flight at a checkpoint act with (empty without actors on both sides)."""
    saved_actors = int(((state.get("scenario") or {}).get("training") or {}).get("actors", 0))
    if not (config.training.actors and start < episodes and saved_actors):
        return {}
    if "actor_snapshots" not in state:
        raise CheckpointError(f"{source} lacks actor_snapshots, which training.actors > 0 needs")
    snapshots = {int(e): (w, int(st)) for e, w, st in unpack(state["actor_snapshots"])}
    window = min(saved_actors, config.training.actors) + 1  # the episodes the saved run had in flight
    lacking = sorted(set(range(start, start + window)) - set(snapshots))
    if lacking:
        raise CheckpointError(f"{source}: actor_snapshots lacks the weights of episode(s) {lacking}")
    return snapshots


def _prepare(config: ScenarioConfig, algo: str, episodes: int, folder: RunFolder, resume: bool) -> _Start:
    """Every check and load before the first episode; writes nothing (but sets the RNGs of a resume)."""
    folder.refuse_foreign_results(resume)
    learner = ALGOS[algo](
        learning=True, training=config.training, seed=config.seed, scenario=config.to_dict()
    )
    start, prior_wall, snapshots = 0, 0.0, {}
    if folder.checkpoint.exists():
        state = load_checkpoint(folder.checkpoint)
        start, prior_wall = folder.check_resume(state, config, algo, episodes)
        snapshots = _actor_snapshots(state, config, start, episodes, folder.source)
        learner.load_state_dict(state, folder.source)
        restore_rng_states(state["rng_states"])
    return _Start(learner, start, prior_wall, folder.read_rows(start), snapshots)


def _run(
    config: ScenarioConfig,
    algo: str,
    episodes: int,
    folder: RunFolder,
    begin: _Start,
    progress: bool | Any,
    checkpoint_every: int,
) -> dict[str, Any]:
    """Run the episodes from ``begin`` on: CSV rows, evaluations, checkpoints, plots; returns the summary."""
    learner, start, prior_wall, snapshots = begin.learner, begin.episode, begin.prior_wall, begin.snapshots
    torch.set_num_threads(config.training.torch_threads)
    limit_blas_threads(config.training.torch_threads)
    folder.write_rows(begin.rows)  # drop rows of episodes lost after the checkpoint
    evaluate = _Evaluator(config, algo, episodes, folder, start)

    def checkpoint(episode: int, wall: float) -> None:
        extra: dict[str, Any] = {"episode": episode, "wall_s": wall}
        if config.training.actors:
            extra["actor_snapshots"] = pack(
                [[e, w, s] for e, (w, s) in sorted(snapshots.items()) if e >= episode]
            )
        learner.save(folder.checkpoint, include_replay=True, rng_states=rng_states(), **extra)
        learner.save(folder.policy, include_replay=False, episode=episode, wall_s=wall)

    from rmfs_agents.experiments.progress import Progress

    if isinstance(progress, Progress):  # a caller's (rmfs train-sweep): it counts our episodes with its own
        bar, own_bar = progress, False
        bar.update(start, timed=False)
    else:
        bar = Progress(episodes, f"rmfs train {algo}", "episodes", enabled=bool(progress), initial=start)
        own_bar = True
    t_run = time.perf_counter()
    last: dict[str, Any] = {}
    if config.training.actors:
        stream = _episodes_actors(config, learner, start, episodes, snapshots, algo)
    else:
        stream = _episodes_serial(config, learner, start, episodes, snapshots)

    with folder.appending_rows() as append_row:
        for episode, last in stream:
            append_row(last)
            done = episode + 1
            evaluate(done, learner)
            if done % checkpoint_every == 0 or done == episodes:
                checkpoint(done, prior_wall + time.perf_counter() - t_run)
            bar.update(
                1,
                revenue=f"{last['total_revenue']:.1f}",
                loss=last["mean_loss"] or "-",
                greedy_prob=f"{last['greedy_prob']:.4f}",
            )
    if own_bar:
        bar.close()
    plots = plot_history(folder.history, folder.path, algo)
    if evaluate.rows:
        plots.append(plot_eval(evaluate.path, folder.path, algo))
    return {
        "algo": algo,
        "episodes": episodes,
        "resumed_from": start,
        "updates": learner.updates,
        "wall_s": prior_wall + time.perf_counter() - t_run,
        "checkpoint": str(folder.checkpoint),
        "policy": str(folder.policy),
        "csv": str(folder.history),
        "eval_csv": str(evaluate.path) if evaluate.enabled else None,
        "plots": [str(p) for p in plots],
        "last": last,
    }


# ---------------------------------------------------------------------------------- the episodes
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
        initargs=(config, algo, os.getpid()),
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


def _row(
    episode: int, summary: dict[str, Any], losses: list[float], greedy_prob: float, wall: float, updates: int
) -> dict[str, Any]:
    """The ``history.csv`` row (:data:`CSV_FIELDS`) of a finished episode."""
    return {
        "episode": episode,
        "total_revenue": round(summary["total_revenue"], 6),
        "mean_loss": round(float(np.mean(losses)), 8) if losses else "",
        "greedy_prob": round(greedy_prob, 6),
        "makespan_s": summary["makespan_s"],
        "energy_neutral_makespan_s": _rounded(summary.get("energy_neutral_makespan_s")),
        "conflicts": summary["conflicts"],
        "wall_s": round(wall, 4),
        "complete": int(summary["complete"]),
        "decision_epochs": summary["decision_epochs"],
        "updates": updates,
    }


def _rounded(value: float | None) -> float | str:
    """A CSV cell of a float that may be missing (``""``), rounded to 6 decimals."""
    return "" if value is None else round(float(value), 6)


def heldout_spans(summary: dict[str, Any]) -> tuple[float, float]:
    """``(makespan, energy-neutral makespan)`` of a held-out cycle; an incomplete one counts its elapsed time.

    The energy-neutral one adds the charger time to give back what the cycle borrowed from the batteries
    (``energy_payback_s``), also when the cycle is incomplete.
    """
    span = float(summary["makespan_s"] if summary["complete"] else summary["elapsed_s"])
    return span, span + float(summary.get("energy_payback_s") or 0.0)


# ---------------------------------------------------------------------------------- actor processes
_SUMMARY_KEYS = (
    "total_revenue",
    "makespan_s",
    "energy_neutral_makespan_s",
    "conflicts",
    "complete",
    "decision_epochs",
    "elapsed_s",
)

#: How actor processes start: forked where the platform can (no second import of torch; the workers only
#: run numpy inference, as PyTorch's own DataLoader workers do), spawned elsewhere.
_START_METHOD = "fork" if sys.platform.startswith("linux") else "spawn"

#: The actor of a worker process (set by :func:`_actor_init`).
_ACTOR: dict[str, Any] = {}


def _actor_init(config: ScenarioConfig, algo: str, parent_pid: int | None = None) -> None:
    """Worker-process set-up: one torch thread and a learner in actor mode (CPU, no replay use).

    A worker ignores Ctrl-C: the main process stops the pool (and says how to resume), so an interrupt
    prints no traceback per worker. It dies with the training process, even one killed with ``kill -9``
    (:func:`~rmfs_agents.experiments.backends.die_with_parent`).
    """
    import signal

    from rmfs_agents.experiments.backends import worker_init

    worker_init(parent_pid)  # dies with the training process; collector frozen after start-up
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _load()  # a spawned worker imports this module afresh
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


# ---------------------------------------------------------------------------------- greedy evaluations
class _Evaluator:
    """Greedy evaluations of the learner's current network on the held-out seeds (``eval.csv``)."""

    def __init__(
        self, config: ScenarioConfig, algo: str, episodes: int, folder: RunFolder, start: int
    ) -> None:
        t = config.training
        self.enabled, self.config, self.folder = t.evaluates, config, folder
        self.path = folder.eval_csv
        self.rows = folder.read_eval_rows(start) if self.enabled else []
        if not self.enabled:
            return
        self.seeds = heldout_seeds(config.seed, t.eval_seeds, episodes)
        training = t.model_copy(update={"device": "cpu"})
        self.policy = ALGOS[algo](learning=True, training=training, seed=0)
        self.policy.learning = False  # greedy; no pretrained file is loaded for a learning=True build
        folder.write_eval_rows(self.rows)

    def __call__(self, done: int, learner: DQNLearner) -> None:
        """Evaluate after episode ``done - 1`` if the schedule says so (``evaluates_after``)."""
        if not self.config.training.evaluates_after(done):
            return
        t0 = time.perf_counter()
        with torch.no_grad():
            self.policy.online.load_state_dict(learner.online.state_dict())
        self.policy.online.mark_stale()
        spans, neutral, borrowed, revenue, complete, conflicts = [], [], [], [], 0, []
        for s in self.seeds:
            summary = RMFSModel(self.config, policy=self.policy, seed=s).run()
            complete += int(summary["complete"])
            span, en = heldout_spans(summary)
            spans.append(span)
            neutral.append(en)
            borrowed.append(float(summary.get("energy_borrowed_pct") or 0.0))
            revenue.append(summary["total_revenue"])
            conflicts.append(summary["conflicts"])
        row = {
            "episode": done,
            "return": round(-float(np.mean(neutral)), 6),
            "makespan_s": round(float(np.mean(spans)), 6),
            "energy_neutral_makespan_s": round(float(np.mean(neutral)), 6),
            "energy_borrowed_pct": round(float(np.mean(borrowed)), 6),
            "total_revenue": round(float(np.mean(revenue)), 6),
            "complete": complete,
            "seeds": len(self.seeds),
            "conflicts": round(float(np.mean(conflicts)), 6),
            "wall_s": round(time.perf_counter() - t0, 4),
        }
        self.rows.append(row)
        self.folder.append_eval_row(row)


# ---------------------------------------------------------------------------------- command line
#: ``rmfs train`` with no flags runs the recipe of the shipped checkpoint (``rmfs_agents/data/README.md``,
#: "How they were made"): this algorithm, ...
RECIPE_ALGO = "improved_dqn"
#: ... these episodes (per algorithm: the shipped improved DQN 300, the shipped DQN 600), ...
RECIPE_EPISODES = {"improved_dqn": 300, "dqn": 600}
#: ... these settings, each unless ``--set`` or the ``--config`` file gives it (on ``--resume``: the
#: resumed run's own value), ...
RECIPE_SETTINGS: dict[str, Any] = {
    "training.obs_version": 2,  # the shipped checkpoint's schema (3 measured no better; docs/results.md)
    "training.warm_start_episodes": 50,
    "training.work_conserving": True,
    "training.eval_every": 50,
    "training.eval_seeds": 4,
}
#: ... and a checkpoint every 50 episodes; the seed is the config's (0). ``train()`` in Python keeps the
#: config's defaults (the paper's Table 1).
RECIPE_CHECKPOINT_EVERY = 50
#: Where ``rmfs train`` writes without ``--out``.
DEFAULT_OUT = "runs/train_{algo}"


def build_parser() -> argparse.ArgumentParser:
    """The ``rmfs train`` argument parser (errors are one paragraph, exit status 2)."""
    p = CommandParser(
        prog="rmfs train",
        description="Train DQN / improved DQN inside the RMFS model. With no flags: the recipe of the "
        f"shipped checkpoint (rmfs_agents/data/README.md): --algo {RECIPE_ALGO} --episodes "
        f"{RECIPE_EPISODES[RECIPE_ALGO]} --checkpoint-every {RECIPE_CHECKPOINT_EVERY} "
        + " ".join(f"--set {k}={str(v).lower()}" for k, v in RECIPE_SETTINGS.items())
        + "; a --set or --config setting replaces the recipe's.",
    )
    p.add_argument(
        "--algo",
        default=RECIPE_ALGO,
        choices=ALGO_NAMES,
        help=f"learning policy (default {RECIPE_ALGO})",
    )
    p.add_argument(
        "--episodes",
        type=positive_int,
        default=None,
        help="total episodes (default: training.episodes if --set or --config gives it, else the recipe's: "
        + ", ".join(f"{n} for {a}" for a, n in RECIPE_EPISODES.items())
        + ")",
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
        "--out",
        type=Path,
        default=None,
        help=f"output folder (locked while training writes it; default {DEFAULT_OUT.format(algo='ALGO')})",
    )
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    p.add_argument(
        "--checkpoint-every",
        type=positive_int,
        default=RECIPE_CHECKPOINT_EVERY,
        help=f"episodes between checkpoints (default {RECIPE_CHECKPOINT_EVERY})",
    )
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
    p.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress on stderr (else a bar on a terminal, a line every few seconds in a log)",
    )
    return p


def _stored_settings(out: Path) -> dict[str, Any]:
    """The recipe settings of the run in ``out`` that ``--resume`` continues (``{}``: none readable)."""
    _load()
    try:
        scenario = load_checkpoint(out / "checkpoint.pt").get("scenario") or {}
    except Exception:  # noqa: BLE001 - an unusable checkpoint is reported by train(), with its reason
        return {}
    stored = {}
    for key in RECIPE_SETTINGS:
        section, _, field = key.partition(".")
        if field in (scenario.get(section) or {}):
            stored[key] = scenario[section][field]
    return stored


def recipe_config(args: argparse.Namespace) -> tuple[ScenarioConfig, int]:
    """The config and episodes of ``rmfs train``: the flags, the ``--config`` file, then the recipe.

    A setting of :data:`RECIPE_SETTINGS` that neither ``--set`` nor the file gives takes the recipe's
    value (or, with ``--resume`` of a run in ``--out``, that run's own); ``--episodes`` defaults to
    ``training.episodes`` if ``--set`` or the file gives it, else to :data:`RECIPE_EPISODES`.

    Returns:
        ``(config, episodes)``.
    """
    overrides = parse_overrides(args.sets)
    if args.seed is not None:
        overrides["seed"] = args.seed
    if args.actors is not None:
        overrides["training.actors"] = args.actors
    if args.device is not None:
        overrides["training.device"] = args.device
    config = ScenarioConfig.load(args.config, **overrides) if args.config else build_config(None, **overrides)
    given = {f"training.{f}" for f in config.training.model_fields_set}
    stored = _stored_settings(Path(args.out)) if args.resume else {}
    recipe = {k: stored.get(k, v) for k, v in RECIPE_SETTINGS.items() if k not in given}
    if recipe:
        config = build_config(config, **recipe)
    if args.episodes is not None:
        episodes = args.episodes
    elif "training.episodes" in given:
        episodes = config.training.episodes
    else:
        episodes = RECIPE_EPISODES[args.algo]
    return config, episodes


def train_main(argv: list[str] | None = None) -> int:
    """``rmfs train`` entry point; returns the exit status (2 on a usage or config error, one paragraph)."""
    try:
        args = build_parser().parse_args(argv)
        require_torch("rmfs train")
        if args.out is None:
            args.out = Path(DEFAULT_OUT.format(algo=args.algo))
        check_output_dir(args.out, "--out")
        config, episodes = recipe_config(args)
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
