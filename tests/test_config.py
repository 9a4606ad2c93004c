"""Scenario config: paper defaults, overrides, bad input named clearly, lossless round trips."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from rmfs_agents.config import (
    FLAT_OVERRIDES,
    PAPER_ROBOTS,
    PAPER_STATIONS,
    ConfigError,
    ScenarioConfig,
    build_config,
)
from rmfs_agents.layout import build_layout
from rmfs_agents.model import RMFSModel


def test_defaults_are_the_papers_scenario() -> None:
    cfg = ScenarioConfig()
    layout = build_layout(cfg)
    assert (cfg.layout.block_rows, cfg.layout.block_cols) == (7, 8)
    assert [layout.xy(c) for c in layout.station_cells] == PAPER_STATIONS
    assert [layout.xy(c) for c in layout.robot_cells] == PAPER_ROBOTS
    assert cfg.orders.n_tasks == 180
    assert (cfg.orders.revenue_min, cfg.orders.revenue_max) == (1.0, 10.0)
    assert cfg.energy.threshold_pct == 15.0 and cfg.energy.n_chargers >= 2
    t = cfg.training
    assert (t.learning_rate, t.replay_size, t.epsilon_start, t.epsilon_end, t.epsilon_increment) == (
        1e-3, 10_000, 0.7, 0.9995, 1e-5)
    assert (t.gamma, t.batch_size, t.learning_starts, t.target_update, t.episodes) == (0.9, 128, 128, 200, 6000)


@pytest.mark.parametrize("suffix", [".toml", ".yaml", ".json"])
def test_round_trip_is_lossless(tmp_path, suffix: str) -> None:
    cfg = build_config(n_robots=12, n_tasks=77, batching="shelf_affinity", seed=9,
                       **{"energy.threshold_pct": 22.5, "stations.positions": [[2, 37], [6, 37]], "n_stations": 2,
                          "policy_kwargs": {"seed": 3}})
    path = tmp_path / f"scenario{suffix}"
    cfg.save(path)
    again = ScenarioConfig.load(path)
    assert again == cfg
    assert again.model_dump() == cfg.model_dump()


def test_flat_overrides_reach_their_fields() -> None:
    values = {"n_robots": 3, "n_stations": 2, "n_tasks": 11, "n_chargers": 3, "block_rows": 2, "block_cols": 3,
              "policy": "hungarian", "seed": 4}
    cfg = build_config(**values)
    for key, value in values.items():
        obj = cfg
        for part in FLAT_OVERRIDES.get(key, key).split("."):
            obj = getattr(obj, part)
        assert obj == value


def test_big_warehouse_is_one_override_away() -> None:
    cfg = build_config(n_robots=1000, block_rows=40, block_cols=50, n_stations=36, n_chargers=20)
    layout = build_layout(cfg)
    assert len(layout.robot_cells) == len(set(layout.robot_cells)) == 1000
    assert len(layout.station_cells) == 36 and len(layout.charger_cells) == 20
    # every station is reachable loaded from every shelf through the one-way aisles
    import numpy as np

    for c in layout.station_cells[::13]:
        assert (layout.field(c, True)[layout.shelf_cells] < 10**6).all()
    assert np.unique(layout.robot_cells).size == 1000


@pytest.mark.parametrize(
    ("overrides", "names"),
    [
        ({"n_robots": 0}, ["fleet.n_robots", "0"]),
        ({"n_tasks": -5}, ["orders.n_tasks", "-5"]),
        ({"n_stations": 0}, ["stations.n_stations", "0"]),
        ({"n_chargers": -1}, ["energy.n_chargers", "-1"]),
        ({"threshold_pct": 120}, ["energy.threshold_pct", "120"]),
        ({"threshold_pct": -1}, ["energy.threshold_pct", "-1"]),
        ({"policy": "telepathy"}, ["policy", "telepathy"]),
        ({"colour": "red"}, ["colour", "red"]),
        ({"fleet.wheels": 3}, ["fleet.wheels", "3"]),
        ({"batching": "fifo"}, ["orders.batching", "fifo"]),
    ],
)
def test_bad_values_name_field_and_value(overrides: dict, names: list[str]) -> None:
    with pytest.raises(ConfigError) as err:
        build_config(**overrides)
    assert isinstance(err.value, ValueError)
    for name in names:
        assert name in str(err.value)


@pytest.mark.parametrize(
    ("overrides", "names"),
    [
        ({"robot_positions": [[99, 2]], "n_robots": 1}, ["fleet.positions[0]", "(99, 2)", "off the"]),
        ({"robot_positions": [[1, 1]], "n_robots": 1}, ["fleet.positions[0]", "(1, 1)", "shelf"]),
        ({"robot_positions": [[0, 0], [0, 0]], "n_robots": 2}, ["fleet.positions[1]", "(0, 0)", "same cell"]),
        ({"station_positions": [[1, 1]], "n_stations": 1}, ["stations.positions[0]", "(1, 1)", "shelf"]),
        ({"station_positions": [[2, 37], [2, 37]], "n_stations": 2}, ["stations.positions[1]", "same cell"]),
        ({"charger_positions": [[-1, 3]], "n_chargers": 1}, ["energy.charger_positions[0]", "(-1, 3)"]),
        ({"n_robots": 5000, "block_rows": 2, "block_cols": 2, "n_stations": 1}, ["fleet.n_robots", "5000", "free cells"]),
        ({"n_stations": 40}, ["stations.n_stations", "40"]),
    ],
)
def test_bad_layouts_name_field_and_value(overrides: dict, names: list[str]) -> None:
    with pytest.raises(ValueError) as err:
        RMFSModel(**overrides)
    for name in names:
        assert name in str(err.value)


def test_malformed_and_unknown_files(tmp_path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("seed = = 3\n")
    with pytest.raises(ConfigError, match="malformed"):
        ScenarioConfig.load(bad)
    unknown = tmp_path / "unknown.json"
    unknown.write_text('{"fleet": {"n_robots": 3, "legs": 4}}')
    with pytest.raises(ConfigError, match=r"fleet\.legs = 4: unknown key"):
        ScenarioConfig.load(unknown)
    with pytest.raises(ConfigError, match="does not exist"):
        ScenarioConfig.load(tmp_path / "missing.yaml")
    with pytest.raises(ConfigError, match="unsupported suffix"):
        (tmp_path / "x.ini").write_text("")
        ScenarioConfig.load(tmp_path / "x.ini")


def test_pydantic_validation_error_in_direct_use() -> None:
    with pytest.raises(ValidationError, match="n_robots"):
        ScenarioConfig.model_validate({"fleet": {"n_robots": -3}})
