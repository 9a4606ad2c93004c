"""Policy comparison over order sizes and seeds on Mesa's batch runner (the paper's Figure 8).

Every (policy, order size, seed) combination is one run of :func:`run_one`: ``mesa.batch_run`` on
:class:`~rmfs_agents.model.RMFSModel` for that single combination, with the flat override names; every
policy sees the same seeds (a paired design). The runs execute on a backend of
:mod:`rmfs_agents.experiments.backends`: this process, ``jobs`` local processes, or Ray tasks on a cluster
(``backend="ray"``, ``rmfs compare --backend ray [--address HOST:PORT]``). Results come back in grid
order (policy, then order size, then seed), so every backend gives the same table, wall times aside.
Outputs in ``out_dir``:

* ``runs.csv``: one tidy row per run (policy, n_tasks, seed, makespan, energy-neutral makespan and the
  energy borrowed from the batteries, bound, gap, throughput, revenue, utilisation, conflicts,
  livelocks, invariant violations, complete, stalled, the reason an incomplete run stopped, steps, wall
  time, and ``config_hash``: a digest of the run's whole resolved config and step limit);
* ``summary.csv`` and ``summary.md``: mean and 95 % confidence interval (t distribution) per policy
  and order size, and the paired difference against the reference policy (``market``) with the
  paper's picking-efficiency improvement ``(T_market - T_policy) / T_market`` and its CI, on the
  energy-neutral makespan (``en_`` columns, first in ``summary.md``) and on the plain makespan beside it;
* ``figure8.png``: energy-neutral completion time against order size, one line per policy, CI bands,
  the plain makespan dashed, the bound.

This module runs the comparison and keeps its files; the numbers of the summary are
:mod:`rmfs_agents.experiments.compare_stats`, the figure :mod:`rmfs_agents.experiments.compare_plots`.

Incomplete runs (a cycle that hit ``max_ticks`` or stalled) have no makespan: ``runs.csv`` leaves
their ``makespan_s`` and ``gap`` empty, and every per-cycle statistic of the summary (makespan, gap,
throughput, revenue, utilisation, conflicts, the paired differences) is over the complete runs
only. Each summary row counts them (``incomplete``), and a warning naming them is printed and
written to ``summary.md``.

**Resume** (``resume=True``, ``rmfs compare --resume``). While a comparison runs, every finished run is
appended to ``runs.partial.csv`` (``runs.csv`` and the other outputs are written, atomically, only at
the end, and the partial file is then removed). With ``resume``, the complete rows of ``runs.csv`` and
``runs.partial.csv`` whose (policy, n_tasks, seed) is in the grid and whose ``config_hash`` equals that
run's are kept and only the other runs execute; the final files equal an uninterrupted comparison's
(a kept row keeps its ``wall_s``). Without ``resume`` every run executes, as before, and the outputs
are overwritten.

Python::

    from rmfs_agents.experiments.compare import run_compare
    res = run_compare(["market", "greedy", "hungarian"], [60, 120], range(3), "out", jobs=2)

CLI: ``rmfs compare --policies market,greedy --tasks 60,120,180,240,300 --seeds 0-4 --out DIR --jobs 4``
(``--seeds``: a list ``0,1,2`` and/or ranges ``0-19``, as in ``rmfs train-sweep`` and ``rmfs protocol``;
``--n-seeds N`` from ``--seed-start``).
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import itertools
import json
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from rmfs_agents.config import whole_number
from rmfs_agents.experiments.compare_plots import plot_figure8
from rmfs_agents.experiments.compare_stats import (
    SUMMARY_COLUMNS,
    incomplete_warning,
    summarise,
    summary_markdown,
)
from rmfs_agents.experiments.compare_stats import t_interval as t_interval  # re-exported: its old home
from rmfs_agents.files import atomic_write, write_csv_atomic

#: Columns of ``runs.csv``.
RUN_COLUMNS = [
    "policy",
    "n_tasks",
    "seed",
    "makespan_s",
    "energy_neutral_makespan_s",
    "energy_borrowed_pct",
    "bound_s",
    "gap",
    "throughput_tasks_per_h",
    "revenue",
    "utilisation",
    "late_lines",
    "late_share",
    "conflicts",
    "livelocks",
    "invariant_violations",
    "complete",
    "stalled",
    "incomplete_reason",
    "steps",
    "wall_s",
    "config_hash",
]
#: Columns of ``runs.csv`` by type, to read rows back (resume); the others are floats or empty (None).
_INT_COLUMNS = {"n_tasks", "seed", "conflicts", "livelocks", "invariant_violations", "steps"}
_OPTIONAL_INT_COLUMNS = {"late_lines"}
_BOOL_COLUMNS = {"complete", "stalled"}
_STR_COLUMNS = {"policy", "incomplete_reason", "config_hash"}
#: The file finished runs are appended to while a comparison runs (what ``resume`` reads besides runs.csv).
PARTIAL_NAME = "runs.partial.csv"


def _grid(policies: Sequence[str], tasks: Sequence[int], seeds: Sequence[int], base: dict[str, Any]) -> dict:
    """batch_run parameters: the three swept axes, every base override as a single value."""
    params: dict[str, Any] = {
        "policy": list(policies),
        "n_tasks": [int(n) for n in tasks],
        "seed": [int(s) for s in seeds],
    }
    for key, value in base.items():
        if key in params:
            raise ValueError(f"compare: {key!r} is swept by compare; do not pass it as an override")
        params[key] = [value]  # one value, even if it is itself a list or a dict
    return params


def _kwargs_by_run(params: dict[str, list[Any]]) -> list[dict[str, Any]]:
    """The kwargs of each RunId, in batch_run's order (iterations=1: the product of the values)."""
    keys = list(params)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(params[k] for k in keys))]


def _bounds(tasks: Iterable[int], seeds: Iterable[int], base: dict[str, Any]) -> dict[tuple[int, int], float]:
    """Lower bound of every (order size, seed) scenario (policy-independent with batch arrivals)."""
    from rmfs_agents.config import build_config
    from rmfs_agents.model import makespan_lower_bound

    out = {}
    for n in tasks:
        for s in seeds:
            cfg = build_config(None, **{**base, "n_tasks": int(n), "seed": int(s)})
            if cfg.orders.arrival != "batch":
                out[(int(n), int(s))] = float("nan")
                continue
            out[(int(n), int(s))] = float(makespan_lower_bound(cfg)["bound"])
    return out


def _float_or_none(x: Any) -> float | None:
    """``x`` as a float; ``None`` for a missing value (``None`` or NaN)."""
    if x is None:
        return None
    x = float(x)
    return None if x != x else x


def _tidy_row(
    row: dict[str, Any],
    kw: dict[str, Any],
    bounds: dict[tuple[int, int], float],
    max_steps: int | None = None,
) -> dict[str, Any]:
    """The ``runs.csv`` row of one batch_run row; an incomplete run gets no makespan and no gap (``None``).

    ``kw`` (the run's parameters) rather than the row names the run: a reporter may shadow a parameter's
    name in the row.
    """
    n, s = int(kw["n_tasks"]), int(kw["seed"])
    bound = float(row.get("lower_bound_s", bounds.get((n, s), float("nan"))))
    complete = bool(row.get("complete", True))
    makespan = _float_or_none(row.get("makespan_s")) if complete else None
    neutral = _float_or_none(row.get("energy_neutral_makespan_s")) if complete else None
    gap = makespan / bound - 1 if makespan is not None and bound > 0 else None
    reason = None
    if not complete:
        reason = row.get("incomplete_reason") or "stopped with tasks open"
        if reason.startswith("still running") and max_steps is not None:
            reason = f"stopped by the step limit max_steps = {max_steps}"
    return {
        "policy": kw["policy"],
        "n_tasks": n,
        "seed": s,
        "makespan_s": makespan,
        "energy_neutral_makespan_s": neutral,
        "energy_borrowed_pct": _float_or_none(row.get("energy_borrowed_pct")),
        "bound_s": bound,
        "gap": gap,
        "throughput_tasks_per_h": float(row.get("throughput_tasks_per_h", float("nan"))),
        "revenue": float(row.get("total_revenue", row.get("revenue", float("nan")))),
        "utilisation": float(row.get("utilisation", float("nan"))),
        "late_lines": row.get("late_lines"),  # None: the run had no due times
        "late_share": row.get("late_share"),
        "conflicts": int(row.get("conflicts", 0)),
        "livelocks": int(row.get("livelocks", 0)),
        "invariant_violations": int(row.get("invariant_violations", 0)),
        "complete": complete,
        "stalled": bool(row.get("stalled", False)),
        "incomplete_reason": reason,
        "steps": int(row["Step"]) + 1,
        "wall_s": float(row.get("wall_s", float("nan"))),
    }


def config_hash(kwargs: dict[str, Any], max_steps: int) -> str:
    """A digest of one run: its whole resolved scenario config (every default filled in) and step limit.

    Two runs with the same digest simulate the same thing (the same code given), so :func:`run_compare`
    with ``resume`` may keep the row of one for the other.
    """
    from rmfs_agents.config import build_config

    cfg = build_config(None, **kwargs).to_dict()
    text = json.dumps({"config": cfg, "max_steps": int(max_steps)}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def run_one(job: dict[str, Any]) -> dict[str, Any]:
    """Run one (policy, order size, seed) of a comparison: its ``runs.csv`` row.

    The one code path of every backend (this process, local processes, a Ray task): ``mesa.batch_run`` on
    :class:`~rmfs_agents.model.RMFSModel` for that single combination, then the tidy row.

    Args:
        job: ``{"kwargs": the run's RMFSModel keyword arguments, "max_steps": the step limit,
            "config_hash": its digest (:func:`config_hash`)}``.

    Returns:
        The row, with the :data:`RUN_COLUMNS`.
    """
    from mesa.batchrunner import batch_run

    from rmfs_agents.model import RMFSModel

    kw = job["kwargs"]
    rows = batch_run(
        RMFSModel,
        parameters={k: [v] for k, v in kw.items()},  # one value each, even a list or a dict
        iterations=1,
        max_steps=job["max_steps"],
        number_processes=1,
        data_collection_period=-1,
        display_progress=False,
    )
    row = rows[0]
    base = {k: v for k, v in kw.items() if k not in ("policy", "n_tasks", "seed")}
    bounds = {} if "lower_bound_s" in row else _bounds([kw["n_tasks"]], [kw["seed"]], base)
    return {**_tidy_row(row, kw, bounds, job["max_steps"]), "config_hash": job["config_hash"]}


def _parse_row(text: dict[str, Any]) -> dict[str, Any] | None:
    """A ``runs.csv`` row read back with its types (``None``: not a complete row, e.g. cut by a kill)."""
    if list(text) != RUN_COLUMNS or any(v is None for v in text.values()) or None in text:
        return None
    out: dict[str, Any] = {}
    try:
        for k, v in text.items():
            if k in _STR_COLUMNS:
                out[k] = v or None
            elif k in _BOOL_COLUMNS:
                if v not in ("True", "False"):
                    return None
                out[k] = v == "True"
            elif k in _INT_COLUMNS:
                out[k] = int(v)
            elif k in _OPTIONAL_INT_COLUMNS:
                out[k] = int(v) if v else None
            else:
                out[k] = float(v) if v else None
    except ValueError:
        return None
    if out["policy"] is None or out["config_hash"] is None:
        return None
    return out


def finished_runs(out_dir: str | Path, jobs: list[dict[str, Any]]) -> dict[int, dict[str, Any]]:
    """The runs of ``jobs`` already finished in ``out_dir``: job index -> its row.

    A row counts when it is complete (every column, the types right), its (policy, n_tasks, seed) is a
    job's and its ``config_hash`` equals that job's; ``runs.csv`` first, then ``runs.partial.csv``.
    """
    want = {
        (j["kwargs"]["policy"], int(j["kwargs"]["n_tasks"]), int(j["kwargs"]["seed"])): i
        for i, j in enumerate(jobs)
    }
    found: dict[int, dict[str, Any]] = {}
    for name in ("runs.csv", PARTIAL_NAME):
        path = Path(out_dir) / name
        if not path.is_file():
            continue
        try:
            with path.open(newline="") as f:
                rows = list(csv.DictReader(f))
        except (OSError, UnicodeDecodeError, csv.Error):
            continue
        for text in rows:
            row = _parse_row(text)
            if row is None:
                continue
            i = want.get((row["policy"], row["n_tasks"], row["seed"]))
            if i is not None and i not in found and row["config_hash"] == jobs[i]["config_hash"]:
                found[i] = row
    return found


#: The files of a comparison in its folder: one of them there means the folder holds a comparison.
_COMPARISON_FILES = ("runs.csv", "summary.csv", "summary.md", "figure8.png", PARTIAL_NAME)


def _refuse_other_comparison(out_dir: Path) -> None:
    """Refuse, without ``resume``, a folder that already holds a comparison (its files would be replaced).

    Raises:
        UsageError: ``out_dir`` holds one of :data:`_COMPARISON_FILES`; the message names the folder and them.
    """
    from rmfs_agents.overrides import UsageError

    found = [name for name in _COMPARISON_FILES if (out_dir / name).exists()]
    if found:
        raise UsageError(
            f"compare: --out (out_dir) {str(out_dir)!r} holds another comparison ({', '.join(found)}); it is "
            "left as it is: pass --resume (resume=True) to continue it, keeping its finished runs, or use a "
            "new --out"
        )


def check_compare(
    policies: Sequence[str],
    tasks: Sequence[int],
    seeds: Sequence[int],
    base: dict[str, Any],
    reference: str | None,
) -> str:
    """Check a comparison before any run: every scenario it builds, the policies' arguments, the reference.

    Args:
        policies: Policy names.
        tasks: Order sizes (whole numbers).
        seeds: Seeds (whole numbers).
        base: Overrides applied to every run.
        reference: The policy of the paired differences (``None``: ``market`` if compared, else the first).

    Returns:
        The reference policy.

    Raises:
        ValueError: An unknown policy, an empty axis, a swept key among the overrides, an invalid scenario
            (for any order size or seed), ``policy_kwargs`` a policy does not take, or a reference that is
            not among the policies; the message names the field and the value.
    """
    from policies.base import check_policy_kwargs, is_policy_spec, registered_policies
    from rmfs_agents.config import ConfigError, build_config
    from rmfs_agents.warehouse.layout import LayoutError
    from rmfs_agents.warehouse.layout_generator import build_layout

    known = registered_policies()
    bad = [p for p in policies if not isinstance(p, str) or (p not in known and not is_policy_spec(p))]
    if bad:
        raise ValueError(f"compare: unknown policies {bad}; known policies: {', '.join(known)}")
    if not policies or not tasks or not seeds:
        raise ValueError(
            "compare: need at least one policy, one order size and one seed "
            f"(policies {list(policies)}, tasks {list(tasks)}, seeds {list(seeds)})"
        )
    dupes = sorted({p for p in policies if list(policies).count(p) > 1})
    if dupes:
        raise ValueError(f"compare: policies {dupes} are listed twice")
    _grid(policies, tasks, seeds, base)  # refuses a swept key among the overrides
    for p in policies:
        for n in tasks:
            cfg = build_config(None, **{**base, "policy": p, "n_tasks": n, "seed": seeds[0]})
        check_policy_kwargs(p, cfg.policy_kwargs)
    cfg = build_config(None, **{**base, "seed": max(seeds)})
    try:
        build_layout(cfg)
    except LayoutError as exc:
        raise ConfigError(str(exc)) from None
    if reference is None:
        return "market" if "market" in policies else policies[0]
    if reference not in policies:
        raise ValueError(
            f"compare: reference policy {reference!r} is not among the compared policies "
            f"({', '.join(policies)}); "
            f"add it to the policies or choose one of them"
        )
    return reference


def run_compare(
    policies: Sequence[str],
    tasks: Sequence[int],
    seeds: Iterable[int],
    out_dir: str | Path | None,
    jobs: int = 1,
    base_overrides: dict[str, Any] | None = None,
    progress: bool = True,
    max_steps: int | None = None,
    reference: str | None = None,
    backend: Any = "local",
    address: str | None = None,
    resume: bool = False,
) -> dict[str, Any]:
    """Run every (policy, order size, seed) (:func:`run_one`) on a backend and write the comparison.

    Everything is checked before the first run (:func:`check_compare`, the output folder), so a
    comparison is never lost at its end to a bad setting or an unwritable ``out_dir``.

    Args:
        policies: Registered policy names.
        tasks: Order sizes (``n_tasks``: picking tasks per allocation cycle).
        seeds: Seeds; every policy runs every seed (paired design).
        out_dir: Folder for ``runs.csv``, ``summary.csv``, ``summary.md`` and ``figure8.png``
            (``None``: write nothing).
        jobs: Local processes (1: serial, in this process); with ``backend="ray"`` and no ``address``,
            the CPUs of the local Ray started (1: all of them).
        base_overrides: Flat or dotted config overrides applied to every run (``n_robots=20``).
        progress: Show the progress on stderr, one step per finished run (a bar on a terminal, a line
            every few seconds elsewhere: :mod:`rmfs_agents.experiments.progress`).
        max_steps: Step limit per run (default: the config's ``max_ticks``).
        reference: The policy the paired differences are taken against; it must be among ``policies``
            (``None``: ``market`` if it is compared, else the first policy).
        backend: ``"local"``, ``"ray"`` or a backend object of :mod:`rmfs_agents.experiments.backends`
            (used as given, not closed).
        address: The Ray cluster's ``HOST:PORT`` (``backend="ray"``; ``None``: the Ray of this process or
            a new local one, shut down at the end).
        resume: Keep the finished runs in ``out_dir`` (same grid point, same ``config_hash``) and run only
            the others.

    Returns:
        ``{"runs": [...], "summary": [...], "markdown": str, "warning": str | None, "files": {name: path},
        "ran": [(policy, n_tasks, seed), ...], "kept": [...]}``; ``warning`` names the incomplete runs
        (left out of the makespan statistics), ``None`` if none; ``ran`` and ``kept`` list the runs
        executed now and the finished ones kept (``resume``), in grid order.

    Raises:
        ValueError: Bad input (see :func:`check_compare`), a bad ``jobs``/``max_steps``/seed/order size,
            an ``out_dir`` that is a file or under one, an unknown backend, Ray not installed or a bad
            ``address``; raised before any run.
    """
    from rmfs_agents.config import build_config
    from rmfs_agents.experiments.backends import check_backend, make_backend
    from rmfs_agents.overrides import check_output_dir

    if isinstance(policies, str):
        policies = [p.strip() for p in policies.split(",") if p.strip()]
    policies = list(policies)
    tasks = [whole_number(n, "compare: n_tasks", 1, error=ValueError) for n in tasks]
    seeds = [whole_number(s, "compare: seed", 0, error=ValueError) for s in seeds]
    jobs = whole_number(jobs, "compare: jobs", 1, error=ValueError)
    if max_steps is not None:
        max_steps = whole_number(max_steps, "compare: max_steps", 1, error=ValueError)
    if base_overrides is not None and not isinstance(base_overrides, dict):
        raise ValueError(f"compare: base_overrides = {base_overrides!r}: expected a dict of settings")
    base = dict(base_overrides or {})
    reference = check_compare(policies, tasks, seeds, base, reference)
    if out_dir is not None:
        out_dir = check_output_dir(out_dir, "out_dir")
    if not isinstance(resume, bool):
        raise ValueError(f"compare: resume = {resume!r}: expected True or False")
    if out_dir is not None and not resume:
        _refuse_other_comparison(Path(out_dir))
    params = _grid(policies, tasks, seeds, base)
    limit = max_steps or build_config(None, **base).max_ticks
    grid = [
        {"kwargs": kw, "max_steps": limit, "config_hash": config_hash(kw, limit)}
        for kw in _kwargs_by_run(params)
    ]
    owned = isinstance(backend, str)
    if owned:
        check_backend(backend, address, option="backend")
    elif address is not None:
        raise ValueError(
            f"compare: address = {address!r} is given with a backend object; give one or the other"
        )
    done: dict[int, dict[str, Any]] = {}
    if resume and out_dir is not None:
        done = finished_runs(out_dir, grid)
    todo = [i for i in range(len(grid)) if i not in done]
    if owned:  # a Ray is started only when there is something to run
        n_cpus = jobs if backend == "local" or jobs > 1 else None
        backend = make_backend(backend if todo else "local", address if todo else None, n_cpus)
    try:
        runs_by_index = dict(done)
        partial = None
        if out_dir is not None:
            Path(out_dir).mkdir(parents=True, exist_ok=True)
            partial = Path(out_dir) / PARTIAL_NAME
            write_csv_atomic(partial, RUN_COLUMNS, [done[i] for i in sorted(done)], extrasaction="ignore")
        from rmfs_agents.experiments.progress import Progress

        bar = Progress(len(todo), "rmfs compare", "runs", enabled=bool(progress and todo))

        def finished(k: int, row: dict[str, Any]) -> None:
            runs_by_index[todo[k]] = row
            if partial is not None:  # as each run finishes: what a resumed comparison keeps
                with partial.open("a", newline="") as f:
                    csv.DictWriter(f, fieldnames=RUN_COLUMNS, extrasaction="ignore").writerow(row)
            bar.update(1, last=f"{row['policy']}/{row['n_tasks']}/s{row['seed']}")

        backend.map(run_one, [grid[i] for i in todo], on_result=finished)
        bar.close()
    finally:
        if owned:
            backend.close()
    runs = [runs_by_index[i] for i in range(len(grid))]
    summary = summarise(runs, reference)
    warning = incomplete_warning(runs)
    md = summary_markdown(summary, warning)
    files: dict[str, Path] = {}
    if out_dir is not None:
        out = Path(out_dir)
        files = {
            "runs": out / "runs.csv",
            "summary": out / "summary.csv",
            "markdown": out / "summary.md",
            "figure": out / "figure8.png",
        }
        write_csv_atomic(files["runs"], RUN_COLUMNS, runs, extrasaction="ignore")
        write_csv_atomic(files["summary"], SUMMARY_COLUMNS, summary, extrasaction="ignore")
        atomic_write(files["markdown"], md)
        plot_figure8(summary, files["figure"])
        (out / PARTIAL_NAME).unlink(missing_ok=True)
    key = [(r["policy"], r["n_tasks"], r["seed"]) for r in runs]
    return {
        "runs": runs,
        "summary": summary,
        "markdown": md,
        "warning": warning,
        "files": files,
        "ran": [key[i] for i in todo],
        "kept": [key[i] for i in sorted(done)],
    }


def _int_list(text: str) -> list[int]:
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def make_parser() -> argparse.ArgumentParser:
    """The argument parser of ``rmfs compare`` (errors are one paragraph, exit status 2)."""
    from rmfs_agents.overrides import CommandParser, positive_int

    p = CommandParser(prog="rmfs compare", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--policies",
        default="market,greedy,hungarian,queue_aware",
        help="comma-separated policy names (default market,greedy,hungarian,queue_aware)",
    )
    p.add_argument(
        "--tasks",
        type=_int_list,
        default=[60, 120, 180, 240, 300],
        help="comma-separated tasks per cycle (orders.n_tasks; default 60,120,180,240,300)",
    )
    p.add_argument(
        "--seeds",
        default=None,
        metavar="SEEDS",
        help="the seeds of every combination, as in train-sweep and protocol: a list 0,1,2 and/or ranges "
        "0-19 (default 0-4). A single number N alone is still read as a count (seeds --seed-start ... "
        "--seed-start+N-1), with a deprecation warning: write --n-seeds N or a range",
    )
    p.add_argument(
        "--n-seeds",
        type=positive_int,
        default=None,
        metavar="N",
        help="instead of --seeds: N seeds from --seed-start on",
    )
    p.add_argument("--seed-start", type=int, default=0, help="first seed of --n-seeds (default 0)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument(
        "--jobs",
        type=positive_int,
        default=1,
        help="parallel local processes (default 1); with --backend ray and no --address, the CPUs of the "
        "local Ray started (default: all)",
    )
    p.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="where the runs execute: local (this machine) or ray (a Ray task per run; pip install -e "
        "'.[distributed]'); the CSVs are the same but for wall times (default local)",
    )
    p.add_argument(
        "--address",
        default=None,
        metavar="HOST:PORT",
        help="with --backend ray: the Ray head node to join (e.g. 10.0.0.5:6379, or auto); default: start "
        "a local Ray",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="keep the finished runs in --out (same grid point and config, runs.csv or runs.partial.csv) "
        "and run only the missing ones",
    )
    p.add_argument(
        "--reference",
        default=None,
        help="policy of the paired differences, one of --policies (default market if compared, "
        "else the first policy)",
    )
    p.add_argument(
        "--max-steps", type=positive_int, default=None, help="step limit per run (default: max_ticks)"
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="config override applied to every run (repeatable), e.g. --set n_robots=20",
    )
    p.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress on stderr (else a bar on a terminal, a line every few seconds in a log)",
    )
    return p


def compare_seeds(args: argparse.Namespace) -> list[int]:
    """The seeds of ``rmfs compare``: ``--seeds`` (a list and/or ranges) or ``--n-seeds``.

    ``--seeds N`` (one number alone) keeps its old meaning, a count, for one more release; the
    deprecation note is left in ``args.seeds_note`` (``rmfs compare`` prints it on stderr at the end of a
    comparison that ran, so a refused command still says one thing only).

    Raises:
        ValueError: Both ``--seeds`` and ``--n-seeds``, or a bad value.
    """
    from rmfs_agents.experiments.backends import parse_seeds

    if args.seeds is not None and args.n_seeds is not None:
        raise ValueError(f"compare: --seeds {args.seeds!r} and --n-seeds {args.n_seeds}: give one of them")
    text = None if args.seeds is None else str(args.seeds).strip()
    if text is not None and text.isdigit():  # the old count
        n = int(text)
        if n < 1:
            raise ValueError(f"compare: --seeds {text}: a count of seeds must be >= 1 (or write a list: 0,1)")
        last = args.seed_start + n - 1
        args.seeds_note = (
            f"rmfs compare: --seeds {text} as a count is deprecated; it ran seeds {args.seed_start}-{last}. "
            f"Write --seeds {args.seed_start}-{last} (a range, as in train-sweep and protocol) or "
            f"--n-seeds {text}"
        )
        return list(range(args.seed_start, last + 1))
    if text is not None:
        if args.seed_start:
            raise ValueError("compare: --seed-start goes with --n-seeds, not with a list of --seeds")
        return parse_seeds(text, "compare: --seeds")
    n = 5 if args.n_seeds is None else args.n_seeds
    return list(range(args.seed_start, args.seed_start + n))


def compare_main(argv: list[str]) -> int:
    """Entry point of ``rmfs compare`` (the ``rmfs`` CLI delegates here; bad input raises ``ValueError``).

    Raises:
        ValueError: Bad input, before any run (``rmfs`` prints it as one paragraph and exits with status 2).
    """
    from rmfs_agents.overrides import check_output_dir, parse_overrides

    args = make_parser().parse_args(argv)
    check_output_dir(args.out, "--out")
    base = parse_overrides(args.set)
    if args.seed_start < 0:
        raise ValueError(f"compare: --seed-start = {args.seed_start}: seeds are whole numbers >= 0")
    policies = [p.strip() for p in args.policies.split(",") if p.strip()]
    seeds = compare_seeds(args)
    res = run_compare(
        policies,
        args.tasks,
        seeds,
        args.out,
        jobs=args.jobs,
        base_overrides=base,
        progress=not args.no_progress,
        max_steps=args.max_steps,
        reference=args.reference,
        backend=args.backend,
        address=args.address,
        resume=args.resume,
    )
    if res["kept"]:
        print(f"rmfs compare: resumed: {len(res['kept'])} finished runs kept, {len(res['ran'])} run now")
    print(res["markdown"], end="")
    print(f"wrote {', '.join(str(p) for p in res['files'].values())}")
    if res["warning"]:
        print(f"rmfs compare: {res['warning']}", file=sys.stderr)
    if getattr(args, "seeds_note", None):
        print(args.seeds_note, file=sys.stderr)
    return 0
