"""The training sweep: every (variant, seed) trained into its own folder, locally or on Ray.

``rmfs train-sweep --algos improved_dqn,dqn --seeds 0,1,2 --episodes N --out DIR [--set KEY=VALUE ...]
[--backend local|ray] [--address ADDR]`` runs :func:`rmfs_agents.experiments.training.train` for every
(variant, seed) into ``DIR/<variant>_s<seed>/``, on a backend of :mod:`rmfs_agents.experiments.backends`.
The variants (:data:`VARIANTS`) are the two algorithms and the two ablations of the improved DQN:
``utilitarian_only`` (``training.prioritized = false``) and ``per_only`` (``training.utilitarian =
false``). A training is a pure function of its config, algorithm and episodes, so a folder holds the same
``history.csv`` (but for ``wall_s``) and the same ``policy.pt`` weights on either backend. A folder that
already holds a finished run (``history.csv`` with every episode and ``policy.pt``) is skipped; an
unfinished one resumes from its checkpoint (``train(..., resume=True)``). On Ray, a worker gets the
run's folder as bytes, trains in a temporary folder and sends every file back, which is written into
``DIR`` as each run finishes: the nodes share no filesystem.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rmfs_agents.config import whole_number
from rmfs_agents.experiments.backends import (
    BACKENDS,
    LocalBackend,
    RayBackend,
    check_backend,
    make_backend,
    parse_seeds,
)
from rmfs_agents.files import atomic_write
from rmfs_agents.overrides import UsageError

__all__ = ["VARIANTS", "finished_run", "run_sweep", "sweep", "sweep_jobs", "sweep_main"]

#: Training variants of the sweep: name -> (algorithm, config overrides); as in benchmarks/bench_training.py.
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "improved_dqn": ("improved_dqn", {}),
    "dqn": ("dqn", {}),
    "utilitarian_only": ("improved_dqn", {"training.prioritized": False}),
    "per_only": ("improved_dqn", {"training.utilitarian": False}),
}


def finished_run(out_dir: str | Path, episodes: int) -> bool:
    """Whether ``out_dir`` holds a finished training of ``episodes`` episodes (a sweep skips it).

    :func:`rmfs_agents.experiments.run_folder.finished_run`, imported on first use (it imports torch), so
    that ``rmfs train-sweep --help`` and ``rmfs protocol --help`` start at once.
    """
    from rmfs_agents.experiments.run_folder import finished_run as finished

    return finished(out_dir, episodes)


def _sweep_job(job: dict[str, Any]) -> dict[str, Any]:
    """One training of the sweep (in a worker): ``train(..., resume=True)``, unless finished there.

    With ``job["files"]`` (the Ray backend) the worker trains in a temporary folder seeded with those
    files (an unfinished run's checkpoint) and returns every file it wrote as bytes (``"files"``), so the
    nodes need no shared filesystem; else it trains in ``job["out"]`` itself.
    """
    import tempfile

    from rmfs_agents.config import build_config
    from rmfs_agents.experiments.training import LOCK_NAME, train

    base = {"variant": job["variant"], "seed": job["seed"], "out": job["out"]}
    cfg = build_config(job["config"], **{**job["overrides"], "seed": job["seed"]})
    if job.get("files") is None:
        out = Path(job["out"])
        if finished_run(out, job["episodes"]):
            return {**base, "skipped": True, "wall_s": None}
        bar = _EPISODES.get("bar") or False  # in this process (serial): the sweep's bar counts episodes
        res = train(cfg, job["algo"], job["episodes"], out, resume=True, progress=bar, option="--out")
        return {**base, "skipped": False, "wall_s": float(res.get("wall_s", float("nan")))}
    with tempfile.TemporaryDirectory(prefix="rmfs-sweep-") as tmp:
        out = Path(tmp) / Path(job["out"]).name
        out.mkdir()
        for name, data in job["files"].items():
            (out / name).write_bytes(data)
        res = train(cfg, job["algo"], job["episodes"], out, resume=True, progress=False, option="--out")
        files = {p.name: p.read_bytes() for p in sorted(out.iterdir()) if p.is_file() and p.name != LOCK_NAME}
    return {**base, "skipped": False, "wall_s": float(res.get("wall_s", float("nan"))), "files": files}


def _write_files(folder: Path, files: dict[str, bytes]) -> None:
    """Write a worker's files into ``folder``, each atomically (:func:`rmfs_agents.files.atomic_write`)."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        if Path(name).name != name or name.startswith("."):
            raise ValueError(f"train-sweep: a worker returned the file name {name!r}, not a plain file name")
        atomic_write(folder / name, data)


def sweep(
    variants: Sequence[str],
    seeds: Sequence[int],
    episodes: int,
    out_dir: str | Path,
    overrides: dict[str, Any] | None = None,
    config: Any = None,
    backend: LocalBackend | RayBackend | None = None,
) -> list[dict[str, Any]]:
    """Train every (variant, seed) into ``out_dir/<variant>_s<seed>/``; finished runs are skipped.

    Args:
        variants: Names from :data:`VARIANTS` (``improved_dqn``, ``dqn``, ``utilitarian_only``, ``per_only``).
        seeds: Training seeds (whole numbers >= 0), each run's ``seed``.
        episodes: Episodes per training (whole number >= 1).
        out_dir: The sweep's folder.
        overrides: Flat or dotted config overrides for every run (``--set``); a variant's own come on top.
        config: A base scenario (a config, a dict or ``None``: the paper's).
        backend: Where the trainings run (default: serial, in this process).

    Returns:
        One row per (variant, seed), variants outer: ``variant``, ``seed``, ``out``, ``skipped``, ``wall_s``.

    Raises:
        ValueError: An unknown variant, a bad seed or episode count, a bad override (checked for every run
            before any training), or ``out_dir`` a file.
    """
    return run_sweep(sweep_jobs(variants, seeds, episodes, out_dir, overrides, config), backend)


#: The progress of a sweep run in this process, which its trainings count their episodes on.
_EPISODES: dict[str, Any] = {}


def run_sweep(
    jobs: list[dict[str, Any]],
    backend: LocalBackend | RayBackend | None = None,
    progress: bool = False,
    desc: str = "rmfs train-sweep",
) -> list[dict]:
    """Run the jobs of :func:`sweep_jobs`; a folder with a finished run is skipped without a dispatch.

    Args:
        jobs: The jobs.
        backend: Where they run (default: serial, in this process).
        progress: Show the progress on stderr in training episodes of the runs to do (a bar on a
            terminal, a line every few seconds elsewhere: :mod:`rmfs_agents.experiments.progress`): episode
            by episode when the runs are in this process, a run's episodes as it finishes otherwise.
        desc: The start of the progress lines.

    Returns:
        One row per job, in job order (see :func:`sweep`).
    """
    from rmfs_agents.experiments.progress import Progress

    rows: list[dict[str, Any] | None] = [None] * len(jobs)
    todo = []
    for i, job in enumerate(jobs):
        if finished_run(job["out"], job["episodes"]):
            rows[i] = {"variant": job["variant"], "seed": job["seed"], "out": job["out"], "skipped": True}
            rows[i]["wall_s"] = None
        else:
            todo.append(i)
    backend = backend or LocalBackend()
    ship = isinstance(backend, RayBackend)  # a Ray worker may sit on another node: files travel by value
    sent = []
    for i in todo:
        job = dict(jobs[i])
        if ship:
            folder = Path(job["out"])
            job["files"] = (
                {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file() and p.name[0] != "."}
                if folder.is_dir()
                else {}
            )
        sent.append(job)

    serial = isinstance(backend, LocalBackend) and (backend.jobs == 1 or len(sent) <= 1)
    bar = Progress(sum(jobs[i]["episodes"] for i in todo), desc, "episodes", enabled=bool(progress and todo))
    runs_done = 0

    def finished(k: int, row: dict[str, Any]) -> None:  # as each run finishes: a killed sweep keeps it
        nonlocal runs_done
        files = row.pop("files", None)
        if files is not None:
            _write_files(Path(jobs[todo[k]]["out"]), files)
        rows[todo[k]] = row
        runs_done += 1
        job = jobs[todo[k]]
        run = f"{runs_done}/{len(todo)}"
        if serial:  # its episodes were counted one by one
            bar.update(0, runs=run)
        else:
            bar.set(bar.n + job["episodes"], runs=run, last=f"{job['variant']}_s{job['seed']}")

    if serial:
        _EPISODES["bar"] = bar if bar.enabled else None
    try:
        backend.map(_sweep_job, sent, on_result=finished)
    finally:
        _EPISODES.pop("bar", None)
        bar.close()
    return rows


def sweep_jobs(
    variants: Sequence[str],
    seeds: Sequence[int],
    episodes: int,
    out_dir: str | Path,
    overrides: dict[str, Any] | None = None,
    config: Any = None,
) -> list[dict[str, Any]]:
    """The jobs of :func:`sweep`, every one checked (its config built) before any training.

    Raises:
        ValueError: See :func:`sweep`.
    """
    from rmfs_agents.config import build_config
    from rmfs_agents.overrides import check_output_dir

    variants = list(variants)
    bad = [v for v in variants if v not in VARIANTS]
    if bad or not variants:
        raise UsageError(f"train-sweep: --algos {bad or variants}: choose among {', '.join(VARIANTS)}")
    if len(set(variants)) != len(variants):
        raise UsageError(f"train-sweep: --algos {variants}: a variant is listed twice")
    seeds = list(seeds)
    if not seeds:
        raise UsageError(f"train-sweep: --seeds {seeds}: expected whole numbers >= 0")
    seeds = [whole_number(s, "train-sweep: --seeds", 0, error=UsageError) for s in seeds]
    if len(set(seeds)) != len(seeds):
        raise UsageError(f"train-sweep: --seeds {seeds}: a seed is listed twice")
    episodes = whole_number(episodes, "train-sweep: --episodes", 1, error=UsageError)
    out = check_output_dir(out_dir, "--out")
    overrides = dict(overrides or {})
    if "seed" in overrides:
        raise UsageError("train-sweep: --set seed=...: the seeds are swept; use --seeds")
    jobs = []
    for v in variants:
        algo, extra = VARIANTS[v]
        for s in seeds:
            build_config(config, **{**overrides, **extra, "seed": s})  # every run's config, before any run
            jobs.append(
                {
                    "variant": v,
                    "algo": algo,
                    "seed": s,
                    "episodes": episodes,
                    "out": str(out / f"{v}_s{s}"),
                    "config": config,
                    "overrides": {**overrides, **extra},
                }
            )
    return jobs


def _list(text: str, kind: type) -> list:
    try:
        return [kind(x.strip()) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list, got {text!r}") from None


def make_sweep_parser() -> argparse.ArgumentParser:
    """The argument parser of ``rmfs train-sweep`` (errors are one paragraph, exit status 2)."""
    from rmfs_agents.overrides import CommandParser, positive_int

    p = CommandParser(
        prog="rmfs train-sweep",
        description="Train every (variant, seed) into DIR/<variant>_s<seed>/, locally or on a Ray cluster; "
        "finished runs are skipped, unfinished ones resume.",
    )
    p.add_argument(
        "--algos",
        type=lambda t: _list(t, str),
        default=["improved_dqn", "dqn"],
        help=f"comma-separated variants among {', '.join(VARIANTS)} (default improved_dqn,dqn)",
    )
    p.add_argument(
        "--seeds",
        type=lambda t: parse_seeds(t, "train-sweep: --seeds"),
        default=[0, 1, 2],
        help="training seeds: a list 0,1,2 and/or ranges 0-19, as in compare and protocol (default 0,1,2)",
    )
    p.add_argument("--episodes", type=positive_int, required=True, help="episodes per training")
    p.add_argument("--out", required=True, metavar="DIR", help="the sweep's folder")
    p.add_argument("--config", metavar="FILE", help="scenario file (.toml, .yaml or .json)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="config override for every run (repeatable), e.g. --set n_robots=20",
    )
    p.add_argument(
        "--backend", choices=BACKENDS, default="local", help="where the runs execute (default local)"
    )
    p.add_argument(
        "--address",
        default=None,
        help="Ray head node HOST:PORT (with --backend ray; default: start a local Ray)",
    )
    p.add_argument(
        "--jobs",
        type=positive_int,
        default=None,
        help="local worker processes (default 1); with --backend ray and no --address, the local Ray's CPUs",
    )
    p.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress on stderr (else a bar on a terminal, a line every few seconds in a log)",
    )
    return p


def sweep_main(argv: list[str]) -> int:
    """Entry point of ``rmfs train-sweep`` (bad input raises ``ValueError``: one paragraph, exit status 2)."""
    from rmfs_agents.config import ScenarioConfig
    from rmfs_agents.experiments.training import require_torch
    from rmfs_agents.overrides import parse_overrides

    args = make_sweep_parser().parse_args(argv)
    require_torch("rmfs train-sweep")
    overrides = parse_overrides(args.set)
    config = ScenarioConfig.load(args.config) if args.config else None
    jobs = sweep_jobs(args.algos, args.seeds, args.episodes, args.out, overrides, config)  # before Ray starts
    check_backend(args.backend, args.address)
    if all(finished_run(j["out"], j["episodes"]) for j in jobs):  # nothing to run: no Ray to start
        args.backend, args.address = "local", None
    with make_backend(args.backend, args.address, args.jobs) as backend:
        rows = run_sweep(jobs, backend, progress=not args.no_progress)
    for r in rows:
        what = "already finished, skipped" if r["skipped"] else f"trained in {r['wall_s']:.1f} s"
        print(f"{r['variant']} seed {r['seed']}: {what} -> {r['out']}")
    print(f"rmfs train-sweep: {len(rows)} runs in {args.out} ({sum(r['skipped'] for r in rows)} skipped)")
    sys.stdout.flush()
    return 0
