"""Stress run of the second scenario generator (``benchmarks/scenario_gen2.py``), watched tick by tick.

Each scenario runs in a worker process with a wall-time cap and a tick cap. After every tick an observer
outside the model reads each robot's cell and battery (:func:`physics_breaches`: a shared cell, a swap, a
jump, a battery outside [0, 100] %), the lowest battery of the fleet, and how often a robot changed cells
with its battery at 0 % before and after the tick (driven or pushed with no energy).

The JSON report holds, per scenario, the overrides and the outcome: ``complete``; ``violated`` (every
task done, but an invariant broke on the way); ``stalled`` (the model's stall detector); ``max_ticks``;
``wall_cap``; ``refused`` by the config or layout validator, with its first line; ``error``, with its
traceback. Then makespan and lower bound, invariant violations, livelocks, the lowest battery, the
warnings the model gave at build, and for an unfinished cycle snapshots of the fleet (robot states,
released orders, open tasks) with a rough kind of failure. At the end: tables by outcome, by generator
part and family, by policy.

Run: ``.venv/bin/python benchmarks/stress_gen2.py --scenarios 200 --seed 0 --processes 1
--out /tmp/gen2.json [--families] [--family-seeds 5] [--wall-cap 20]``; ``--only-families`` runs the
hand-drawn maps alone, ``--policies greedy,ssi`` restricts the policies.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import platform
import re
import signal
import sys
import time
import traceback
import warnings
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from scenario_gen2 import BASE_ENERGY, FAMILIES, draw, hand_drawn  # noqa: E402

from policies.base import registered_policies  # noqa: E402
from rmfs_agents.config import ConfigError  # noqa: E402
from rmfs_agents.model import RMFSModel  # noqa: E402
from rmfs_agents.warehouse.layout import LayoutError  # noqa: E402
from rmfs_agents.warehouse.physics_check import physics_breaches  # noqa: E402

#: ``violated``: every task done, but an invariant broke on the way (the model calls such a run incomplete).
OUTCOMES = ("complete", "violated", "stalled", "max_ticks", "wall_cap", "refused", "error")
#: Robot states (``rmfs_agents.entities.RobotState``) that belong to charging.
CHARGE_STATES = {"to_charger", "charge_queue", "charging"}
#: Robot states in which a robot may be offered a task.
FREE_STATES = {"idle", "parking", "holding"}


#: Ticks after the last finished task at which the fleet is photographed (the snapshot ``stuck``).
STUCK_AFTER = 600


class _HardTimeout(Exception):
    """A single tick (or the build) took far longer than the wall cap."""


def _alarm(signum: int, frame: Any) -> None:
    raise _HardTimeout("hard timeout: one call ran past three times the wall cap")


def _features(model: RMFSModel) -> dict[str, Any]:
    """What the scenario is made of, for grouping the failures."""
    cfg = model.config
    e = cfg.energy
    n = len(model.robots)
    chargers = len(model.chargers)
    bays = sum(1 + len(model.layout.queue_cells.get(c, [])) for c in model.layout.charger_cells)
    return {
        "n_robots": n,
        "n_stations": len(model.stations),
        "n_chargers": chargers,
        "robots_per_charger": round(n / chargers, 2),
        "robots_per_charger_bay": round(n / max(1, bays), 2),
        "threshold_pct": e.threshold_pct,
        "initial_pct": [e.initial_min_pct, e.initial_max_pct],
        "start_below_threshold": int(sum(r.battery < e.threshold_pct for r in model.robots)),
        "energy_factor": round(e.move_pct / BASE_ENERGY["move_pct"], 2),
        "density": round(n / max(1, int(model.layout.through_unloaded.sum())), 3),
        "grid": [model.layout.width, model.layout.height],
        "arrival": cfg.orders.arrival,
        "bursts": len(cfg.faults.order_bursts),
        "faults": bool(
            cfg.faults.robot_rate_per_h > 0 or cfg.faults.charger_outages or cfg.faults.station_closures
        ),
        "max_candidates": cfg.max_candidates_per_robot,
    }


def _snapshot(model: RMFSModel) -> dict[str, Any]:
    """The fleet now: robot states, batteries, released orders, open tasks, and a rough kind of stall.

    The kind, first match: ``waiting_for_orders`` (orders are still to arrive, no task is open and no
    robot works on one), ``idle_with_open_tasks`` (tasks wait for a robot while half the fleet or more
    is free), ``dead_battery`` (a robot at 0 %), ``charging_crowd`` (half the fleet or more charging,
    queueing for a charger or below the threshold), else ``traffic``.
    """
    states = Counter(r.state.name.lower() for r in model.robots)
    batteries = [float(r.battery) for r in model.robots]
    thr = model.config.energy.threshold_pct
    n = len(model.robots)
    released = bool(model.order_processing.all_released)
    open_tasks = len(model.picking.open_tasks)
    charging = sum(states[s] for s in CHARGE_STATES)
    free = sum(states[s] for s in FREE_STATES)
    working = n - free - charging - states["fault"]
    if not released and open_tasks == 0 and working == 0:
        kind = "waiting_for_orders"
    elif open_tasks > 0 and free >= n / 2:
        kind = "idle_with_open_tasks"
    elif min(batteries) <= 0:
        kind = "dead_battery"
    elif charging >= n / 2 or sum(b < thr for b in batteries) >= n / 2:
        kind = "charging_crowd"
    else:
        kind = "traffic"
    return {
        "tick": int(model.steps),
        "states": dict(states),
        "below_threshold": int(sum(b < thr for b in batteries)),
        "at_zero": int(sum(b <= 0 for b in batteries)),
        "orders_all_released": released,
        "open_tasks": open_tasks,
        "tasks_done": int(model.picking.completed),
        "charging_events": int(sum(r.charging_events for r in model.robots)),
        "min_battery_pct": round(min(batteries), 3),
        "kind": kind,
    }


def run_one(job: dict[str, Any]) -> dict[str, Any]:
    """Run one scenario under the observer; never raises (errors are part of the result)."""
    out: dict[str, Any] = {k: job[k] for k in ("index", "part", "family", "overrides")}
    overrides = job["overrides"]
    out["policy"] = overrides.get("policy", "greedy")
    wall_cap, observe = float(job["wall_cap_s"]), bool(job["observe"])
    t0 = time.perf_counter()
    signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(int(3 * wall_cap + 60))
    try:
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                model = RMFSModel(**{"policy": "greedy", **overrides})
        except (ConfigError, LayoutError) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            return {**out, "outcome": "refused", "reason": first, "wall_s": time.perf_counter() - t0}
        out["warnings"] = [str(w.message).splitlines()[0] for w in caught]
        out["features"] = _features(model)
        tick_cap = min(int(job["tick_cap"] or model.config.max_ticks), model.config.max_ticks)
        breaches: Counter[str] = Counter()
        first_breach = None
        moved_at_zero = 0
        prev = [int(r.c) for r in model.robots]
        prev_bat = [float(r.battery) for r in model.robots]
        min_bat = min(prev_bat)
        if observe:
            for b in physics_breaches(None, prev, prev_bat, model.layout.width):
                breaches[b.kind] += 1
                first_breach = first_breach or f"tick 0: {b.kind} robots {b.robots} cells {b.cells}"
        capped = False
        done, last_done, stuck, first_stuck, first_zero = 0, 0, None, None, None
        while model.running and model.steps < tick_cap:
            model.step()
            if model.picking.completed != done:
                done, last_done = model.picking.completed, model.steps
            elif model.steps - last_done == STUCK_AFTER:
                stuck = _snapshot(model)
                first_stuck = first_stuck or stuck
            cur = [int(r.c) for r in model.robots]
            bat = [float(r.battery) for r in model.robots]
            low = min(bat)
            min_bat = min(min_bat, low)
            if first_zero is None and low <= 0:
                first_zero = int(model.steps)
            if low <= 0 and min(prev_bat) <= 0:  # moved with no energy before or after (no rescue)
                moved_at_zero += sum(
                    1
                    for a, c, e, f in zip(prev, cur, prev_bat, bat, strict=True)
                    if a != c and e <= 0 and f <= 0
                )
            if observe:
                for b in physics_breaches(prev, cur, bat, model.layout.width):
                    breaches[b.kind] += 1
                    first_breach = (
                        first_breach or f"tick {model.steps}: {b.kind} robots {b.robots} cells {b.cells}"
                    )
            prev, prev_bat = cur, bat
            if time.perf_counter() - t0 > wall_cap:
                capped = model.running
                break
        s = model.summary()
        if model.cycle_complete:
            outcome = "violated" if model.violations else "complete"
        elif s.get("stalled"):
            outcome = "stalled"
        elif capped:
            outcome = "wall_cap"
        else:
            outcome = "max_ticks"
        makespan, bound = s.get("makespan_s"), s.get("lower_bound_s") or 0.0
        out.update(
            outcome=outcome,
            reason=s.get("incomplete_reason"),
            makespan_s=makespan,
            lower_bound_s=float(bound),
            ratio=float(makespan / bound) if outcome == "complete" and makespan and bound > 0 else None,
            ticks=int(s["ticks"]),
            completed_tasks=int(s["completed_tasks"]),
            open_tasks=int(s["open_tasks"]),
            open_orders=int(s["open_orders"]),
            invariant_violations=int(s["invariant_violations"]),
            first_violation=model.violations[0] if model.violations else None,
            livelocks=int(s.get("livelocks", 0)),
            observer_breaches=dict(breaches),
            first_breach=first_breach,
            min_battery_pct=float(min_bat),
            moved_at_zero=int(moved_at_zero),
            charging_events=int(s.get("charging_events", 0)),
            energy_stops=s.get("energy_stops"),
            breakdowns=s.get("breakdowns"),
            last_done_tick=int(last_done),
            first_zero_tick=first_zero,
        )
        if outcome not in ("complete", "violated"):
            # the kind of failure: from the fleet 600 ticks into the last stretch without progress
            stuck = stuck if stuck is not None and model.steps - last_done >= STUCK_AFTER else None
            out["end"] = _snapshot(model)
            out["stuck"] = stuck
            out["first_stuck"] = first_stuck
            out["kind"] = (stuck or out["end"])["kind"]
            if (
                out["kind"] == "dead_battery"
                and first_stuck is not None
                and first_stuck["kind"] == "traffic"
                and first_zero is not None
                and first_stuck["tick"] < first_zero
            ):
                out["kind"] = "traffic_then_dead_battery"
            if outcome == "wall_cap" and model.steps - last_done < STUCK_AFTER:
                out["kind"] = "progressing"
        model.close()
    except Exception as exc:  # a crash of the model (or a hard timeout) is a result, not a failure here
        out.update(outcome="error", reason=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
    finally:
        signal.alarm(0)
    out["wall_s"] = time.perf_counter() - t0
    return out


# ------------------------------------------------------------------------------------------ tables
def _table(results: list[dict[str, Any]], key: str, title: str) -> str:
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in results:
        groups.setdefault(str(r.get(key)), []).append(r)
    head = (
        f"{title:>18} {'n':>5} "
        + " ".join(f"{o:>9}" for o in OUTCOMES)
        + f" {'viol':>5} {'livel':>5} {'at0%':>5}"
    )
    lines = [head, "-" * len(head)]
    for name, g in [*sorted(groups.items()), ("all", results)]:
        c = Counter(r["outcome"] for r in g)
        viol = sum(bool(r.get("invariant_violations")) or bool(r.get("observer_breaches")) for r in g)
        liv = sum(bool(r.get("livelocks")) for r in g)
        zero = sum(bool(r.get("moved_at_zero")) for r in g)
        lines.append(
            f"{name:>18} {len(g):5d} "
            + " ".join(f"{c[o]:9d}" for o in OUTCOMES)
            + f" {viol:5d} {liv:5d} {zero:5d}"
        )
    return "\n".join(lines)


def summary_tables(results: list[dict[str, Any]]) -> str:
    """Outcome counts by generator part and family, by policy, and the kinds of unfinished cycles."""
    for r in results:
        r["_group"] = r["family"] if r["part"] == "hand" else f"gen2/{r['family']}"
        r["_part"] = r["part"]
    parts = [
        "viol: scenarios with an invariant violation or an observer breach; livel: with a livelock report; "
        "at0%: with a robot that changed cells at 0 % battery",
        _table(results, "_part", "part"),
        _table(results, "_group", "part / family"),
        _table(results, "policy", "policy"),
    ]
    kinds = Counter((r["_group"], r["outcome"], r["kind"]) for r in results if "kind" in r)
    if kinds:
        parts.append(
            "unfinished cycles by kind (rough, from the fleet 600 ticks into the last stretch without a "
            "finished task):\n"
            + "\n".join(f"  {g:>24} {o:>9} {k:>26} {n:5d}" for (g, o, k), n in sorted(kinds.items()))
        )
    refused = Counter(
        re.sub(r"\d+(\.\d+)?", "N", r["reason"])[:100] for r in results if r["outcome"] == "refused"
    )
    if refused:
        parts.append(
            "refused, by the validator's first line (numbers as N):\n"
            + "\n".join(f"  {n:4d}  {msg}" for msg, n in refused.most_common())
        )
    errors = Counter(r["reason"][:120] for r in results if r["outcome"] == "error")
    if errors:
        parts.append("errors:\n" + "\n".join(f"  {n:4d}  {msg}" for msg, n in errors.most_common()))
    for r in results:
        del r["_group"], r["_part"]
    return "\n\n".join(parts)


# ------------------------------------------------------------------------------------------ main
def make_jobs(args: argparse.Namespace, policies: list[str]) -> list[dict[str, Any]]:
    """The scenarios of the run: ``--scenarios`` random ones, then K seeds of each hand-drawn family."""
    common = {"wall_cap_s": args.wall_cap, "tick_cap": args.tick_cap, "observe": not args.no_observer}
    jobs: list[dict[str, Any]] = []
    if not args.only_families:
        rng = np.random.default_rng(args.seed)
        for i in range(args.scenarios):
            o = draw(rng, policies)
            shape = "line" if min(o["block_rows"], o["block_cols"]) == 1 else "grid"
            jobs.append({"index": i, "part": "gen2", "family": shape, "overrides": o, **common})
    if args.families or args.only_families:
        for f, fam in enumerate(FAMILIES):
            rng = np.random.default_rng([args.seed, 1 + f])
            for _ in range(args.family_seeds):
                o = hand_drawn(rng, fam, policies)
                jobs.append({"index": len(jobs), "part": "hand", "family": fam, "overrides": o, **common})
    return jobs


def _quiet_worker() -> None:
    """One torch thread per worker (the learning policies), so that workers do not oversubscribe the cores."""
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency of the learning policies only
        pass


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenarios", type=int, default=200, help="random scenarios (default 200)")
    p.add_argument("--seed", type=int, default=0, help="seed of the generator (default 0)")
    p.add_argument("--processes", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--out", type=Path, default=None, help="the JSON report")
    p.add_argument("--families", action="store_true", help="also run the hand-drawn families")
    p.add_argument("--only-families", action="store_true", help="run the hand-drawn families only")
    p.add_argument("--family-seeds", type=int, default=5, help="maps per family (default 5)")
    p.add_argument("--wall-cap", type=float, default=20.0, help="wall seconds per scenario (default 20)")
    p.add_argument("--tick-cap", type=int, default=None, help="ticks per scenario (default: its max_ticks)")
    p.add_argument("--policies", default=None, help="comma-separated policies (default: every registered)")
    p.add_argument("--no-observer", action="store_true", help="skip the outside physics check")
    args = p.parse_args()
    policies = args.policies.split(",") if args.policies else registered_policies(planners=False)
    jobs = make_jobs(args, policies)
    t0 = time.perf_counter()
    results: list[dict[str, Any]] = []

    def dump(final: bool) -> None:
        if args.out is None:
            return
        args.out.parent.mkdir(parents=True, exist_ok=True)
        report = {
            "args": {k: str(v) for k, v in vars(args).items()},
            "machine": f"{platform.processor() or platform.machine()}, python {platform.python_version()}",
            "wall_s": time.perf_counter() - t0,
            "finished": final,
            "results": sorted(results, key=lambda r: r["index"]),
        }
        if final:
            report["tables"] = summary_tables(results)
        args.out.write_text(json.dumps(report, indent=1, default=str))

    with multiprocessing.Pool(args.processes, initializer=_quiet_worker, maxtasksperchild=25) as pool:
        for r in pool.imap_unordered(run_one, jobs):
            results.append(r)
            if r["outcome"] not in ("complete", "violated", "refused"):
                print(
                    f"[{len(results)}/{len(jobs)}] {r['part']}/{r['family']} #{r['index']}: {r['outcome']} "
                    f"({r.get('reason')}) {r.get('kind', '')}",
                    flush=True,
                )
            if len(results) % 25 == 0:
                dump(False)
    wall = time.perf_counter() - t0
    print(
        f"\n{len(jobs)} scenarios, seed {args.seed}, {args.processes} processes, {wall:.0f} s, wall cap "
        f"{args.wall_cap:g} s ({platform.processor() or platform.machine()}, python "
        f"{platform.python_version()})\n"
    )
    print(summary_tables(results))
    dump(True)
    if args.out is not None:
        print(f"\nreport: {args.out}")


if __name__ == "__main__":
    main()
