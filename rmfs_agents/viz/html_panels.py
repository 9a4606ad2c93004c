"""HTML panels of the teaching app: an allocation decision as a table, the latest bus messages as a list.

:func:`decision_rows` tabulates a :class:`~rmfs_agents.decision.DecisionRecord` (one row per offered
(robot, task) pair, the most telling first); :func:`decision_html` renders it with a summary line;
:func:`bus_html` lists the latest messages of the bus. Robots and other agents are named as in
:mod:`rmfs_agents.measures.explain` (``R<row>``, ``P<k>``, ...). Each function returns an HTML fragment (a
string),
for the Solara app (:mod:`rmfs_agents.viz.app`) and notebooks.
"""

from __future__ import annotations

import html
from typing import TYPE_CHECKING, Any

import numpy as np

from rmfs_agents.measures.explain import agent_names, robot_label
from rmfs_agents.viz.decision_text import decision_summary, row_reason, scalar_notes, view_columns

if TYPE_CHECKING:
    from rmfs_agents.decision import DecisionRecord
    from rmfs_agents.model import RMFSModel


def decision_rows(record: DecisionRecord, limit: int = 30) -> list[dict[str, Any]]:
    """Tabulate an allocation decision: one row per offered (robot, task) pair, the most telling first.

    Pairs are listed assigned first, then the policy's other accepts (dropped by Eq. 2-4), then refused
    feasible pairs by descending score, and infeasible ones last. Only the first ``limit`` rows are built,
    so a 1000 x 1000 epoch costs a few array sorts.

    Args:
        record: A :class:`~rmfs_agents.decision.DecisionRecord` (``model.decisions[-1]``).
        limit: At most this many rows.

    Returns:
        Dicts with ``robot`` (the robot's registry row ``robot.idx``, 0..N-1, shown as ``R<idx>``; not its
        Mesa id), ``task``, ``battery``, ``travel_s``, ``energy``, ``reward`` (Eq. 7 reward of accepting),
        ``score`` (``decision.scores``, Q advantage / negated bid / negated time, or None), one key per
        (R, T) array in ``decision.info`` (e.g. Q-values, bids), and ``status``: ``"assigned"``,
        ``"accepted, dropped"``, ``"refused"`` or ``"infeasible"``.
    """
    ctx, dec = record.context, record.decision
    shape = (ctx.n_robots, ctx.n_tasks)
    if 0 in shape:
        return []
    rank = np.where(np.asarray(ctx.feasible, dtype=bool), 2, 3).astype(np.int8)
    for i, k in dec.accepts:
        rank[i, k] = 1
    for i, k in record.assigned:
        rank[i, k] = 0
    extras = {
        k: np.asarray(v, dtype=np.float64)
        for k, v in (dec.info or {}).items()
        if isinstance(v, np.ndarray | list) and np.shape(v) == shape
    }
    scores = (
        np.asarray(dec.scores, dtype=np.float64)
        if dec.scores is not None and np.shape(dec.scores) == shape
        else None
    )
    key = (
        np.nan_to_num(-scores, nan=np.inf, posinf=np.inf, neginf=-np.inf)
        if scores is not None
        else np.zeros(shape)
    )
    order = np.lexsort((key.ravel(), rank.ravel()))[:limit]
    robot_rows = [int(r) for r in ctx.robot_rows]
    names = ("assigned", "accepted, dropped", "refused", "infeasible")
    rows = []
    for flat in order:
        i, k = divmod(int(flat), ctx.n_tasks)
        rows.append(
            {
                "robot": robot_rows[i],
                "task": int(ctx.task_ids[k]),
                "battery": float(ctx.robot_battery[i]),
                "travel_s": float(ctx.travel_s[i, k]),
                "energy": float(ctx.energy[i, k]),
                "reward": float(ctx.reward[i, k]),
                "score": float(scores[i, k]) if scores is not None else None,
                **{name: float(arr[i, k]) for name, arr in extras.items()},
                "status": names[int(rank[i, k])],
            }
        )
    return rows


_STATUS_STYLE = {
    "assigned": "background:#d8f0d8",
    "accepted, dropped": "background:#fde7c8",
    "refused": "",
    "infeasible": "color:#999",
}


def _fmt(value: Any, column: str = "") -> str:
    """One table cell: ``-`` for None, robots as ``R<row>``, floats to 3 significant digits, text escaped."""
    if value is None:
        return "-"
    if column == "robot":
        return robot_label(value)
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 1e4 else f"{value:.0f}"
    return html.escape(str(value))


def decision_html(record: DecisionRecord | None, limit: int = 20) -> str:
    """Return an HTML account of an allocation decision, explained in plain words.

    A summary line (offered pairs, assigned, conflicts), what the policy weighed
    (:func:`rmfs_agents.viz.decision_text.decision_summary`), the jargon of ``decision.info`` explained, and
    a table of the most telling pairs with only the columns this policy uses
    (:func:`~rmfs_agents.viz.decision_text.view_columns`: greedy its time to the shelf, queue_aware its
    cost, the DQN policies Q(accept), Q(refuse) and the advantage, ...) and, per row, why it ended as it did
    (:func:`~rmfs_agents.viz.decision_text.row_reason`).

    Args:
        record: The decision record, or None when no decision was taken yet.
        limit: At most this many pairs in the table.

    Returns:
        An HTML fragment.
    """
    if record is None:
        return "<p><i>No allocation decision yet: step the model.</i></p>"
    ctx = record.context
    rows = decision_rows(record, limit=limit)
    n_pairs = ctx.n_robots * ctx.n_tasks
    head = (
        f"<p><b>step {ctx.step}</b>, policy <b>{html.escape(record.policy)}</b>: "
        f"{ctx.n_robots} free robots x "
        f"{ctx.n_tasks} open tasks = {n_pairs} offered pairs ({int(ctx.feasible.sum())} feasible); "
        f"{len(record.decision.accepts)} accepted by the policy, {len(record.assigned)} assigned, "
        f"{record.conflicts} conflicts, {record.infeasible} infeasible; Eq. 7 reward "
        f"{record.total_reward:.3f}; decided in {1000 * record.seconds:.1f} ms.</p>"
        f'<p class="rmfs-decision-summary">{html.escape(decision_summary(record))}</p>'
    )
    notes = scalar_notes(record.decision.info)
    if notes:
        head += (
            '<p class="rmfs-decision-notes" style="font-size:11px">'
            + "; ".join(html.escape(n) for n in notes)
            + "</p>"
        )
    if not rows:
        return head
    cols = view_columns(record, list(rows[0]))
    th = 'style="padding:1px 4px;text-align:right;white-space:nowrap"'
    out = [head, '<table style="border-collapse:collapse;font-size:11px">', "<tr>"]
    out.append(f'<th {th} title="the robot, named as on the map and the bus">robot</th>')
    out.append(f'<th {th} title="the task id">task</th>')
    out += [f'<th {th} title="{html.escape(tip)}">{html.escape(label)}</th>' for _key, label, tip in cols]
    out.append(f'<th {th}>status</th><th style="padding:1px 4px;text-align:left">why</th>')
    out.append("</tr>")
    td = 'style="padding:1px 4px;text-align:right"'
    for r in rows:
        out.append(f'<tr style="{_STATUS_STYLE[r["status"]]}">')
        out.append(f"<td {td}>{_fmt(r['robot'], 'robot')}</td><td {td}>{_fmt(r['task'])}</td>")
        for key, _label, _tip in cols:
            value = r.get(key[1:]) if key.startswith("-") else r.get(key)
            if key.startswith("-") and value is not None:
                value = -value
            if r["status"] == "infeasible" and key != "reward":
                value = None  # the policy never weighs a pair it may not take
            out.append(f"<td {td}>{_fmt(value)}</td>")
        out.append(f"<td {td}>{_fmt(r['status'])}</td>")
        out.append(f'<td class="rmfs-why" style="padding:1px 4px">{html.escape(row_reason(record, r))}</td>')
        out.append("</tr>")
    out.append("</table>")
    if n_pairs > len(rows):
        out.append(f"<p><i>{n_pairs - len(rows)} more pairs not shown.</i></p>")
    return "".join(out)


def bus_html(model: RMFSModel, limit: int = 15) -> str:
    """Return the latest bus messages as an HTML list, newest first.

    Agents are shown by their short names (:class:`rmfs_agents.measures.explain.AgentNames`): robots ``R0``
    ...
    ``R{N-1}`` by registry row, stations ``P<k>``, chargers ``C<k>``, shelves ``S<k>``; long lists as counts.

    Args:
        model: The model.
        limit: At most this many messages.

    Returns:
        An HTML fragment.
    """
    recent = model.bus.history(step=(max(0, model.steps - 50), model.steps))[-limit:]
    if not recent:
        return "<p><i>No messages in the last 50 steps.</i></p>"
    names = agent_names(model)
    items = "".join(
        f"<li><code>{html.escape(names.message(m, short=True))}</code></li>" for m in reversed(recent)
    )
    return (
        f"<p>{len(model.bus)} messages kept; latest {len(recent)}:</p>"
        f'<ul style="font-size:11px;padding-left:14px;margin:0">{items}</ul>'
    )
