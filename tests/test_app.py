"""The teaching app: its pure helpers, and the app itself in headless Chromium, offline.

The unit tests check the helpers the app draws with: the names on the picture (the bus's names), the
station queue counts (robots in the lane and on the station, not robots bound for it), the legend, the
robot details and hover areas, and the decision panel's per-policy columns and plain-words reasons.

The browser tests serve ``examples/app.py`` with ``solara run`` with its CDN cut off and a fresh Solara home
(nothing marks Solara's call home as done: the app must avoid it itself). They press Step and Play, check
that the step counter advances, and compare the grid image the browser shows with the grid the renderer
draws for the same model state (same seed, same number of steps) computed here. They also check that a
second browser session gets its own model, that the decision and bus panels fill in and name the robots
R0 ... R9 (never by Mesa id), that there is no stray "Page 0" tab, that every parameter slider shows its
value, that Reset with a changed slider gives the panels the new model, and, at 1280 x 720: that the whole
warehouse picture is in the window, the legend and the hover areas are there, the station queue counts
match the model, the robot panel shows a robot's task, Play runs well above the old 3 steps/s, and no
request left localhost.
"""

from __future__ import annotations

import base64
import io
import re
import time
from pathlib import Path

import numpy as np
import pytest
from browser_util import launch_browser, solara_server, wait_for_solara_app, watch_requests
from matplotlib.colors import to_rgb
from PIL import Image

from rmfs_agents.measures.explain import AgentNames
from rmfs_agents.model import RMFSModel
from rmfs_agents.viz import GridRenderer, background_rgb, decision_html, decision_rows
from rmfs_agents.viz.app import DEFAULTS, STEPS_PER_FRAME, VizModel, make_grid_renderer
from rmfs_agents.viz.decision_text import decision_summary, policy_view, row_reason, scalar_notes
from rmfs_agents.viz.labels import facility_labels, legend_entries, robot_details, station_queues
from rmfs_agents.viz.map_panels import grid_html, legend_html, robot_html, stations_html
from rmfs_agents.viz.palette import CATEGORY_COLOURS, EMPTY_SHELF_COLOUR, KIND_COLOURS, PARKING_COLOUR
from rmfs_agents.warehouse.layout import FLOOR

ROOT = Path(__file__).resolve().parents[1]
APP = ROOT / "examples" / "app.py"

_FETCH_GRID = """async () => {
    const img = document.querySelector('img.rmfs-grid');
    const blob = await (await fetch(img.src)).blob();
    const buf = new Uint8Array(await blob.arrayBuffer());
    let s = ''; for (let i = 0; i < buf.length; i++) s += String.fromCharCode(buf[i]);
    return btoa(s);
}"""
_COUNT_FRAMES = (
    """() => { window.__frames = 0; const box = document.querySelector('.rmfs-grid-view');
    new MutationObserver(() => { window.__frames++; }).observe(box, """
    """{childList: true, subtree: true, attributes: true, attributeFilter: ['src']}); }"""
)


def _steps(page) -> int:
    text = page.evaluate("() => document.body.innerText")
    found = re.search(r"Step: (\d+)", text)
    assert found, f"no step counter on the page; its text: {text[-3000:]!r}"
    return int(found.group(1))


def _grid_pixels(page) -> np.ndarray:
    data = base64.b64decode(page.evaluate(_FETCH_GRID))
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"), dtype=np.int16)


def _model_after(steps: int) -> VizModel:
    model = VizModel(**DEFAULTS)
    for _ in range(steps):
        model.step()
    return model


def _expected_grid(steps: int) -> np.ndarray:
    return make_grid_renderer(_model_after(steps)).to_array().astype(np.int16)


def _wait_grid_matches(page, steps: int, timeout: float = 15.0) -> np.ndarray:
    """Poll the browser's grid image until it shows the state after ``steps`` steps; return it."""
    expected = _expected_grid(steps)
    deadline = time.monotonic() + timeout
    diff = np.inf
    while time.monotonic() < deadline:
        shown = _grid_pixels(page)
        if shown.shape == expected.shape:
            diff = float(np.abs(shown - expected).mean())
            if diff < 0.5:
                return shown
        time.sleep(0.25)
    raise AssertionError(
        f"the grid in the browser does not show the model after {steps} steps (mean |diff| {diff})"
    )


def _assert_robots_by_row(page, n_robots: int) -> None:
    """The decision table and the bus list name robots R0 ... R{n-1}, and no agent by a bare Mesa id."""
    table = page.locator(".rmfs-decision table")
    robots = table.locator("tr td:first-child").all_inner_texts()
    assert robots and all(re.fullmatch(r"R\d+", r) for r in robots), robots
    assert {int(r[1:]) for r in robots} <= set(range(n_robots)), robots
    bus = page.locator(".rmfs-bus").inner_text()
    assert re.search(r"-> R\d+ \(task=\d+, robot=R\d+\)", bus), bus[:500]
    assert not re.search(r"(?:: |-> )\d", bus), f"an agent shown by its Mesa id: {bus[:800]}"
    assert {int(r) for r in re.findall(r"\bR(\d+)\b", bus)} <= set(range(n_robots))


def _set_render_interval(page, slider, value: int) -> None:
    """Move Mesa's Render Interval slider (1, 3, 5, ...) to ``value`` with the keyboard."""
    slider.focus()
    page.keyboard.press("Home")
    for _ in range((value - 1) // 2):
        page.keyboard.press("ArrowRight")
    card = page.locator(".v-card", has_text="Controls")
    card.locator(".v-slider__thumb-label").nth(1).get_by_text(str(value), exact=True).wait_for(timeout=15_000)


def _assert_station_queues(page, model: RMFSModel) -> None:
    """The station strip shows, per station, the robots in its lane and on it, as the model has them."""
    shown = {
        el.get_attribute("data-name"): int(el.get_attribute("data-queued"))
        for el in page.locator(".rmfs-station").all()
    }
    assert shown == {q.name: q.queued for q in station_queues(model)}, shown


def _assert_teaching_panels(page, model: RMFSModel) -> None:
    """At 1280 x 720: the whole picture in the window; legend, hover areas, robot panel, station queues."""
    box = page.locator("img.rmfs-grid").bounding_box()
    assert box and box["x"] >= 0 and box["y"] >= 0, box
    assert box["x"] + box["width"] <= 1280 and box["y"] + box["height"] <= 720, f"cut off: {box}"
    assert page.evaluate("() => document.querySelector('img.rmfs-grid').naturalWidth") > 300
    legend = page.locator(".rmfs-legend").inner_text()
    for entry in legend_entries():
        assert entry.label in legend, entry.label
    hovers = page.locator(".rmfs-hover-robot")
    assert hovers.count() == len(model.robots)
    for robot in model.robots:
        tip = hovers.nth(robot.idx).get_attribute("title")
        assert tip.startswith(f"R{robot.idx}\n") and "battery:" in tip and "plan:" in tip, tip
    assert page.locator(".rmfs-hover-station").count() == len(model.stations)
    assert page.locator(".rmfs-hover-charger").count() == len(model.chargers)
    details = page.locator(".rmfs-robot").inner_text()
    want = robot_details(model, 0)
    assert want["battery"] in details and want["plan"] in details, details
    _assert_station_queues(page, model)
    # pick another robot: the panel follows
    page.locator(".rmfs-robot-select").click()
    page.locator(".v-menu__content .v-list-item", has_text="R3").first.click()
    want = robot_details(model, 3)
    page.locator(".rmfs-robot").get_by_text(want["at"], exact=True).wait_for(timeout=15_000)
    assert "R3" in page.locator(".rmfs-robot").inner_text()


def test_app_steps_plays_and_draws(tmp_path: Path) -> None:
    server = solara_server(APP, log_path=tmp_path / "server.log", solara_checked=False)
    with server as url, launch_browser() as browser:
        page = browser.new_page(viewport={"width": 1400, "height": 1300})
        requests = watch_requests(page)
        page.goto(url, wait_until="load", timeout=60_000)
        wait_for_solara_app(page, requests=requests)
        page.get_by_text("Step: 0").wait_for(timeout=30_000)
        page.wait_for_selector("img.rmfs-grid", timeout=30_000)

        # no page tabs; every parameter slider shows its value
        assert "page 0" not in page.evaluate("() => document.body.innerText").lower()
        assert page.locator(".v-tab").count() == 0
        params = page.locator(".v-card", has_text="Model Parameters")
        labels = params.locator(".v-slider__thumb-label")
        assert labels.all_inner_texts() == [str(DEFAULTS[k]) for k in ("n_robots", "n_tasks", "seed")]
        assert all(labels.nth(i).is_visible() for i in range(labels.count()))

        # the grid is drawn, not blank, and is the renderer's picture of the fresh model
        first = _wait_grid_matches(page, 0)
        assert first.std() > 20, "the grid image looks blank"
        assert len(np.unique(first.reshape(-1, 3), axis=0)) > 8

        # Step advances one frame of Render Interval steps (STEPS_PER_FRAME by default); at 1, one step
        step = page.get_by_role("button", name="Step")
        render_interval = page.locator(".v-card", has_text="Controls").get_by_role("slider").nth(1)
        _set_render_interval(page, render_interval, 1)
        for n in (1, 2, 3):
            step.click()
            page.get_by_text(f"Step: {n}", exact=True).wait_for(timeout=30_000)
        after_steps = _wait_grid_matches(page, 3)
        assert np.abs(after_steps - first).mean() > 0.05, "the grid did not change after three steps"

        # panels: the last decision (step 1 assigns every robot a task) and the bus messages
        page.locator(".rmfs-decision").get_by_text("assigned").first.wait_for(timeout=15_000)
        assert f"policy {DEFAULTS['policy']}" in page.locator(".rmfs-decision").inner_text()
        assert "task_assigned" in page.locator(".rmfs-bus").inner_text()
        _assert_robots_by_row(page, DEFAULTS["n_robots"])

        # Play at the default frame: the counter runs and the grid image is replaced frame by frame
        _set_render_interval(page, render_interval, STEPS_PER_FRAME)
        page.evaluate(_COUNT_FRAMES)
        page.get_by_role("button", name="▶").click()
        page.get_by_role("button", name="❚❚").wait_for(timeout=15_000)  # playing
        t0 = time.monotonic()
        s0 = _steps(page)
        deadline = t0 + 60.0
        while _steps(page) < 3 + 10 * STEPS_PER_FRAME:
            assert time.monotonic() < deadline, (
                f"Play did not advance the model (still at step {_steps(page)})"
            )
            time.sleep(0.2)
        frames = page.evaluate("() => window.__frames")
        rate = (_steps(page) - s0) / (time.monotonic() - t0)
        page.get_by_role("button", name="❚❚").click()
        page.get_by_role("button", name="Step").and_(page.locator(":not([disabled])")).wait_for(
            timeout=15_000
        )
        time.sleep(0.5)
        played = _steps(page)
        assert played >= 3 + 10 * STEPS_PER_FRAME > s0
        # the image is replaced during Play, not once at the end (frames/s is a benchmark: docs/benchmarks.md)
        assert frames >= 5, f"only {frames} grid frames in {played - s0} played steps"
        # a loose floor, twice the old 3 steps/s (the figure, 25-40 steps/s: benchmarks/bench_app.py)
        assert rate >= 6.0, f"Play ran {rate:.1f} steps/s"
        shot = page.screenshot(full_page=True)
        _wait_grid_matches(page, played)
        _assert_station_queues(page, _model_after(played))

        # a second session has its own model, still at step 0
        other = browser.new_page(viewport={"width": 1280, "height": 720})
        other_requests = watch_requests(other)
        other.goto(url, wait_until="load", timeout=60_000)
        wait_for_solara_app(other, requests=other_requests)
        other.get_by_text("Step: 0").wait_for(timeout=30_000)
        _wait_grid_matches(other, 0)
        assert _steps(page) == played
        _assert_teaching_panels(other, _model_after(0))
        other_requests.assert_clean()

        # a changed slider shows its new value and takes effect on Reset: the panels get the new model
        params.get_by_role("slider").first.focus()
        page.keyboard.press("ArrowRight")
        labels.first.get_by_text(str(DEFAULTS["n_robots"] + 1), exact=True).wait_for(timeout=15_000)
        page.get_by_role("button", name="Reset").click()
        page.get_by_text("Step: 0", exact=True).wait_for(timeout=30_000)
        n = DEFAULTS["n_robots"] + 1
        page.locator(".rmfs-scenario").get_by_text(f"{n} robots (R0 ... R{n - 1})").wait_for(timeout=15_000)
        _set_render_interval(page, render_interval, 1)
        step.click()
        page.get_by_text("Step: 1", exact=True).wait_for(timeout=30_000)
        page.locator(".rmfs-decision").get_by_text(f"{n} free robots").wait_for(timeout=30_000)
        _assert_robots_by_row(page, n)

    pixels = np.asarray(Image.open(io.BytesIO(shot)).convert("L"), dtype=np.float64)
    assert pixels.std() > 10.0
    requests.assert_clean()


# ----------------------------------------------------------------------------- pure functions (no browser)


def _first_decision(model: RMFSModel) -> None:
    while not model.decisions:
        model.step()


def test_labels_use_the_names_of_the_bus() -> None:
    model = RMFSModel(seed=0)
    names = AgentNames(model)
    labels = dict(facility_labels(model))
    assert [n for n in labels if n.startswith("P")] == [f"P{i}" for i in range(len(model.stations))]
    assert [n for n in labels if n.startswith("C")] == [f"C{i}" for i in range(len(model.chargers))]
    by_cell = {a.c: names.agent(a.unique_id) for a in (*model.stations, *model.chargers)}
    assert {c: n for n, c in labels.items()} == by_cell
    renderer = make_grid_renderer(model)
    renderer.to_array()
    drawn = [text for text, _x, _y in renderer.drawn_labels]
    for robot in model.robots:
        assert names.agent(robot.unique_id) == f"R{robot.idx}" and f"R{robot.idx}" in drawn
    assert set(labels) <= set(drawn)


def test_labels_are_drawn_into_the_picture() -> None:
    model = RMFSModel(seed=0)
    plain = GridRenderer(model, legend=False, labels=False).to_array().astype(int)
    labelled = GridRenderer(model, legend=False, labels=True).to_array().astype(int)
    renderer = GridRenderer(model, legend=False, labels=True)
    for cell in (*model.layout.station_cells, *model.layout.charger_cells):
        row, col = renderer.cell_pixel(*model.layout.xy(cell))
        half = int(renderer.cell_px // 2)
        box = (slice(row - half, row + half), slice(col - half, col + half))
        assert np.abs(labelled[box] - plain[box]).max() > 100, "no name written on a station / charger"
        assert (labelled[box].min(axis=-1) > 200).any(), "the name is not written in white"
    for robot in model.robots:
        row, col = renderer.cell_pixel(*model.layout.xy(robot.c))
        box = (slice(row - 4, row + 5), slice(col - 4, col + 5))
        assert np.abs(labelled[box] - plain[box]).max() > 60, f"R{robot.idx} is not named"


def test_station_queues_count_robots_standing_there_not_bound() -> None:
    model = RMFSModel(seed=0)
    model.step()
    queues = station_queues(model)
    assert [q.name for q in queues] == [f"P{s.index}" for s in model.stations]
    # after the first decision robots are bound for stations, but none is there yet
    assert sum(q.bound for q in queues) > 0 and sum(q.queued for q in queues) == 0
    # put robots on a lane and a station cell (paint only: the model is not stepped afterwards)
    station = model.stations[2]
    lane = model.layout.queue_cells[station.c]
    model.robots[0].c, model.robots[1].c, model.robots[2].c = lane[0], lane[1], station.c
    q = station_queues(model)[2]
    assert (q.in_lane, q.at_station, q.queued) == (2, 1, 3)
    assert all(other.queued == 0 for i, other in enumerate(station_queues(model)) if i != 2)
    renderer = GridRenderer(model, legend=False)
    renderer.to_array()
    assert [t for t, _x, _y in renderer.drawn_labels if t.endswith("queued")] == ["3 queued"]
    html = stations_html(model)
    assert 'data-name="P2" data-queued="3"' in html and "lane 2, station 1" in html


def test_station_queues_against_the_lanes_while_running() -> None:
    model = RMFSModel(seed=0, policy="greedy")
    seen = 0
    for _ in range(400):
        model.step()
        cells = [r.c for r in model.robots]
        for q in station_queues(model):
            lane = model.layout.queue_cells[q.cell]
            assert q.in_lane == sum(c in lane for c in cells)
            assert q.at_station == cells.count(q.cell)
            seen += q.queued
    assert seen > 0, "no robot ever queued: the test saw nothing"


def test_legend_has_every_colour_of_the_picture() -> None:
    entries = legend_entries()
    colours = {e.colour for e in entries}
    assert set(CATEGORY_COLOURS.values()) <= colours
    assert set(KIND_COLOURS.values()) <= colours
    assert {EMPTY_SHELF_COLOUR, PARKING_COLOUR} <= colours
    text = " ".join(e.label for e in entries)
    for word in ("shelf", "picking station", "queue lane", "charger", "parking", "battery", "queued", "R3"):
        assert word in text, word
    assert {e.kind for e in entries} == {"cell", "robot", "ring", "text"}
    html = legend_html()
    assert html.count('class="rmfs-legend-entry"') == len(entries)


def test_parking_places_are_drawn_apart_from_aisles() -> None:
    model = RMFSModel(seed=0)
    rgb = background_rgb(model.layout)
    x, y = model.layout.xy(model.robots[0].c)  # robots start parked off the aisles
    assert np.allclose(rgb[y, x], to_rgb(PARKING_COLOUR))
    assert np.allclose(rgb[36, 5], to_rgb(KIND_COLOURS[FLOOR]))  # the aisle under the station row


def test_robot_details_and_hover_areas() -> None:
    model = RMFSModel(seed=0)
    idle = robot_details(model, 0)
    assert idle["robot"] == "R0" and idle["task"] == "none" and idle["battery"].endswith("%")
    for _ in range(5):
        model.step()
    robot = next(r for r in model.robots if r.task is not None)
    details = robot_details(model, robot.idx)
    assert details["task"].startswith(
        f"task {robot.task.id}: shelf S{robot.task.shelf} to P{robot.task.station}"
    )
    assert f"S{robot.task.shelf}" in details["plan"] and "cells left" in details["plan"]
    assert f"{robot.battery:.1f} %" == details["battery"]
    assert "<table" in robot_html(model, robot.idx)
    renderer = make_grid_renderer(model)
    pixels = renderer.update(model).to_array()
    page = grid_html(renderer, model, b"png", pixels.shape[:2])
    assert page.count("rmfs-hover-robot") == len(model.robots)
    assert page.count("rmfs-hover-station") == len(model.stations)
    assert page.count("rmfs-hover-charger") == len(model.chargers)
    assert f'title="R{robot.idx}&#10;' in page or f'title="R{robot.idx}\n' in page
    assert 'class="rmfs-grid"' in page


def _decision(policy: str, steps: int = 1):
    model = RMFSModel(seed=0, policy=policy)
    for _ in range(steps):
        model.step()
    _first_decision(model)
    return model.decisions[-1]


def test_greedy_decision_shows_its_score_only() -> None:
    record = _decision("greedy")
    assert policy_view(record) == "greedy"
    text = decision_html(record)
    assert "to shelf s" in text and "Q(accept)" not in text and "advantage" not in text
    rows = decision_rows(record, limit=50)
    assigned = [r for r in rows if r["status"] == "assigned"]
    ctx = record.context
    # the column greedy weighs is its score: seconds to the shelf
    for r in assigned:
        i = [int(x) for x in ctx.robot_rows].index(r["robot"])
        k = [int(t) for t in ctx.task_ids].index(r["task"])
        assert -r["score"] == pytest.approx(float(ctx.to_shelf_s[i, k]))
    assert "nearest free robot" in row_reason(record, assigned[0])
    assert "oldest first" in decision_summary(record)


@pytest.mark.parametrize(("policy", "header"), [("hungarian", "task time s"), ("queue_aware", "cost s")])
def test_cost_policies_show_their_cost(policy: str, header: str) -> None:
    record = _decision(policy)
    assert policy_view(record) == policy
    text = decision_html(record)
    assert f">{header}</th>" in text and "Q(accept)" not in text
    assert "least total" in row_reason(record, decision_rows(record, limit=1)[0])


def test_dqn_decision_explains_negative_advantage() -> None:
    pytest.importorskip("torch")
    record = _decision("improved_dqn")
    assert policy_view(record) == "q"
    text = decision_html(record)
    for header in ("Q(accept)", "Q(refuse)", "advantage"):
        assert f">{header}</th>" in text
    assert "to shelf s" not in text
    rows = [r for r in decision_rows(record, limit=50) if r["status"] == "assigned"]
    assert rows
    for r in rows:
        assert r["advantage"] == pytest.approx(r["q_accept"] - r["q_refuse"])
        reason = row_reason(record, r)
        if r["advantage"] < 0:
            assert "work-conserving" in reason and "refusing scores" in reason
        else:
            assert "accepting beats refusing" in reason
    if any(r["advantage"] < 0 for r in rows):
        assert "work-conserving" in decision_summary(record).lower()
    notes = " ".join(scalar_notes(record.decision.info))
    assert "greedy_prob = 1 (probability of taking the best-scored action" in notes
    assert "demonstrated = False (whether these actions were queue_aware's demonstrations" in notes


def test_refused_rows_say_who_got_the_task() -> None:
    record = _decision("hungarian")
    rows = decision_rows(record, limit=400)
    ctx = record.context
    winner = {int(ctx.task_ids[k]): int(ctx.robot_rows[i]) for i, k in record.assigned}
    refused = [r for r in rows if r["status"] == "refused" and r["task"] in winner and r["robot"] not in {}]
    assert refused
    r = refused[0]
    reason = row_reason(record, r)
    assert reason.startswith(f"R{r['robot']} got another task") or f"went to R{winner[r['task']]}" in reason
