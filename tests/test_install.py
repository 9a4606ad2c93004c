"""The install: torch is an extra, and everything but the learning policies works without it.

Without torch is tested in subprocesses where a meta-path finder refuses to import ``torch`` (as in a
``pip install -e .`` venv without the ``learn`` extra); the package metadata is read from
``pyproject.toml`` with :mod:`tomllib`.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tomllib
from importlib.metadata import requires
from pathlib import Path

import pytest
from packaging.requirements import Requirement

from policies.base import (
    _LEARNING_SUMMARIES,
    LEARNING_POLICIES,
    NO_TORCH_POLICY,
    ON_LEARNERS,
    policy_summary,
)
from rmfs_agents.cli import RUN_DEFAULT_POLICY

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
CPU_INDEX = "https://download.pytorch.org/whl/cpu"
# n_tasks first: rmfs compare sweeps it, and takes the rest (TINY[2:]).
TINY = ["--set", "n_tasks=8", "--set", "n_robots=3", "--set", "block_rows=2", "--set", "block_cols=3",
        "--set", "n_stations=2"]

BLOCK_TORCH = '''
import sys


class _NoTorch:
    """Behave as if torch were not installed."""

    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None


sys.meta_path.insert(0, _NoTorch())
'''


@pytest.fixture(scope="module")
def no_torch_env(tmp_path_factory) -> dict[str, str]:
    """Environment of a Python in which ``import torch`` fails (a ``sitecustomize`` on PYTHONPATH)."""
    folder = tmp_path_factory.mktemp("notorch")
    (folder / "sitecustomize.py").write_text(BLOCK_TORCH)
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(folder), str(ROOT)])}


def _names(reqs: list[str]) -> set[str]:
    return {Requirement(r).name.lower() for r in reqs}


def test_torch_is_an_extra_and_every_extra_holds_what_it_should() -> None:
    project = PYPROJECT["project"]
    assert "torch" not in _names(project["dependencies"])
    extras = {k: _names(v) for k, v in project["optional-dependencies"].items()}
    assert extras["learn"] == {"torch"}
    assert {"torch", "gymnasium", "pettingzoo", "stable-baselines3", "sb3-contrib"} <= extras["rl"]
    assert extras["distributed"] == {"ray"}
    ray = next(Requirement(r) for r in project["optional-dependencies"]["distributed"])
    assert ray.specifier.contains("2.9.0") and not ray.specifier.contains("3.0.0")  # ray 2.x
    assert "jupyterlab" in extras["notebook"]
    assert {"solara", "pillow"} <= extras["viz"]
    assert {"pytest", "ruff", "hypothesis"} <= extras["dev"]


def test_the_installed_metadata_needs_torch_only_for_extras() -> None:
    reqs = [Requirement(r) for r in requires("rmfs-agents") or []]
    torch = [r for r in reqs if r.name == "torch"]
    assert torch and all(r.marker is not None and "extra" in str(r.marker) for r in torch)


def test_setup_installs_the_pinned_cpu_torch_before_the_extras() -> None:
    text = (ROOT / "scripts" / "setup.sh").read_text()
    pin = text.index('"torch==2.13.0"')
    extras = re.search(r'-e "\.\[([a-z,]+)\]"', text)
    assert extras is not None and pin < extras.start()
    assert {"viz", "dev", "learn", "rl", "distributed"} <= set(extras.group(1).split(","))


def test_the_stand_in_descriptions_match_the_learning_policies() -> None:
    for name in LEARNING_POLICIES:
        assert policy_summary(name) == _LEARNING_SUMMARIES[name]


NO_TORCH_SCRIPT = """
import contextlib, io, json, sys

out_dir, tiny = sys.argv[1], json.loads(sys.argv[2])
try:
    import torch  # noqa: F401
    blocked = False
except ModuleNotFoundError:
    blocked = True
import rmfs_agents
from rmfs_agents import RMFSModel
from rmfs_agents.cli import main
from policies.base import LEARNING_POLICIES, ON_LEARNERS, make_policy, registered_policies

names = registered_policies()
built = [type(make_policy(n)).__name__ for n in names if n not in (*LEARNING_POLICIES, *ON_LEARNERS)]
small = dict(n_robots=3, n_tasks=8, block_rows=2, block_cols=3, n_stations=2)
summary = RMFSModel(policy="queue_aware", seed=1, **small).run()
out, err = io.StringIO(), io.StringIO()
with contextlib.redirect_stdout(out):
    policies_rc = main(["policies"])
compare = ["compare", "--policies", "greedy,queue_aware", "--tasks", "8", "--seeds", "1", "--out",
           out_dir + "/cmp", "--no-progress", *tiny[2:]]
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
    compare_rc = main(compare)
errs = {}
for label, argv in [
    ("idqn", ["run", "--policy", "improved_dqn", *tiny]),
    ("dqn", ["run", "--policy", "dqn", *tiny]),
    ("train", ["train", "--algo", "dqn", "--episodes", "1", "--out", out_dir + "/train"]),
]:
    buf = io.StringIO()
    with contextlib.redirect_stderr(buf):
        errs[label] = (main(argv), buf.getvalue())
print(json.dumps({
    "blocked": blocked, "names": names, "built": built, "complete": summary["complete"],
    "policies_rc": policies_rc, "policies": out.getvalue(), "compare_rc": compare_rc,
    "compare_err": err.getvalue(), "errs": errs, "torch": "torch" in sys.modules,
}))
"""


def test_everything_but_learning_works_without_torch(no_torch_env, tmp_path) -> None:
    res = subprocess.run(
        [sys.executable, "-c", NO_TORCH_SCRIPT, str(tmp_path), json.dumps(TINY)],
        capture_output=True, text=True, env=no_torch_env, timeout=300, cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    got = json.loads(res.stdout.strip().splitlines()[-1])
    assert got["blocked"] and not got["torch"]
    heuristics = {"greedy", "queue_aware", "hungarian", "market", "ssi"}
    assert set(LEARNING_POLICIES) | heuristics <= set(got["names"])
    assert len(got["built"]) == len(got["names"]) - len(LEARNING_POLICIES) - len(ON_LEARNERS)
    assert got["complete"] and got["policies_rc"] == 0 and got["compare_rc"] == 0, got["compare_err"]
    listed = {line.split()[0]: line for line in got["policies"].splitlines()}
    assert set(listed) == set(got["names"]) and "needs torch" in listed["improved_dqn"]
    assert (tmp_path / "cmp" / "runs.csv").exists()
    for label, (code, err) in got["errs"].items():
        assert code == 2, (label, err)
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
        assert "torch" in err and CPU_INDEX in err and "pip install" in err
    for label in ("idqn", "dqn"):
        assert NO_TORCH_POLICY in got["errs"][label][1]
    assert "'dqn'" in got["errs"]["dqn"][1] and "'improved_dqn'" in got["errs"]["idqn"][1]


def test_rmfs_run_default_without_torch_exits_2_with_the_install_command(no_torch_env, tmp_path) -> None:
    res = subprocess.run(
        [sys.executable, "-m", "rmfs_agents.cli", "run", *TINY],
        capture_output=True, text=True, env=no_torch_env, timeout=120, cwd=tmp_path,
    )
    assert res.returncode == 2 and res.stdout == ""
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert RUN_DEFAULT_POLICY in err and "default" in err
    assert f"pip install -e '.[learn]' --extra-index-url {CPU_INDEX}" in err
    assert f"--policy {NO_TORCH_POLICY}" in err


def test_a_run_without_a_learning_policy_does_not_import_torch():
    """torch costs seconds of start-up: only a learning policy looked up by name imports it."""
    code = (
        "import sys\n"
        "from rmfs_agents.model import RMFSModel\n"
        "from policies.base import registered_policies, policy_summary\n"
        "m = RMFSModel(policy='queue_aware', n_tasks=5)\n"
        "m.run()\n"
        "assert m.summary()['complete'], m.summary()\n"
        "assert {'dqn', 'improved_dqn'} <= set(registered_policies())\n"
        "print('before', 'torch' in sys.modules)\n"
        "policy_summary('improved_dqn')\n"
        "print('after', 'torch' in sys.modules)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300, check=True
    ).stdout
    assert "before False" in out and "after True" in out, out
