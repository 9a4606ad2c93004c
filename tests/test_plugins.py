"""Plugin policies: ``package.module:ClassName`` and the ``rmfs_agents.policies`` entry-point group.

The plugins are written into temporary folders: a module on ``sys.path`` for the ``module:Class`` form, and
a fake installed package (``myplugin-0.1.dist-info`` with an ``entry_points.txt``) that
:mod:`importlib.metadata` finds there, so no ``pip install`` is needed.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import policies.base as base
from policies.base import ENTRY_POINT_GROUP, make_policy, registered_policies
from rmfs_agents.cli import main
from rmfs_agents.model import RMFSModel

ROOT = Path(__file__).resolve().parents[1]
TINY = {"n_robots": 3, "n_tasks": 10, "block_rows": 2, "block_cols": 3, "n_stations": 2}
TINY_SET = [a for k, v in TINY.items() if k != "n_tasks" for a in ("--set", f"{k}={v}")]

PLUGIN = '''
"""Policies of a test plugin."""

from policies.base import BasePolicy
from rmfs_agents.decision import Decision

CALLS = []


class FirstFit(BasePolicy):
    """Each free robot takes the first feasible open task (a test plugin)."""

    def __init__(self, reverse: bool = False) -> None:
        self.reverse = reverse

    def decide(self, ctx):
        CALLS.append(ctx.n_robots)
        taken, accepts = set(), []
        robots = range(ctx.n_robots - 1, -1, -1) if self.reverse else range(ctx.n_robots)
        for i in robots:
            for k in range(ctx.n_tasks):
                if ctx.feasible[i, k] and k not in taken:
                    accepts.append((i, k))
                    taken.add(k)
                    break
        return Decision(accepts)


class Named(FirstFit):
    """A plugin that names itself."""

    name = "named_by_itself"


class NotAPolicy:
    """No decide method."""


not_a_class = 42
'''


def _write(folder: Path, module: str, text: str) -> None:
    (folder / f"{module}.py").write_text(textwrap.dedent(text))


@pytest.fixture(autouse=True)
def clean_registry():
    """Whatever a test loads (entry points, module:Class) is forgotten after it."""
    base._load_builtin()
    registry, specs = dict(base._REGISTRY), dict(base._SPECS)
    yield
    base._REGISTRY.clear()
    base._REGISTRY.update(registry)
    base._SPECS.clear()
    base._SPECS.update(specs)


@pytest.fixture(scope="module")
def plugin_dir(tmp_path_factory) -> Path:
    """A folder on sys.path with the module ``rmfs_test_plugin`` (and one that fails on import)."""
    folder = tmp_path_factory.mktemp("plugin")
    _write(folder, "rmfs_test_plugin", PLUGIN)
    _write(folder, "rmfs_test_plugin_raises", 'raise RuntimeError("this plugin is broken on purpose")\n')
    sys.path.insert(0, str(folder))
    yield folder
    sys.path.remove(str(folder))
    for name in ("rmfs_test_plugin", "rmfs_test_plugin_raises"):
        sys.modules.pop(name, None)


SPEC = "rmfs_test_plugin:FirstFit"


def test_module_class_builds_the_class_and_is_not_registered(plugin_dir) -> None:
    import rmfs_test_plugin

    policy = make_policy(SPEC, reverse=True)
    assert type(policy) is rmfs_test_plugin.FirstFit and policy.reverse is True
    assert policy.name == SPEC  # the class names nothing: it is called what it was chosen by
    assert make_policy("rmfs_test_plugin:Named").name == "named_by_itself"
    assert SPEC not in registered_policies()
    assert rmfs_test_plugin.FirstFit.name == "base"  # the plugin's class is left as it was


@pytest.mark.parametrize(
    ("spec", "kwargs", "words"),
    [
        ("rmfs_no_such_pkg.sub:Policy", {}, ["rmfs_no_such_pkg.sub", "no module"]),
        ("rmfs_test_plugin:Missing", {}, ["rmfs_test_plugin:Missing", "no attribute 'Missing'"]),
        ("rmfs_test_plugin:NotAPolicy", {}, ["rmfs_test_plugin:NotAPolicy", "not a policy", "decide"]),
        ("rmfs_test_plugin:not_a_class", {}, ["not a policy", "42"]),
        (SPEC, {"speed": 3}, ["speed", "3", SPEC, "reverse"]),
        ("rmfs_test_plugin:", {}, ["unknown policy", "package.module:ClassName"]),
    ],
)
def test_bad_module_class_is_a_clear_error(plugin_dir, spec, kwargs, words) -> None:
    with pytest.raises(ValueError) as err:
        make_policy(spec, **kwargs)
    for word in words:
        assert word in str(err.value)


def test_a_plugin_raising_on_import_is_a_policy_error(plugin_dir) -> None:
    with pytest.raises(base.PolicyError) as err:
        make_policy("rmfs_test_plugin_raises:X")
    for word in ("rmfs_test_plugin_raises", "import", "RuntimeError", "on purpose", "policy's code"):
        assert word in str(err.value)
    assert not isinstance(err.value, ValueError)  # not the user's bad input
    assert isinstance(err.value.__cause__, RuntimeError) and err.value.call == "import"


def test_module_class_in_the_model_a_config_file_and_batch_run(plugin_dir, tmp_path) -> None:
    import rmfs_test_plugin
    from mesa.batchrunner import batch_run

    rmfs_test_plugin.CALLS.clear()
    cfg_file = tmp_path / "scenario.toml"
    cfg_file.write_text(f'policy = "{SPEC}"\nseed = 2\n')
    by_file = RMFSModel(cfg_file, **TINY).run()
    assert by_file["complete"] and by_file["policy"] == SPEC and rmfs_test_plugin.CALLS
    by_object = RMFSModel(policy=rmfs_test_plugin.FirstFit(), seed=2, **TINY).run()
    assert by_object["makespan_s"] == by_file["makespan_s"]  # the plugin really decided, deterministically

    rows = batch_run(
        RMFSModel,
        parameters={"policy": ["greedy", SPEC], "seed": [2], **TINY},
        iterations=1,
        max_steps=20_000,
        number_processes=1,
        display_progress=False,
    )
    ours = [r for r in rows if r["policy"] == SPEC]
    assert len(rows) == 2 and len(ours) == 1 and ours[0]["makespan_s"] == by_file["makespan_s"]


def test_module_class_on_the_cli_run_and_compare(plugin_dir, tmp_path, capsys) -> None:
    out = tmp_path / "s.json"
    args = ["run", "--policy", SPEC, "--seed", "2", "--quiet", "--json", str(out), *TINY_SET]
    assert main([*args, "--set", "n_tasks=10"]) == 0
    assert json.loads(out.read_text())["policy"] == SPEC

    cmp = tmp_path / "cmp"
    code = main(
        ["compare", "--policies", f"greedy,{SPEC}", "--tasks", "8", "--seeds", "1", "--out", str(cmp),
         "--no-progress", *TINY_SET]
    )
    assert code == 0
    with (cmp / "runs.csv").open() as f:
        names = [row["policy"] for row in csv.DictReader(f)]
    assert names == ["greedy", SPEC]  # the CSV names it as it was given: readable and the same every run
    capsys.readouterr()

    assert main(["run", "--policy", "rmfs_test_plugin:NotAPolicy", *TINY_SET]) == 2
    err = capsys.readouterr().err
    assert "rmfs_test_plugin:NotAPolicy" in err and "not a policy" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert main(["compare", "--policies", "greedy,rmfs_no_such_pkg:P", "--out", str(tmp_path / "c2")]) == 2
    err = capsys.readouterr().err
    assert "rmfs_no_such_pkg" in err and not (tmp_path / "c2" / "runs.csv").exists()


# ------------------------------------------------------------------------------------- entry points
EP_MODULE = '''
"""The module of a fake installed plugin."""

from rmfs_test_plugin import FirstFit


class EntryFirstFit(FirstFit):
    """First fit, installed as a plugin (entry point)."""
'''


@pytest.fixture()
def installed_plugin(plugin_dir, tmp_path) -> Path:
    """A folder that looks like site-packages with the package myplugin 0.1 and its entry points."""
    site = tmp_path / "site"
    info = site / "myplugin-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: myplugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        f"[{ENTRY_POINT_GROUP}]\n"
        "first_fit = rmfs_ep_plugin:EntryFirstFit\n"
        "broken_one = rmfs_ep_missing_module:Thing\n"
        "greedy = rmfs_ep_plugin:EntryFirstFit\n"  # a built-in name: the built-in wins
    )
    _write(site, "rmfs_ep_plugin", EP_MODULE)
    sys.path.insert(0, str(site))
    yield site
    sys.path.remove(str(site))
    sys.modules.pop("rmfs_ep_plugin", None)


def test_entry_point_plugin_in_process(installed_plugin) -> None:
    names = registered_policies()
    assert {"first_fit", "broken_one", "greedy", "queue_aware", "improved_dqn"} <= set(names)
    assert names == sorted(names) and names.count("greedy") == 1
    import rmfs_ep_plugin

    policy = make_policy("first_fit")
    assert isinstance(policy, rmfs_ep_plugin.EntryFirstFit) and policy.name == "first_fit"
    assert rmfs_ep_plugin.EntryFirstFit.name == "base"  # the plugin's class is not renamed
    assert not isinstance(make_policy("greedy"), rmfs_ep_plugin.EntryFirstFit)  # the built-in wins
    summary = RMFSModel(policy="first_fit", seed=1, **TINY).run()
    assert summary["complete"] and summary["policy"] == "first_fit"
    with pytest.raises(base.PolicyError) as err:
        make_policy("broken_one")
    for word in ("broken_one = rmfs_ep_missing_module:Thing", ENTRY_POINT_GROUP, "myplugin 0.1", "No module"):
        assert word in str(err.value)
    make_policy("queue_aware")  # a broken plugin breaks nothing else


def test_entry_point_plugin_is_listed_by_rmfs_policies(installed_plugin, plugin_dir) -> None:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(installed_plugin), str(plugin_dir), str(ROOT)])}
    res = subprocess.run(
        [sys.executable, "-m", "rmfs_agents.cli", "policies"],
        capture_output=True, text=True, env=env, timeout=120, cwd=installed_plugin,
    )
    assert res.returncode == 0, res.stderr
    lines = {line.split()[0]: line.split(None, 1)[1] for line in res.stdout.splitlines()}
    assert lines["first_fit"] == "First fit, installed as a plugin (entry point)."
    assert lines["greedy"].startswith("FIFO tasks")
    assert "UNUSABLE" in lines["broken_one"] and "rmfs_ep_missing_module:Thing" in lines["broken_one"]
    assert {"queue_aware", "hungarian", "market", "improved_dqn", "dqn"} <= set(lines)
    assert "broken_one" in res.stderr and "Traceback" not in res.stderr


@pytest.mark.parametrize(
    ("source", "words"),
    [
        ("import sys\nsys.exit(0)\n", ["import", "SystemExit(0)", "sys.exit()"]),
        ("raise KeyboardInterrupt\n", ["import", "KeyboardInterrupt"]),
        (
            "from policies.base import BasePolicy\n\n\nclass P(BasePolicy):\n"
            "    def decide(self, ctx):\n        raise ValueError('not my input')\n",
            ["decide()", "ValueError", "not my input"],
        ),
    ],
    ids=["sys-exit-on-import", "keyboard-interrupt-on-import", "value-error-in-decide"],
)
def test_a_failing_plugin_exits_4_with_one_line_then_its_traceback(tmp_path, source, words) -> None:
    """In a real process: not 0 (a plugin's sys.exit), not 2 (not the user's input), not a bare traceback."""
    (tmp_path / "rmfs_failing_plugin.py").write_text(source)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    res = subprocess.run(
        [sys.executable, "-m", "rmfs_agents.cli", "run", "--quiet", "--policy", "rmfs_failing_plugin:P",
         *TINY_SET],
        capture_output=True, text=True, env=env, timeout=120, cwd=tmp_path,
    )
    assert res.returncode == 4, res.stderr
    first, _, rest = res.stderr.partition("\n")
    assert "rmfs_failing_plugin:P" in first and "Traceback" not in first
    for word in words:
        assert word in first, (word, first)
    assert "Traceback" in rest and "rmfs_failing_plugin.py" in rest  # the plugin's own frames
