"""The teaching app in a browser: load times, steps/s while playing, outside requests, screenshots.

Run: ``.venv/bin/python benchmarks/bench_app.py [--play-s 6] [--figures] [--production]``. It serves
``examples/app.py`` with ``solara run`` (offline: the CDN cut off, a fresh Solara home *without* the
"already checked" flag, so the app itself must avoid Solara's call home), opens it in headless Debian
Chromium at 1280 x 720 and prints one JSON line:

* ``first_load_s``: from ``goto`` to the warehouse picture in the first tab (the server's first session:
  imports, the policy's checkpoint, the first model);
* ``second_load_s``: the same in a second tab (a new session of a warm server);
* ``steps_per_s``: model steps per wall second while playing with the default settings, measured over
  ``--play-s`` seconds after a second of warm-up (the step counter of the sidebar);
* ``grid_in_viewport``: the warehouse picture's box lies inside the 1280 x 720 viewport;
* ``outside_requests``: every request to a host other than localhost (should be empty).

``--figures`` writes the screenshots ``docs/figures/app_overview.png`` (the 1280 x 720 window after a few
seconds of play), ``app_warehouse.png`` (the warehouse card) and ``app_decision.png`` (the decision card).
Figures go to docs/teaching.md.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from browser_util import launch_browser, solara_server, wait_for_solara_app, watch_requests  # noqa: E402

APP = ROOT / "examples" / "app.py"
FIGURES = ROOT / "docs" / "figures"


def steps_shown(page) -> int:
    """The step counter of the sidebar (``Step: N``)."""
    found = re.search(r"Step: (\d+)", page.evaluate("() => document.body.innerText"))
    return int(found.group(1)) if found else -1


def load(page, url: str) -> float:
    """Open ``url`` and return the seconds until the warehouse picture is shown."""
    t0 = time.monotonic()
    page.goto(url, wait_until="load", timeout=120_000)
    wait_for_solara_app(page, timeout=120.0)
    page.wait_for_selector("img.rmfs-grid", timeout=120_000)
    return time.monotonic() - t0


def measure_play(page, seconds: float) -> float:
    """Press Play, wait a second, count steps over ``seconds``, pause; return steps per second."""
    page.get_by_role("button", name="▶").click()
    page.get_by_role("button", name="❚❚").wait_for(timeout=15_000)
    time.sleep(1.0)
    s0, t0 = steps_shown(page), time.monotonic()
    time.sleep(seconds)
    s1, t1 = steps_shown(page), time.monotonic()
    page.get_by_role("button", name="❚❚").click()
    page.get_by_role("button", name="▶").wait_for(timeout=15_000)
    return (s1 - s0) / (t1 - t0)


def in_viewport(page, selector: str) -> bool:
    """Whether the element's box lies inside the viewport (no scrolling needed to see all of it)."""
    box = page.locator(selector).bounding_box()
    size = page.viewport_size
    return bool(
        box
        and box["x"] >= 0
        and box["y"] >= 0
        and box["x"] + box["width"] <= size["width"] + 0.5
        and box["y"] + box["height"] <= size["height"] + 0.5
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--play-s", type=float, default=6.0, help="seconds of play to count steps over")
    parser.add_argument("--figures", action="store_true", help="write docs/figures/app_*.png")
    parser.add_argument("--production", action="store_true", help="serve with solara run --production")
    args = parser.parse_args(argv)
    extra = ("--production",) if args.production else ()
    out: dict[str, object] = {"production": args.production}
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "server.log"
        with (
            solara_server(APP, log_path=log, solara_checked=False, extra_args=extra) as url,
            launch_browser() as browser,
        ):
            page = browser.new_page(viewport={"width": 1280, "height": 720})
            requests = watch_requests(page)
            out["first_load_s"] = round(load(page, url), 2)
            out["grid_in_viewport"] = in_viewport(page, "img.rmfs-grid")
            other = browser.new_page(viewport={"width": 1280, "height": 720})
            other_requests = watch_requests(other)
            out["second_load_s"] = round(load(other, url), 2)
            other.close()
            out["steps_per_s"] = round(measure_play(page, args.play_s), 1)
            out["steps"] = steps_shown(page)
            if args.figures:
                FIGURES.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(FIGURES / "app_overview.png"))
                page.locator(".v-card", has=page.locator("img.rmfs-grid")).screenshot(
                    path=str(FIGURES / "app_warehouse.png")
                )
                page.locator(".v-card", has=page.locator(".rmfs-decision")).screenshot(
                    path=str(FIGURES / "app_decision.png")
                )
            out["outside_requests"] = requests.external + other_requests.external
            out["problems"] = requests.problems() + other_requests.problems()
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
