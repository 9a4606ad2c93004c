"""``rmfs viz``: the launcher of the Solara teaching app (:mod:`rmfs_agents.viz.app`).

:func:`viz_main` starts ``solara run`` on the app file inside the installed package. This module imports
no Solara until :func:`viz_main` really serves the app.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

__all__ = ["app_path", "skip_solara_call_home", "viz_main"]


def app_path() -> Path:
    """Return the path of the Solara app file (:mod:`rmfs_agents.viz.app`, inside the installed package)."""
    return Path(__file__).resolve().with_name("app.py")


def skip_solara_call_home() -> None:
    """Mark Solara's one-time "call home" check as done, so that no page embeds an iframe from solara.dev.

    Solara (in development mode) adds two hidden iframes from solara.dev to the first page it serves from a
    fresh Solara home (``~/.solara``, or ``$SOLARA_HOME``), then writes the flag file
    ``.solara_checked`` there; writing that flag first means the app calls no outside site. ``rmfs viz``
    does it before it serves (:mod:`rmfs_agents.viz.launcher`), and so does importing this module (for
    ``solara run examples/app.py``). A Solara home that cannot be written is left alone.
    """
    try:
        from solara.checks import solara_checked_path

        solara_checked_path.parent.mkdir(parents=True, exist_ok=True)
        solara_checked_path.touch(exist_ok=True)
    except (ImportError, OSError):
        pass


def _solara_command() -> list[str]:
    candidate = Path(sys.executable).with_name("solara")
    if candidate.is_file():
        return [str(candidate)]
    found = shutil.which("solara")
    if found:
        return [found]
    return [sys.executable, "-m", "solara"]


def viz_main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``rmfs viz``: serve the interactive app with ``solara run``.

    Args:
        argv: Command-line arguments (without the program name): ``--host``, ``--port``, ``--open``,
            ``--dry-run`` (print the command instead of running it), ``--dev`` (Solara's development mode;
            by default the app is served with ``--production``: a second tab loads in about 2.5 s instead
            of 4, ``benchmarks/bench_app.py``); anything after ``--`` goes to
            ``solara run`` unchanged (e.g. ``-- --production``).

    Returns:
        The exit status of ``solara run`` (0 for ``--dry-run``; 2 when Solara is not installed).
    """
    parser = argparse.ArgumentParser(
        prog="rmfs viz", description="Serve the interactive RMFS visualisation (Mesa SolaraViz) in a browser."
    )
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8765, help="port (default 8765)")
    parser.add_argument("--open", action="store_true", help="open a browser tab")
    parser.add_argument("--dry-run", action="store_true", help="print the solara command and exit")
    parser.add_argument(
        "--dev",
        action="store_true",
        help="serve in Solara's development mode (hot reload; slower pages) instead of --production",
    )
    parser.add_argument("solara_args", nargs=argparse.REMAINDER, help="after --: more `solara run` options")
    args = parser.parse_args(list(argv) if argv is not None else None)
    extra = [a for a in args.solara_args if a != "--"]
    cmd = [
        *_solara_command(),
        "run",
        str(app_path()),
        "--host",
        args.host,
        "--port",
        str(args.port),
        "--no-check-version",
        *([] if args.open else ["--no-open"]),
        *([] if args.dev or "--production" in extra else ["--production"]),
        *extra,
    ]
    if args.dry_run:
        print(" ".join(cmd))
        return 0
    try:
        import solara  # noqa: F401
    except ImportError:
        print("rmfs viz needs the viz extra: pip install 'rmfs-agents[viz]'", file=sys.stderr)
        return 2
    skip_solara_call_home()  # no hidden iframes from solara.dev on the first page (rmfs_agents.viz.app)
    env = dict(os.environ)
    env.setdefault("SOLARA_ASSETS_PROXY", "True")  # serve JS from the local CDN cache (offline)
    env.setdefault("SOLARA_TELEMETRY_MIXPANEL_ENABLE", "False")
    print(f"serving the RMFS app at http://{args.host}:{args.port}/ (Ctrl-C stops)", file=sys.stderr)
    sys.stderr.flush()
    if hasattr(os, "execvpe"):  # become the server: stopping or killing `rmfs viz` stops it, nothing is left
        os.execvpe(cmd[0], cmd, env)
    try:  # pragma: no cover - platforms without exec
        return subprocess.call(cmd, env=env)
    except KeyboardInterrupt:  # pragma: no cover
        return 130
