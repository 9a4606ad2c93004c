"""Start-up time of the ``rmfs`` command line: ``--help`` of every command, wall seconds.

Each command runs ``--repeat`` times in a fresh interpreter (after one warm-up run that fills the bytecode
cache); the table gives the median and the fastest, beside a bare ``python -c pass``. ``--importtime``
also lists the slowest imports of one command (``python -X importtime``)::

    .venv/bin/python benchmarks/bench_startup.py                      # every command, 5 runs each
    .venv/bin/python benchmarks/bench_startup.py --commands run,train --importtime run --json out/startup.json

The figures are in ``docs/benchmarks.md`` ("CLI start-up"). A command's ``--help`` should never import
torch, mesa or matplotlib: it costs seconds (``rmfs train --help`` took 4.8 s before its imports were made
lazy).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

COMMANDS = (
    "",
    "run",
    "config",
    "policies",
    "layout",
    "train",
    "compare",
    "train-sweep",
    "protocol",
    "figures",
)
HEAVY = ("torch", "mesa", "matplotlib", "scipy", "solara", "ray")


def wall(argv: list[str]) -> float:
    """Seconds one run of ``argv`` takes (it must exit with status 0)."""
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=120)
    return time.perf_counter() - t0


def rmfs_argv(command: str) -> list[str]:
    """The ``rmfs`` call of ``command --help`` (``""``: ``rmfs --help``)."""
    return [sys.executable, "-m", "rmfs_agents.cli", *([command] if command else []), "--help"]


def imports(command: str, top: int = 8) -> dict:
    """The slowest imports of ``rmfs COMMAND --help`` and which heavy packages it loads."""
    res = subprocess.run(
        [sys.executable, "-X", "importtime", *rmfs_argv(command)[1:]],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    rows = []
    for line in res.stderr.splitlines():
        if not line.startswith("import time:") or "|" not in line or "cumulative" in line:
            continue
        _, cumulative, name = line.split("|")
        rows.append((int(cumulative), name.strip()))
    heavy = sorted({n.split(".")[0] for _, n in rows if n.split(".")[0] in HEAVY})
    slowest = [{"module": n, "cumulative_ms": round(us / 1000, 1)} for us, n in sorted(rows)[::-1][:top]]
    return {"heavy": heavy, "slowest": slowest}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--commands", default=",".join(c or "-" for c in COMMANDS), help="'-' is rmfs --help")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--importtime", default="run", help="the command whose imports are listed ('' none)")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    commands = ["" if c == "-" else c for c in args.commands.split(",") if c]
    python = [sys.executable, "-c", "pass"]
    wall(python)
    baseline = min(wall(python) for _ in range(args.repeat))
    result = {
        "machine": f"{platform.machine()}, {platform.processor() or '?'}, Python {platform.python_version()}",
        "date": time.strftime("%Y-%m-%d"),
        "python_s": round(baseline, 3),
        "commands": {},
    }
    print(f"python -c pass: {baseline:.2f} s (fastest of {args.repeat})")
    print(f"{'command':<28} {'median':>8} {'fastest':>8}")
    for command in commands:
        argv_ = rmfs_argv(command)
        wall(argv_)  # warm-up: bytecode cache, page cache
        times = [wall(argv_) for _ in range(args.repeat)]
        label = f"rmfs {command} --help".replace("  ", " ")
        result["commands"][label] = {
            "median_s": round(statistics.median(times), 3),
            "min_s": round(min(times), 3),
        }
        print(f"{label:<28} {statistics.median(times):>7.2f}s {min(times):>7.2f}s")
    if args.importtime is not None and args.importtime != "-":
        found = imports(args.importtime)
        result["imports"] = {args.importtime or "rmfs": found}
        print(f"rmfs {args.importtime} --help imports heavy packages: {found['heavy'] or 'none'}; slowest:")
        for row in found["slowest"]:
            print(f"  {row['cumulative_ms']:>8.1f} ms  {row['module']}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
