"""Scenario config: paper defaults, overrides, bad input named clearly, lossless round trips."""

from __future__ import annotations

import re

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
from rmfs_agents.model import RMFSModel
from rmfs_agents.warehouse.layout_generator import build_layout


def test_defaults_are_the_papers_scenario() -> None:
    cfg = ScenarioConfig()
    layout = build_layout(cfg)
    assert (cfg.layout.block_rows, cfg.layout.block_cols) == (7, 8)
    assert [layout.xy(c) for c in layout.station_cells] == PAPER_STATIONS
    assert [layout.xy(c) for c in layout.robot_cells] == PAPER_ROBOTS
    assert cfg.orders.n_tasks == 180
    assert (cfg.orders.revenue_min, cfg.orders.revenue_max) == (1.0, 10.0)
    assert cfg.energy.threshold_pct == 15.0 and len(layout.charger_cells) == 2  # the fleet rule, 10 robots
    t = cfg.training
    assert (t.learning_rate, t.replay_size) == (1e-3, 10_000)
    assert (t.greedy_prob_start, t.greedy_prob_end, t.greedy_prob_increment) == (0.7, 0.9995, 1e-5)
    assert (t.gamma, t.batch_size, t.learning_starts, t.target_update, t.episodes) == (
        0.9,
        128,
        128,
        200,
        6000,
    )


@pytest.mark.parametrize("suffix", [".toml", ".yaml", ".json"])
def test_round_trip_is_lossless(tmp_path, suffix: str) -> None:
    cfg = build_config(
        n_robots=12,
        n_tasks=77,
        batching="shelf_affinity",
        seed=9,
        **{
            "energy.threshold_pct": 22.5,
            "stations.positions": [[2, 37], [6, 37]],
            "n_stations": 2,
            "policy_kwargs": {"seed": 3},
        },
    )
    path = tmp_path / f"scenario{suffix}"
    cfg.save(path)
    again = ScenarioConfig.load(path)
    assert again == cfg
    assert again.model_dump() == cfg.model_dump()


def test_flat_overrides_reach_their_fields() -> None:
    values = {
        "n_robots": 3,
        "n_stations": 2,
        "n_tasks": 11,
        "n_chargers": 3,
        "block_rows": 2,
        "block_cols": 3,
        "policy": "hungarian",
        "seed": 4,
    }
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


def test_an_unknown_policy_is_refused_by_the_model_naming_it() -> None:
    """The config holds any name (it imports no policies); the model refuses an unknown one, with a hint."""
    from rmfs_agents.model import RMFSModel

    assert build_config(policy="telepathy").policy == "telepathy"
    with pytest.raises(ConfigError, match=r"policy = 'telepathy'.*known policies") as err:
        RMFSModel(policy="telepathy")
    with pytest.raises(ConfigError, match=r"did you mean 'queue_aware'"):
        RMFSModel(policy="queue_awar")
    assert "greedy" in str(err.value)


@pytest.mark.parametrize(
    ("overrides", "names"),
    [
        ({"robot_positions": [[99, 2]], "n_robots": 1}, ["fleet.positions[0]", "(99, 2)", "off the"]),
        ({"robot_positions": [[1, 1]], "n_robots": 1}, ["fleet.positions[0]", "(1, 1)", "shelf"]),
        ({"robot_positions": [[0, 0], [0, 0]], "n_robots": 2}, ["fleet.positions[1]", "(0, 0)", "same cell"]),
        ({"station_positions": [[1, 1]], "n_stations": 1}, ["stations.positions[0]", "(1, 1)", "shelf"]),
        ({"station_positions": [[2, 37], [2, 37]], "n_stations": 2}, ["stations.positions[1]", "same cell"]),
        ({"charger_positions": [[-1, 3]], "n_chargers": 1}, ["energy.charger_positions[0]", "(-1, 3)"]),
        (
            {"n_robots": 5000, "block_rows": 2, "block_cols": 2, "n_stations": 1},
            ["fleet.n_robots", "5000", "free cells"],
        ),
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


# ----------------------------------------------------------------------------- descriptions and did you mean


def _config_models() -> list[type]:
    from rmfs_agents import config

    return [
        obj
        for obj in vars(config).values()
        if isinstance(obj, type) and issubclass(obj, config._Strict) and obj is not config._Strict
    ]


#: Integer fields that are identifiers, not quantities.
NOT_QUANTITIES = {"seed", "charger", "station"}


def _is_number(annotation) -> bool:
    import typing

    args = typing.get_args(annotation) or (annotation,)
    return any(a in (int, float) for a in args) and bool not in args


def test_every_field_has_a_description_and_quantities_a_unit() -> None:
    import re

    unit_at_end = re.compile(r"\(([^()]+)\)\.?$")
    models = _config_models()
    assert len(models) == 14
    for model in models:
        for name, field in model.model_fields.items():
            where = f"{model.__name__}.{name}"
            desc = field.description or ""
            assert len(desc) > 5, f"{where} has no description"
            if not _is_number(field.annotation) or name in NOT_QUANTITIES:
                continue
            unit = unit_at_end.search(desc)
            assert unit, f"{where}: a quantity's description ends with its unit in parentheses: {desc!r}"
            unit = unit.group(1)
            tokens = name.split("_")
            if tokens[-1] == "s" and tokens[-2] != "per" and name != "zipf_s":  # zipf_s: the exponent s
                assert unit == "s", (where, unit)
            if name.endswith("per_s"):
                assert unit.endswith("per s"), (where, unit)
            if name.endswith("per_h"):
                assert "per" in unit and unit.endswith("h"), (where, unit)
            if "pct" in tokens:
                assert unit.startswith("% of battery"), (where, unit)
        # one source: the generated or written docstring lists every field
        for name in model.model_fields:
            assert f"{name}:" in (model.__doc__ or ""), f"{model.__name__} docstring misses {name}"


def test_json_schema_shows_the_descriptions() -> None:
    schema = ScenarioConfig.model_json_schema()
    assert "seed" in schema["properties"]["seed"]["description"]
    assert schema["properties"]["fleet"]["description"] == "Robots."
    fleet = schema["$defs"]["FleetConfig"]["properties"]
    assert fleet["n_robots"]["description"] == "Number of robots I (count)."
    assert fleet["lift_s"]["description"].endswith("(s).")
    assert schema["$defs"]["ChargerOutage"]["properties"]["start_s"]["description"].endswith("(s).")
    for name, definition in schema["$defs"].items():
        for key, prop in definition["properties"].items():
            assert prop.get("description"), f"{name}.{key} has no description in the JSON schema"


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"n_robot": 5}, "unknown setting 'n_robot' (value 5); did you mean 'n_robots'?"),
        ({"sed": 3}, "did you mean 'seed'?"),
        ({"move_pct": 0.02}, "did you mean 'energy.move_pct'?"),
        ({"enrgy.threshold_pct": 20}, "did you mean 'energy.threshold_pct'?"),
        (
            {"energy.treshold_pct": 20},
            "treshold_pct = 20: unknown key (did you mean 'energy.threshold_pct'?)",
        ),
        ({"fleet.wheels": 3}, "wheels = 3: unknown key (fleet has: n_robots, positions, lift_s, set_down_s)"),
    ],
)
def test_unknown_keys_get_did_you_mean(overrides: dict, message: str) -> None:
    with pytest.raises(ConfigError) as err:
        build_config(**overrides)
    assert message in str(err.value)


def test_unknown_keys_in_files_get_did_you_mean(tmp_path) -> None:
    path = tmp_path / "typo.toml"
    path.write_text("n_robots = 4\n[fleet]\nn_robot = 3\n[trafic]\nstall_s = 10\n")
    with pytest.raises(ConfigError) as err:
        ScenarioConfig.load(path)
    text = str(err.value)
    assert "n_robots = 4: unknown key (did you mean 'fleet.n_robots'?)" in text
    assert "fleet.n_robot = 3: unknown key (did you mean 'fleet.n_robots'?)" in text
    assert "trafic = {'stall_s': 10}: unknown key (did you mean 'traffic'?)" in text
    bad = {"faults": {"charger_outages": [{"chargr": 0, "start_s": 1, "duration_s": 2}]}}
    with pytest.raises(ConfigError, match=r"did you mean 'faults\.charger_outages\.0\.charger'\?"):
        build_config(bad)


@pytest.mark.parametrize("old", ["epsilon_start", "epsilon_end", "epsilon_increment"])
def test_renamed_greedy_prob_keys_are_refused_naming_the_new_one(tmp_path, old: str) -> None:
    new = "training." + old.replace("epsilon", "greedy_prob")
    for key in (f"training.{old}", old):  # --set training.epsilon_end=... and the flat name
        with pytest.raises(ConfigError, match=rf"unknown (key|setting).*did you mean '{re.escape(new)}'"):
            build_config(**{key: 0.5})
    path = tmp_path / "old.toml"
    path.write_text(f"[training]\n{old} = 0.5\n")
    hint = rf"training\.{old} = 0\.5: unknown key \(did you mean '{re.escape(new)}'"
    with pytest.raises(ConfigError, match=hint):
        ScenarioConfig.load(path)


def test_commented_toml_round_trips_with_a_comment_above_every_key(tmp_path) -> None:
    import tomllib

    from rmfs_agents.config import setting_paths, to_commented_toml

    cfg = build_config(
        n_robots=12,
        n_stations=2,
        seed=9,
        policy_kwargs={"seed": 3},
        **{"faults.charger_outages": [{"charger": 1, "start_s": 60, "duration_s": 30}]},
    )
    text = to_commented_toml(cfg)
    assert build_config(tomllib.loads(text)) == cfg
    path = tmp_path / "c.toml"
    cfg.save(path, commented=True)
    assert path.read_text() == text and ScenarioConfig.load(path) == cfg
    lines = text.splitlines()
    fields = setting_paths()
    table = ""
    for i, line in enumerate(lines):
        if line.startswith("["):
            table = line.strip("[]")
            desc = fields[table].description
        elif " = " in line and not line.startswith((" ", "#", "}")) and table != "policy_kwargs":
            key = line.split(" = ")[0]
            desc = fields[f"{table}.{key}" if table else key].description
        else:
            continue
        j = i
        while j > 0 and lines[j - 1].startswith("# "):
            j -= 1
        above = " ".join(c[2:] for c in lines[j:i])
        assert desc in above, (line, above)
    assert "# Number of robots I (count).\nn_robots = 12" in text
    assert "# positions: unset" in text  # an unset optional field is a comment only
    assert "an item: {charger = ... (index), start_s = ... (s), duration_s = ... (s)}" in text


def test_flat_keys_help_lists_every_flat_name() -> None:
    from rmfs_agents.config import flat_keys_help

    text = flat_keys_help()
    defaults = ScenarioConfig()
    for name, path in FLAT_OVERRIDES.items():
        obj = defaults
        for part in path.split("."):
            obj = getattr(obj, part)
        shown = "unset" if obj is None else (str(obj).lower() if isinstance(obj, bool) else str(obj))
        row = rf"^{name} = {re.escape(shown)}\s+{re.escape(path)}$"
        assert re.search(row, text, re.M), (name, path, shown)
    assert "Number of robots I (count)." in text and "seed = 0" in text
    assert max(len(line) for line in text.splitlines()) <= 110
    every = flat_keys_help(every=True)
    assert "energy.move_pct = 0.01" in every and "training.per_eps = 0.001" in every


def test_a_grid_too_large_to_build_in_reasonable_time_is_refused_before_any_work() -> None:
    with pytest.raises(ConfigError, match=r"block_rows = 500, block_cols = 500 .*at most 1,000,000"):
        build_config(block_rows=500, block_cols=500)
    width, height = build_config(block_rows=200, block_cols=200).layout.grid_size()
    assert width * height <= 1_000_000


def test_strict_kinds_keep_what_is_of_the_right_kind() -> None:
    """A whole float for a whole number and an int for a number still pass; a bool or a text does not."""
    from rmfs_agents.config import ConfigError, build_config

    cfg = build_config(None, n_robots=4.0, tick_s=2, **{"orders.merge_lines": False})
    assert cfg.fleet.n_robots == 4 and cfg.tick_s == 2.0 and cfg.orders.merge_lines is False
    assert build_config(None, **{"energy.n_chargers": None}).energy.n_chargers is None
    for key, value in (("n_robots", True), ("n_robots", "4"), ("tick_s", "1"), ("orders.merge_lines", "yes")):
        with pytest.raises(ConfigError, match=key.rpartition(".")[2]):
            build_config(None, **{key: value})


@pytest.mark.parametrize("suffix", [".toml", ".yaml", ".json"])
def test_saved_configs_load_back_under_the_file_limits(tmp_path, suffix) -> None:
    """Every format round-trips under the strict kinds and the size, depth and alias limits."""
    from rmfs_agents.config import ScenarioConfig

    cfg = ScenarioConfig(policy_kwargs={"a": {"b": [1, 2, {"c": 3}]}})
    path = tmp_path / f"c{suffix}"
    cfg.save(path, commented=True)
    assert ScenarioConfig.load(path) == cfg
