"""``rollout``: a planner that tries candidate decisions on copies of the model (Bertsekas' rollout).

At every decision epoch the base policy (``queue_aware`` by default) proposes its joint decision. The
planner builds a few alternatives to it - for one free robot at a time, that robot takes one of its next
best tasks by the base policy's own scores instead, the others keep the base's tasks - and simulates each
candidate on its own copy of the model (:meth:`RMFSModel.snapshot <rmfs_agents.model.RMFSModel.snapshot>`),
the epoch answered with the candidate and every later epoch by the base policy, to the end of the cycle
(or ``horizon_s`` ahead). With charging as a decision (``energy.charge_options_pct``) the candidates
also send the ``charge_robots`` free robots with the lowest batteries to "charge now to T", one
candidate per robot and target T (the robot's base task, if any, left for the next epoch). It takes
the candidate with the lowest simulated cost, the base's on a tie::

    cost(candidate) = energy-neutral makespan of the simulated cycle       (horizon_s = None)
                    = t_H + remaining work / robots + energy payback        (horizon_s = H, an estimate)

Because the base decision is always a candidate and a copy continues exactly as the model would (one
seeded stream, the same state), with ``horizon_s = None`` the planner's cycle is never worse than the
base's on the same seed, on the simulated objective (the cost improvement property of rollout; tested
with a deterministic base). With random events drawn during the cycle (breakdowns, Poisson orders) the
copies draw the same numbers as long as the decisions leave the stream alone, which the built-in
policies do. The planner is slow by design - a cycle per candidate per epoch - and exists to measure
how much any allocation policy could gain over its base (``docs/results.md``); the time it spends is
the ``decision_seconds`` of the summary.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from policies.base import BasePolicy, make_policy, register_policy
from rmfs_agents.decision import Decision, DecisionContext

if TYPE_CHECKING:
    from rmfs_agents.fleet import ScenarioView


@register_policy("rollout")
class RolloutPolicy(BasePolicy):
    """Rollout over a base policy: simulate each candidate decision to the end, take the best.

    Args:
        base: Name of the base policy (a registered name; it must not draw random numbers for the
            improvement property to hold exactly).
        base_kwargs: Keyword arguments of the base policy.
        alternatives: Per free robot, how many of its next best tasks (by the base's scores) are tried.
        max_candidates: At most this many candidates per epoch, the base's included (the alternatives
            whose scores are closest to the base choice first).
        horizon_s: Simulate this many seconds ahead and score by an estimate (module docstring);
            ``None`` simulates to the end of the cycle and scores exactly.
        charge_robots: With ``energy.charge_options_pct``, how many free robots (lowest battery first)
            are tried with each "charge now" target; these candidates come on top of ``max_candidates``.

    Raises:
        ValueError: A count below its minimum, or a horizon that is not a positive number.
    """

    plans_ahead = True
    decides_charging = True

    def __init__(
        self,
        base: str = "queue_aware",
        base_kwargs: dict[str, Any] | None = None,
        alternatives: int = 2,
        max_candidates: int = 4,
        horizon_s: float | None = None,
        charge_robots: int = 1,
    ) -> None:
        for name, value, low in (
            ("alternatives", alternatives, 0),
            ("max_candidates", max_candidates, 1),
            ("charge_robots", charge_robots, 0),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"rollout: {name} must be a whole number >= {low}, got {value!r}")
        if horizon_s is not None and (
            isinstance(horizon_s, bool) or not isinstance(horizon_s, int | float) or not horizon_s > 0
        ):
            raise ValueError(f"rollout: horizon_s must be a number of seconds > 0 or None, got {horizon_s!r}")
        if base == "rollout":
            raise ValueError("rollout: base = 'rollout': the base policy must be another policy")
        self.base_name = base
        self.base = make_policy(base, **(base_kwargs or {}))
        if getattr(self.base, "plans_ahead", False) or getattr(self.base, "external", False):
            raise ValueError(f"rollout: base = {base!r} cannot be a base (it plans or waits for an answer)")
        self.alternatives = alternatives
        self.max_candidates = max_candidates
        self.horizon_s = None if horizon_s is None else float(horizon_s)
        self.charge_robots = charge_robots
        #: Set by the picking agent before each decision: ``look_ahead(policy) -> Snapshot``.
        self.look_ahead: Any = None
        #: Epochs decided, epochs where a candidate other than the base's won, copies simulated.
        self.epochs = 0
        self.changed = 0
        self.simulated = 0

    def reset(self, scenario: ScenarioView) -> None:
        """Pass the scenario on to the base policy."""
        self.base.reset(scenario)
        self.epochs = self.changed = self.simulated = 0

    # ----------------------------------------------------------------------------- candidates
    def candidates(self, ctx: DecisionContext, base: Decision) -> list[list[tuple[int, int]]]:
        """The base's joint decision first, then single-robot deviations from it (by score gap).

        A deviation gives robot ``i`` one of its ``alternatives`` next best feasible tasks by the base's
        scores (higher is better); a robot whose base task it takes keeps none this epoch (it stays free
        and is decided again at the next epoch).
        """
        pairs = [(int(i), int(k)) for i, k in base.accepts]
        out: list[tuple[float, list[tuple[int, int]]]] = []
        if self.alternatives and self.max_candidates > 1 and base.scores is not None:
            scores = np.asarray(base.scores, dtype=float)
            feasible = np.asarray(ctx.feasible, dtype=bool)
            own = dict(pairs)
            for i in range(ctx.n_robots):
                row = np.where(feasible[i], scores[i], -np.inf)
                ref = row[own[i]] if i in own else row.max(initial=-np.inf)
                order = np.argsort(-row, kind="stable")
                tried = 0
                for k in order:
                    if tried >= self.alternatives or not np.isfinite(row[k]):
                        break
                    if own.get(i) == int(k):
                        continue
                    tried += 1
                    alt = [(j, t) for j, t in pairs if j != i and t != int(k)] + [(i, int(k))]
                    out.append((float(ref - row[k]), sorted(alt)))
        out.sort(key=lambda gc: gc[0])
        return [pairs] + [alt for _, alt in out[: self.max_candidates - 1]]

    def charge_candidates(self, ctx: DecisionContext, base: Decision) -> list[Decision]:
        """Candidates that charge: the base's decision, one robot charging now to T instead.

        For each of the ``charge_robots`` free robots with the lowest batteries that may charge
        (:meth:`DecisionContext.may_charge`) and each target T: that robot charges to T, the others keep
        the base's tasks.
        """
        if not self.charge_robots or not ctx.charge_options_pct:
            return []
        out = []
        for i in ctx.charge_rows()[: self.charge_robots]:
            rest = [(int(j), int(k)) for j, k in base.accepts if int(j) != i]
            out += [Decision(rest, charges=[(i, t)]) for t in ctx.charge_options_pct if ctx.may_charge(t)[i]]
        return out

    # ----------------------------------------------------------------------------- scoring
    def simulate(self, snapshot: Any, decision: Decision | list[tuple[int, int]]) -> float:
        """The cost of answering the epoch with ``decision`` and the base policy after (module docstring)."""
        sim = snapshot.restore()
        self.simulated += 1
        sim.resume(decision if isinstance(decision, Decision) else Decision(decision))
        tick = sim.config.tick_s
        limit = sim.config.max_ticks
        if self.horizon_s is not None:
            limit = min(limit, sim.steps + max(1, math.ceil(self.horizon_s / tick)))
        while sim.running and sim.steps < limit:
            sim.step()
        try:
            return sim.rollout_cost()
        finally:
            sim.close()

    def decide(self, ctx: DecisionContext) -> Decision:
        """The base's decision, or the candidate whose simulated cycle costs least."""
        self.epochs += 1
        base = self.base.decide(ctx) if ctx.n_tasks else Decision([])  # a charge-only epoch: no task
        if self.look_ahead is None:
            return base
        cands = [Decision(c) for c in self.candidates(ctx, base)] + self.charge_candidates(ctx, base)
        if len(cands) == 1:
            return base
        snapshot = self.look_ahead(self.base)
        costs = [self.simulate(snapshot, c) for c in cands]
        best = int(np.argmin(costs))  # the first minimum: the base's on a tie
        # each candidate's charge orders beside its cost (what policies.learning.charge_q learns from)
        info = {"rollout_costs": costs, "rollout_charges": [list(c.charges) for c in cands]}
        if best == 0:
            return Decision(base.accepts, scores=base.scores, info=info)
        self.changed += 1
        win = cands[best]
        info["candidate"] = best
        return Decision(win.accepts, scores=base.scores, info=info, charges=win.charges)
