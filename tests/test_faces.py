"""The faces of the model agree: KPI panels show collected data, robots are R0 ... R{N-1} everywhere,
``explain()`` is short by default and complete with ``verbose=True``."""

from __future__ import annotations

import re

import numpy as np
import pytest

from rmfs_agents.bus import Topic
from rmfs_agents.measures.explain import LINE_WIDTH, MAX_LINES, AgentNames, explain
from rmfs_agents.measures.metrics import MODEL_REPORTERS
from rmfs_agents.model import RMFSModel
from rmfs_agents.viz import KPI_PANELS, KpiPlotter, bus_html, decision_html, decision_rows


def _first_decision(model: RMFSModel) -> None:
    while not (model.decisions and model.decisions[-1].context.step == model.steps):
        model.step()


@pytest.fixture(scope="module")
def ran() -> RMFSModel:
    model = RMFSModel(policy="greedy", seed=1)
    for _ in range(400):
        model.step()
    return model


def test_every_kpi_panel_column_is_collected() -> None:
    model = RMFSModel(policy="greedy", seed=1)
    for column, title in KPI_PANELS:
        assert column in MODEL_REPORTERS, f"panel {title!r} asks for {column!r}, which no reporter collects"
        assert column in model.datacollector.model_vars


def test_every_rendered_kpi_panel_holds_data(ran: RMFSModel) -> None:
    plotter = KpiPlotter().update(ran)
    n_rows = len(ran.datacollector.model_vars["time_s"])
    assert n_rows > 10
    for line, (column, title) in zip(plotter.lines, plotter.panels, strict=True):
        x, y = np.asarray(line.get_xdata()), np.asarray(line.get_ydata())
        assert len(x) == len(y) == n_rows, f"panel {title!r} ({column}) is empty"
        assert np.isfinite(y).all() and np.any(y != 0), f"panel {title!r} ({column}) shows no data"
    revenue = dict(zip([c for c, _ in plotter.panels], plotter.lines, strict=True))["total_revenue"]
    assert revenue.get_ydata()[-1] == pytest.approx(ran.picking.total_reward)
    assert plotter.to_png()[:4] == b"\x89PNG"


def test_a_panel_of_an_unknown_column_fails_loudly(ran: RMFSModel) -> None:
    with pytest.raises(KeyError, match="revenue"):
        KpiPlotter(panels=[("revenue", "revenue")]).update(ran)


def test_explain_numbers_robots_by_row() -> None:
    model = RMFSModel(policy="greedy", seed=1)
    model.step()
    uids = {r.unique_id for r in model.robots}
    assert min(uids) >= len(model.robots), "the test needs Mesa ids that differ from the rows"
    for text in (model.explain(), explain(model, verbose=True)):
        shown = {int(n) for n in re.findall(r"\bR(\d+)\b", text)}
        assert shown == set(range(len(model.robots)))
        for uid in uids:
            assert not re.search(rf"(?<![\w=.\[]){uid}\b", text), f"Mesa id {uid} shown in explain()"
        assert "robot R0 " not in text and "ACCEPTS task" in text


def test_explain_is_short_by_default_and_complete_when_verbose() -> None:
    model = RMFSModel(policy="greedy", seed=1, n_robots=40, n_tasks=300, block_rows=10, block_cols=10)
    model.step()
    short = model.explain()
    lines = short.splitlines()
    assert len(lines) <= MAX_LINES and max(map(len, lines)) <= LINE_WIDTH, short
    assert "tasks=[" not in short and not re.search(r"\d+, \d+, \d+", short)  # offered tasks as counts
    assert re.search(r"task_offered: picking -> R0 \(\d+ tasks\)", short)
    assert "more robots" in short and "task_offered 40" in short
    full = explain(model, verbose=True)
    n_messages = len(model.bus.history(step=model.steps))
    assert sum(1 for line in full.splitlines() if line.startswith("    #")) == n_messages
    assert "tasks=[0, 1, 2" in full
    assert all(f"R{i} (battery" in full for i in range(40))


def test_decision_rows_and_html_use_rows() -> None:
    model = RMFSModel(policy="greedy", seed=4, n_robots=12)
    _first_decision(model)
    record = model.decisions[-1]
    ctx = record.context
    names = AgentNames(model)
    rows = [int(r) for r in ctx.robot_rows]
    assert rows == [names.robot_row(u) for u in ctx.robot_ids]
    table = decision_rows(record, limit=1000)
    assert {r["robot"] for r in table} == set(rows) <= set(range(12))
    text = decision_html(record)
    cells = re.findall(r'<td style="[^"]*">(R\d+)</td>', text)
    assert cells and all(int(c[1:]) < 12 for c in cells)


def test_messages_name_robots_by_row_even_when_ids_overlap_rows() -> None:
    # a small warehouse and a big fleet: Mesa ids of robots fall inside 0..N-1
    model = RMFSModel(
        policy="greedy", seed=2, n_robots=70, n_tasks=120, block_rows=2, block_cols=3, n_stations=2
    )
    uids = sorted(r.unique_id for r in model.robots)
    assert uids[0] < len(model.robots), "the test needs Mesa ids inside the row range"
    for _ in range(300):
        model.step()
    names = AgentNames(model)
    robot_of = {r.unique_id: r for r in model.robots}
    checked = set()
    for m in model.bus.history():
        if "robot" not in m.payload:
            continue
        ends = [robot_of[u] for u in (m.sender, m.recipient) if u in robot_of]
        assert len(ends) == 1, m
        assert names.robot_in(m, m.payload["robot"]) == f"R{ends[0].idx}", (m, names.message(m))
        assert names.message(m).count(f"R{ends[0].idx}") == 2
        checked.add(m.topic)
    assert {Topic.TASK_ASSIGNED, Topic.ARRIVED_AT_STATION, Topic.TASK_COMPLETED} <= checked
    html = bus_html(model, limit=50)
    assert not re.search(r"(?:: |-&gt; )\d", html), html[:1000]


def test_stopping_rmfs_viz_stops_its_server() -> None:
    import signal
    import socket
    import subprocess
    import sys
    import time
    from pathlib import Path

    with socket.socket() as s:  # a free port on the loopback
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]

    def serving() -> bool:
        with socket.socket() as s:
            s.settimeout(1)
            return s.connect_ex(("127.0.0.1", port)) == 0

    rmfs = Path(sys.executable).with_name("rmfs")
    proc = subprocess.Popen(
        [str(rmfs), "viz", "--port", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        deadline = time.monotonic() + 90
        while not serving():
            assert proc.poll() is None and time.monotonic() < deadline, "rmfs viz did not start serving"
            time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
        deadline = time.monotonic() + 10
        while serving() and time.monotonic() < deadline:
            time.sleep(0.5)
        assert not serving(), "the app server outlived rmfs viz"
    finally:
        if proc.poll() is None:
            proc.kill()
