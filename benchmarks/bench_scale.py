"""Thousands of robots: tick cost against fleet size, one 1,000 x 5,000 decision epoch, RWARE side by side.

Run: ``.venv/bin/python benchmarks/bench_scale.py [--part fleet,epoch,rware] [--ticks 100] [--json F]``.

* ``fleet``: end-to-end runs at 100, 500, 1,000 and 2,000 robots (layout, allocation, PIBT motion,
  charging; layouts and stations/chargers grow with the fleet as in ``bench_core.py``), greedy with
  ``max_candidates_per_robot=32`` at every size and the improved DQN at 1,000. Batteries start at 16-40 %,
  so robots go to charge inside the measured window. Per run: ms per tick (mean and p95 over ``--ticks``
  ticks after ``--warmup``), peak RSS of the process, robot-steps/s (robots x ticks / s), tasks done,
  charging events, invariant violations. Each run is a fresh process (``--one``), so the peak RSS is the
  run's own. Writes ``docs/figures/tick_cost_vs_fleet.png``.
* ``epoch``: one decision epoch with 1,000 free robots x 5,000 open tasks (the model's first epoch, every
  robot free), decided by the improved DQN (shipped checkpoint) on the full matrix and with k-nearest
  pruning (k = 8, 16, 32) on the sparse route (Q of the kept pairs only, sparse matching:
  ``policies/pruned.py``; the largest k also on the dense route); the context build is timed too: the
  picking agent's build from candidate pairs (``rmfs_agents/warehouse/candidates.py``) beside the dense build
  of the
  same epoch (checked to give the same pairs), then build and decision together, ``queue_aware``'s build
  and decision on the same epochs (its sparse matching on the pairs), and the scheduling layer's
  ``execute`` of one answer (once: it assigns). Pruning
  rules: ``picking`` (``max_candidates_per_robot``, built by the picking agent: shortest empty drive since
  2026-12-16), ``travel`` (the rule before: shortest whole task time), ``to_shelf`` (shortest empty
  drive) and ``to_shelf+task`` (also each task's k nearest robots), the last three applied to the full
  context's mask. Quality of pruning: the utilitarian objective (sum of Q
  advantages of the accepted pairs, under the full matrix's Q) and the predicted empty travel of the
  accepted pairs, against the full decision.
* ``rware``: the pure-Python RWARE warehouse (the ``bench`` extra: ``pip install -e '.[bench]'``; the
  tests do not need it) with the same fleet sizes at a comparable density (robots per grid cell),
  random actions, stepped in the same process right after our run of that size, so the ratio is
  measured side by side.

Figures go to docs/benchmarks.md ("Thousands of robots").
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FIGURE = ROOT / "docs" / "figures" / "tick_cost_vs_fleet.png"

#: robots: proportionally larger layouts (blocks, stations, chargers); 2 open tasks per robot.
SCALES = {
    100: {"block_rows": 14, "block_cols": 16, "n_stations": 12, "n_chargers": 5},
    500: {"block_rows": 30, "block_cols": 36, "n_stations": 25, "n_chargers": 25},
    1000: {"block_rows": 40, "block_cols": 50, "n_stations": 36, "n_chargers": 50},
    2000: {"block_rows": 56, "block_cols": 72, "n_stations": 50, "n_chargers": 90},
    # the League of Robot Runners' class of warehouse: 499 x 138 cells (LoRR's large map is 500 x 140),
    # 100 stations along the top, 40 chargers on the right edge (as many as its height holds with lanes)
    5000: {"block_rows": 27, "block_cols": 165, "n_stations": 100, "n_chargers": 40},
    10000: {"block_rows": 27, "block_cols": 165, "n_stations": 100, "n_chargers": 40},
}
TASKS_PER_ROBOT = 2
LOW_BATTERY = {"energy.initial_min_pct": 16.0, "energy.initial_max_pct": 40.0}
RWARE_HINT = (
    "the RWARE comparison needs the rware package (the bench extra): "
    ".venv/bin/pip install -e '.[bench]' torch==2.13.0 "
    "(the torch pin keeps the CPU build; add --find-links /opt/wheels where that folder exists)"
)


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MiB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def fleet_run(n: int, policy: str, ticks: int, warmup: int, seed: int = 1) -> dict:
    """One end-to-end run of ``n`` robots: build, ``warmup`` ticks, then ``ticks`` timed ticks."""
    from rmfs_agents.entities import RobotState
    from rmfs_agents.model import RMFSModel

    t0 = time.perf_counter()
    model = RMFSModel(
        policy=policy,
        n_robots=n,
        n_tasks=TASKS_PER_ROBOT * n,
        seed=seed,
        max_candidates_per_robot=32,
        **SCALES[n],
        **LOW_BATTERY,
    )
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(warmup):
        model.step()
    warmup_s = time.perf_counter() - t0
    done0 = model.picking.completed
    tick_ms = []
    charging = (RobotState.TO_CHARGER, RobotState.CHARGE_QUEUE, RobotState.CHARGING)
    charging_max = 0
    for _ in range(ticks):
        t = time.perf_counter()
        model.step()
        tick_ms.append((time.perf_counter() - t) * 1000)
        charging_max = max(charging_max, int(np.isin(model.info.state, charging).sum()))
    total_s = sum(tick_ms) / 1000
    res = {
        "robots": n,
        "policy": policy,
        "cells": model.layout.width * model.layout.height,
        "tasks": TASKS_PER_ROBOT * n,
        "build_s": build_s,
        "warmup_s": warmup_s,
        "warmup": warmup,
        "ticks": ticks,
        "tick_ms_mean": statistics.fmean(tick_ms),
        "tick_ms_p95": float(np.percentile(tick_ms, 95)),
        "robot_steps_per_s": n * ticks / total_s,
        "tasks_done_window": model.picking.completed - done0,
        "tasks_done": model.picking.completed,
        "charging_events": int(sum(r.charging_events for r in model.robots)),
        "charging_max": charging_max,
        "violations": len(model.violations),
        "peak_rss_mb": peak_rss_mb(),
    }
    model.close()
    return res


def rware_env(n: int, cells: int):  # noqa: ANN201 - rware's Warehouse, imported lazily
    """An RWARE warehouse with ``n`` agents on about ``cells`` grid cells (the density of our run)."""
    from rware.warehouse import RewardType, Warehouse

    column_height = 8
    best = None
    for cols in range(3, 301, 2):  # shelf_columns must be odd
        for rows in range(1, 301):
            size = ((column_height + 1) * rows + 2) * (3 * cols + 1)
            if size >= cells:
                aspect = abs(np.log(((column_height + 1) * rows + 2) / (3 * cols + 1)))
                if best is None or (size - cells) / cells + 0.1 * aspect < best[0]:
                    best = ((size - cells) / cells + 0.1 * aspect, cols, rows)
                break
    _, cols, rows = best
    env = Warehouse(
        shelf_columns=cols,
        column_height=column_height,
        shelf_rows=rows,
        n_agents=n,
        msg_bits=0,
        sensor_range=1,
        request_queue_size=max(1, n // 2),
        max_inactivity_steps=None,
        max_steps=None,
        reward_type=RewardType.INDIVIDUAL,
    )
    return env, cols, rows


def rware_run(n: int, cells: int, steps: int, seed: int = 1) -> dict:
    """Agent-steps/s of RWARE with ``n`` agents and random actions (after a 5-step warm-up)."""
    t0 = time.perf_counter()
    env, cols, rows = rware_env(n, cells)
    env.reset(seed=seed)
    build_s = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 5, size=(steps + 5, n))
    for a in actions[:5]:
        env.step(a.tolist())
    step_ms = []
    for a in actions[5:]:
        t = time.perf_counter()
        env.step(a.tolist())
        step_ms.append((time.perf_counter() - t) * 1000)
    grid = env.grid_size
    env.close()
    return {
        "robots": n,
        "shelf_columns": cols,
        "shelf_rows": rows,
        "cells": int(grid[0] * grid[1]),
        "build_s": build_s,
        "steps": steps,
        "step_ms_mean": statistics.fmean(step_ms),
        "robot_steps_per_s": n * steps / (sum(step_ms) / 1000),
    }


def _epoch_context(n_robots: int, n_tasks: int, seed: int):  # noqa: ANN202
    """The model's first epoch with every robot free: the model and the free robots' rows."""
    from rmfs_agents.model import RMFSModel

    class Hold:  # an external policy: the tick pauses with the epoch in model.picking.pending
        name = "hold"
        external = True
        learning = False

        def reset(self, scenario: object) -> None:
            pass

    model = RMFSModel(policy="greedy", n_robots=n_robots, n_tasks=n_tasks, seed=seed, **SCALES[1000])
    model.picking.policy = Hold()
    while model.picking.pending is None:
        model.step()
    ctx = model.picking.pending
    if ctx.n_robots != n_robots or ctx.n_tasks != n_tasks:
        raise RuntimeError(f"first epoch has {ctx.n_robots} robots x {ctx.n_tasks} tasks")
    return model, ctx.robot_rows


def _k_nearest(cost: np.ndarray, feasible: np.ndarray, k: int, axis: int) -> np.ndarray:
    """Mask of the ``k`` cheapest feasible entries along ``axis`` (1: per robot, 0: per task)."""
    if cost.shape[axis] <= k:
        return feasible.copy()
    masked = np.where(feasible, cost, np.inf)
    idx = np.argpartition(masked, k - 1, axis=axis)
    idx = idx[:, :k] if axis == 1 else idx[:k, :]
    keep = np.zeros_like(feasible)
    np.put_along_axis(keep, idx, True, axis=axis)
    return keep & feasible


def _dense(m) -> np.ndarray:  # noqa: ANN001 - a numpy array or a scipy sparse array
    return m.toarray() if hasattr(m, "toarray") else np.asarray(m)


def _timed(fn, repeats: int) -> tuple[float, object]:  # noqa: ANN001
    """Median wall ms of ``fn()`` over ``repeats`` calls, and the last result."""
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - t0) * 1000)
    return statistics.median(times), out


def epoch_bench(
    n_robots: int = 1000,
    n_tasks: int = 5000,
    ks: tuple[int, ...] = (8, 16, 32),
    seed: int = 1,
    repeats: int = 5,
) -> dict:
    """Time ``ImprovedDQNPolicy.decide`` on one big epoch, full and pruned, and measure what pruning loses."""
    from policies.learning.dqn import ImprovedDQNPolicy

    t0 = time.perf_counter()
    model, rows = _epoch_context(n_robots, n_tasks, seed)
    setup_s = time.perf_counter() - t0
    picking, cfg = model.picking, model.config
    policy = ImprovedDQNPolicy()
    policy.reset(model.info.scenario_view())

    def decide(ctx):  # noqa: ANN001, ANN202
        policy._idle.clear()  # a fresh idle count: the idle guard forces nothing
        ctx._forecast = None  # the station forecast is part of the decision: built anew each time
        return policy.decide(ctx)

    out: dict = {"robots": n_robots, "tasks": n_tasks, "setup_s": setup_s, "runs": []}
    cfg.max_candidates_per_robot = 0  # every open task (unset would be auto)
    build_ms, full = _timed(lambda: picking.build_context(rows), 2)
    decide_ms, dec = _timed(lambda: decide(full), 1)
    adv = dec.info["advantage"]  # Q advantages of every pair (dense route)
    pairs = dec.accepts

    def quality(accepts: list[tuple[int, int]]) -> dict:
        i, k = np.asarray(accepts, dtype=np.int64).T if accepts else (np.zeros(0, int), np.zeros(0, int))
        return {
            "assigned": len(accepts),
            "objective": float(adv[i, k].sum()),
            "empty_travel_s": float(full.to_shelf_s[i, k].sum()),
            "empty_travel_mean_s": float(full.to_shelf_s[i, k].mean()) if len(accepts) else 0.0,
        }

    base = quality(pairs)
    out["runs"].append(
        {
            "k": None,
            "rule": "none",
            "tasks_offered": int(full.feasible.any(axis=0).sum()),
            "route": "dense",
            "build_ms": build_ms,
            "decide_ms": decide_ms,
            "feasible_pairs": int(full.feasible.sum()),
            **base,
        }
    )
    variants = []  # (pruning rule, k, context, build ms)
    built: dict[int, dict] = {}  # the picking agent's rule: its build from pairs, dense, and the whole epoch
    for k in ks:
        cfg.max_candidates_per_robot = k
        build_ms, ctx = _timed(lambda: picking.build_context(rows), repeats)
        picking.sparse_min_pairs = 10**12  # the same epoch built on dense matrices, side by side
        dense_ms, dense = _timed(lambda: picking.build_context(rows), 1)
        picking.sparse_min_pairs = type(picking).sparse_min_pairs
        epoch_ms, _ = _timed(lambda: decide(picking.build_context(rows)), repeats)
        built[k] = {
            "from_pairs": ctx.candidates is not None,
            "same_pairs": bool(np.array_equal(ctx.feasible, dense.feasible)),
            "dense_build_ms": dense_ms,
            "epoch_ms": epoch_ms,
        }
        del dense
        variants.append(("picking", k, ctx, build_ms))
    for k in ks:  # other rules, applied to the full context's feasibility (not built by the picking agent)
        by_travel = _k_nearest(full.travel_s, full.feasible, k, axis=1)
        variants.append(("travel", k, replace(full, feasible=full.feasible & by_travel), None))
        near = _k_nearest(full.to_shelf_s, full.feasible, k, axis=1)
        variants.append(("to_shelf", k, replace(full, feasible=full.feasible & near), None))
        both = near | _k_nearest(full.to_shelf_s, full.feasible, k, axis=0)
        variants.append(("to_shelf+task", k, replace(full, feasible=full.feasible & both), None))
    for rule, k, ctx, build_ms in variants:
        kept = ctx.feasible
        routes = [("sparse", ImprovedDQNPolicy.sparse_min_pairs)]
        if rule == "picking" and k == max(ks):
            routes.append(("dense", 10**12))  # the same pruned epoch without the sparse route
        for route, min_pairs in routes:
            policy.sparse_min_pairs = min_pairs
            ms, dec = _timed(lambda ctx=ctx: decide(ctx), repeats if route == "sparse" else 1)
            q = quality(dec.accepts)
            r, c = np.nonzero(kept)
            robots = [p[0] for p in dec.accepts]
            tasks = [p[1] for p in dec.accepts]
            out["runs"].append(
                {
                    "k": k,
                    "rule": rule,
                    "route": route,
                    "build_ms": build_ms,
                    "decide_ms": ms,
                    "feasible_pairs": int(kept.sum()),
                    "tasks_offered": int(kept.any(axis=0).sum()),
                    "valid": bool(
                        all(kept[p] for p in dec.accepts)
                        and len(set(robots)) == len(robots)
                        and len(set(tasks)) == len(tasks)
                    ),
                    "q_max_diff": float(np.abs(_dense(dec.info["advantage"])[r, c] - adv[r, c]).max()),
                    **q,
                    "objective_vs_full": q["objective"] / base["objective"] if base["objective"] else 0.0,
                    **(built[k] if rule == "picking" and route == "sparse" else {}),
                }
            )
        policy.sparse_min_pairs = ImprovedDQNPolicy.sparse_min_pairs
    from policies.queue_aware import QueueAwarePolicy

    qa = QueueAwarePolicy()  # the strongest heuristic, on the same epochs (its pairs route)
    out["queue_aware"] = []
    for k in ks:
        cfg.max_candidates_per_robot = k

        def qa_epoch():  # noqa: ANN202
            ctx = picking.build_context(rows)
            ctx._forecast = None
            return ctx, qa.decide(ctx)

        ms, (ctx, dec) = _timed(qa_epoch, repeats)
        cost = qa.pair_costs(ctx, ctx.candidates.rows, ctx.candidates.cols)
        pos = ctx.candidates.find(*np.asarray(dec.accepts, dtype=np.int64).T)
        out["queue_aware"].append(
            {"k": k, "epoch_ms": ms, "assigned": len(dec.accepts), "cost_s": float(cost[pos].sum())}
        )
    k = min(ks)  # the scheduling layer's part of the epoch: Eq. 2-4 on the answer, assign, publish
    cfg.max_candidates_per_robot = k
    ctx = picking.build_context(rows)
    dec = decide(ctx)
    t0 = time.perf_counter()
    record = picking.execute(ctx, dec, 0.0)
    out["execute"] = {"k": k, "ms": (time.perf_counter() - t0) * 1000, "assigned": len(record.assigned)}
    model.close()
    out["peak_rss_mb"] = peak_rss_mb()
    return out


_RESULTS: list[dict] = []
_JSON: list[Path] = []


def _in_fresh_process(args: list[str]) -> dict:
    """Run this file with ``args`` in a fresh interpreter; its last stdout line is the JSON result.

    Every result is also appended to the ``--json`` file at once, so a later failure loses nothing.
    """
    proc = subprocess.run(
        [sys.executable, __file__, *args], cwd=ROOT, capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        raise RuntimeError(f"bench_scale {' '.join(args)} failed:\n{proc.stderr[-3000:]}")
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    _RESULTS.append(res)
    for path in _JSON:
        path.write_text(json.dumps(_RESULTS, indent=1))
    return res


def plot(rows: list[dict], path: Path) -> None:
    """Mean and p95 ms per tick against fleet size, one line per policy (and RWARE's ms per step)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=110)
    for policy in sorted({r["policy"] for r in rows if "policy" in r}):
        pts = sorted(
            (r["robots"], r["tick_ms_mean"], r["tick_ms_p95"]) for r in rows if r.get("policy") == policy
        )
        n, mean, p95 = zip(*pts, strict=True)
        line = ax.plot(n, mean, "o-", label=f"rmfs-agents, {policy}: mean")[0]
        ax.plot(n, p95, "^--", color=line.get_color(), alpha=0.7, label=f"rmfs-agents, {policy}: p95")
    rw = sorted((r["robots"], r["step_ms_mean"]) for r in rows if "step_ms_mean" in r)
    if rw:
        n, mean = zip(*rw, strict=True)
        ax.plot(n, mean, "s:", color="grey", label="RWARE (random actions): mean")
    ax.set_xscale("log")
    ax.set_yscale("log")
    sizes = sorted({r["robots"] for r in rows})
    ax.set_xticks(sizes, [str(n) for n in sizes])
    ax.minorticks_off()
    ax.set_xlabel("robots (log scale)")
    ax.set_ylabel("wall ms per tick (log scale)")
    ax.set_title("Cost per tick against fleet size (2-core dev machine)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--part", default="fleet,epoch,rware", help="comma-separated: fleet, epoch, rware")
    p.add_argument("--scales", default="100,500,1000,2000", help="fleet sizes, comma-separated")
    p.add_argument("--ticks", type=int, default=100, help="timed ticks per run")
    p.add_argument("--warmup", type=int, default=30, help="ticks before timing")
    p.add_argument("--rware-steps", type=int, default=30, help="timed RWARE steps per fleet size")
    p.add_argument("--dqn-at", default="1000", help="fleet sizes also run with the improved DQN")
    p.add_argument("--json", type=Path, help="write every result here")
    p.add_argument("--plot-from", type=Path, help="only redraw the figure from a --json file of a fleet run")
    p.add_argument("--one", help=argparse.SUPPRESS)  # internal: one measurement in this process
    args = p.parse_args()
    if args.plot_from:
        plot(json.loads(args.plot_from.read_text()), FIGURE)
        print(f"figure: {FIGURE.relative_to(ROOT)}")
        return
    if args.one:
        what, *rest = args.one.split(":")
        if what == "fleet":
            res = fleet_run(int(rest[0]), rest[1], args.ticks, args.warmup)
        elif what == "rware":
            res = rware_run(int(rest[0]), int(rest[1]), args.rware_steps)
        else:
            res = epoch_bench()
        print(json.dumps(res))
        return
    parts = set(args.part.split(","))
    unknown = parts - {"fleet", "epoch", "rware"}
    if unknown:
        p.error(f"--part: unknown part(s) {sorted(unknown)}; choose from fleet, epoch, rware")
    scales = [int(s) for s in args.scales.split(",")]
    bad = [s for s in scales if s not in SCALES]
    if bad:
        p.error(f"--scales: no layout for {bad}; choose from {sorted(SCALES)}")
    if "rware" in parts:
        try:
            import rware  # noqa: F401
        except ImportError:
            print(f"bench_scale: {RWARE_HINT}.", file=sys.stderr)
            raise SystemExit(2) from None
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"python {platform.python_version()}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}",
        flush=True,
    )
    common = [
        "--ticks",
        str(args.ticks),
        "--warmup",
        str(args.warmup),
        "--rware-steps",
        str(args.rware_steps),
    ]
    results: list[dict] = []
    if args.json:
        _JSON.append(args.json)
    dqn_at = {int(s) for s in args.dqn_at.split(",") if s}
    if parts & {"fleet", "rware"}:
        for n in scales:
            ours = _in_fresh_process([*common, "--one", f"fleet:{n}:greedy"])
            results.append(ours)
            print(
                f"{n:5d} robots greedy: {ours['tick_ms_mean']:8.1f} ms/tick (p95 {ours['tick_ms_p95']:.1f}), "
                f"{ours['robot_steps_per_s']:9.0f} robot-steps/s, peak RSS {ours['peak_rss_mb']:.0f} MiB, "
                f"{ours['tasks_done']} tasks done, {ours['charging_events']} charging events, "
                f"{ours['violations']} violations; build {ours['build_s']:.1f} s, "
                f"warm-up {ours['warmup_s']:.1f} s",
                flush=True,
            )
            if "rware" in parts:  # right after ours, in the same run: a side-by-side ratio
                rw = _in_fresh_process([*common, "--one", f"rware:{n}:{ours['cells']}"])
                rw["ours_robot_steps_per_s"] = ours["robot_steps_per_s"]
                results.append(rw)
                print(
                    f"{n:5d} robots RWARE: {rw['step_ms_mean']:8.1f} ms/step, {rw['robot_steps_per_s']:9.0f} "
                    f"robot-steps/s on {rw['cells']} cells (ours {ours['cells']}); ours / RWARE "
                    f"{ours['robot_steps_per_s'] / rw['robot_steps_per_s']:.2f}",
                    flush=True,
                )
            if n in dqn_at and "fleet" in parts:
                dq = _in_fresh_process([*common, "--one", f"fleet:{n}:improved_dqn"])
                results.append(dq)
                print(
                    f"{n:5d} robots improved_dqn: {dq['tick_ms_mean']:8.1f} ms/tick "
                    f"(p95 {dq['tick_ms_p95']:.1f}), "
                    f"{dq['robot_steps_per_s']:9.0f} robot-steps/s, peak RSS {dq['peak_rss_mb']:.0f} MiB, "
                    f"{dq['tasks_done']} tasks done, {dq['violations']} violations",
                    flush=True,
                )
        if "fleet" in parts:
            plot(results, FIGURE)
            print(f"figure: {FIGURE.relative_to(ROOT)}", flush=True)
    if "epoch" in parts:
        ep = _in_fresh_process(["--one", "epoch"])
        results.append(ep)
        print(
            f"epoch {ep['robots']} robots x {ep['tasks']} tasks (set-up {ep['setup_s']:.1f} s):", flush=True
        )
        for r in ep["runs"]:
            build = "" if r["build_ms"] is None else f"build {r['build_ms']:6.0f} ms, "
            if "epoch_ms" in r:
                build += (
                    f"(dense build {r['dense_build_ms']:.0f} ms, same pairs {r['same_pairs']}), "
                    f"build + decide {r['epoch_ms']:.1f} ms, "
                )
            print(
                f"  {r['rule']:>13} k={r['k']!s:>4} {r['route']:6s}: {build}decide {r['decide_ms']:8.1f} ms, "
                f"{r['feasible_pairs']} pairs on {r['tasks_offered']} tasks, {r['assigned']} assigned, "
                f"objective {r['objective']:.3f} ({r.get('objective_vs_full', 1.0):.3f} of full), "
                f"empty travel mean {r['empty_travel_mean_s']:.1f} s",
                flush=True,
            )
        for r in ep["queue_aware"]:
            print(
                f"  queue_aware k={r['k']:>4}: build + decide {r['epoch_ms']:.1f} ms, "
                f"{r['assigned']} assigned, cost {r['cost_s']:.1f} s",
                flush=True,
            )
        ex = ep["execute"]
        print(f"  execute (k={ex['k']}): {ex['ms']:.1f} ms, {ex['assigned']} assigned", flush=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
