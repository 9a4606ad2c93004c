"""Core simulation speed: the paper's cycle with greedy, and robot-steps/s at 100, 500 and 1000 robots.

Run: ``.venv/bin/python benchmarks/bench_core.py [--ticks 300] [--baseline DIR [--rounds N]]``. With
``--baseline`` (a checkout of another commit, e.g. ``git worktree add /tmp/base <commit>``) every figure
is measured for both trees, alternating in fresh processes of the same interpreter, and the table shows
new / baseline: a ratio measured side by side, fair even when the machine is busy; ``--rounds`` repeats
the paper cycle's pair of processes and takes medians (one pair alone is at the mercy of a load spike).
Figures go to docs/benchmarks.md. ``--freeze`` measures the paper cycle in processes set up as the ``rmfs``
command sets up its own (``gc.freeze()`` before the first model, :mod:`rmfs_agents.process`); a baseline
without that module runs plain. ``RMFS_PIBT=python`` in the environment measures the pure-Python planner.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

SCALES = {  # robots: proportionally larger layouts (blocks, stations, chargers, order lines)
    100: {"block_rows": 14, "block_cols": 16, "n_stations": 12, "n_chargers": 5, "n_tasks": 2000},
    500: {"block_rows": 30, "block_cols": 36, "n_stations": 25, "n_chargers": 25, "n_tasks": 10000},
    1000: {"block_rows": 40, "block_cols": 50, "n_stations": 36, "n_chargers": 50, "n_tasks": 20000},
}
ROOT = Path(__file__).resolve().parents[1]


def paper_cycle(repeats: int) -> tuple[float, float, float]:
    """Median and best wall seconds, and median CPU seconds, of one full paper cycle with greedy.

    The model build is included. With ``RMFS_BENCH_FREEZE=1`` the process asks for the collector freeze
    the ``rmfs`` command asks for (:mod:`rmfs_agents.process`; a tree without that module runs plain).
    """
    if os.environ.get("RMFS_BENCH_FREEZE") == "1":
        try:
            from rmfs_agents.process import freeze_after_startup
        except ImportError:
            pass
        else:
            freeze_after_startup()
    from rmfs_agents.model import RMFSModel

    times, cpu = [], []
    for seed in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        model = RMFSModel(policy="greedy", seed=seed)
        model.run()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        model.close()
    return statistics.median(times), min(times), statistics.median(cpu)


def robot_steps(n: int, ticks: int) -> tuple[float, float, int]:
    """Robot-steps per second with allocation running (after a 50-tick warm-up), and build seconds."""
    from rmfs_agents.model import RMFSModel

    t0 = time.perf_counter()
    model = RMFSModel(policy="greedy", n_robots=n, seed=1, max_candidates_per_robot=32, **SCALES[n])
    build = time.perf_counter() - t0
    for _ in range(50):
        model.step()
    t0 = time.perf_counter()
    for _ in range(ticks):
        model.step()
    rate = n * ticks / (time.perf_counter() - t0)
    done = model.picking.completed
    model.close()
    return rate, build, done


def _measure_in(tree: Path, what: str, arg: int, ticks: int) -> dict:
    """Run one measurement of this file's functions against the package in ``tree``, in a fresh process."""
    code = (
        "import json, sys; sys.path.insert(0, sys.argv[1]); sys.path.insert(1, sys.argv[2]);"
        "import bench_core as b; w, a, t = sys.argv[3], int(sys.argv[4]), int(sys.argv[5]);"
        "r = b.paper_cycle(a) if w == 'paper' else b.robot_steps(a, t); print(json.dumps(r))"
    )
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run(
        [sys.executable, "-c", code, str(tree), str(Path(__file__).parent), what, str(arg), str(ticks)],
        cwd=tree,
        env=env,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--ticks", type=int, default=300)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--baseline", type=Path, help="another checkout to measure side by side")
    p.add_argument("--scales", default="100,500,1000", help="fleet sizes, comma-separated")
    p.add_argument("--freeze", action="store_true", help="paper cycle with the rmfs command's gc freeze")
    p.add_argument(
        "--rounds",
        type=int,
        default=1,
        help="with --baseline: measure the paper cycle this many times per tree, alternating (medians)",
    )
    args = p.parse_args()
    if args.freeze:
        os.environ["RMFS_BENCH_FREEZE"] = "1"  # read by paper_cycle, here and in the measuring processes
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"python {platform.python_version()}, {time.strftime('%Y-%m-%d')}"
    )
    scales = [int(s) for s in args.scales.split(",")]
    if args.baseline is None:
        med, best, _ = paper_cycle(args.repeats)
        print(f"paper cycle (greedy): median {med:.3f} s, best {best:.3f} s over {args.repeats} seeds")
        for n in scales:
            rate, build, done = robot_steps(n, args.ticks)
            print(
                f"{n:5d} robots: {rate:9.0f} robot-steps/s (build {build:.2f} s, {done} tasks done in "
                f"{args.ticks + 50} ticks)"
            )
        return
    trees = {"new": ROOT, "baseline": args.baseline.resolve()}
    for what, arg in [("paper", args.repeats), *(("steps", n) for n in scales)]:
        res: dict[str, list] = {}
        for _ in range(max(1, args.rounds) if what == "paper" else 1):
            for name, tree in trees.items():  # alternate: new, baseline (a load spike hits both)
                res.setdefault(name, []).append(_measure_in(tree, what, arg, args.ticks))
        if what == "paper":
            wall = {k: statistics.median(r[0] for r in v) for k, v in res.items()}
            cpu = {k: statistics.median(r[2] for r in v) for k, v in res.items()}
            print(
                f"paper cycle median s over {len(res['new'])} round(s): new {wall['new']:.3f} "
                f"(CPU {cpu['new']:.3f}), baseline {wall['baseline']:.3f} (CPU {cpu['baseline']:.3f}), "
                f"new/baseline {wall['new'] / wall['baseline']:.2f} (CPU {cpu['new'] / cpu['baseline']:.2f})"
            )
            continue
        new, base = res["new"][0], res["baseline"][0]
        print(
            f"{arg:5d} robots robot-steps/s: new {new[0]:9.0f} ({new[2]} tasks done), "
            f"baseline {base[0]:9.0f} ({base[2]} done), new/baseline {new[0] / base[0]:.2f}"
        )


if __name__ == "__main__":
    main()
