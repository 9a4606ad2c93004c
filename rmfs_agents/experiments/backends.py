"""Where runs execute: this machine (:class:`LocalBackend`) or a Ray cluster (:class:`RayBackend`).

A backend maps a module-level function over a list of jobs and returns the results **in job order**,
whatever order they finish in, so a comparison or a sweep is the same table on one core, on several
processes or on a cluster. ``rmfs compare --backend ray`` (:mod:`rmfs_agents.experiments.compare`) and
``rmfs train-sweep`` (:func:`sweep`, :func:`sweep_main`, here) use them.

Ray is the optional extra ``distributed`` (``pip install -e '.[distributed]'``) and is imported only when
a :class:`RayBackend` is made; without it, ``--backend ray`` is refused with that install command. With
``address=None`` a :class:`RayBackend` uses the Ray already initialised in this process, else starts a
local one (and shuts it down on :meth:`RayBackend.close`); with ``address="HOST:PORT"`` (or ``"auto"``)
it joins a running cluster (``ray start --head`` on the head node). ``docs/distributed.md`` says how to
run on a real cluster.

**Training sweep.** ``rmfs train-sweep --algos improved_dqn,dqn --seeds 0,1,2 --episodes N --out DIR
[--set KEY=VALUE ...] [--backend local|ray] [--address ADDR]`` runs
:func:`rmfs_agents.experiments.training.train` for every (variant, seed) into ``DIR/<variant>_s<seed>/``. The
variants
(:data:`VARIANTS`) are the two algorithms and the two ablations of the improved DQN:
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
import csv
import re
import socket
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from rmfs_agents.overrides import UsageError

__all__ = [
    "BACKENDS",
    "RAY_INSTALL",
    "VARIANTS",
    "LocalBackend",
    "RayBackend",
    "check_address",
    "check_backend",
    "finished_run",
    "make_backend",
    "sweep",
    "sweep_main",
]

#: The backends a command accepts (``--backend``).
BACKENDS = ("local", "ray")
#: How to install Ray (the ``distributed`` extra).
RAY_INSTALL = "pip install -e '.[distributed]' (in the repository root, on every node of the cluster)"
#: Training variants of the sweep: name -> (algorithm, config overrides); as in benchmarks/bench_training.py.
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "improved_dqn": ("improved_dqn", {}),
    "dqn": ("dqn", {}),
    "utilitarian_only": ("improved_dqn", {"training.prioritized": False}),
    "per_only": ("improved_dqn", {"training.utilitarian": False}),
}
_ADDRESS = re.compile(r"^(?:ray://)?(?P<host>\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]+):(?P<port>\d{1,5})$")

Callback = Callable[[int, Any], None]


class LocalBackend:
    """Runs jobs on this machine: in this process (``jobs=1``) or on ``jobs`` spawned worker processes.

    Args:
        jobs: Worker processes (1: serial, in this process).
    """

    name = "local"

    def __init__(self, jobs: int = 1) -> None:
        if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
            raise UsageError(f"jobs = {jobs!r}: expected a whole number >= 1")
        self.jobs = jobs

    def map(self, fn: Callable[[Any], Any], jobs: Sequence[Any], on_result: Callback | None = None) -> list:
        """``[fn(job) for job in jobs]``, in job order.

        Args:
            fn: A module-level function (picklable by reference) of one job.
            jobs: The jobs (picklable).
            on_result: Called as ``on_result(index, result)`` as each job finishes, in job order.

        Returns:
            The results, in the order of ``jobs``.
        """
        jobs = list(jobs)
        out = []
        if self.jobs == 1 or len(jobs) <= 1:
            for i, job in enumerate(jobs):
                out.append(fn(job))
                if on_result is not None:
                    on_result(i, out[-1])
            return out
        import multiprocessing

        with multiprocessing.get_context("spawn").Pool(min(self.jobs, len(jobs))) as pool:
            for i, result in enumerate(pool.imap(fn, jobs)):
                out.append(result)
                if on_result is not None:
                    on_result(i, result)
        return out

    def close(self) -> None:
        """Nothing to release."""

    def __enter__(self) -> LocalBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _import_ray(option: str = "--backend ray"):
    try:
        import ray
    except ImportError:
        raise UsageError(
            f"{option}: Ray is not installed in this environment (the 'distributed' extra). "
            f"Install it: {RAY_INSTALL}"
        ) from None
    return ray


def check_address(address: str | None, option: str = "--address") -> str | None:
    """Check a Ray address before connecting: ``"auto"``, ``HOST:PORT`` or ``ray://HOST:PORT``, reachable.

    Args:
        address: The address (``None``: none, a local Ray).
        option: The option that named it, for the message.

    Returns:
        The address, stripped.

    Raises:
        UsageError: A malformed address, a port out of range, or no server listening there (checked with a
            TCP connection of a few seconds, so a typo fails fast instead of in Ray's long retry loop).
    """
    if address is None:
        return None
    if not isinstance(address, str) or not address.strip():
        raise UsageError(f"{option} = {address!r}: expected HOST:PORT of a Ray head node (or 'auto')")
    address = address.strip()
    if address == "auto":
        return address
    m = _ADDRESS.match(address)
    if not m or not 0 < int(m["port"]) < 65536:
        raise UsageError(
            f"{option} = {address!r}: expected HOST:PORT of a Ray head node, e.g. 10.0.0.5:6379 "
            "(or ray://HOST:10001 for Ray Client, or 'auto' for the cluster this node belongs to)"
        )
    host = m["host"].strip("[]")
    try:
        with socket.create_connection((host, int(m["port"])), timeout=3):
            pass
    except OSError as exc:
        raise UsageError(
            f"{option} = {address!r}: no Ray head node answers there ({exc.strerror or exc}). Start one with "
            "'ray start --head --port=6379' on the head node, and check the host, the port and the firewall"
        ) from None
    return address


class RayBackend:
    """Runs every job as a Ray task (one CPU each); results come back in job order.

    Args:
        address: A running cluster's address (``HOST:PORT``, ``ray://HOST:PORT`` or ``"auto"``); ``None``:
            the Ray already initialised in this process, else a new local one.
        num_cpus: CPUs of a local Ray started here (``None``: all); ignored when joining a cluster.
        option: The option that named the address, for messages.

    Raises:
        UsageError: Ray is not installed (the message names ``pip install -e '.[distributed]'``), or the
            address is malformed or unreachable (:func:`check_address`).
    """

    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None, option: str = "--address"):
        ray = _import_ray()
        address = check_address(address, option)
        if num_cpus is not None and (
            isinstance(num_cpus, bool) or not isinstance(num_cpus, int) or num_cpus < 1
        ):
            raise UsageError(f"num_cpus = {num_cpus!r}: expected a whole number >= 1")
        self._ray = ray
        self._owned = False
        if ray.is_initialized():
            if address is not None:
                raise UsageError(
                    f"{option} = {address!r}: this process is already connected to a Ray cluster; "
                    "leave out the address to use it"
                )
        else:
            import logging

            kwargs: dict[str, Any] = {
                "include_dashboard": False,
                "log_to_driver": False,
                "logging_level": logging.WARNING,
            }
            if address is None:
                kwargs["num_cpus"] = num_cpus
            try:
                ray.init(address=address, **kwargs)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise UsageError(f"{option} = {address!r}: Ray could not connect or start: {exc}") from None
            self._owned = True

    def map(self, fn: Callable[[Any], Any], jobs: Sequence[Any], on_result: Callback | None = None) -> list:
        """``[fn(job) for job in jobs]`` as Ray tasks, in job order whatever order they finish in.

        Args:
            fn: A module-level function of one job (workers import it from the installed package).
            jobs: The jobs (picklable).
            on_result: Called as ``on_result(index, result)`` as each job finishes (completion order).

        Returns:
            The results, in the order of ``jobs``.

        Raises:
            Exception: The first failed job's own exception (not Ray's wrapper).
        """
        ray = self._ray
        remote = ray.remote(num_cpus=1, max_retries=0)(fn)
        refs = [remote.remote(job) for job in jobs]
        index = {ref: i for i, ref in enumerate(refs)}
        out: list[Any] = [None] * len(refs)
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    try:
                        result = ray.get(ref)
                    except ray.exceptions.RayTaskError as exc:
                        cause = getattr(exc, "cause", None)
                        raise (cause if isinstance(cause, BaseException) else exc) from None
                    out[index[ref]] = result
                    if on_result is not None:
                        on_result(index[ref], result)
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
        return out

    def close(self) -> None:
        """Stop the local Ray this backend started, or leave the cluster it joined (which keeps running).

        A Ray initialised before this backend is left as it was.
        """
        if self._owned and self._ray.is_initialized():
            self._ray.shutdown()
        self._owned = False

    def __enter__(self) -> RayBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def check_backend(backend: str, address: str | None = None, option: str = "--backend") -> None:
    """Check a backend choice without starting anything: the name, an address only with Ray, Ray there.

    Raises:
        UsageError: An unknown backend, an address without ``ray``, Ray missing, a bad address.
    """
    if backend not in BACKENDS:
        raise UsageError(f"{option} = {backend!r}: choose one of {', '.join(BACKENDS)}")
    if backend == "local" and address is not None:
        raise UsageError(f"--address = {address!r} needs --backend ray (the backend is {backend!r})")
    if backend == "ray":
        _import_ray()
        check_address(address)


def make_backend(
    backend: str, address: str | None = None, jobs: int | None = None, option: str = "--backend"
) -> LocalBackend | RayBackend:
    """The backend named ``backend`` (``"local"`` or ``"ray"``).

    Args:
        backend: ``"local"`` or ``"ray"``.
        address: Ray address (only with ``"ray"``).
        jobs: Local worker processes; with ``"ray"`` and no address, the CPUs of the local Ray.
        option: The option that named the backend, for messages.

    Returns:
        A backend; use it as a context manager (a local Ray it started is shut down at the end).

    Raises:
        UsageError: See :func:`check_backend`.
    """
    check_backend(backend, address, option)
    if backend == "local":
        return LocalBackend(1 if jobs is None else jobs)
    return RayBackend(address, num_cpus=jobs)


# --------------------------------------------------------------------------------------------- sweep


def finished_run(out_dir: str | Path, episodes: int) -> bool:
    """Whether ``out_dir`` holds a finished training of ``episodes`` episodes.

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
        res = train(cfg, job["algo"], job["episodes"], out, resume=True, progress=False, option="--out")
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
    """Write a worker's files into ``folder``, each atomically (a temporary file, then ``os.replace``)."""
    import os

    folder.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        if Path(name).name != name or name.startswith("."):
            raise ValueError(f"train-sweep: a worker returned the file name {name!r}, not a plain file name")
        tmp = folder / f".{name}.tmp"
        tmp.write_bytes(data)
        os.replace(tmp, folder / name)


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


def run_sweep(jobs: list[dict[str, Any]], backend: LocalBackend | RayBackend | None = None) -> list[dict]:
    """Run the jobs of :func:`sweep_jobs`; a folder with a finished run is skipped without a dispatch.

    Returns:
        One row per job, in job order (see :func:`sweep`).
    """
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

    def finished(k: int, row: dict[str, Any]) -> None:  # as each run finishes: a killed sweep keeps it
        files = row.pop("files", None)
        if files is not None:
            _write_files(Path(jobs[todo[k]]["out"]), files)
        rows[todo[k]] = row

    backend.map(_sweep_job, sent, on_result=finished)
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
    if not seeds or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds):
        raise UsageError(f"train-sweep: --seeds {seeds}: expected whole numbers >= 0")
    if len(set(seeds)) != len(seeds):
        raise UsageError(f"train-sweep: --seeds {seeds}: a seed is listed twice")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise UsageError(f"train-sweep: --episodes = {episodes!r}: expected a whole number >= 1")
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
        type=lambda t: _list(t, int),
        default=[0, 1, 2],
        help="comma-separated seeds (default 0,1,2)",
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
    return p


def sweep_main(argv: list[str]) -> int:
    """Entry point of ``rmfs train-sweep`` (bad input raises ``ValueError``: one paragraph, exit status 2)."""
    from rmfs_agents.config import ScenarioConfig
    from rmfs_agents.overrides import parse_overrides

    args = make_sweep_parser().parse_args(argv)
    overrides = parse_overrides(args.set)
    config = ScenarioConfig.load(args.config) if args.config else None
    jobs = sweep_jobs(args.algos, args.seeds, args.episodes, args.out, overrides, config)  # before Ray starts
    check_backend(args.backend, args.address)
    if all(finished_run(j["out"], j["episodes"]) for j in jobs):  # nothing to run: no Ray to start
        args.backend, args.address = "local", None
    with make_backend(args.backend, args.address, args.jobs) as backend:
        rows = run_sweep(jobs, backend)
    for r in rows:
        what = "already finished, skipped" if r["skipped"] else f"trained in {r['wall_s']:.1f} s"
        print(f"{r['variant']} seed {r['seed']}: {what} -> {r['out']}")
    print(f"rmfs train-sweep: {len(rows)} runs in {args.out} ({sum(r['skipped'] for r in rows)} skipped)")
    sys.stdout.flush()
    return 0
