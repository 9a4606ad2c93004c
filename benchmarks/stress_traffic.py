"""Traffic stress test: many random scenarios, each watched tick by tick from outside the model.

An external observer reads every robot's cell and battery after every tick and counts breaches of the
physics (two robots in one cell, stations, chargers and queue lanes included; a swap; a move of more than
one cell; a battery outside [0, 100] %). Each run also reports whether its cycle completed, stalled, had
invariant violations or livelocks, and its makespan over the lower bound. The scenarios span 1-80 robots,
1-12 stations, 2-12 x 2-14 block grids, 0-0.3 robots per free cell, every registered policy, batch and
Poisson orders, faults on and off. ``tests/test_traffic.py`` runs a smaller sample of the same kind in CI.

Run: ``.venv/bin/python benchmarks/stress_traffic.py [--scenarios 1000] [--seed 0] [--processes 2]
[--out runs/stress_traffic.json]``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import platform
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from policies.base import registered_policies
from rmfs_agents.config import ConfigError, build_config
from rmfs_agents.model import RMFSModel
from rmfs_agents.warehouse.layout import LayoutError
from rmfs_agents.warehouse.layout_generator import build_layout
from rmfs_agents.warehouse.physics_check import physics_breaches

MAX_TICKS = 20_000
SAFETY: dict[str, Any] = {"max_ticks": MAX_TICKS, "traffic.stall_s": 3000}
BANDS = ((0.0, 0.05, "<0.05"), (0.05, 0.1, "0.05-0.1"), (0.1, 0.2, "0.1-0.2"), (0.2, float("inf"), ">0.2"))


def _width(cols: int) -> int:
    return 1 + cols * 2 + (cols - 1) + 4


def _height(rows: int) -> int:
    return 1 + rows * 4 + (rows - 1) + 3


def draw_scenario(rng: np.random.Generator, policies: list[str]) -> tuple[dict[str, Any], float]:
    """Scenario overrides and the target density.

    The grid is kept small enough for <= 80 robots to reach it.
    """
    density = float(rng.uniform(0.002, 0.3))
    rows = int(
        rng.integers(2, max(r for r in range(2, 13) if r == 2 or density * _width(2) * _height(r) <= 80) + 1)
    )
    cols = int(
        rng.integers(
            2, max(c for c in range(2, 15) if c == 2 or density * _width(c) * _height(rows) <= 80) + 1
        )
    )
    n_stations = int(rng.integers(1, min(12, max(1, (_width(cols) - 3) // 4)) + 1))
    n_chargers = int(rng.integers(1, 4))
    params: dict[str, Any] = {
        "policy": str(rng.choice(policies)),
        "seed": int(rng.integers(0, 2**31)),
        "block_rows": rows,
        "block_cols": cols,
        "n_stations": n_stations,
        "n_chargers": n_chargers,
        "n_tasks": int(rng.integers(5, 61)),
        "batching": str(rng.choice(["round_robin", "least_loaded", "shelf_affinity"])),
    }
    if rng.random() < 0.25:
        params.update(arrival="poisson", arrival_rate_per_h=float(rng.choice([120.0, 600.0, 2400.0])))
    if rng.random() < 0.5:
        params["faults.robot_rate_per_h"] = float(rng.choice([0.5, 2.0, 6.0]))
        params["faults.robot_repair_s"] = float(rng.choice([30.0, 60.0, 300.0]))
        if rng.random() < 0.5:
            params["faults.charger_outages"] = [
                {
                    "charger": int(rng.integers(n_chargers)),
                    "start_s": float(rng.integers(0, 600)),
                    "duration_s": 300.0,
                }
            ]
        if rng.random() < 0.5:
            params["faults.station_closures"] = [
                {
                    "station": int(rng.integers(n_stations)),
                    "start_s": float(rng.integers(0, 600)),
                    "duration_s": 400.0,
                }
            ]
        if rng.random() < 0.5:
            params["faults.order_bursts"] = [
                {"start_s": float(rng.integers(0, 900)), "n_lines": int(rng.integers(1, 30))}
            ]
    return params, density


def _observe(model: RMFSModel, prev: list[int] | None, cur: list[int], breaches: dict[str, Any]) -> None:
    xy = model.layout.xy
    batteries = [r.battery for r in model.robots]
    for kind, rows, cells in physics_breaches(prev, cur, batteries, model.layout.width):
        breaches["counts"][kind] = breaches["counts"].get(kind, 0) + 1
        who = ", ".join(str(model.robots[i].unique_id) for i in rows)
        where = [xy(c) for c in cells]
        breaches["first"] = breaches["first"] or f"tick {model.steps}: {kind}: robots {who} at {where}"


def run_scenario(job: tuple[int, dict[str, Any], float]) -> dict[str, Any]:
    """Run one scenario under the observer; never raises (errors are reported in the result)."""
    index, params, density = job
    out: dict[str, Any] = {"index": index, "params": params, "target_density": density}
    t0 = time.perf_counter()
    try:
        keys = ("block_rows", "block_cols", "n_stations", "n_chargers")
        free = int(
            build_layout(build_config(n_robots=1, **{k: params[k] for k in keys})).through_unloaded.sum()
        )
    except (ConfigError, LayoutError) as exc:  # the layout cannot be built
        return {**out, "invalid": str(exc)}
    params = {**params, "n_robots": max(1, min(80, round(density * free)))}
    out.update(params=params, free_cells=free, density=params["n_robots"] / free)
    breaches: dict[str, Any] = {"counts": {}, "first": None}
    try:
        model = RMFSModel(**params, **SAFETY)
        prev = [int(r.c) for r in model.robots]
        _observe(model, None, prev, breaches)
        while model.running and model.steps < MAX_TICKS:
            model.step()
            cur = [int(r.c) for r in model.robots]
            _observe(model, prev, cur, breaches)
            prev = cur
        s = model.summary()
        model.close()
    except Exception as exc:
        return {
            **out,
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(),
            "wall_s": time.perf_counter() - t0,
        }
    bound = s.get("lower_bound_s") or 0.0
    makespan = s.get("makespan_s")  # None for an incomplete cycle
    out.update(
        complete=bool(s["complete"]),
        stalled=bool(s.get("stalled", False)),
        incomplete_reason=s.get("incomplete_reason"),
        open_orders=int(s["open_orders"]),
        invariant_violations=int(s["invariant_violations"]),
        livelocks=int(s.get("livelocks", 0)),
        observer_breaches=breaches["counts"],
        first_breach=breaches["first"],
        makespan_s=None if makespan is None else float(makespan),
        lower_bound_s=float(bound),
        ratio=float(makespan / bound) if s["complete"] and makespan is not None and bound > 0 else None,
        ticks=int(s["ticks"]),
        wall_s=time.perf_counter() - t0,
    )
    return out


def _band(density: float) -> str:
    return next(name for lo, hi, name in BANDS if lo <= density < hi)


def table(results: list[dict[str, Any]]) -> str:
    """Counts by density band (robots per free cell), and the worst makespan / lower bound."""
    runs = [r for r in results if "density" in r]
    rows = [(name, [r for r in runs if _band(r["density"]) == name]) for *_, name in BANDS] + [("all", runs)]
    head = (
        f"{'density':>9} {'count':>6} {'complete':>9} {'stalled':>8} {'breaches':>9} {'livelocks':>10} "
        f"{'errors':>7} {'wall s':>7} {'worst x':>8}"
    )
    lines = [head, "-" * len(head)]
    for name, group in rows:
        ok = [r for r in group if "error" not in r]
        ratios = [r["ratio"] for r in ok if r.get("ratio") is not None]
        lines.append(
            f"{name:>9} {len(group):6d} {sum(r['complete'] for r in ok):9d} "
            f"{sum(r['stalled'] for r in ok):8d} "
            f"{sum(bool(r['observer_breaches']) or r['invariant_violations'] > 0 for r in ok):9d} "
            f"{sum(r['livelocks'] > 0 for r in ok):10d} {len(group) - len(ok):7d} "
            f"{np.mean([r['wall_s'] for r in group]) if group else float('nan'):7.2f} "
            f"{max(ratios) if ratios else float('nan'):8.2f}"
        )
    invalid = sum("invalid" in r for r in results)
    lines.append(f"({invalid} of {len(results)} drawn scenarios had a layout that cannot be built)")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenarios", type=int, default=1000, help="random scenarios to run (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the scenario generator (default 0)")
    p.add_argument("--processes", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--out", type=Path, default=None, help="write every result to this JSON file")
    args = p.parse_args()
    rng = np.random.default_rng(args.seed)
    policies = registered_policies(planners=False)
    jobs = [(i, *draw_scenario(rng, policies)) for i in range(args.scenarios)]
    t0 = time.perf_counter()
    results: list[dict[str, Any]] = []
    with multiprocessing.Pool(args.processes, initializer=_quiet_torch) as pool:
        for r in pool.imap_unordered(run_scenario, jobs):
            results.append(r)
            if "error" in r or r.get("observer_breaches") or (r.get("complete") is False):
                print(
                    f"scenario {r['index']}: "
                    f"{r.get('error') or r.get('first_breach') or r.get('incomplete_reason')} "
                    f"{r['params']}",
                    flush=True,
                )
    results.sort(key=lambda r: r["index"])
    wall = time.perf_counter() - t0
    print(
        f"\n{args.scenarios} scenarios, seed {args.seed}, {args.processes} processes, {wall:.0f} s "
        f"({platform.processor() or platform.machine()}, python {platform.python_version()})\n"
    )
    print(table(results))
    ranked = [r for r in results if r.get("ratio") is not None]
    if ranked:
        worst = max(ranked, key=lambda r: r["ratio"])
        print(
            f"\nworst makespan / lower bound: {worst['ratio']:.2f} ({worst['makespan_s']:.0f} s / "
            f"{worst['lower_bound_s']:.0f} s), scenario {worst['params']}"
        )
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(
            json.dumps(
                {"args": {k: str(v) for k, v in vars(args).items()}, "wall_s": wall, "results": results},
                indent=1,
            )
        )
        print(f"results: {args.out}")


def _quiet_torch() -> None:
    """One torch thread per worker (the learning policies), so that workers do not oversubscribe the cores."""
    import torch

    torch.set_num_threads(1)


if __name__ == "__main__":
    main()
