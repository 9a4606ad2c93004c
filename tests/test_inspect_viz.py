"""The grid renderer draws the right colours; the decision and bus tables; explain(); ``rmfs viz`` command."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure

from rmfs_agents.entities import RobotState
from rmfs_agents.model import RMFSModel
from rmfs_agents.viz import (
    BATTERY_CMAP,
    CATEGORY_COLOURS,
    KIND_COLOURS,
    STATE_CATEGORY,
    GridRenderer,
    KpiPlotter,
    app_path,
    bus_html,
    decision_html,
    decision_rows,
    plot_grid,
    state_colour,
    viz_main,
)
from rmfs_agents.warehouse.layout import SHELF, STATION


def _rgb255(colour) -> np.ndarray:
    return np.round(np.asarray(to_rgb(colour)) * 255)


def _at(pixels: np.ndarray, renderer: GridRenderer, x: float, y: float) -> np.ndarray:
    row, col = renderer.cell_pixel(x, y)
    return pixels[row, col].astype(np.float64)


@pytest.fixture
def model() -> RMFSModel:
    return RMFSModel(policy="greedy", n_robots=len(RobotState), n_tasks=30, seed=5)


def test_every_state_has_a_category_colour() -> None:
    assert set(STATE_CATEGORY) == set(RobotState)
    assert set(STATE_CATEGORY.values()) == set(CATEGORY_COLOURS)
    assert len({CATEGORY_COLOURS[c] for c in CATEGORY_COLOURS}) == len(CATEGORY_COLOURS)
    assert state_colour(RobotState.FAULT) == to_rgb(CATEGORY_COLOURS["fault"])
    assert state_colour(RobotState.CARRYING) != state_colour(RobotState.IDLE)


def test_robots_are_drawn_in_their_state_colour(model: RMFSModel) -> None:
    cells = [r.c for r in model.robots]
    assert len(set(cells)) == len(cells), "the test needs the robots on distinct start cells"
    for robot, state in zip(model.robots, RobotState, strict=True):
        robot.state = state  # paint only; the model is not stepped afterwards
    renderer = GridRenderer(model)
    pixels = renderer.to_array()
    for robot in model.robots:
        got = _at(pixels, renderer, *model.layout.xy(robot.c))
        want = np.round(np.asarray(state_colour(robot.state)) * 255)
        assert np.abs(got - want).max() <= 3, f"{robot.state.name}: pixel {got}, expected {want}"


def test_battery_ring_colour(model: RMFSModel) -> None:
    low, full = model.robots[0], model.robots[1]
    low.battery, full.battery = 2.0, 100.0
    renderer = GridRenderer(model)
    pixels = renderer.to_array()
    for robot in (low, full):
        x, y = model.layout.xy(robot.c)
        ring = _at(pixels, renderer, x + 0.385, y)
        want = np.round(np.asarray(BATTERY_CMAP(robot.battery / 100.0)[:3]) * 255)
        face = np.round(np.asarray(state_colour(robot.state)) * 255)
        assert np.abs(ring - want).sum() < np.abs(ring - face).sum(), (robot.battery, ring, want)


def test_background_kinds_and_shelves_away(model: RMFSModel) -> None:
    layout = model.layout
    renderer = GridRenderer(model, legend=False, title=False, station_labels=False)
    pixels = renderer.to_array()
    shelf = int(layout.shelf_cells[0])
    assert np.abs(_at(pixels, renderer, *layout.xy(shelf)) - _rgb255(KIND_COLOURS[SHELF])).max() <= 2
    station = layout.station_cells[0]
    assert np.abs(_at(pixels, renderer, *layout.xy(station)) - _rgb255(KIND_COLOURS[STATION])).max() <= 2
    # a lifted shelf leaves its storage location drawn as empty
    while not any(s.carried_by is not None for s in model.shelves):
        model.step()
    away = next(s for s in model.shelves if s.carried_by is not None)
    occupied = {r.c for r in model.robots}
    pixels = renderer.update(model).to_array()
    if away.home not in occupied:
        assert np.abs(_at(pixels, renderer, *layout.xy(away.home)) - _rgb255("#ece3d2")).max() <= 2


def test_renderer_frames_change_and_reuse_artists() -> None:
    model = RMFSModel(policy="greedy", n_robots=100, n_tasks=200, seed=2)
    renderer = GridRenderer(model)
    first = renderer.to_array()
    scatter, image = renderer.robots, renderer.image
    for _ in range(20):
        model.step()
    second = renderer.update(model).to_array()
    assert renderer.robots is scatter and renderer.image is image
    assert len(renderer.fig.axes[0].collections) == 1
    assert first.shape == second.shape and np.abs(first.astype(int) - second).mean() > 0.1
    assert renderer.to_png()[:8] == b"\x89PNG\r\n\x1a\n"
    assert isinstance(plot_grid(model), Figure)


def test_kpi_plotter_caches_until_new_data() -> None:
    model = RMFSModel(policy="greedy", seed=1)
    plotter = KpiPlotter()
    png = plotter.update(model).to_png()
    assert plotter.update(model).to_png() is png
    for _ in range(model.config.collect_every):
        model.step()
    again = plotter.update(model).to_png()
    assert again is not png and again[:4] == b"\x89PNG"
    assert len(plotter.lines[0].get_xdata()) == len(model.datacollector.model_vars["time_s"])


def test_explain_mentions_layers_and_decision() -> None:
    model = RMFSModel(policy="greedy", seed=4)
    model.step()
    while not (model.decisions and model.decisions[-1].context.step == model.steps):
        model.step()
    text = model.explain()
    for layer in ("processing layer", "scheduling layer", "execution layer"):
        assert layer in text
    assert "decision by 'greedy'" in text and "ACCEPTS task" in text


def test_decision_table_and_html() -> None:
    model = RMFSModel(policy="greedy", seed=4)
    while not model.decisions:
        model.step()
    record = model.decisions[-1]
    rows = decision_rows(record, limit=1000)
    n_pairs = record.context.n_robots * record.context.n_tasks
    assert len(rows) == min(1000, n_pairs)
    statuses = [r["status"] for r in rows]
    assert statuses.count("assigned") == len(record.assigned) > 0
    assert statuses[: len(record.assigned)] == ["assigned"] * len(record.assigned)
    rows_of = {r.unique_id: r.idx for r in model.robots}
    assert {(r["robot"], r["task"]) for r in rows if r["status"] == "assigned"} == {
        (rows_of[int(record.context.robot_ids[i])], int(record.context.task_ids[k]))
        for i, k in record.assigned
    }
    assert {r["robot"] for r in rows} <= set(range(len(model.robots)))  # registry rows, not Mesa ids
    assert all(r["score"] is not None for r in rows)  # greedy scores are negated travel times
    text = decision_html(record)
    assert "assigned" in text and "offered pairs" in text and "<table" in text
    assert "No allocation decision" in decision_html(None)
    messages = bus_html(model)
    assert "task_assigned" in messages or "task_created" in messages


def test_viz_main_dry_run(capsys: pytest.CaptureFixture[str]) -> None:
    assert app_path().is_file() and app_path().name == "app.py"
    assert viz_main(["--dry-run", "--port", "9999", "--", "--production"]) == 0
    out = capsys.readouterr().out
    assert " run " in out and str(app_path()) in out and "--port 9999" in out and "--production" in out
    assert "--no-open" in out


def test_decision_table_shows_policy_info_arrays() -> None:
    import dataclasses

    from rmfs_agents.decision import Decision

    model = RMFSModel(policy="greedy", seed=4)
    while not model.decisions:
        model.step()
    record = model.decisions[-1]
    shape = (record.context.n_robots, record.context.n_tasks)
    q = np.arange(np.prod(shape), dtype=float).reshape(shape)
    decision = Decision(record.decision.accepts, scores=q, info={"q_accept": q + 0.5, "greedy_prob": 0.25})
    fake = dataclasses.replace(record, decision=decision, assigned=[])
    rows = decision_rows(fake, limit=3)
    assert all(r["q_accept"] == r["score"] + 0.5 for r in rows)
    assert rows[0]["status"] == "accepted, dropped"
    text = decision_html(fake)
    assert "q_accept" in text and "greedy_prob = 0.25" in text
