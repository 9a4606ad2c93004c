"""The names of settings: flat override names, renamed keys, the section at a path, "did you mean".

Nothing here knows the scenario itself: :func:`_model_at` walks down from the model it is given, so that
:mod:`rmfs_agents.config.scenario` (which builds configs) and :mod:`rmfs_agents.config.toml` (which
writes them) can both use it.
"""

from __future__ import annotations

import difflib
import typing
from typing import Any

from pydantic import BaseModel

#: Flat override names (for ``mesa.batch_run``, ``--set`` and keyword arguments) -> dotted paths.
FLAT_OVERRIDES: dict[str, str] = {
    "n_robots": "fleet.n_robots",
    "robot_positions": "fleet.positions",
    "n_stations": "stations.n_stations",
    "station_positions": "stations.positions",
    "n_tasks": "orders.n_tasks",
    "n_chargers": "energy.n_chargers",
    "charger_positions": "energy.charger_positions",
    "block_rows": "layout.block_rows",
    "block_cols": "layout.block_cols",
    "block_width": "layout.block_width",
    "block_depth": "layout.block_depth",
    "ascii_map": "layout.ascii_map",
    "batching": "orders.batching",
    "arrival": "orders.arrival",
    "arrival_rate_per_h": "orders.arrival_rate_per_h",
    "threshold_pct": "energy.threshold_pct",
    "alpha": "reward.alpha",
    "beta": "reward.beta",
    "objective": "reward.objective",
    "tau_s": "reward.tau_s",
    "pick_s_per_item": "stations.pick_s_per_item",
    "fault_rate_per_h": "faults.robot_rate_per_h",
    "queue_length": "stations.queue_length",
    "episodes": "training.episodes",
    "utilitarian": "training.utilitarian",
    "prioritized": "training.prioritized",
}

#: Settings renamed since earlier versions, old name -> new name: a config or checkpoint with an old name is
#: refused (configs, naming the new one) or migrated (checkpoints, :mod:`policies.learning.checkpoint`).
RENAMED_KEYS: dict[str, str] = {
    "epsilon_start": "greedy_prob_start",
    "epsilon_end": "greedy_prob_end",
    "epsilon_increment": "greedy_prob_increment",
}


def _section_model(annotation: Any) -> type[BaseModel] | None:
    """The config model inside a field annotation (``FleetConfig``, ``list[ChargerOutage]``), if any."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        found = _section_model(arg)
        if found is not None:
            return found
    return None


def _model_at(root: type[BaseModel], loc: tuple[str | int, ...] | list[str | int]) -> type[BaseModel] | None:
    """The config model that holds the keys at ``loc`` below ``root`` (``()``: ``root`` itself).

    Args:
        root: The model ``loc`` starts from: the scenario, :class:`~rmfs_agents.config.ScenarioConfig`.
        loc: Field names and list indices, e.g. ``("fleet",)`` for the fleet section.

    Returns:
        The model, or ``None`` where ``loc`` leads to no model.
    """
    model: type[BaseModel] | None = root
    for part in loc:
        if isinstance(part, int) or model is None:
            continue  # a list index: the list's item model is already the current one
        field = model.model_fields.get(part)
        model = _section_model(field.annotation) if field is not None else None
        if model is None:
            return None
    return model


def did_you_mean(name: str, candidates: list[str] | tuple[str, ...] | set[str]) -> list[str]:
    """Known names close to a mistyped one, best first (at most three).

    A candidate whose last dotted part equals ``name``'s (``move_pct`` -> ``energy.move_pct``) comes first,
    then those similar to ``name`` both as a whole and in their last part (:class:`difflib.SequenceMatcher`
    ratio >= 0.6, as :func:`difflib.get_close_matches`). An old name of a renamed setting
    (:data:`RENAMED_KEYS`) also puts its new name first. A flat override name and its dotted path are one
    setting: only the first of the two is kept.

    Args:
        name: The unknown name.
        candidates: The names it could have meant.

    Returns:
        Up to three candidates, possibly none.
    """
    pool = sorted(set(candidates) - {name})
    last = name.rsplit(".", 1)[-1]

    def ratio(a: str, b: str) -> float:
        return difflib.SequenceMatcher(None, a, b).ratio()

    renamed = RENAMED_KEYS.get(last)
    same_leaf = [c for c in pool if c.rsplit(".", 1)[-1] in (last, renamed)]
    scored = [(ratio(name, c), c) for c in pool if ratio(last, c.rsplit(".", 1)[-1]) >= 0.6]
    close = [c for score, c in sorted(scored, key=lambda sc: -sc[0]) if score >= 0.6]
    found: list[str] = []
    for c in dict.fromkeys(same_leaf + close):
        setting = FLAT_OVERRIDES.get(c, c)
        if all(FLAT_OVERRIDES.get(f, f) != setting for f in found):
            found.append(c)
    return found[:3]


def _alternatives(names: list[str]) -> str:
    quoted = [repr(n) for n in names]
    return quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + " or " + quoted[-1]
