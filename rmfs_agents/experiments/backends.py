"""Where runs execute: this machine (:class:`LocalBackend`) or a Ray cluster (:class:`RayBackend`).

A backend maps a module-level function over a list of jobs and returns the results **in job order**,
whatever order they finish in, so a comparison or a sweep is the same table on one core, on several
processes or on a cluster. ``rmfs compare --backend ray`` (:mod:`rmfs_agents.experiments.compare`),
``rmfs train-sweep`` (:mod:`rmfs_agents.experiments.sweep`) and ``rmfs protocol``
(:mod:`rmfs_agents.experiments.figures`) use them.

Ray is the optional extra ``distributed`` (``pip install -e '.[distributed]'``) and is imported only when
a :class:`RayBackend` is made; without it, ``--backend ray`` is refused with that install command. With
``address=None`` a :class:`RayBackend` uses the Ray already initialised in this process, else starts a
local one (and shuts it down on :meth:`RayBackend.close`); with ``address="HOST:PORT"`` (or ``"auto"``)
it joins a running cluster (``ray start --head`` on the head node). ``docs/distributed.md`` says how to
run on a real cluster.
"""

from __future__ import annotations

import re
import socket
from collections.abc import Callable, Sequence
from typing import Any

from rmfs_agents.config import whole_number
from rmfs_agents.overrides import UsageError

__all__ = [
    "BACKENDS",
    "parse_seeds",
    "RAY_INSTALL",
    "LocalBackend",
    "RayBackend",
    "check_address",
    "check_backend",
    "die_with_parent",
    "worker_init",
    "make_backend",
]

#: The backends a command accepts (``--backend``).
BACKENDS = ("local", "ray")
#: How to install Ray (the ``distributed`` extra).
RAY_INSTALL = "pip install -e '.[distributed]' (in the repository root, on every node of the cluster)"
_ADDRESS = re.compile(r"^(?:ray://)?(?P<host>\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]+):(?P<port>\d{1,5})$")

Callback = Callable[[int, Any], None]

#: Linux ``prctl`` option: the signal a process gets when the thread that started it dies.
_PR_SET_PDEATHSIG = 1
#: Seconds between two looks of a worker's watchdog at its parent.
PARENT_POLL_S = 1.0


def die_with_parent(parent_pid: int | None = None) -> None:
    """Make this worker process end when its parent ends, even by ``kill -9`` (a worker initializer).

    On Linux the kernel sends the worker ``SIGKILL`` when its parent dies (``prctl(PR_SET_PDEATHSIG)``,
    through ctypes); everywhere, a daemon thread looks every :data:`PARENT_POLL_S` seconds whether the
    parent is still the one that started it, and ends the worker if not. Without this the actors of a
    killed ``rmfs train --actors N`` (hundreds of MB each) or the workers of a killed comparison kept
    running.

    Args:
        parent_pid: The PID of the process that started this one (``None``: the current parent).
    """
    import os
    import sys
    import threading
    import time

    parent = os.getppid() if parent_pid is None else int(parent_pid)
    if sys.platform.startswith("linux"):
        try:
            import ctypes
            import signal

            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # no libc prctl: the watchdog still works
            pass
    if os.getppid() != parent:  # the parent died before the kernel was told
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="rmfs-parent-watchdog", daemon=True).start()


def worker_init(parent_pid: int | None = None) -> None:
    """A worker process's set-up (a pool initializer): it dies with its parent, collector frozen.

    It dies with its parent (:func:`die_with_parent`), and its collector is frozen just before its first
    model is made (:func:`rmfs_agents.process.freeze_after_startup`).
    """
    from rmfs_agents.process import freeze_after_startup

    die_with_parent(parent_pid)
    freeze_after_startup()


def _in_ray_worker(fn: Callable[[Any], Any], job: Any) -> Any:
    """One Ray task: ``fn(job)`` in a worker whose collector is frozen before its first model."""
    from rmfs_agents.process import freeze_after_startup

    freeze_after_startup()
    return fn(job)


_SEED_ITEM = re.compile(r"^\s*(\d+)\s*(?:-\s*(\d+)\s*)?$")


def parse_seeds(text: str, option: str = "--seeds") -> list[int]:
    """The seeds of a ``--seeds`` value, one meaning in every command: a list and/or ranges.

    ``"0,1,2"`` is seeds 0, 1 and 2; ``"0-19"`` is seeds 0 to 19 (both ends included); they mix:
    ``"0-4,10,12-13"``. ``rmfs compare``, ``rmfs train-sweep`` and ``rmfs protocol`` read ``--seeds`` so.

    Args:
        text: The value.
        option: The option's name, for the message.

    Returns:
        The seeds, in the order given.

    Raises:
        UsageError: Not whole numbers >= 0, a range that runs backwards, a seed listed twice, or none.
    """
    seeds: list[int] = []
    for item in str(text).split(","):
        if not item.strip():
            continue
        m = _SEED_ITEM.match(item)
        if not m:
            raise UsageError(
                f"{option} {text!r}: expected seeds as a list and/or ranges of whole numbers >= 0, "
                "e.g. 0,1,2 or 0-19 or 0-4,10"
            )
        lo, hi = int(m[1]), int(m[2]) if m[2] is not None else int(m[1])
        if hi < lo:
            raise UsageError(f"{option} {text!r}: the range {item.strip()!r} runs backwards; write {hi}-{lo}")
        seeds.extend(range(lo, hi + 1))
    if not seeds:
        raise UsageError(f"{option} {text!r}: no seeds; e.g. 0,1,2 or 0-19")
    if len(set(seeds)) != len(seeds):
        twice = sorted({s for s in seeds if seeds.count(s) > 1})
        raise UsageError(f"{option} {text!r}: seed(s) {twice} listed twice")
    return seeds


class LocalBackend:
    """Runs jobs on this machine: in this process (``jobs=1``) or on ``jobs`` spawned worker processes.

    Args:
        jobs: Worker processes (1: serial, in this process).
    """

    name = "local"

    def __init__(self, jobs: int = 1) -> None:
        self.jobs = whole_number(jobs, "jobs", 1, error=UsageError)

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
        import os

        pool = multiprocessing.get_context("spawn").Pool(
            min(self.jobs, len(jobs)), initializer=worker_init, initargs=(os.getpid(),)
        )
        try:
            for i, result in enumerate(pool.imap(fn, jobs)):
                out.append(result)
                if on_result is not None:
                    on_result(i, result)
        except BaseException:
            pool.terminate()  # a failed job or Ctrl-C: stop the others now
            pool.join()
            raise
        # close + join (not the context manager's terminate): the workers exit on their own and release
        # their semaphores, so no "leaked semaphore" warning ends the command
        pool.close()
        pool.join()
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
        if num_cpus is not None:
            num_cpus = whole_number(num_cpus, "num_cpus", 1, error=UsageError)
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
        remote = ray.remote(num_cpus=1, max_retries=0)(_in_ray_worker)
        refs = [remote.remote(fn, job) for job in jobs]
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
