"""Shrinking the improved DQN towards its formula: does any weight on the network help?

The shipped improved DQN ranks pairs by its network's ``Q(accept)``; the ``formula`` control ranks them by
the known part ``-cost / tau_s`` (:func:`rmfs_agents.mdp.known_accept_q`) in the same work-conserving
utilitarian selection. This study ranks by the blend ``(1 - w) * formula + w * network`` for a few weights
``w`` on the paper scenario under the best fixed charging rule (below 30 % to 80 %, ``docs/results.md``),
energy-neutral, paired against ``w = 0`` with 95 % t intervals. If the network knew something the formula
does not, some ``w > 0`` would be faster.

Run::

    .venv/bin/python benchmarks/shrinkage.py [--seeds 100-109] [--weights 0,0.25,0.5,0.75,1]
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np

from policies.learning.dqn import ImprovedDQNPolicy
from policies.learning.selection import utilitarian_assignment, work_conserving_scores
from rmfs_agents.decision import Decision, DecisionContext
from rmfs_agents.experiments.backends import parse_seeds
from rmfs_agents.experiments.compare_stats import t_interval
from rmfs_agents.model import RMFSModel

RULE = {"energy.threshold_pct": 30.0, "energy.charge_target_pct": 80.0}


class Shrunk(ImprovedDQNPolicy):
    """The shipped improved DQN whose accept values are shrunk towards the formula by ``weight``."""

    def __init__(self, weight: float) -> None:
        super().__init__()
        self.weight = float(weight)

    def decide(self, ctx: DecisionContext) -> Decision:
        """The improved DQN's greedy selection on ``(1 - w) * known + w * Q(accept)``."""
        _, _, q_accept = self.q_matrices(ctx)
        known = np.asarray(self.known_q(ctx), dtype=np.float64)
        values = (1.0 - self.weight) * known + self.weight * np.asarray(q_accept, dtype=np.float64)
        feas = ctx.feasible
        return Decision(
            accepts=utilitarian_assignment(work_conserving_scores(values, feas), feas), scores=values
        )


def cycle(weight: float, seed: int) -> float:
    """The energy-neutral makespan of one paper cycle under the rule."""
    model = RMFSModel(policy=Shrunk(weight), seed=seed, **RULE)
    summary = model.run()
    model.close()
    return float(summary["energy_neutral_makespan_s"])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", default="100-109", help="seeds (list/range; default: the validation seeds)")
    p.add_argument("--weights", default="0,0.25,0.5,0.75,1", help="weights on the network, comma-separated")
    args = p.parse_args()
    seeds = parse_seeds(args.seeds)
    weights = [float(w) for w in args.weights.split(",")]
    runs = {w: [cycle(w, s) for s in seeds] for w in weights}
    base = runs[weights[0]]
    print(f"| weight on the network | energy-neutral makespan (s) | faster than weight {weights[0]:g} |")
    print("|---:|---:|---:|")
    for w, v in runs.items():
        m, h = t_interval([100 * (a - b) / a for a, b in zip(base, v, strict=True)])
        gain = "-" if w == weights[0] else f"{m:+.2f} % +- {h:.2f}"
        print(f"| {w:g} | {statistics.mean(v):.1f} | {gain} |")


if __name__ == "__main__":
    main()
