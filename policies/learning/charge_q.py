"""``charge_q``: charging as a decision for the learners, by approximate policy iteration on the rollout.

The rollout planner (:mod:`policies.rollout`) decides charging by simulation. At an epoch it tries
"charge now to T" for the free robot with the lowest battery that may charge, for each target T of
``energy.charge_options_pct``. Each of these candidates is simulated to the end of the cycle, and so is
the base decision. The difference of the energy-neutral makespans, ``Q_T - Q_base`` in seconds, is the
rollout's Q-factor of charging to T instead. Approximate policy iteration (Bertsekas) fits these Q-factors
with an approximation and acts greedily on it.

Here the approximation is one ridge regression per target on :data:`CHARGE_FEATURES` of the robot and
the epoch (:class:`ChargeQ`; numpy, fitted in closed form, stored as JSON). The data come from
``rmfs charge-teacher`` (:mod:`rmfs_agents.experiments.charge_teacher`).

:class:`ChargeQPolicy` (registered as ``charge_q``) is a base policy, the shipped improved DQN by
default, that decides the tasks. It adds the fitted charge decision: the lowest-battery free robot that
may charge is sent to charge to the T of the lowest predicted ``Q_T - Q_base``, if that is below
``-margin_s``; it gives up its task for that. With ``base="formula"`` the same charge decision sits on
the formula control, so a table shows what the network adds.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from policies.base import BasePolicy, make_policy, register_policy
from rmfs_agents.decision import Decision, DecisionContext
from rmfs_agents.fleet import ScenarioView

__all__ = [
    "CHARGE_FEATURES",
    "ChargeQ",
    "ChargeQPolicy",
    "charge_candidate",
    "charge_features",
    "to_charger_s",
]

#: What the charge decision sees, per robot and epoch (times over the scenario's time scale).
CHARGE_FEATURES: tuple[str, ...] = (
    "battery",  # the robot's battery / 100
    "above_threshold",  # (battery - energy.threshold_pct) / 100
    "charger_wait",  # seconds of charge owed at the least-owed charger in service / time scale
    "charger_backlog",  # mean seconds of charge owed per charger in service / time scale
    "to_charger",  # drive seconds (empty) to the nearest charger / time scale
    "open_tasks",  # open tasks offered this epoch / fleet size
    "free_robots",  # free robots offered this epoch / fleet size
    "free_battery",  # mean battery of the free robots / 100
    "elapsed",  # seconds since the cycle began / time scale
)
#: The file format version of :meth:`ChargeQ.save`.
FORMAT_VERSION = 1
#: The shipped model (``rmfs_agents/data/README.md``: how it was made), used when none is given.
SHIPPED_MODEL = Path(__file__).resolve().parents[2] / "rmfs_agents" / "data" / "charge_q.json"


def charge_candidate(ctx: DecisionContext) -> int:
    """The row of the free robot with the lowest battery that may charge to some target (-1: none).

    The rollout planner tries the same robot (``charge_robots = 1``).
    """
    rows = ctx.charge_rows()
    return rows[0] if rows else -1


def to_charger_s(view: ScenarioView | None, ctx: DecisionContext, i: int) -> float:
    """Drive seconds (empty) of robot row ``i`` to its nearest charger (0 without a scenario)."""
    if view is None or not view.layout.charger_cells:
        return 0.0
    layout = view.layout
    x, y = (int(v) for v in ctx.robot_pos[i])
    cell = y * layout.width + x
    return float(min(layout.distance(cell, int(c), False) for c in layout.charger_cells)) * view.tick_s


def charge_features(ctx: DecisionContext, i: int, to_charger: float) -> np.ndarray:
    """:data:`CHARGE_FEATURES` of robot row ``i`` in ``ctx``.

    Args:
        ctx: The decision epoch (its ``info`` holds ``charger_free_s`` and ``time_scale_s``).
        i: The robot's row.
        to_charger: Its drive time to the nearest charger (seconds, :func:`to_charger_s`).
    """
    scale = float(ctx.info.get("time_scale_s", 1.0)) or 1.0
    owed = np.asarray(ctx.info.get("charger_free_s", np.zeros(0)), dtype=np.float64)
    fleet = max(1, int(ctx.fleet_size))
    battery = float(ctx.robot_battery[i])
    return np.array(
        [
            battery / 100.0,
            (battery - float(ctx.battery_threshold_pct)) / 100.0,
            (float(owed.min()) if owed.size else 0.0) / scale,
            (float(owed.mean()) if owed.size else 0.0) / scale,
            to_charger / scale,
            ctx.n_tasks / fleet,
            ctx.n_robots / fleet,
            float(ctx.robot_battery.mean()) / 100.0,
            float(ctx.time_s) / scale,
        ]
    )


class ChargeQ:
    """One ridge regression per charge target: features -> predicted ``Q_T - Q_base`` (seconds).

    Args:
        targets: The charge targets (%), one model each.
        mean, std: Feature standardisation, shape (F,).
        weights: Shape (T, F); ``bias``: shape (T,).
        ridge: The L2 penalty it was fitted with.
        samples: How many samples per target it was fitted on.
    """

    def __init__(
        self,
        targets: list[float],
        mean: np.ndarray,
        std: np.ndarray,
        weights: np.ndarray,
        bias: np.ndarray,
        ridge: float = 1.0,
        samples: list[int] | None = None,
    ) -> None:
        self.targets = [float(t) for t in targets]
        self.mean, self.std = np.asarray(mean, dtype=np.float64), np.asarray(std, dtype=np.float64)
        self.weights, self.bias = np.asarray(weights, dtype=np.float64), np.asarray(bias, dtype=np.float64)
        self.ridge = float(ridge)
        self.samples = list(samples or [])
        if self.weights.shape != (len(self.targets), len(CHARGE_FEATURES)):
            raise ValueError(
                f"charge_q: weights of shape {self.weights.shape}, expected "
                f"({len(self.targets)}, {len(CHARGE_FEATURES)})"
            )

    @classmethod
    def fit(cls, x: np.ndarray, target: np.ndarray, dq: np.ndarray, ridge: float = 1.0) -> ChargeQ:
        """Fit on samples: features ``x`` (N, F), the target of each (N,), its ``Q_T - Q_base`` (N,).

        Raises:
            ValueError: No samples, or a target with fewer than two.
        """
        x, target, dq = np.asarray(x, float), np.asarray(target, float), np.asarray(dq, float)
        if len(x) == 0:
            raise ValueError("charge_q: no samples to fit")
        mean, std = x.mean(axis=0), x.std(axis=0)
        std[std < 1e-9] = 1.0
        z = (x - mean) / std
        targets = sorted(set(target.tolist()))
        weights, bias, counts = [], [], []
        for t in targets:
            rows = target == t
            if rows.sum() < 2:
                raise ValueError(f"charge_q: target {t} % has {int(rows.sum())} sample(s), need 2")
            zt, yt = z[rows], dq[rows]
            zc, mz, my = zt - zt.mean(axis=0), zt.mean(axis=0), float(yt.mean())
            # ridge on centred data (the intercept is not penalised): (Zc'Zc + ridge I) w = Zc'(y - mean y)
            w = np.linalg.solve(zc.T @ zc + ridge * np.eye(zt.shape[1]), zc.T @ (yt - my))
            weights.append(w)
            bias.append(my - float(mz @ w))
            counts.append(int(rows.sum()))
        return cls(targets, mean, std, np.array(weights), np.array(bias), ridge, counts)

    def predict(self, x: np.ndarray) -> np.ndarray:
        """Predicted ``Q_T - Q_base`` (seconds) for each target: shape (T,) for one row, (N, T) for rows."""
        z = (np.asarray(x, dtype=np.float64) - self.mean) / self.std
        return z @ self.weights.T + self.bias

    def to_dict(self) -> dict[str, Any]:
        """The model as JSON-able data."""
        return {
            "kind": "rmfs-charge-q",
            "format_version": FORMAT_VERSION,
            "features": list(CHARGE_FEATURES),
            "targets": self.targets,
            "mean": self.mean.tolist(),
            "std": self.std.tolist(),
            "weights": self.weights.tolist(),
            "bias": self.bias.tolist(),
            "ridge": self.ridge,
            "samples": self.samples,
        }

    def save(self, path: str | Path) -> Path:
        """Write the model as JSON."""
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=1) + "\n")
        return path

    @classmethod
    def load(cls, path: str | Path) -> ChargeQ:
        """Read a model written by :meth:`save`.

        Raises:
            ValueError: Not such a file, or fitted on other features (the message names the file).
        """
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"charge_q: model {str(path)!r} cannot be read: {exc}") from None
        if not isinstance(data, dict) or data.get("kind") != "rmfs-charge-q":
            raise ValueError(
                f"charge_q: model {str(path)!r} is not a charge-Q file (rmfs charge-teacher fit writes one)"
            )
        if data.get("features") != list(CHARGE_FEATURES):
            raise ValueError(
                f"charge_q: model {str(path)!r} was fitted on features {data.get('features')}, this code "
                f"computes {list(CHARGE_FEATURES)}"
            )
        return cls(
            data["targets"],
            data["mean"],
            data["std"],
            data["weights"],
            data["bias"],
            data["ridge"],
            data.get("samples"),
        )


@register_policy("charge_q")
class ChargeQPolicy(BasePolicy):
    """A base policy's tasks, and charging decided on the rollout planner's fitted Q-factors (API).

    Args:
        model: A :class:`ChargeQ` file (``rmfs charge-teacher fit``); default the shipped one,
            :data:`SHIPPED_MODEL`.
        base: The policy that decides the tasks (default the improved DQN; ``formula`` for the control).
        base_kwargs: Its keyword arguments (e.g. ``{"checkpoint": ...}``).
        margin_s: Charge only where the predicted gain exceeds this many seconds.

    Raises:
        ValueError: A model that cannot be read, or a base that plans or decides charging.
    """

    decides_charging = True

    def __init__(
        self,
        model: str | None = None,
        base: str = "improved_dqn",
        base_kwargs: dict[str, Any] | None = None,
        margin_s: float = 0.0,
    ) -> None:
        if isinstance(margin_s, bool) or not isinstance(margin_s, int | float) or margin_s < 0:
            raise ValueError(f"charge_q: margin_s must be a number of seconds >= 0, got {margin_s!r}")
        self.q = ChargeQ.load(SHIPPED_MODEL if model is None else model)
        self.base_name = base
        self.base = make_policy(base, **(base_kwargs or {}))
        if getattr(self.base, "plans_ahead", False) or getattr(self.base, "decides_charging", False):
            raise ValueError(f"charge_q: base = {base!r} plans or decides charging itself")
        self.name = f"charge_q({base})"
        self.margin_s = float(margin_s)
        self._view: ScenarioView | None = None
        #: Charge orders given.
        self.orders = 0

    def reset(self, scenario: ScenarioView) -> None:
        """Keep the layout (drive times to chargers) and reset the base."""
        self._view = scenario
        self.base.reset(scenario)

    def decide(self, ctx: DecisionContext) -> Decision:
        """The base's decision, and one charge order where the fitted Q-factors say it pays."""
        base = self.base.decide(ctx) if ctx.n_tasks else Decision([])
        i = charge_candidate(ctx)
        if i < 0:
            return base
        pred = self.q.predict(charge_features(ctx, i, to_charger_s(self._view, ctx, i)))
        allowed = [(float(p), t) for p, t in zip(pred, self.q.targets, strict=True) if ctx.may_charge(t)[i]]
        if not allowed:
            return base
        gain, target = min(allowed)
        info = dict(base.info or {}, charge_q=pred.tolist())
        if gain >= -self.margin_s:
            return Decision(base.accepts, scores=base.scores, info=info, charges=list(base.charges))
        self.orders += 1
        rest = [(int(j), int(k)) for j, k in base.accepts if int(j) != i]
        return Decision(rest, scores=base.scores, info=info, charges=[(i, target)])

    def observe(self, record: Any) -> None:
        """Passed to the base."""
        self.base.observe(record)

    def end_episode(self) -> None:
        """Passed to the base."""
        self.base.end_episode()
