"""Scenarios from the second, independent generator (``benchmarks/scenario_gen2.py``), watched from outside.

The generator was written apart from the project's own (``layout_generator`` and the stress script's
sampler): block rows or columns of 1, block widths 1-3, queues of 1-4, 1-4 chargers, thresholds 5-60 %,
low starting batteries, energy use up to 20x, up to 160 robots, faults in a third, and hand-drawn maps
(corridors, pockets, dead ends, bottlenecks). A draw the validator refuses must be refused cleanly, naming a
field or a cell; every other run must keep the physics (checked every tick from outside), never take a
battery below zero, break no invariant, and end either complete or incomplete with its reason. The
stall-free target over 1,000 draws is measured by ``benchmarks/stress_gen2.py`` (``docs/benchmarks.md``).
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from scenario_gen2 import FAMILIES, draw, hand_drawn  # noqa: E402

from policies.base import registered_policies  # noqa: E402
from rmfs_agents.config import ConfigError  # noqa: E402
from rmfs_agents.model import RMFSModel  # noqa: E402
from rmfs_agents.warehouse.physics_check import physics_breaches  # noqa: E402

TICKS = 2500


def _watch(overrides: dict) -> dict | None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # too few chargers are warned about, by design
        try:
            model = RMFSModel(**{**overrides, "max_ticks": TICKS})
        except ConfigError as exc:
            assert str(exc).strip(), "a refusal says why"
            return None
    width = model.layout.width
    prev = None
    while model.running:
        cur = model.info.pos.tolist()
        breaches = physics_breaches(prev, cur, model.info.battery.tolist(), width)
        assert breaches == [], breaches[:3]
        prev = cur
        model.step()
    summary = model.summary()
    assert summary["invariant_violations"] == 0, model.violations[:3]
    assert summary["min_battery_pct"] >= 0.0
    assert summary["complete"] or summary["incomplete_reason"]
    return summary


@pytest.mark.parametrize("k", range(6))
def test_block_scenarios_of_the_second_generator_keep_every_invariant(k: int) -> None:
    overrides = draw(np.random.default_rng(1000 + k), registered_policies(planners=False))
    overrides["n_robots"] = min(int(overrides.get("n_robots", 10)), 60)  # CI's time: at most 60 robots
    _watch(overrides)


@pytest.mark.parametrize("family", FAMILIES)
def test_hand_drawn_maps_are_refused_or_run_to_the_end(family: str) -> None:
    """Corridors and pockets, where loaded robots meet head-on with no way round, are refused naming the cell;
    a dead end or bottleneck map the validator accepts (a loop, a one-way lane) runs to the end."""
    for k in range(3):
        overrides = hand_drawn(np.random.default_rng(k), family, ["greedy", "queue_aware"])
        if family in ("corridor", "pockets"):
            with pytest.raises(ConfigError, match=r"at \(\d+, \d+\) .* cannot pass each other"):
                RMFSModel(**overrides)
            continue
        summary = _watch(overrides)
        if summary is not None:
            assert summary["complete"], summary["incomplete_reason"]
