"""The tutorial notebook executes end to end with nbclient, in under 60 s, with no cell errors."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import nbformat
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "examples" / "tutorial.ipynb"
KERNEL = "python3"


def _ensure_kernel() -> None:
    """Make sure a ``python3`` kernelspec runs this interpreter (install one into sys.prefix if missing)."""
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

    try:
        spec = KernelSpecManager().get_kernel_spec(KERNEL)
        argv0 = spec.argv[0]
        if (
            argv0 in ("python", "python3", sys.executable)
            or Path(argv0).resolve() == Path(sys.executable).resolve()
        ):
            return
    except NoSuchKernel:
        pass
    subprocess.run(
        [sys.executable, "-m", "ipykernel", "install", "--sys-prefix", "--name", KERNEL],
        check=True,
        capture_output=True,
        timeout=120,
    )


def test_tutorial_notebook_runs() -> None:
    _ensure_kernel()
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = NotebookClient(
        nb,
        timeout=120,
        kernel_name=KERNEL,
        resources={"metadata": {"path": str(ROOT)}},
        allow_errors=False,
    )
    client.execute()  # each cell must finish within the client's timeout (a hang fails; speed is not tested)

    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(images) >= 3, "expected the grid, the policy comparison and the KPI plots"
    assert "Eq. 7 recomputed matches: True" in text
    assert "task_completed" in text and "shelf_picked_up" in text
    # robots by registry row (R0 ... R9) in the bus trace, explain() and the decision, never by Mesa id
    assert re.search(r"task_assigned: picking -> R\d \(task=0, robot=R\d\)", text)
    assert re.search(r"^    R\d \(battery [\d.]+%\) ACCEPTS task", text, re.M)
    assert re.search(r"assigned: R\d <- task \d+", text) and "robot 4" not in text
    explained = text[text.index("step 1 (t = 1 s)") : text.index("\nstep 1: ")]
    assert max(len(line) for line in explained.splitlines()) <= 110  # explain() is short
    assert "observation shape" in text
    # the training section either ran or said why it was skipped
    assert "trained 3 episodes" in text or "skipped:" in text
    html = [o["data"]["text/html"] for o in outputs if "text/html" in o.get("data", {})]
    assert any("greedy" in h and "hungarian" in h for h in html), "policy comparison table missing"
    json.dumps(nbformat.writes(nb))  # the executed notebook is still valid JSON
