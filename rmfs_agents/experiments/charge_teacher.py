"""``rmfs charge-teacher``: the rollout planner as teacher of the learners' charge decisions.

Approximate policy iteration on charging (:mod:`policies.learning.charge_q`) has three steps:

``collect``
    Runs the rollout planner on training seeds. At each epoch it tries "charge now to T" for its
    lowest-battery free robot that may charge, and simulates each option to the end of the cycle. One
    sample per tried target: the robot's :data:`~policies.learning.charge_q.CHARGE_FEATURES`, the target,
    and ``Q_T - Q_base``, the energy-neutral makespan of charging minus that of the base decision
    (seconds). Written to ``samples.csv``.
``fit``
    Fits :class:`~policies.learning.charge_q.ChargeQ` on the samples: one ridge regression per target.
    Written to ``charge_q.json``.
``evaluate``
    Runs the learners with the fitted charge decision (``charge_q`` on the improved DQN, and on the
    ``formula`` control) beside ``queue_aware`` and the plain improved DQN. Every line runs under the same
    fixed rule, on seeds of their own. Written to ``runs.csv`` and ``summary.md`` (paired 95 % t
    intervals against ``queue_aware``, energy-neutral first).

The scenario of all three is the paper's under the best fixed rule of ``rmfs charging-rules`` (charge
below 30 % to 80 %), with ``energy.charge_options_pct = [50, 80, 95]`` (:data:`REGIME`); ``--set``
changes it::

    rmfs charge-teacher collect --seeds 0-11 --jobs 2 --out runs/charge_teacher
    rmfs charge-teacher fit --out runs/charge_teacher
    rmfs charge-teacher evaluate --model runs/charge_teacher/charge_q.json --seeds 700-719 --out runs/ct_eval
"""

from __future__ import annotations

import csv
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from policies.learning.charge_q import CHARGE_FEATURES, ChargeQ, charge_features, to_charger_s
from policies.rollout import RolloutPolicy
from rmfs_agents.decision import Decision, DecisionContext
from rmfs_agents.fleet import ScenarioView

__all__ = ["REGIME", "TeacherRollout", "charge_teacher_main", "collect_seed", "evaluate_seed", "fit"]

#: The scenario of the teacher and the evaluation: the paper's under the best fixed rule, with charge
#: options (``docs/results.md``, "Charging as a decision").
REGIME: dict[str, Any] = {
    "energy.threshold_pct": 30.0,
    "energy.charge_target_pct": 80.0,
    "energy.charge_options_pct": [50.0, 80.0, 95.0],
}
SAMPLE_FIELDS = ("seed", "step", "robot", "target", "dq_s", *CHARGE_FEATURES)
#: The evaluation's lines: name -> (policy, policy_kwargs builder given the model path).
LINES: dict[str, tuple[str, Any]] = {
    "queue_aware": ("queue_aware", lambda model: {}),
    "improved_dqn": ("improved_dqn", lambda model: {}),
    "charge_q (improved_dqn)": ("charge_q", lambda model: {"model": model}),
    "charge_q (formula)": ("charge_q", lambda model: {"model": model, "base": "formula"}),
}
RUN_FIELDS = (
    "line",
    "seed",
    "energy_neutral_makespan_s",
    "makespan_s",
    "energy_borrowed_pct",
    "charge_orders",
    "decision_ms_per_epoch",
    "complete",
)


class TeacherRollout(RolloutPolicy):
    """The rollout planner (its charge candidates only), keeping every charge candidate's Q-factor."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**{"max_candidates": 1, **kwargs})
        self.samples: list[dict[str, Any]] = []
        self.seed = -1
        self._view: ScenarioView | None = None

    def reset(self, scenario: ScenarioView) -> None:
        """Keep the scenario (drive times to chargers)."""
        super().reset(scenario)
        self._view = scenario

    def decide(self, ctx: DecisionContext) -> Decision:
        """The planner's decision; one sample per charge candidate it simulated."""
        decision = super().decide(ctx)
        costs, charges = decision.info.get("rollout_costs"), decision.info.get("rollout_charges")
        if costs is None or charges is None:
            return decision
        for cost, orders in zip(costs, charges, strict=True):
            if not orders:
                continue
            i, target = orders[0]
            x = charge_features(ctx, i, to_charger_s(self._view, ctx, i))
            row = {"seed": self.seed, "step": ctx.step, "robot": int(ctx.robot_ids[i]), "target": target}
            row["dq_s"] = float(cost - costs[0])
            self.samples.append(row | dict(zip(CHARGE_FEATURES, x.tolist(), strict=True)))
        return decision


def collect_seed(job: tuple[int, dict[str, Any]]) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """One teacher cycle: its samples and its KPI summary."""
    from rmfs_agents.config import build_config
    from rmfs_agents.model import RMFSModel

    seed, overrides = job
    teacher = TeacherRollout()
    teacher.seed = seed
    model = RMFSModel(build_config(None, **overrides), policy=teacher, seed=seed)
    summary = model.run()
    model.close()
    return teacher.samples, summary


def fit(samples: list[dict[str, Any]], ridge: float = 1.0) -> ChargeQ:
    """:class:`ChargeQ` fitted on ``samples`` (rows of ``samples.csv``)."""
    x = np.array([[float(r[f]) for f in CHARGE_FEATURES] for r in samples])
    target = np.array([float(r["target"]) for r in samples])
    dq = np.array([float(r["dq_s"]) for r in samples])
    return ChargeQ.fit(x, target, dq, ridge=ridge)


def evaluate_seed(job: tuple[str, int, dict[str, Any], str]) -> dict[str, Any]:
    """One evaluation cycle of a line of :data:`LINES`."""
    from rmfs_agents.config import build_config
    from rmfs_agents.model import RMFSModel

    line, seed, overrides, model_path = job
    policy, kwargs = LINES[line]
    model = RMFSModel(
        build_config(None, **overrides), policy=policy, seed=seed, policy_kwargs=kwargs(model_path)
    )
    s = model.run()
    model.close()
    return {"line": line, "seed": seed} | {f: s[f] for f in RUN_FIELDS if f not in ("line", "seed")}


def _map(fn: Any, jobs: list[Any], n: int) -> list[Any]:
    if n <= 1:
        return [fn(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=n) as pool:
        return list(pool.map(fn, jobs))


def _write_csv(path: Path, rows: list[dict[str, Any]], fields: tuple[str, ...]) -> None:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)


def charge_teacher_main(argv: list[str]) -> int:
    """Entry point of ``rmfs charge-teacher`` (bad input raises ``ValueError`` before any run)."""
    from rmfs_agents.config import build_config
    from rmfs_agents.experiments.backends import parse_seeds
    from rmfs_agents.experiments.charging_rules import summary_markdown
    from rmfs_agents.overrides import CommandParser, UsageError, parse_overrides, positive_int

    p = CommandParser(prog="rmfs charge-teacher", description=__doc__.split("\n\n")[0])
    p.add_argument("step", choices=("collect", "fit", "evaluate"))
    p.add_argument("--seeds", default=None, help="seeds (list/range): collect 0-11, evaluate 700-719")
    p.add_argument("--out", default="runs/charge_teacher", help="output folder")
    p.add_argument("--model", default=None, help="evaluate: the charge_q.json to use (required)")
    p.add_argument("--samples", default=None, help="fit: samples.csv (default OUT/samples.csv)")
    p.add_argument("--ridge", type=float, default=1.0, help="fit: the L2 penalty (default 1)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
    p.add_argument("--jobs", type=positive_int, default=1, help="worker processes (default 1)")
    args = p.parse_args(argv)
    overrides = REGIME | parse_overrides(args.set)
    build_config(None, **overrides)  # a bad override fails here, naming the field
    out = Path(args.out)
    if args.step == "fit":
        path = Path(args.samples) if args.samples else out / "samples.csv"
        if not path.is_file():
            raise UsageError(f"--samples: {str(path)!r} does not exist (run rmfs charge-teacher collect)")
        with path.open(newline="") as fh:
            model = fit(list(csv.DictReader(fh)), ridge=args.ridge)
        out.mkdir(parents=True, exist_ok=True)
        model.save(out / "charge_q.json")
        print(
            f"fitted on {sum(model.samples)} samples "
            f"({dict(zip(model.targets, model.samples, strict=True))}): {out}/charge_q.json"
        )
        return 0
    seeds = parse_seeds(args.seeds or ("0-11" if args.step == "collect" else "700-719"), "--seeds")
    out.mkdir(parents=True, exist_ok=True)
    if args.step == "collect":
        results = _map(collect_seed, [(s, overrides) for s in seeds], args.jobs)
        samples = [row for rows, _ in results for row in rows]
        _write_csv(out / "samples.csv", samples, SAMPLE_FIELDS)
        teacher = [
            {"seed": s, **{k: v for k, v in summ.items() if k in RUN_FIELDS}}
            for s, (_, summ) in zip(seeds, results, strict=True)
        ]
        _write_csv(
            out / "teacher.csv", teacher, ("seed", *[f for f in RUN_FIELDS if f not in ("line", "seed")])
        )
        print(f"{len(samples)} samples from {len(seeds)} teacher cycles: {out}/samples.csv")
        return 0
    if not args.model:
        raise UsageError("--model: evaluate needs the charge_q.json of rmfs charge-teacher fit")
    model_path = args.model
    ChargeQ.load(model_path)  # a bad model fails before any run
    jobs = [(line, s, overrides, model_path) for line in LINES for s in seeds]
    runs = _map(evaluate_seed, jobs, args.jobs)
    _write_csv(out / "runs.csv", runs, RUN_FIELDS)
    (out / "summary.md").write_text(summary_markdown(runs, "queue_aware"))
    sys.stdout.write((out / "summary.md").read_text())
    return 0
