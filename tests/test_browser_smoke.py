"""Smoke test: a Solara page loads fully offline in headless Chromium, from the filled CDN cache.

A tiny app (a counter button, a Markdown block with math, a matplotlib figure) is written to a
temporary folder, served by ``solara run`` with its upstream CDN cut off, and opened in Debian
Chromium. The test fails, and never skips, when Chromium, Playwright or the cache is missing.
"""

from __future__ import annotations

import io
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from browser_util import launch_browser, solara_server, wait_for_solara_app, watch_requests
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]

APP = textwrap.dedent(
    '''
    """Temporary app for tests/test_browser_smoke.py."""
    import matplotlib

    matplotlib.use("Agg")

    import solara
    from matplotlib.figure import Figure

    clicks = solara.reactive(0)


    @solara.component
    def Page():
        solara.Button(f"Clicked {clicks.value} times", on_click=lambda: clicks.set(clicks.value + 1))
        solara.Markdown("Offline smoke test: $e^{i\\\\pi} + 1 = 0$")
        fig = Figure(figsize=(4, 3), dpi=80)
        ax = fig.subplots()
        ax.plot([0, 1, 2, 3], [0, 1, 4, 9], color="tab:red", linewidth=3)
        ax.set_title("smoke")
        solara.FigureMatplotlib(fig, format="png")
    '''
)


@pytest.fixture(scope="module")
def app_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("smoke_app") / "smoke_app.py"
    path.write_text(APP, encoding="utf-8")
    return path


def test_cdn_cache_is_filled() -> None:
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "fill_solara_cdn.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, (
        f"Solara's CDN cache is not filled; run scripts/fill_solara_cdn.py\n{proc.stdout}{proc.stderr}"
    )


def test_offline_page_loads_and_reacts(app_file: Path, tmp_path: Path) -> None:
    with solara_server(app_file, log_path=tmp_path / "server.log") as url, launch_browser() as browser:
        page = browser.new_page(viewport={"width": 1000, "height": 700})
        requests = watch_requests(page)
        page.goto(url, wait_until="load", timeout=60_000)
        wait_for_solara_app(page, requests=requests)

        button = page.get_by_role("button", name="Clicked 0 times")
        button.wait_for(timeout=30_000)
        button.click()
        page.get_by_role("button", name="Clicked 1 times").wait_for(timeout=30_000)
        button = page.get_by_role("button", name="Clicked 1 times")
        button.click()
        page.get_by_role("button", name="Clicked 2 times").wait_for(timeout=30_000)

        # the figure arrived as a decoded image, and KaTeX (from the cache) typeset the math
        page.wait_for_function(
            "() => [...document.images].some(img => img.complete && img.naturalWidth >= 200)",
            timeout=30_000,
        )
        page.locator(".katex").first.wait_for(timeout=30_000)
        page.wait_for_load_state("networkidle", timeout=30_000)
        shot = page.screenshot(full_page=True)

    pixels = np.asarray(Image.open(io.BytesIO(shot)).convert("L"), dtype=np.float64)
    assert pixels.std() > 10.0, f"the screenshot looks blank (pixel std {pixels.std():.2f})"
    assert len(np.unique(pixels)) > 32, "the screenshot has too few shades to hold a rendered page"

    requests.assert_clean()
    cdn = requests.cdn_requests()
    assert any("/_solara/cdn/@widgetti/solara-vuetify-app@" in item for item in cdn), cdn
    assert any("/_solara/cdn/requirejs@" in item for item in cdn), cdn
    assert any("/_solara/cdn/katex@" in item for item in cdn), cdn
