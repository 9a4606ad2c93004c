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


def _imports(path: Path, known: set[str]) -> set[str]:
    """Project modules imported by ``path`` anywhere in the file."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        found |= {n for n in names if n in known}
    return found


MODULES = _modules()
GRAPH = nx.DiGraph()
GRAPH.add_nodes_from(MODULES)
for _mod, _path in MODULES.items():
    GRAPH.add_edges_from((_mod, dep) for dep in _imports(_path, set(MODULES)) if dep != _mod)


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
        allowed = [c.strip().strip("`") for c in cells[2].split(",") if c.strip()]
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
    assert {"base", "agents", "policies", "layers", "model", "faces"} <= TIER_NAMES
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
        if tier in ("base", "agents"):
            assert not {d for d in deps if d.split(".")[0] in ("layers", "policies")}, module
        if tier == "policies":
            assert not {
                d for d in deps if d.startswith(("rmfs_agents.model", "rmfs_agents.agents", "layers"))
            }
    assert "rmfs_agents.model" not in nx.descendants(GRAPH, "rmfs_agents.agents.picking")
