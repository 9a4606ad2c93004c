"""Shared fixtures: small scenarios that run in well under a second."""

from __future__ import annotations

import pytest

SMALL = {"n_robots": 4, "n_tasks": 30, "block_rows": 3, "block_cols": 4, "n_stations": 3}


@pytest.fixture
def small() -> dict:
    """Overrides of a small warehouse (4 robots, 30 order lines, 3x4 blocks, 3 stations)."""
    return dict(SMALL)


class _Hold:
    """An external policy: the tick pauses with the epoch left in ``model.picking.pending``."""

    name = "hold"
    external = True
    learning = False

    def reset(self, scenario: object) -> None:
        pass


@pytest.fixture(scope="session")
def first_epoch():  # noqa: ANN201
    """A function that steps a model to its first decision epoch and returns the free robots' rows.

    The model's policy is replaced by an external one, so the epoch stays in ``model.picking.pending``.
    """

    def pause(model):  # noqa: ANN001, ANN202
        model.picking.policy = _Hold()
        while model.picking.pending is None:
            model.step()
        return model.picking.pending.robot_rows

    return pause
