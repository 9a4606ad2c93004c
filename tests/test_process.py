"""The collector freeze after start-up: only where a process asks for it, once, at its first model."""

from __future__ import annotations

import subprocess
import sys

_COUNT = "import gc; print(gc.get_freeze_count())"


def _python(code: str) -> list[str]:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return out.stdout.split()


def test_a_library_user_s_collector_is_left_alone() -> None:
    code = (
        "import gc\n"
        "from rmfs_agents.model import RMFSModel\n"
        "RMFSModel(policy='greedy', seed=0, n_tasks=5).run()\n"
        "print(gc.get_freeze_count())\n"
    )
    assert _python(code) == ["0"]


def test_asked_for_it_freezes_once_when_the_first_model_is_built() -> None:
    code = (
        "import gc\n"
        "from rmfs_agents.process import freeze_after_startup, startup_done\n"
        "from rmfs_agents.model import RMFSModel\n"
        "freeze_after_startup()\n"
        "print(gc.get_freeze_count())\n"
        "m = RMFSModel(policy='greedy', seed=0, n_tasks=5)\n"
        "first = gc.get_freeze_count()\n"
        "print(first > 0, any(o is m for o in gc.get_objects()))\n"
        "m.run()\n"
        "RMFSModel(policy='greedy', seed=1, n_tasks=5).run()\n"
        "print(gc.get_freeze_count() == first, startup_done())\n"
    )
    # frozen before the first model exists (the model itself stays collectable), never again
    assert _python(code) == ["0", "True", "True", "True", "False"]


def test_the_console_script_asks_for_it_and_main_from_python_does_not() -> None:
    run = "['run', '--policy', 'greedy', '--set', 'n_tasks=5', '--seed', '0']"
    code = (
        "import contextlib, io, gc\n"
        "from rmfs_agents import cli\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        f"    assert cli.main({run}) == 0\n"
        "print(gc.get_freeze_count())\n"
        "import sys\n"
        f"sys.argv = ['rmfs'] + {run}\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    assert cli.console_main() == 0\n"
        "print(gc.get_freeze_count() > 0)\n"
    )
    assert _python(code) == ["0", "True"]
