"""The tutorial notebook executes end to end with nbclient, with no cell errors, and its figures hold data.

Set-up (``scripts/setup.sh``) installs the ``notebook`` extra, so the README's commands run it:
``.venv/bin/jupyter lab examples/tutorial.ipynb`` and ``.venv/bin/jupyter nbconvert --to notebook --execute``.
"""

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
#: Checks run in the kernel right after the cell that draws a figure (found by a piece of its source): the
#: figure has data, and its tick labels do not overlap.
FIGURE_CHECKS = {
    "mean over seeds": """
import math as _math

from matplotlib.backends.backend_agg import FigureCanvasAgg as _Agg

_r = _Agg(fig).get_renderer()  # the inline backend closed the figure after showing it: draw it again
fig.draw(_r)
for _ax in fig.axes:
    _labels = [t for t in _ax.get_xticklabels() if t.get_text()]
    assert [t.get_text() for t in _labels] == sorted(policies), [t.get_text() for t in _labels]
    _boxes = [t.get_window_extent(_r) for t in _labels]
    _xs = sorted(_ax.transData.transform([(x, 0) for x in _ax.get_xticks()])[:, 0])
    _dx = min(b - a for a, b in zip(_xs, _xs[1:]))  # pixels between neighbouring names
    _rot = _math.radians(_labels[0].get_rotation() % 180)
    _h = _labels[0].get_fontsize() * fig.dpi / 72  # a line of text, in pixels
    if _rot == 0:  # level names: their boxes must not overlap
        assert not any(a.overlaps(b) for a, b in zip(_boxes, _boxes[1:])), "policy names overlap"
    else:  # tilted names: parallel lines, clear of each other if the gap across them exceeds a line
        assert _dx * _math.sin(_rot) > 1.2 * _h, "policy names overlap"
    _heights = [p.get_height() for p in _ax.patches]
    assert len(_heights) == len(policies) and min(_heights) > 0, _heights
print("figure check: policy comparison ok")
""",
    'for policy in ["greedy", "hungarian"]': """
for _ax in fig.axes:
    assert len(_ax.lines) == 2 and all(len(_l.get_xdata()) > 10 for _l in _ax.lines), _ax.get_title()
    assert max(max(_l.get_ydata()) for _l in _ax.lines) > 0, _ax.get_title()
print("figure check: KPIs over time ok")
""",
}


def _with_figure_checks(nb: nbformat.NotebookNode) -> nbformat.NotebookNode:
    """The notebook with a check cell after each cell of :data:`FIGURE_CHECKS` (each must be found once)."""
    cells = []
    for cell in nb.cells:
        cells.append(cell)
        for marker, code in FIGURE_CHECKS.items():
            if cell.cell_type == "code" and marker in cell.source:
                cells.append(nbformat.v4.new_code_cell(code))
    assert len(cells) == len(nb.cells) + len(FIGURE_CHECKS), "a figure cell of the tutorial moved"
    nb.cells = cells
    return nb


def _ink(png: str) -> tuple[float, int]:
    """The share of a PNG's pixels that are not background white, and its number of distinct colours."""
    import base64
    import io

    import matplotlib.image
    import numpy as np

    rgb = matplotlib.image.imread(io.BytesIO(base64.b64decode(png)), format="png")[..., :3]
    ink = float((rgb < 0.97).any(axis=-1).mean())
    return ink, len(np.unique((rgb * 255).astype(np.uint8).reshape(-1, 3), axis=0))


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
    nb = _with_figure_checks(nbformat.read(NOTEBOOK, as_version=4))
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
    for image in images:  # every figure holds data: not a blank or one-colour canvas
        ink, colours = _ink(image["data"]["image/png"])
        assert ink > 0.05 and colours > 8, (ink, colours)
    assert "figure check: policy comparison ok" in text and "figure check: KPIs over time ok" in text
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


def test_setup_installs_every_extra_the_readme_names_and_its_notebook_commands_exist() -> None:
    readme = (ROOT / "README.md").read_text()
    table = readme.split("| extra | what | for |", 1)[1].split("\n\n", 1)[0]
    named = set(re.findall(r"^\| `([a-z]+)` \|", table, re.M))
    assert {"learn", "viz", "notebook", "dev"} <= named
    setup = (ROOT / "scripts" / "setup.sh").read_text()
    installed = re.search(r'-e "\.\[([a-z,]+)\]"', setup)
    assert installed is not None and named <= set(installed.group(1).split(","))
    for command in ("jupyter lab examples/tutorial.ipynb", "jupyter nbconvert --to notebook --execute"):
        assert f".venv/bin/{command}" in readme
    jupyter = Path(sys.executable).with_name("jupyter")
    for sub in ("lab", "nbconvert"):  # the notebook extra is installed here, as scripts/setup.sh does
        res = subprocess.run([str(jupyter), sub, "--version"], capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr
