"""Fixed charging rules, fairly: each heuristic's line is its best fixed rule on validation seeds.

Charging as a decision (``energy.charge_options_pct``) lets a learner or the rollout planner choose, at each
decision epoch, whether a free robot above its threshold charges now and to which level. A heuristic gets
the same choices as *fixed rules* (:data:`CHARGING_RULES`): when (below a level, or when idle) and how far
(a target of the same documented set, 50 / 80 / 95 %). A comparison that gave only the learner these
choices would credit the learner with what any rule could have done, so :func:`charging_rules` picks each
heuristic's best rule on *validation* seeds by the energy-neutral makespan (the makespan plus the charger
time to restore the fleet's starting energy, ``docs/scenario.md``), then runs every policy on *test* seeds
with its rule, and ``market`` under the paper's rule too. ``rmfs charging-rules`` is its command line::

    rmfs charging-rules --policies greedy,market,queue_aware --validation-seeds 100-109 --seeds 700-719

It writes ``validation.csv`` (every policy x rule x validation seed), ``runs.csv`` (the test runs),
``rules.json`` (the chosen rule per policy) and ``summary.md`` (paired 95 % t intervals against
``--reference``, energy-neutral first, the plain makespan beside it).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

#: The fixed rules: name -> ``energy`` overrides. "paper" is the paper's rule (charge below 15 % to 95 %);
#: "below B to T" sends a robot to charge below B % and charges it to T %; "idle ..." adds opportunistic
#: charging (an idle robot below the level charges at a free charger, leaving at 40 % once work waits).
CHARGING_RULES: dict[str, dict[str, Any]] = {
    "paper": {},
    "below 15 to 80": {"charge_target_pct": 80.0},
    "below 15 to 50": {"charge_target_pct": 50.0},
    "below 30 to 95": {"threshold_pct": 30.0},
    "below 30 to 80": {"threshold_pct": 30.0, "charge_target_pct": 80.0},
    "below 30 to 50": {"threshold_pct": 30.0, "charge_target_pct": 50.0},
    "below 50 to 95": {"threshold_pct": 50.0},
    "below 50 to 80": {"threshold_pct": 50.0, "charge_target_pct": 80.0},
    "idle below 80 to 95": {"charging": "opportunistic", "opportunistic_below_pct": 80.0},
    "idle below 50 to 80": {
        "charging": "opportunistic",
        "opportunistic_below_pct": 50.0,
        "charge_target_pct": 80.0,
    },
}
#: Policies that decide charging themselves (``energy.charge_options_pct``) and are too slow for a rule
#: search: they run under the paper's rule, with the scenario's charge options. Every other policy, the
#: learners included, gets its best fixed rule.
DECIDES_CHARGING = ("rollout",)
FIELDS = (
    "energy_neutral_makespan_s",
    "makespan_s",
    "energy_borrowed_pct",
    "charging_events",
    "charge_orders",
    "decision_ms_per_epoch",
    "complete",
)


def _rule_overrides(rule: str) -> dict[str, Any]:
    return {f"energy.{k}": v for k, v in CHARGING_RULES[rule].items()}


#: The learning policies a ``--checkpoint`` applies to.
LEARNERS = ("improved_dqn", "dqn")


def run_rule(job: tuple[str, str, int, int, dict[str, Any], str | None]) -> dict[str, Any]:
    """Run one (policy, rule, seed, order size) on the base overrides (a learner from ``checkpoint``)."""
    from rmfs_agents.config import build_config
    from rmfs_agents.model import RMFSModel

    policy, rule, seed, n_tasks, base, checkpoint = job
    cfg = build_config(None, **{**base, "orders.n_tasks": n_tasks, **_rule_overrides(rule)})
    model = RMFSModel(cfg, policy=policy, seed=seed, checkpoint=checkpoint if policy in LEARNERS else None)
    s = model.run()
    model.close()
    return {"policy": policy, "rule": rule, "seed": seed, "n_tasks": n_tasks} | {f: s[f] for f in FIELDS}


def best_rules(rows: list[dict[str, Any]]) -> dict[str, str]:
    """Each policy's rule with the lowest mean energy-neutral makespan over its validation rows.

    A rule with an incomplete run is never chosen (its mean is infinite); ties go to the rule listed first
    in :data:`CHARGING_RULES`.
    """
    out: dict[str, str] = {}
    for policy in dict.fromkeys(r["policy"] for r in rows):
        best, best_mean = "paper", math.inf
        for rule in CHARGING_RULES:
            mine = [r for r in rows if r["policy"] == policy and r["rule"] == rule]
            if not mine:
                continue
            ok = all(r["complete"] for r in mine)
            mean = float(np.mean([r["energy_neutral_makespan_s"] for r in mine])) if ok else math.inf
            if mean < best_mean:
                best, best_mean = rule, mean
        out[policy] = best
    return out


def _line(policy: str, rule: str) -> str:
    return policy if rule == "paper" and policy in DECIDES_CHARGING else f"{policy} ({rule})"


def summary_markdown(runs: list[dict[str, Any]], reference: str) -> str:
    """Per line (policy and rule): means and the paired 95 % t interval of the gain over ``reference``."""
    from rmfs_agents.experiments.compare_stats import t_interval

    lines = list(dict.fromkeys(r["line"] for r in runs))
    ref = {r["seed"]: r for r in runs if r["line"] == reference}
    out = [
        f"| line | energy-neutral makespan (s) | faster than {reference}, energy-neutral | makespan (s) | "
        f"faster than {reference}, plain | complete |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for line in lines:
        mine = [r for r in runs if r["line"] == line]
        cells = [line]
        for key in ("energy_neutral_makespan_s", "makespan_s"):
            mean = float(np.mean([r[key] for r in mine]))
            gains = [
                (ref[r["seed"]][key] - r[key]) / ref[r["seed"]][key] * 100.0
                for r in mine
                if r["seed"] in ref and line != reference
            ]
            g, h = t_interval(gains) if gains else (float("nan"), float("nan"))
            cells += [f"{mean:.1f}", "-" if not gains else f"{g:+.2f} % +- {h:.2f} %"]
        cells.append(f"{sum(bool(r['complete']) for r in mine)}/{len(mine)}")
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def charging_rules(
    policies: list[str],
    validation_seeds: list[int],
    seeds: list[int],
    out_dir: str | Path,
    n_tasks: int = 180,
    base: dict[str, Any] | None = None,
    reference: str | None = None,
    jobs: int = 1,
    progress: bool = True,
    checkpoint: str | None = None,
    paper_lines: tuple[str, ...] = ("market",),
) -> dict[str, Any]:
    """Choose each heuristic's best fixed rule on ``validation_seeds``, then run every line on ``seeds``.

    Args:
        policies: Registered policy names. Those of :data:`DECIDES_CHARGING` are not given rules: they
            run under the paper's rule (with the scenario's ``energy.charge_options_pct``); every other
            policy (the learners too) gets its best rule.
        validation_seeds: Seeds the rules are chosen on (never used for the results).
        seeds: Test seeds.
        out_dir: Where the CSV, JSON and Markdown files go.
        n_tasks: Order lines per cycle.
        base: Dotted config overrides of the scenario (``--set``).
        reference: The line the gains are measured against (default: the first heuristic's line).
        jobs: Worker processes.
        progress: Show the progress on stderr.
        checkpoint: The learners' checkpoint (``improved_dqn`` / ``dqn``; default: the shipped one).
        paper_lines: Policies also run under the paper's rule on the test seeds (``market``: the paper's
            mechanism as the paper runs it).

    Returns:
        ``{"rules", "validation", "runs", "markdown", "files"}``.
    """
    from rmfs_agents.experiments.backends import LocalBackend
    from rmfs_agents.experiments.progress import Progress

    base = dict(base or {})
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    heuristics = [p for p in policies if p not in DECIDES_CHARGING]
    val_jobs = [
        (p, r, s, n_tasks, base, checkpoint)
        for p in heuristics
        for r in CHARGING_RULES
        for s in validation_seeds
    ]
    bar = Progress(len(val_jobs), "charging rules: validation", "runs", enabled=progress)
    with LocalBackend(jobs) as backend:
        val = backend.map(run_rule, val_jobs, on_result=lambda i, r: bar.update())
        bar.close()
        rules = best_rules(val) | {p: "paper" for p in policies if p in DECIDES_CHARGING}
        lines = [(p, rules[p]) for p in policies]
        for policy in paper_lines:  # e.g. the paper's mechanism under the paper's rule
            if policy in policies and rules[policy] != "paper":
                lines.append((policy, "paper"))
        test_jobs = [(p, r, s, n_tasks, base, checkpoint) for p, r in lines for s in seeds]
        bar = Progress(len(test_jobs), "charging rules: test seeds", "runs", enabled=progress)
        runs = backend.map(run_rule, test_jobs, on_result=lambda i, r: bar.update())
        bar.close()
    for r in runs:
        r["line"] = _line(r["policy"], r["rule"])
    reference = reference or _line(lines[0][0], lines[0][1])
    if reference not in {r["line"] for r in runs}:
        reference = next((r["line"] for r in runs if r["policy"] == reference), reference)
    markdown = summary_markdown(runs, reference)
    files = {"validation": out / "validation.csv", "runs": out / "runs.csv", "rules": out / "rules.json"}
    files["summary"] = out / "summary.md"
    for key, rows in (("validation", val), ("runs", runs)):
        with open(files[key], "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]) if rows else ["policy"])
            w.writeheader()
            w.writerows(rows)
    files["rules"].write_text(json.dumps({"rules": rules, "reference": reference}, indent=2) + "\n")
    files["summary"].write_text(markdown)
    return {"rules": rules, "validation": val, "runs": runs, "markdown": markdown, "files": files}


def make_parser() -> argparse.ArgumentParser:
    """The argument parser of ``rmfs charging-rules``."""
    from rmfs_agents.overrides import CommandParser, positive_int

    p = CommandParser(
        prog="rmfs charging-rules",
        description="Fixed charging rules, fairly: pick each heuristic's best fixed rule (when and how far "
        "robots charge; rmfs_agents/experiments/charging_rules.py lists them) on validation seeds by the "
        "energy-neutral makespan, then run every policy with its rule on the test seeds, and market under "
        "the paper's rule too. The rollout planner, which decides charging itself, runs under the paper's "
        "rule with the scenario's energy.charge_options_pct.",
    )
    p.add_argument("--policies", default="greedy,market,queue_aware", help="comma-separated policy names")
    p.add_argument("--validation-seeds", default="100-109", help="seeds the rules are chosen on (list/range)")
    p.add_argument("--seeds", default="700-719", help="test seeds (list/range), never the validation seeds")
    p.add_argument("--tasks", type=positive_int, default=180, help="order lines per cycle (default 180)")
    p.add_argument("--reference", default=None, help="line the gains are measured against (default: first)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
    p.add_argument("--jobs", type=positive_int, default=1, help="worker processes (default 1)")
    p.add_argument("--out", default="runs/charging_rules", help="output folder")
    p.add_argument("--checkpoint", metavar="PATH", help="the learners' checkpoint (default: the shipped one)")
    p.add_argument(
        "--paper-lines",
        default="market",
        help="policies also run under the paper's rule on the test seeds (default market)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress on stderr")
    return p


def charging_rules_main(argv: list[str]) -> int:
    """Entry point of ``rmfs charging-rules`` (bad input raises ``ValueError`` before any run)."""
    from policies.base import registered_policies
    from rmfs_agents.config import build_config
    from rmfs_agents.experiments.backends import parse_seeds
    from rmfs_agents.overrides import check_output_dir, parse_overrides

    args = make_parser().parse_args(argv)
    check_output_dir(args.out, "--out")
    base = parse_overrides(args.set)
    build_config(None, **base)  # a bad override fails here, naming the field, before any run
    policies = [p.strip() for p in args.policies.split(",") if p.strip()]
    unknown = [p for p in policies if p not in registered_policies()]
    if unknown or not policies:
        raise ValueError(
            f"charging-rules: --policies {args.policies!r}: unknown {unknown or 'none given'}; "
            f"registered: {', '.join(registered_policies())}"
        )
    val = parse_seeds(args.validation_seeds, "--validation-seeds")
    seeds = parse_seeds(args.seeds)
    if set(val) & set(seeds):
        raise ValueError(
            f"charging-rules: --seeds and --validation-seeds share {sorted(set(val) & set(seeds))}: the "
            "rules must be chosen on seeds the results do not use"
        )
    for policy in (p for p in policies if p in LEARNERS):  # a bad checkpoint fails here, before any run
        from rmfs_agents.model import RMFSModel

        RMFSModel(build_config(None, **base), policy=policy, checkpoint=args.checkpoint).close()
    res = charging_rules(
        policies,
        val,
        seeds,
        args.out,
        args.tasks,
        base,
        args.reference,
        args.jobs,
        not args.no_progress,
        args.checkpoint,
        tuple(p.strip() for p in args.paper_lines.split(",") if p.strip()),
    )
    print("chosen rules: " + ", ".join(f"{p}: {r}" for p, r in res["rules"].items()))
    print(res["markdown"], end="")
    print(f"wrote {', '.join(str(p) for p in res['files'].values())}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(charging_rules_main(sys.argv[1:]))
