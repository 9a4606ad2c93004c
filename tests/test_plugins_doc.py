"""docs/plugins.md runs as written: its module, commands, config file, batch_run call and entry points."""

from __future__ import annotations

import importlib
import os
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "plugins.md").read_text()
TINY = {"n_robots": 3, "n_tasks": 8, "block_rows": 2, "block_cols": 3, "n_stations": 2}


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", DOC, re.S)


@pytest.fixture(scope="module")
def plugin_root(tmp_path_factory) -> Path:
    """The doc's ``mypkg/allocation.py``, written where ``PYTHONPATH=.`` finds it."""
    root = tmp_path_factory.mktemp("plugin")
    (module,) = [b for b in _blocks("python") if b.startswith("# mypkg/allocation.py")]
    (root / "mypkg").mkdir()
    (root / "mypkg" / "__init__.py").write_text("")
    (root / "mypkg" / "allocation.py").write_text(module)
    sys.path.insert(0, str(root))
    yield root
    sys.path.remove(str(root))
    for name in [m for m in sys.modules if m == "mypkg" or m.startswith("mypkg.")]:
        del sys.modules[name]


def test_every_entry_point_names_a_class_the_module_defines(plugin_root: Path) -> None:
    from policies.base import make_policy

    (pyproject,) = [b for b in _blocks("toml") if "entry-points" in b]
    points = tomllib.loads(pyproject)["project"]["entry-points"]["rmfs_agents.policies"]
    assert points
    for name, value in points.items():
        module, _, attr = value.partition(":")
        cls = getattr(importlib.import_module(module), attr, None)
        assert isinstance(cls, type) and callable(getattr(cls, "decide", None)), f"{name} = {value!r}"
        assert make_policy(value) is not None
    assert make_policy("mypkg.allocation:FirstFitReverse").reverse is True


def test_the_documented_policy_runs_in_the_model_a_config_file_and_batch_run(plugin_root: Path) -> None:
    from rmfs_agents import RMFSModel

    (scenario,) = [b for b in _blocks("toml") if b.startswith("# scenario.toml")]
    cfg = plugin_root / "scenario.toml"
    cfg.write_text(scenario)
    model = RMFSModel(cfg, seed=1, **TINY)
    assert model.policy.reverse is True  # policy_kwargs = { reverse = true }
    assert model.run()["complete"]
    (batch,) = [b for b in _blocks("python") if "batch_run(" in b]
    namespace: dict = {}
    exec(batch.replace("range(5)", "range(1)").replace('"seed"', f"**{TINY!r}, " + '"seed"'), namespace)
    rows = namespace["rows"]
    assert {r["policy"] for r in rows} == {"greedy", "mypkg.allocation:FirstFit"}
    assert all(r["complete"] for r in rows)


def test_the_documented_commands_run(plugin_root: Path) -> None:
    commands = [
        line
        for block in _blocks("bash")
        for line in block.splitlines()
        if line.startswith("PYTHONPATH=. .venv/bin/rmfs ")
    ]
    assert len(commands) == 2
    sets = [x for k, v in TINY.items() if k != "n_tasks" for x in ("--set", f"{k}={v}")]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([".", str(ROOT)])}
    for line in commands:
        argv = shlex.split(line.split("#")[0])[1:]  # without PYTHONPATH=.
        assert argv[0] == ".venv/bin/rmfs"
        argv = [sys.executable, "-m", "rmfs_agents.cli", *argv[1:], *sets]
        if "compare" in argv:
            argv = [a if a != "runs/cmp" else str(plugin_root / "cmp") for a in argv] + ["--no-progress"]
            argv[argv.index("--tasks") + 1] = "8"
            argv[argv.index("--seeds") + 1] = "0-1"
        else:
            argv += ["--set", "n_tasks=8"]
        res = subprocess.run(argv, cwd=plugin_root, env=env, capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, (line, res.stderr)
        assert "deprecated" not in res.stderr
