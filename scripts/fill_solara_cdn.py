"""Fill Solara's CDN cache from the npm registry, so that a Solara page loads with no internet.

Solara's page (``solara/server/templates/solara.html.j2``) and several of its components load their
JavaScript, CSS and fonts from ``<root>/_solara/cdn/<npm-name>@<version>/<file>``. The Solara server
answers such a URL from its proxy cache directory (``solara.server.settings.assets.proxy_cache_dir``,
by default ``<sys.prefix>/share/solara/cdn/``) and, on a miss, fetches it from a public CDN
(jsdelivr), which is unreachable on an offline machine. This script fills that cache ahead of time
with whole npm packages fetched by ``npm pack`` from the npm registry, laid out exactly as the CDN
(and so the cache) names them::

    <cache>/@widgetti/solara-vuetify-app@10.1.1/dist/solara-vuetify-app8.js
    <cache>/requirejs@2.3.6/require.js
    <cache>/vega@5/build/vega.min.js          (a range, as the URL spells it: npm resolves it)

The packages are not hard-coded: the script reads the CDN references from the installed Solara's
page template and component sources (so a Solara upgrade follows by itself), keeps the Vuetify app
that matches the installed ipyvue (Vue 2 or 3), and adds Font Awesome from Solara's settings.
References whose version Solara computes at run time (``echarts@${version}``, ``codemirror@...``,
``@widgetti/solara-milkdown@...``) cannot be read this way; pass them with ``--extra`` when an app
needs them.

It is idempotent: a marker file (``.rmfs-cdn-fill.json`` in the cache) records what was filled, and
a run whose packages are all there already returns at once. Exit status: 0 filled or already filled,
1 a fetch or unpack failed (or ``--check`` found the cache incomplete), 2 npm or Solara is missing.

Usage::

    .venv/bin/python scripts/fill_solara_cdn.py            # fill (no-op when already filled)
    .venv/bin/python scripts/fill_solara_cdn.py --check    # only report; exit 1 if incomplete
    .venv/bin/python scripts/fill_solara_cdn.py --force    # fetch everything again
    .venv/bin/python scripts/fill_solara_cdn.py --list     # print the packages and exit
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tarfile
import tempfile
from concurrent.futures import ThreadPoolExecutor
from importlib import metadata
from pathlib import Path

MARKER_NAME = ".rmfs-cdn-fill.json"
"""File in the cache directory that records a completed fill."""

MARKER_FORMAT = 1
"""Bumped when the layout this script writes changes, so that old fills are redone."""

# A CDN reference in Solara's sources: ``{{cdn}}/SPEC/...`` in the Jinja page template and
# ``${this.getCdn()}/SPEC/...`` in the Vue components. SPEC is ``[@scope/]name@version``; a version
# that Solara fills in at run time (``${version}``) does not match, on purpose.
_CDN_REF = re.compile(
    r"(?:\{\{\s*cdn\s*\}\}|getCdn\(\)\})/"
    r"(?P<spec>(?:@[a-z0-9][\w.-]*/)?[a-z0-9][\w.-]*@[0-9][\w.+-]*)/",
    re.IGNORECASE,
)
_SPEC = re.compile(
    r"^(?P<name>(?:@[a-z0-9][\w.-]*/)?[a-z0-9][\w.-]*)@(?P<version>[0-9][\w.+-]*)$", re.IGNORECASE
)
# Package folders of Solara's install that hold no page or component code.
_SKIP_DIRS = {"website", "test", "tests", "__pycache__"}
# The Vuetify app bundles: Solara's template names both and picks one by the ipyvue major version.
_VUE2_APP = "@widgetti/solara-vuetify-app"
_VUE3_APP = "@widgetti/solara-vuetify3-app"
# Must be found in the sources, or Solara's layout has changed and this script needs a look.
_REQUIRED_NAMES = ("requirejs",)


class FillError(Exception):
    """A fill step failed; the message says what to do about it."""

    def __init__(self, message: str, exit_code: int = 1) -> None:
        super().__init__(message)
        self.exit_code = exit_code


def split_spec(spec: str) -> tuple[str, str]:
    """Split an npm spec into its package name and version (or range).

    Args:
        spec: ``name@version`` or ``@scope/name@version``.

    Returns:
        The name and the version part.

    Raises:
        FillError: The spec is not of that form.
    """
    match = _SPEC.match(spec)
    if not match:
        raise FillError(f"not an npm spec of the form [@scope/]name@version: {spec!r}")
    return match["name"], match["version"]


def _solara_paths() -> tuple[Path, Path, str]:
    """Return Solara's package directory, its CDN cache directory and its Font Awesome path.

    Raises:
        FillError: Solara is not installed in this Python.
    """
    try:
        import solara
        import solara.server.settings as server_settings
    except ImportError as exc:
        raise FillError(
            f"solara is not importable from {sys.executable} ({exc}); install the viz extra first "
            "(scripts/setup.sh, or pip install -e '.[viz]')",
            exit_code=2,
        ) from exc
    assets = server_settings.assets
    return Path(solara.__file__).parent, Path(assets.proxy_cache_dir), str(assets.fontawesome_path)


def _uses_vue3() -> bool:
    """Tell whether Solara will serve the Vue 3 app (it decides by the ipyvue major version)."""
    try:
        return metadata.version("ipyvue").startswith("3")
    except metadata.PackageNotFoundError:
        return False


def discover_specs(solara_dir: Path, fontawesome_path: str = "", vue3: bool = False) -> list[str]:
    """Find the npm specs that Solara's page and components load through its CDN proxy.

    Args:
        solara_dir: The installed ``solara`` package directory.
        fontawesome_path: Solara's ``assets.fontawesome_path`` setting
            (``/font-awesome@4.5.0/css/font-awesome.min.css``); empty to leave Font Awesome out.
        vue3: Keep the Vue 3 Vuetify app instead of the Vue 2 one.

    Returns:
        The specs, sorted, exactly as the CDN URLs spell them.

    Raises:
        FillError: A reference that every Solara page needs was not found.
    """
    specs: set[str] = set()
    for path in solara_dir.rglob("*"):
        if path.suffix not in {".j2", ".html", ".vue", ".py", ".js"} or not path.is_file():
            continue
        if _SKIP_DIRS.intersection(path.relative_to(solara_dir).parts[:-1]):
            continue
        text = path.read_text(encoding="utf-8", errors="replace")
        specs.update(match["spec"] for match in _CDN_REF.finditer(text))
    unwanted = _VUE2_APP if vue3 else _VUE3_APP
    specs = {spec for spec in specs if split_spec(spec)[0] != unwanted}
    if fontawesome_path:
        first = fontawesome_path.strip("/").split("/")[0]
        if _SPEC.match(first):
            specs.add(first)
    names = {split_spec(spec)[0] for spec in specs}
    wanted_app = _VUE3_APP if vue3 else _VUE2_APP
    missing = [name for name in (*_REQUIRED_NAMES, wanted_app) if name not in names]
    if missing:
        raise FillError(
            f"found no CDN reference to {', '.join(missing)} in {solara_dir}; Solara's page layout "
            "has changed and scripts/fill_solara_cdn.py needs updating"
        )
    return sorted(specs)


def _read_marker(cache_dir: Path) -> dict:
    try:
        data = json.loads((cache_dir / MARKER_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) and data.get("format") == MARKER_FORMAT else {}


def missing_specs(cache_dir: Path, specs: list[str]) -> list[str]:
    """Return the specs that the cache does not hold from a completed fill.

    Args:
        cache_dir: Solara's CDN cache directory.
        specs: The specs wanted.

    Returns:
        The specs not recorded in the marker file or whose package folder is gone.
    """
    filled = _read_marker(cache_dir).get("packages", {})
    return [spec for spec in specs if spec not in filled or not (cache_dir / spec / "package.json").is_file()]


def _npm() -> str:
    npm = shutil.which("npm")
    if npm is None:
        raise FillError(
            "npm is not on PATH: Solara's JavaScript is fetched from the npm registry with `npm pack`. "
            "Install Node.js and npm (Debian: apt-get install -y npm) and run this script again.",
            exit_code=2,
        )
    return npm


def _pack_one(npm: str, spec: str, dest: Path) -> Path:
    """Run ``npm pack SPEC`` into the empty folder ``dest`` and return the tarball it wrote."""
    dest.mkdir(parents=True)
    cmd = [npm, "pack", "--json", "--loglevel=error", "--pack-destination", str(dest), spec]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=dest, check=False)
    except subprocess.TimeoutExpired as exc:
        raise FillError(
            f"`npm pack {spec}` took over {exc.timeout:.0f} s (is the npm registry reachable?)"
        ) from exc
    if proc.returncode != 0:
        detail = (proc.stderr.strip() or proc.stdout.strip())[-2000:]
        raise FillError(f"`npm pack {spec}` failed (exit {proc.returncode}):\n{detail}")
    tarballs = sorted(dest.glob("*.tgz"))
    if len(tarballs) != 1:
        raise FillError(
            f"`npm pack {spec}` left {len(tarballs)} tarballs instead of one; its output: "
            f"{proc.stdout[-1000:]}"
        )
    return tarballs[0]


def npm_pack(specs: list[str], dest: Path, jobs: int = 4) -> dict[str, Path]:
    """Download the tarballs of ``specs`` from the npm registry, a few ``npm pack`` calls at a time.

    Args:
        specs: The npm specs (a range is resolved by npm).
        dest: Directory under which each tarball gets a folder of its own.
        jobs: How many ``npm pack`` calls run at once.

    Returns:
        Each spec mapped to its tarball.

    Raises:
        FillError: npm is missing or failed for some spec (the first such failure is raised).
    """
    npm = _npm()
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = {
            spec: pool.submit(_pack_one, npm, spec, dest / str(index)) for index, spec in enumerate(specs)
        }
        return {spec: future.result() for spec, future in futures.items()}


def unpack(tarball: Path, target: Path) -> str:
    """Unpack an npm tarball's ``package/`` folder into ``target``, replacing what was there.

    The files land in a temporary sibling first and are then renamed into place, so a server
    reading the cache never sees a half-written package.

    Args:
        tarball: An ``npm pack`` tarball.
        target: The package folder in the cache (``<cache>/<spec>``).

    Returns:
        ``name@version`` from the package's ``package.json``.

    Raises:
        FillError: The tarball is unreadable or not an npm package.
    """
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".fill-", dir=target.parent))
    try:
        with tarfile.open(tarball, "r:gz") as tar:
            members = []
            for member in tar.getmembers():
                _, _, rest = member.name.partition("/")
                if not rest or not (member.isfile() or member.isdir()):
                    continue
                member.name = rest  # npm tarballs put everything under one top folder ("package")
                members.append(member)
            tar.extractall(staging, members=members, filter="data")
        meta = json.loads((staging / "package.json").read_text(encoding="utf-8"))
        staging.chmod(0o755)
        if target.exists():
            shutil.rmtree(target)
        os.replace(staging, target)
    except (OSError, tarfile.TarError, ValueError, KeyError) as exc:
        raise FillError(f"could not unpack {tarball.name} into {target}: {exc}") from exc
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
    return f"{meta['name']}@{meta['version']}"


def fill(cache_dir: Path, specs: list[str], force: bool = False) -> dict[str, str]:
    """Fetch and unpack every missing spec into the cache and record it in the marker file.

    Args:
        cache_dir: Solara's CDN cache directory.
        specs: The npm specs to have there.
        force: Fetch all of them again, even those already filled.

    Returns:
        The specs that were fetched, each mapped to the ``name@version`` it resolved to.

    Raises:
        FillError: A fetch or unpack failed.
    """
    todo = list(specs) if force else missing_specs(cache_dir, specs)
    if not todo:
        return {}
    cache_dir.mkdir(parents=True, exist_ok=True)
    marker = _read_marker(cache_dir) or {"format": MARKER_FORMAT, "packages": {}}
    fetched: dict[str, str] = {}
    with tempfile.TemporaryDirectory(prefix="rmfs-npm-pack-") as tmp:
        tarballs = npm_pack(todo, Path(tmp))
        for spec, tarball in tarballs.items():
            fetched[spec] = unpack(tarball, cache_dir / spec)
    marker["packages"].update(fetched)
    tmp_marker = cache_dir / f".{MARKER_NAME}.tmp"
    tmp_marker.write_text(json.dumps(marker, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp_marker, cache_dir / MARKER_NAME)
    return fetched


def main(argv: list[str] | None = None) -> int:
    """Run the command line; see the module docstring.

    Args:
        argv: The arguments (default: ``sys.argv[1:]``).

    Returns:
        The exit status.
    """
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cache-dir", type=Path, help="cache directory (default: the one Solara uses)")
    parser.add_argument(
        "--extra", action="append", default=[], metavar="SPEC", help="another npm spec to fill"
    )
    parser.add_argument("--force", action="store_true", help="fetch every package again")
    parser.add_argument(
        "--check", action="store_true", help="fetch nothing; exit 1 if the cache is incomplete"
    )
    parser.add_argument("--list", action="store_true", help="print the packages and exit")
    args = parser.parse_args(argv)
    try:
        solara_dir, default_cache, fontawesome_path = _solara_paths()
        cache_dir = (args.cache_dir or default_cache).resolve()
        specs = discover_specs(solara_dir, fontawesome_path, vue3=_uses_vue3())
        for extra in args.extra:
            split_spec(extra)
        specs = sorted({*specs, *args.extra})
        if args.list:
            print("\n".join(specs))
            return 0
        if args.check:
            missing = missing_specs(cache_dir, specs)
            if missing:
                print(f"fill_solara_cdn: {cache_dir} lacks {', '.join(missing)}", file=sys.stderr)
                return 1
            print(f"fill_solara_cdn: {cache_dir} holds all {len(specs)} packages")
            return 0
        fetched = fill(cache_dir, specs, force=args.force)
    except FillError as exc:
        print(f"fill_solara_cdn: error: {exc}", file=sys.stderr)
        return exc.exit_code
    if fetched:
        for spec, resolved in fetched.items():
            print(f"fill_solara_cdn: {spec} -> {resolved}")
        print(f"fill_solara_cdn: filled {len(fetched)} package(s) into {cache_dir}")
    else:
        print(f"fill_solara_cdn: already filled ({len(specs)} packages in {cache_dir})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
