"""The learning targets of issue 24 (item 7), checked from measured runs: met or missed, and by how much.

Inputs: the ``runs.csv`` of an ``rmfs charging-rules`` run per regime (every line on test seeds that neither
training nor checkpoint choice used, each heuristic under its best fixed charging rule chosen on validation
seeds) and the rollout planner's headroom runs (``benchmarks/headroom.py`` JSON lines). For each regime:

* the headroom: the planner's paired gain over ``queue_aware`` on the energy-neutral makespan (95 % t);
* where the headroom exceeds its interval, the learner must capture at least half of it, beat
  ``queue_aware`` with an interval that excludes zero, and decide within 10x ``queue_aware``'s time;
* on the paper scenario (180 tasks) the learner must be at least 2 % faster than the best fixed-rule
  heuristic (stretch: the paper's +14.91 % over ``market``).

Run::

    python benchmarks/targets.py --regime paper=runs/cr_paper/runs.csv --headroom docs/data/headroom.jsonl

Prints a Markdown table (``docs/results.md``, "Targets").
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from rmfs_agents.experiments.compare_stats import t_interval

KEY = "energy_neutral_makespan_s"


def read_runs(path: Path) -> list[dict[str, Any]]:
    """The rows of a ``charging-rules`` ``runs.csv``, numbers as floats."""
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        r["seed"] = int(r["seed"])
        r["complete"] = r["complete"] == "True"
        for k in (KEY, "makespan_s", "decision_ms_per_epoch"):
            if k in r and r[k] not in ("", "None"):
                r[k] = float(r[k])
    return rows


def gain(ref: list[dict[str, Any]], new: list[dict[str, Any]], key: str = KEY) -> tuple[float, float, int]:
    """Paired gain of ``new`` over ``ref`` in percent (positive: faster), its 95 % t half-width, pairs."""
    by = {r["seed"]: r for r in ref if r["complete"]}
    d = [
        100 * (by[r["seed"]][key] - r[key]) / by[r["seed"]][key]
        for r in new
        if r["complete"] and r["seed"] in by
    ]
    m, h = t_interval(d)
    return m, h, len(d)


def headroom(path: Path | None, regime: str) -> tuple[float, float, int] | None:
    """The rollout planner's paired gain over ``queue_aware`` on ``regime`` (``None``: not measured)."""
    if path is None or not path.exists():
        return None
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    rows = [r for r in rows if r["regime"] == regime]
    base = [r for r in rows if r["policy"] == "queue_aware"]
    plan = [r for r in rows if r["policy"] == "rollout"]
    return gain(base, plan) if plan else None


def check(
    regime: str, runs: list[dict[str, Any]], room: tuple[float, float, int] | None, learner: str
) -> list[str]:
    """The target rows of one regime."""
    lines = list(dict.fromkeys(r["line"] for r in runs))
    by_line = {ln: [r for r in runs if r["line"] == ln] for ln in lines}
    mine = next((ln for ln in lines if ln.split(" (")[0] == learner), None)
    qa = next((ln for ln in lines if ln.split(" (")[0] == "queue_aware"), None)
    heur = [ln for ln in lines if ln.split(" (")[0] not in (learner, "dqn", "formula", "rollout")]
    if mine is None or qa is None:
        return [f"| {regime} | (needs the lines {learner} and queue_aware) | | | |"]
    best = min(heur, key=lambda ln: np.mean([r[KEY] for r in by_line[ln] if r["complete"]]))
    out = []
    g_qa = gain(by_line[qa], by_line[mine])
    t_qa = np.mean([r["decision_ms_per_epoch"] for r in by_line[qa]])
    t_me = np.mean([r["decision_ms_per_epoch"] for r in by_line[mine]])
    if room is not None:
        m, h, n = room
        out.append(
            f"| {regime} | headroom: rollout over queue_aware ({n} seeds) | {m:+.2f} % +- {h:.2f} | - | - |"
        )
        if m - h > 0:
            need = m / 2
            ok = g_qa[0] >= need and g_qa[0] - g_qa[1] > 0 and t_me <= 10 * t_qa
            out.append(
                f"| {regime} | {mine} over {qa}: >= half the headroom ({need:+.2f} %), interval above 0, "
                f"decision time <= 10x | {g_qa[0]:+.2f} % +- {g_qa[1]:.2f} ({g_qa[2]} seeds); "
                f"{t_me:.2f} vs {t_qa:.2f} ms/epoch | {'met' if ok else 'missed'} | "
                f"{g_qa[0] - need:+.2f} points |"
            )
        else:
            out.append(
                f"| {regime} | headroom within its interval: no capture target | {mine} over {qa}: "
                f"{g_qa[0]:+.2f} % +- {g_qa[1]:.2f} | - | - |"
            )
    else:
        out.append(
            f"| {regime} | headroom not measured | {mine} over {qa}: "
            f"{g_qa[0]:+.2f} % +- {g_qa[1]:.2f} | - | - |"
        )
    if regime == "paper":
        g_b = gain(by_line[best], by_line[mine])
        out.append(
            f"| {regime} | {mine} >= 2 % faster than the best fixed-rule heuristic ({best}) | "
            f"{g_b[0]:+.2f} % +- {g_b[1]:.2f} | {'met' if g_b[0] >= 2 else 'missed'} | "
            f"{g_b[0] - 2:+.2f} points |"
        )
        market = next((ln for ln in lines if ln == "market (paper)"), None) or next(
            (ln for ln in lines if ln.startswith("market")), None
        )
        if market is not None:
            g_m = gain(by_line[market], by_line[mine])
            out.append(
                f"| {regime} | stretch: {mine} >= 14.91 % faster than {market} (the paper) | "
                f"{g_m[0]:+.2f} % +- {g_m[1]:.2f} | {'met' if g_m[0] >= 14.91 else 'missed'} | "
                f"{g_m[0] - 14.91:+.2f} points |"
            )
    return out


def main() -> None:
    """Print the targets table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--regime", action="append", required=True, help="NAME=runs.csv of rmfs charging-rules")
    p.add_argument("--headroom", type=Path, action="append", default=[], help="headroom.py JSON lines")
    p.add_argument(
        "--headroom-regime", action="append", default=[], help="NAME=HEADROOM_REGIME (default NAME)"
    )
    p.add_argument("--learner", default="improved_dqn")
    args = p.parse_args()
    alias = dict(a.split("=", 1) for a in args.headroom_regime)
    print("| regime | target | measured (energy-neutral, paired 95 % t) | met? | margin |")
    print("|---|---|---|---|---|")
    for spec in args.regime:
        name, path = spec.split("=", 1)
        runs = read_runs(Path(path))
        room = None
        for hp in args.headroom:
            room = room or headroom(hp, alias.get(name, name))
        for row in check(name, runs, room, args.learner):
            print(row)


if __name__ == "__main__":
    main()
