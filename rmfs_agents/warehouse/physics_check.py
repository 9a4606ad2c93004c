"""A check of the physics from outside the model: what robots' cells and batteries show between two ticks.

It reads nothing but each robot's cell and battery, so tests and the stress benchmark can judge the motion
layer without trusting the model's own invariant check (``RMFSModel.check_invariants``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple


class Breach(NamedTuple):
    """One breach: ``kind`` is ``shared_cell``, ``jump``, ``swap`` or ``battery``; robots by registry row."""

    kind: str
    robots: tuple[int, ...]
    cells: tuple[int, ...]


def physics_breaches(
    prev: Sequence[int] | None, cur: Sequence[int], batteries: Sequence[float], width: int
) -> list[Breach]:
    """Every breach between the cells ``prev`` and ``cur`` of the fleet (flat cells, one per robot).

    Args:
        prev: Each robot's cell at the previous tick, or ``None`` at the first look.
        cur: Each robot's cell now.
        batteries: Each robot's battery now (percent).
        width: The grid width (flat cell = ``y * width + x``).

    Returns:
        Two robots on one cell, a move of more than one cell, two robots swapping cells, a battery outside
        [0, 100] (NaN included).
    """
    found: list[Breach] = []
    by_cell: dict[int, list[int]] = {}
    for i, c in enumerate(cur):
        by_cell.setdefault(c, []).append(i)
    found += [Breach("shared_cell", tuple(rows), (c,)) for c, rows in by_cell.items() if len(rows) > 1]
    if prev is not None:
        was_at = {c: i for i, c in enumerate(prev)}
        for i, (a, b) in enumerate(zip(prev, cur, strict=True)):
            if a == b:
                continue
            if abs(a % width - b % width) + abs(a // width - b // width) > 1:
                found.append(Breach("jump", (i,), (a, b)))
            j = was_at.get(b)
            if j is not None and j > i and cur[j] == a:
                found.append(Breach("swap", (i, j), (a, b)))
    found += [Breach("battery", (i,), (cur[i],)) for i, b in enumerate(batteries) if not 0 <= float(b) <= 100]
    return found
