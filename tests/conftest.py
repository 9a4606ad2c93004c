"""Shared fixtures: small scenarios that run in well under a second."""

from __future__ import annotations

from pathlib import Path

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


@pytest.fixture(scope="module")
def assets(tmp_path_factory) -> Path:
    """One real 1-episode training to derive checkpoints and run folders from (the bad-input corpus)."""
    from test_bad_input_common import train_assets  # torch: imported only by the tests that need it

    return train_assets(tmp_path_factory)


@pytest.fixture()
def plugin_path(tmp_path, monkeypatch) -> Path:
    """The case folder, on ``sys.path``, for plugin modules (the bad-input corpus)."""
    from test_bad_input_common import forget_plugins, plugin_folder

    yield plugin_folder(tmp_path, monkeypatch)
    forget_plugins()
