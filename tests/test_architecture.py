"""The import graph: no circle of files, and the tiers of ``docs/architecture.md`` hold in the code.

Every ``import`` and ``from ... import`` of the three packages counts, TYPE_CHECKING blocks and imports
inside functions included. The table in ``docs/architecture.md`` ("Import graph: one direction") is parsed
here, so the docs and the code cannot drift apart.
"""

from __future__ import annotations

import ast
import fnmatch
import re
from pathlib import Path

import networkx as nx
import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("rmfs_agents", "layers", "policies")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = path
    return out


def _package_of(module: str, path: Path) -> str:
    return module if path.name == "__init__.py" else module.rpartition(".")[0]


def _imports(path: Path, known: set[str], module: str = "") -> set[str]:
    """Project modules imported by ``path`` anywhere in the file.

    Absolute and relative imports count, and so does ``importlib.import_module`` / ``import_module``
    called with a literal module name (a module loaded by name is imported all the same).
    """
    found = set()
    package = _package_of(module, path) if module else ""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                anchor = ".".join(parts[: len(parts) - node.level + 1])
                base = f"{anchor}.{base}" if base else anchor
            names = [base] + [f"{base}.{a.name}" for a in node.names]
        elif (
            isinstance(node, ast.Call)
            and getattr(node.func, "attr", getattr(node.func, "id", None)) == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            names = [node.args[0].value]
        else:
            continue
        found |= {n for n in names if n in known}
    return found


MODULES = _modules()
GRAPH = nx.DiGraph()
GRAPH.add_nodes_from(MODULES)
for _mod, _path in MODULES.items():
    GRAPH.add_edges_from((_mod, dep) for dep in _imports(_path, set(MODULES), _mod) if dep != _mod)


def _tiers() -> list[tuple[str, list[str], list[str]]]:
    """The rows of the docs' tier table: (tier, module patterns, what it may import)."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    section = text.split("## Import graph: one direction", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 3 or cells[0] in ("tier", "---") or set(cells[0]) <= {"-"}:
            continue
        patterns = re.findall(r"`([^`]+)`", cells[1])
        allowed = [c.strip().strip("`") for c in cells[2].split(",") if c.strip() not in ("", "nothing else")]
        rows.append((cells[0], patterns, allowed))
    return rows


TIERS = _tiers()
TIER_NAMES = {name for name, _, _ in TIERS}


def _tier_of(module: str) -> str:
    exact = [name for name, pats, _ in TIERS if module in pats]
    if exact:
        assert len(exact) == 1, f"{module} is listed in tiers {exact}"
        return exact[0]
    globbed = [name for name, pats, _ in TIERS if any(fnmatch.fnmatchcase(module, p) for p in pats)]
    assert len(globbed) == 1, f"{module} matches tiers {globbed} of docs/architecture.md (need exactly one)"
    return globbed[0]


def test_the_table_was_read() -> None:
    expected = {"base", "warehouse", "view", "agents", "policies", "layers", "model"}
    expected |= {"experiments", "viz", "cli"}
    assert expected <= TIER_NAMES
    for name, _, allowed in TIERS:
        for a in allowed:
            assert a in TIER_NAMES or a in MODULES, f"tier {name}: {a!r} is neither a tier nor a module"


def test_no_circle_of_files() -> None:
    circles = [sorted(c) for c in nx.strongly_connected_components(GRAPH) if len(c) > 1]
    assert circles == []


def test_the_finder_sees_type_checking_and_function_imports(tmp_path: Path) -> None:
    src = tmp_path / "m.py"
    src.write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from rmfs_agents.model import RMFSModel\n"
        "def f():\n    import layers\n"
    )
    assert _imports(src, set(MODULES)) == {"rmfs_agents.model", "layers"}


def test_the_finder_sees_relative_imports_and_import_module_by_name(tmp_path: Path) -> None:
    pkg = tmp_path / "rmfs_agents" / "experiments"
    pkg.mkdir(parents=True)
    src = pkg / "m.py"
    src.write_text(
        "import importlib\nfrom . import compare\nfrom ..viz import app\nfrom .. import cli\n"
        "def f():\n    importlib.import_module('rmfs_agents.model')\n"
    )
    found = _imports(src, set(MODULES), "rmfs_agents.experiments.m")
    assert found == {
        "rmfs_agents.experiments.compare",
        "rmfs_agents.viz.app",
        "rmfs_agents.cli",
        "rmfs_agents.model",
        "rmfs_agents",
        "rmfs_agents.experiments",
        "rmfs_agents.viz",
    }


def test_nothing_imports_the_cli() -> None:
    assert sorted(GRAPH.predecessors("rmfs_agents.cli")) == []


def test_experiments_import_neither_the_app_nor_the_cli() -> None:
    for module in MODULES:
        if module.startswith("rmfs_agents.experiments"):
            reached = nx.descendants(GRAPH, module)
            bad = {d for d in reached if d.startswith(("rmfs_agents.viz", "rmfs_agents.cli"))}
            assert bad == set(), f"{module} reaches {sorted(bad)}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_every_module_imports_only_what_its_tier_may(module: str) -> None:
    tier = _tier_of(module)
    allowed = next(a for name, _, a in TIERS if name == tier)
    bad = []
    for dep in GRAPH.successors(module):
        dep_tier = _tier_of(dep)
        if dep_tier == tier or dep_tier in allowed or dep in allowed:
            continue
        bad.append(f"{dep} (tier {dep_tier})")
    assert bad == [], f"{module} (tier {tier}) may import {allowed or 'nothing else'}; it imports {bad}"


def test_the_named_rules_of_issue_nine() -> None:
    """Base modules import neither layers nor policies; agents never import policies; policies no model."""
    for module in MODULES:
        deps = set(GRAPH.successors(module))
        tier = _tier_of(module)
        if tier in ("base", "warehouse", "view", "agents"):
            assert not {d for d in deps if d.split(".")[0] in ("layers", "policies")}, module
        if tier == "policies":
            assert not {
                d for d in deps if d.startswith(("rmfs_agents.model", "rmfs_agents.agents", "layers"))
            }
    assert "rmfs_agents.model" not in nx.descendants(GRAPH, "rmfs_agents.agents.picking")


def test_no_package_top_holds_more_than_fifteen_modules() -> None:
    tops: dict[str, int] = {}
    for module, path in MODULES.items():
        if path.name != "__init__.py":
            tops[module.rpartition(".")[0]] = tops.get(module.rpartition(".")[0], 0) + 1
    assert {pkg: n for pkg, n in tops.items() if n > 15} == {}


def test_every_old_path_imports_the_new_module_with_a_warning() -> None:
    import importlib
    import sys

    from rmfs_agents._moved import MOVED

    for old, new in MOVED.items():
        assert new in MODULES, f"{old} points to {new}, which is not a module"
        assert old not in MODULES, f"{old} is a real module again"
        sys.modules.pop(old, None)
        with pytest.warns(DeprecationWarning, match=new.replace(".", r"\.")):
            shim = importlib.import_module(old)
        target = importlib.import_module(new)
        public = [n for n in getattr(target, "__all__", dir(target)) if not n.startswith("_")]
        assert public, new
        for name in public[:3]:
            assert getattr(shim, name) is getattr(target, name)
