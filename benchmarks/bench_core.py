"""Core simulation speed: the paper's cycle with greedy, and robot-steps/s at 100, 500 and 1000 robots.

Run: ``.venv/bin/python benchmarks/bench_core.py [--ticks 300]``. Figures go to docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

from rmfs_agents.model import RMFSModel

SCALES = {  # robots: proportionally larger layouts (blocks, stations, chargers, order lines)
    100: {"block_rows": 14, "block_cols": 16, "n_stations": 12, "n_chargers": 5, "n_tasks": 2000},
    500: {"block_rows": 30, "block_cols": 36, "n_stations": 25, "n_chargers": 25, "n_tasks": 10000},
    1000: {"block_rows": 40, "block_cols": 50, "n_stations": 36, "n_chargers": 50, "n_tasks": 20000},
}


def paper_cycle(repeats: int) -> tuple[float, float]:
    """Median and best wall seconds of one full paper cycle with greedy (model build included)."""
    times = []
    for seed in range(repeats):
        t0 = time.perf_counter()
        model = RMFSModel(policy="greedy", seed=seed)
        model.run()
        times.append(time.perf_counter() - t0)
        model.close()
    return statistics.median(times), min(times)


def robot_steps(n: int, ticks: int) -> tuple[float, float, int]:
    """Robot-steps per second with allocation running (after a 50-tick warm-up), and build seconds."""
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


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--ticks", type=int, default=300)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}")
    med, best = paper_cycle(args.repeats)
    print(f"paper cycle (greedy): median {med:.3f} s, best {best:.3f} s over {args.repeats} seeds")
    for n in SCALES:
        rate, build, done = robot_steps(n, args.ticks)
        print(f"{n:5d} robots: {rate:9.0f} robot-steps/s (build {build:.2f} s, {done} tasks done in {args.ticks + 50} ticks)")


if __name__ == "__main__":
    main()
