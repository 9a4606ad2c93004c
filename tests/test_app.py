"""Browser test of the SolaraViz app (examples/app.py) in headless Chromium, offline.

The app is served by ``solara run`` with its CDN cut off. The test presses Step and Play, checks that the
step counter advances, and compares the grid image the browser shows with the grid the renderer draws for
the same model state (same seed, same number of steps) computed here. It also checks that a second
browser session gets its own model, that the decision and bus panels fill in and name the robots R0 ...
R9 (never by Mesa id), that there is no stray "Page 0" tab, that every parameter slider shows its value,
and that Reset with a changed slider gives the panels the new model.
"""

from __future__ import annotations

import base64
import io
import re
import time
from pathlib import Path

import numpy as np
from browser_util import launch_browser, solara_server, wait_for_solara_app, watch_requests
from PIL import Image

from rmfs_agents.viz import GridRenderer
from rmfs_agents.viz.app import DEFAULTS, VizModel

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
    """() => { window.__frames = 0; const img = document.querySelector('img.rmfs-grid');
    new MutationObserver(() => { window.__frames++; }).observe(img, """
    """{attributes: true, attributeFilter: ['src']}); }"""
)


def _steps(page) -> int:
    text = page.evaluate("() => document.body.innerText")
    found = re.search(r"Step: (\d+)", text)
    assert found, f"no step counter on the page; its text: {text[-3000:]!r}"
    return int(found.group(1))


def _grid_pixels(page) -> np.ndarray:
    data = base64.b64decode(page.evaluate(_FETCH_GRID))
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"), dtype=np.int16)


def _expected_grid(steps: int) -> np.ndarray:
    model = VizModel(**DEFAULTS)
    for _ in range(steps):
        model.step()
    return GridRenderer(model).to_array().astype(np.int16)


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


def test_app_steps_plays_and_draws(tmp_path: Path) -> None:
    with solara_server(APP, log_path=tmp_path / "server.log") as url, launch_browser() as browser:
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

        step = page.get_by_role("button", name="Step")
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

        # Play: the counter runs and the grid image is replaced frame by frame
        page.evaluate(_COUNT_FRAMES)
        page.get_by_role("button", name="▶").click()
        page.get_by_role("button", name="❚❚").wait_for(timeout=15_000)  # playing
        t0 = time.monotonic()
        s0 = _steps(page)
        deadline = t0 + 40.0
        while _steps(page) < 30:
            assert time.monotonic() < deadline, (
                f"Play did not advance the model (still at step {_steps(page)})"
            )
            time.sleep(0.2)
        frames = page.evaluate("() => window.__frames")
        page.get_by_role("button", name="❚❚").click()
        page.get_by_role("button", name="Step").and_(page.locator(":not([disabled])")).wait_for(
            timeout=15_000
        )
        time.sleep(0.5)
        played = _steps(page)
        assert played >= 30 > s0
        # the image is replaced during Play, not once at the end (frames/s is a benchmark: docs/benchmarks.md)
        assert frames >= 5, f"only {frames} grid frames in {played - s0} played steps"
        shot = page.screenshot(full_page=True)
        _wait_grid_matches(page, played)

        # a second session has its own model, still at step 0
        other = browser.new_page(viewport={"width": 1200, "height": 900})
        other.goto(url, wait_until="load", timeout=60_000)
        wait_for_solara_app(other)
        other.get_by_text("Step: 0").wait_for(timeout=30_000)
        _wait_grid_matches(other, 0)
        assert _steps(page) == played

        # a changed slider shows its new value and takes effect on Reset: the panels get the new model
        params.get_by_role("slider").first.focus()
        page.keyboard.press("ArrowRight")
        labels.first.get_by_text(str(DEFAULTS["n_robots"] + 1), exact=True).wait_for(timeout=15_000)
        page.get_by_role("button", name="Reset").click()
        page.get_by_text("Step: 0", exact=True).wait_for(timeout=30_000)
        n = DEFAULTS["n_robots"] + 1
        page.locator(".rmfs-scenario").get_by_text(f"{n} robots (R0 ... R{n - 1})").wait_for(timeout=15_000)
        step.click()
        page.locator(".rmfs-decision").get_by_text(f"{n} free robots").wait_for(timeout=30_000)
        _assert_robots_by_row(page, n)

    pixels = np.asarray(Image.open(io.BytesIO(shot)).convert("L"), dtype=np.float64)
    assert pixels.std() > 10.0
    requests.assert_clean()
