"""Helpers for browser tests of Solara apps: a Solara server subprocess and headless Debian Chromium.

The pieces, each usable on its own::

    from browser_util import launch_browser, solara_server, wait_for_solara_app, watch_requests

    with solara_server("app.py") as url, launch_browser() as browser:
        page = browser.new_page()
        requests = watch_requests(page)
        page.goto(url)
        wait_for_solara_app(page, requests=requests)
        ...
        requests.assert_clean()

The server runs with Solara's CDN proxy on and its upstream CDN pointed at a closed local port, so
every asset must come from the cache that ``scripts/fill_solara_cdn.py`` fills: a missing file
shows as a failed (404) response instead of a silent download from the internet. Playwright cannot
download its own browsers here, so :func:`launch_browser` drives Debian's ``/usr/bin/chromium``
(``apt-get install chromium``; ``scripts/setup.sh`` does it). Anything missing raises
:class:`BrowserTestError`, so a test fails with the reason and never skips.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

if TYPE_CHECKING:
    from playwright.sync_api import Browser, Page

CHROMIUM_PATH = os.environ.get("RMFS_CHROMIUM", "/usr/bin/chromium")
"""The Chromium binary :func:`launch_browser` drives (``$RMFS_CHROMIUM`` overrides it)."""

CHROMIUM_ARGS: tuple[str, ...] = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
"""Flags for Debian Chromium as root, offline, with no GPU and no calls home."""

OFFLINE_CDN = "http://127.0.0.1:9/npm/"
"""Upstream CDN for a server started with ``offline=True``: a closed port, so a cache miss fails fast."""

LOCAL_HOSTS = frozenset({"127.0.0.1", "localhost", "::1", "[::1]"})
"""Hosts that a page under test may load from."""

_ROOT = Path(__file__).resolve().parents[1]


class BrowserTestError(RuntimeError):
    """A browser test cannot run or its page misbehaved; the message says why and what to do."""


def _solara_executable() -> str:
    """Return the ``solara`` command of the running Python's environment."""
    candidate = Path(sys.executable).with_name("solara")
    if candidate.is_file():
        return str(candidate)
    found = shutil.which("solara")
    if found is None:
        raise BrowserTestError(
            f"no `solara` command next to {sys.executable} or on PATH; install the viz extra "
            "(scripts/setup.sh, or pip install -e '.[viz,dev]')"
        )
    return found


def free_port(host: str = "127.0.0.1") -> int:
    """Return a TCP port on ``host`` that is free at the moment of asking.

    Args:
        host: The address to bind.

    Returns:
        The port number.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


def _tail(path: Path, limit: int = 4000) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return "(no server log)"
    return text[-limit:] or "(empty server log)"


def _stop(proc: subprocess.Popen[bytes], grace: float) -> None:
    """Stop the server's process group: SIGTERM, then SIGKILL after ``grace`` seconds."""
    if proc.poll() is not None:
        return
    for sig, wait in ((signal.SIGTERM, grace), (signal.SIGKILL, 10.0)):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        try:
            proc.wait(timeout=wait)
            return
        except subprocess.TimeoutExpired:
            continue


@contextlib.contextmanager
def solara_server(
    app: str | os.PathLike[str],
    *,
    port: int | None = None,
    host: str = "127.0.0.1",
    offline: bool = True,
    env: Mapping[str, str] | None = None,
    extra_args: Sequence[str] = (),
    startup_timeout: float = 90.0,
    log_path: str | os.PathLike[str] | None = None,
    cwd: str | os.PathLike[str] | None = None,
    solara_checked: bool = True,
) -> Iterator[str]:
    """Run ``solara run APP`` on a free localhost port and yield its URL; stop it on exit.

    Args:
        app: The app: a ``.py`` file (or anything ``solara run`` accepts, e.g. ``pkg.module:Page``).
        port: The port; a free one when None.
        host: The address to listen on.
        offline: Point Solara's upstream CDN at a closed local port (:data:`OFFLINE_CDN`), so every
            asset must come from the filled cache and nothing is fetched from the internet.
        env: Extra environment variables for the server (they win over the defaults set here:
            ``SOLARA_ASSETS_PROXY=True``, ``SOLARA_TELEMETRY_MIXPANEL_ENABLE=False``, a fresh
            temporary ``SOLARA_HOME``, and with ``offline`` ``SOLARA_ASSETS_CDN``).
        extra_args: More ``solara run`` options, e.g. ``("--production",)``.
        startup_timeout: Seconds to wait for the server to answer.
        log_path: File for the server's output; a temporary file when None.
        cwd: Working directory of the server; the repository root when None.
        solara_checked: Mark Solara's one-time "call home" check as done in the fresh ``SOLARA_HOME``;
            False leaves it to the app (a test that the app itself calls no outside site).

    Yields:
        The app's URL, e.g. ``http://127.0.0.1:41234/``.

    Raises:
        BrowserTestError: ``solara`` is missing, or the server exited or did not answer in time
            (the message holds the tail of its log).
    """
    port = free_port(host) if port is None else port
    url = f"http://{host}:{port}/"
    server_env = dict(os.environ)
    server_env.update(
        {
            "SOLARA_ASSETS_PROXY": "True",  # serve assets via /_solara/cdn (from the cache), even in VS Code
            "SOLARA_TELEMETRY_MIXPANEL_ENABLE": "False",
            "PYTHONUNBUFFERED": "1",
        }
    )
    if offline:
        server_env["SOLARA_ASSETS_CDN"] = OFFLINE_CDN
    cmd = [
        _solara_executable(),
        "run",
        os.fspath(app),
        "--host",
        host,
        "--port",
        str(port),
        "--no-open",
        "--no-check-version",
        *extra_args,
    ]
    with contextlib.ExitStack() as stack:
        scratch = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="solara-server-")))
        # A fresh Solara home whose "already checked" flag is set: otherwise the first page of a
        # new home embeds an iframe from solara.dev (a call home that fails offline).
        home = scratch / "solara-home"
        home.mkdir()
        if solara_checked:
            (home / ".solara_checked").touch()
        else:  # Solara skips its check under pytest; the app must avoid it without that help
            server_env.pop("PYTEST_CURRENT_TEST", None)
        server_env["SOLARA_HOME"] = str(home)
        server_env.update(env or {})
        log = scratch / "server.log" if log_path is None else Path(log_path)
        with open(log, "wb") as log_file:
            proc = subprocess.Popen(
                cmd,
                stdout=log_file,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                cwd=os.fspath(cwd) if cwd is not None else _ROOT,
                env=server_env,
                start_new_session=True,  # its own process group, so stopping it takes its children
            )
        try:
            _wait_until_answers(proc, url, startup_timeout, log)
            yield url
        finally:
            _stop(proc, grace=10.0)


def _wait_until_answers(proc: subprocess.Popen[bytes], url: str, timeout: float, log: Path) -> None:
    deadline = time.monotonic() + timeout
    last_error = "no answer yet"
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise BrowserTestError(
                f"solara server exited with status {proc.returncode} before answering at {url}; "
                f"its log:\n{_tail(log)}"
            )
        try:
            with urllib.request.urlopen(url, timeout=5) as response:
                if response.status == 200:
                    return
                last_error = f"status {response.status}"
        except (urllib.error.URLError, OSError) as exc:
            last_error = str(exc)
        time.sleep(0.25)
    raise BrowserTestError(
        f"solara server did not answer at {url} within {timeout:.0f} s ({last_error}); its log:\n{_tail(log)}"
    )


@contextlib.contextmanager
def launch_browser(
    *,
    executable_path: str | os.PathLike[str] | None = None,
    extra_args: Sequence[str] = (),
    **launch_kwargs: Any,
) -> Iterator[Browser]:
    """Start headless Debian Chromium under Playwright and yield the browser; close it on exit.

    Args:
        executable_path: The Chromium binary; :data:`CHROMIUM_PATH` when None.
        extra_args: More Chromium flags after :data:`CHROMIUM_ARGS`.
        **launch_kwargs: Passed on to ``playwright.chromium.launch`` (e.g. ``slow_mo``).

    Yields:
        A Playwright ``Browser``.

    Raises:
        BrowserTestError: The Playwright package or the Chromium binary is missing, or Chromium
            would not start.
    """
    path = Path(executable_path or CHROMIUM_PATH)
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise BrowserTestError(
            f"Chromium not found at {path}: install Debian's chromium (scripts/setup.sh does it; "
            "or apt-get install -y chromium), or point $RMFS_CHROMIUM at a Chromium binary. "
            "Playwright's own browser downloads are not available here."
        )
    try:
        from playwright.sync_api import Error as PlaywrightError
        from playwright.sync_api import sync_playwright
    except ImportError as exc:
        raise BrowserTestError(
            f"the playwright package is not importable ({exc}); install the dev extra (pip install -e "
            "'.[dev]')"
        ) from exc
    with sync_playwright() as playwright:
        try:
            browser = playwright.chromium.launch(
                executable_path=str(path),
                headless=True,
                args=[*CHROMIUM_ARGS, *extra_args],
                **launch_kwargs,
            )
        except PlaywrightError as exc:
            raise BrowserTestError(f"Chromium at {path} would not start under Playwright: {exc}") from exc
        try:
            yield browser
        finally:
            browser.close()


@dataclass
class RequestLog:
    """What a page asked for that went wrong, recorded by :func:`watch_requests`.

    Attributes:
        allowed_hosts: Hosts whose requests are expected; any other host is ``external``.
        failed: ``"METHOD URL: error"`` for each request that failed at the network level.
        bad_responses: ``"STATUS URL"`` for each response with status 400 or more.
        external: Each URL requested from a host outside ``allowed_hosts``.
        console_errors: Console messages of type ``error`` and uncaught page errors.
        requested: Every URL requested, in order.
    """

    allowed_hosts: frozenset[str] = LOCAL_HOSTS
    failed: list[str] = field(default_factory=list)
    bad_responses: list[str] = field(default_factory=list)
    external: list[str] = field(default_factory=list)
    console_errors: list[str] = field(default_factory=list)
    requested: list[str] = field(default_factory=list)

    def cdn_requests(self) -> list[str]:
        """Return the requested URLs that went through Solara's CDN proxy (``/_solara/cdn/``)."""
        return [url for url in self.requested if "/_solara/cdn/" in url]

    def problems(self, console: bool = False) -> list[str]:
        """Return every recorded problem as a line of text.

        Args:
            console: Count console errors too.

        Returns:
            The problems; empty when the page loaded cleanly.
        """
        lines = [f"request failed: {item}" for item in self.failed]
        lines += [f"bad response: {item}" for item in self.bad_responses]
        lines += [f"non-local request: {item}" for item in self.external]
        if console:
            lines += [f"console: {item}" for item in self.console_errors]
        return lines

    def assert_clean(self, console: bool = False) -> None:
        """Raise if any request failed, answered 400 or more, or left localhost.

        Args:
            console: Also raise on console errors.

        Raises:
            AssertionError: With every problem listed.
        """
        problems = self.problems(console=console)
        if problems:
            raise AssertionError(
                "the page made failing or non-local requests (is the Solara CDN cache filled? run "
                "scripts/fill_solara_cdn.py):\n  " + "\n  ".join(problems)
            )


def watch_requests(page: Page, allowed_hosts: frozenset[str] = LOCAL_HOSTS) -> RequestLog:
    """Record a page's failing, erroring and non-local requests, and its console errors.

    Attach it before ``page.goto``.

    Args:
        page: A Playwright page.
        allowed_hosts: Hosts whose requests are expected.

    Returns:
        The log, filled in as the page runs.
    """
    log = RequestLog(allowed_hosts=allowed_hosts)

    def on_request(request: Any) -> None:
        log.requested.append(request.url)
        parts = urlsplit(request.url)
        if parts.scheme in {"http", "https", "ws", "wss"} and parts.hostname not in allowed_hosts:
            log.external.append(request.url)

    def on_failed(request: Any) -> None:
        log.failed.append(f"{request.method} {request.url}: {request.failure}")

    def on_response(response: Any) -> None:
        if response.status >= 400:
            log.bad_responses.append(f"{response.status} {response.url}")

    def on_console(message: Any) -> None:
        if message.type == "error":
            log.console_errors.append(message.text)

    page.on("request", on_request)
    page.on("requestfailed", on_failed)
    page.on("response", on_response)
    page.on("console", on_console)
    page.on("pageerror", lambda error: log.console_errors.append(f"uncaught: {error}"))
    return log


def wait_for_solara_app(page: Page, timeout: float = 60.0, requests: RequestLog | None = None) -> None:
    """Wait until Solara has loaded its front end and mounted the app in ``page``.

    Args:
        page: A page that has navigated to a Solara app.
        timeout: Seconds to wait.
        requests: The page's :func:`watch_requests` log, whose problems a timeout then reports.

    Raises:
        BrowserTestError: The app did not mount in time (often: an asset missing from the cache).
    """
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    script = """() => {
        const app = document.querySelector('#app');
        return !!app && !document.querySelector('#loader-container')
            && !!document.querySelector('.jupyter-widgets, .v-application--wrap > *')
            && !app.innerText.includes('should go here');
    }"""
    try:
        page.wait_for_function(script, timeout=timeout * 1000)
    except PlaywrightTimeout as exc:
        text = page.evaluate("() => (document.body && document.body.innerText || '').slice(0, 500)")
        problems = requests.problems(console=True) if requests is not None else []
        detail = "".join(f"\n  {line}" for line in problems[:40])
        raise BrowserTestError(
            f"the Solara app at {page.url} did not mount within {timeout:.0f} s; page text: {text!r}"
            + (
                f"; the page's problems (is the CDN cache filled? scripts/fill_solara_cdn.py):{detail}"
                if detail
                else ""
            )
        ) from exc
