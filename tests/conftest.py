"""Shared fixtures: small scenarios that run in well under a second."""

from __future__ import annotations

import pytest

SMALL = {"n_robots": 4, "n_tasks": 30, "block_rows": 3, "block_cols": 4, "n_stations": 3}


@pytest.fixture
def small() -> dict:
    """Overrides of a small warehouse (4 robots, 30 order lines, 3x4 blocks, 3 stations)."""
    return dict(SMALL)
