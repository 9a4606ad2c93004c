"""Plain words for the decision panel: what a policy weighed, and why each offered pair ended as it did.

:func:`policy_view` says which kind of policy decided (by its name and what its decision carries);
:data:`VIEW_COLUMNS` lists, per kind, only the columns that policy actually uses; :func:`decision_summary`
says in a sentence or two what it weighed; :func:`row_reason` explains one row of
:func:`rmfs_agents.viz.html_panels.decision_rows`: why this robot got this task, or why not.

About the DQN policies' **advantage** ``A = Q(accept) - Q(refuse)``: how much better the network thinks
accepting the task is than refusing it and waiting for the next decision. The paper's utilitarian selection
(Eq. 11-12) assigns only pairs with ``A > 0``. The shipped checkpoint is trained and run *work-conserving*
(``training.work_conserving``, :func:`policies.learning.selection.work_conserving_scores`): a free robot
never refuses a feasible task it can get, and ``Q(accept)`` only ranks the tasks, so an assigned pair may
well have a negative advantage: refusing would have scored higher, but work-conserving selection does not
allow it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from rmfs_agents.measures.explain import robot_label

if TYPE_CHECKING:
    from rmfs_agents.decision import DecisionRecord

__all__ = ["VIEW_COLUMNS", "decision_summary", "policy_view", "row_reason", "scalar_notes", "view_columns"]

#: Per policy kind, the columns it uses: ``(row key, header, tooltip)``; key ``-score``: the negated score.
VIEW_COLUMNS: dict[str, list[tuple[str, str, str]]] = {
    "greedy": [("-score", "to shelf s", "greedy's score: the seconds the robot needs to reach the shelf")],
    "hungarian": [("travel_s", "task time s", "hungarian's cost: drive to the shelf, carry, return (s)")],
    "queue_aware": [
        ("-score", "cost s", "queue_aware's cost: drive to the shelf + expected wait at the station (s)")
    ],
    "q": [
        ("q_accept", "Q(accept)", "q_accept: the network's value of accepting this task now"),
        (
            "q_refuse",
            "Q(refuse)",
            "q_refuse: the network's value of refusing and waiting for the next decision",
        ),
        ("advantage", "advantage", "advantage = Q(accept) - Q(refuse): how much better accepting looks"),
        ("reward", "Eq.7 r", "the Eq. 7 reward the system earns if this pair is assigned"),
    ],
    "planner": [("travel_s", "task time s", "drive to the shelf, carry, return (s)")],
    "random": [],
    "other": [("score", "score", "the policy's score of the pair (decision.scores)")],
}

_PLANNERS = frozenset({"market", "ssi"})


def policy_view(record: DecisionRecord) -> str:
    """Which kind of policy decided ``record``: a key of :data:`VIEW_COLUMNS`.

    A decision carrying per-pair ``q_accept`` values is a Q policy (``dqn``, ``improved_dqn``) whatever
    its name; else the name decides (``greedy``, ``hungarian``, ``queue_aware``, ``random``, the planners
    ``market`` and ``ssi``); any other policy is ``other``.
    """
    info = record.decision.info or {}
    if isinstance(info.get("q_accept"), np.ndarray | list):
        return "q"
    name = record.policy
    if name in _PLANNERS:
        return "planner"
    if name in VIEW_COLUMNS and name not in ("q", "other", "planner"):
        return name
    return "other"


def view_columns(record: DecisionRecord, row_keys: list[str]) -> list[tuple[str, str, str]]:
    """The columns of :data:`VIEW_COLUMNS` for ``record`` that its rows hold (plus unknown info arrays)."""
    view = policy_view(record)
    have = set(row_keys) | {"-score"} if "score" in row_keys else set(row_keys)
    cols = [c for c in VIEW_COLUMNS[view] if c[0] in have]
    if view == "other":
        known = {"robot", "task", "battery", "travel_s", "energy", "reward", "score", "status"}
        cols += [(k, k, "an array the policy reports in decision.info") for k in row_keys if k not in known]
    return cols


def _wc_assigned_negative(record: DecisionRecord) -> bool:
    """Whether an assigned pair has a negative advantage without being forced: work-conserving selection."""
    info = record.decision.info or {}
    adv = info.get("advantage")
    if not isinstance(adv, np.ndarray) or adv.ndim != 2:
        return False
    forced = set(info.get("forced") or ())
    return any(adv[i, k] < 0 and i not in forced for i, k in record.assigned)


def decision_summary(record: DecisionRecord) -> str:
    """What the policy weighed in this decision, in one or two plain sentences."""
    view = policy_view(record)
    if view == "greedy":
        return (
            "greedy walks the open tasks oldest first and gives each to the nearest free robot not yet used; "
            "its score is the time to reach the shelf (lower is better)."
        )
    if view == "hungarian":
        return (
            "hungarian matches free robots to open tasks so that the total task time (to the shelf, to "
            "the station, back) of the matched pairs is least; every robot that can get a task gets one."
        )
    if view == "queue_aware":
        return (
            "queue_aware matches robots to tasks minimising cost = drive to the shelf + the wait expected "
            "at the task's station (its queue), so busy stations get fewer robots."
        )
    if view == "q":
        text = (
            "The Q network rates each (robot, task) pair: Q(accept) if the robot takes the task, Q(refuse) "
            "if it waits for the next decision; advantage = Q(accept) - Q(refuse)."
        )
        if record.policy == "dqn":
            return text + " dqn: each robot on its own takes its best task if its advantage is positive."
        if _wc_assigned_negative(record):
            return text + (
                " Work-conserving selection (training.work_conserving): a free robot never refuses a "
                "feasible task it can get; the joint assignment maximises the sum of Q(accept), so an "
                "assigned pair can have a negative advantage (refusing scored higher, but is not allowed)."
            )
        return (
            text + " The joint assignment (Eq. 11-12) maximises the summed advantage over pairs with A > 0."
        )
    if view == "planner":
        return (
            f"{record.policy} plans a sequence of tasks per robot by auction (the robot with the cheapest "
            "bid wins each task); a free robot accepts the first task of its sequence."
        )
    if view == "random":
        return "random gives each free robot, in random order, a random feasible task."
    return f"{record.policy}: scores as reported by the policy (decision.scores)."


def row_reason(record: DecisionRecord, row: dict[str, Any]) -> str:
    """Why one offered pair (a row of ``decision_rows``) ended as it did, in plain words.

    Args:
        record: The decision.
        row: The row (``robot`` registry row, ``task`` id, ``status``, scores).

    Returns:
        One short sentence.
    """
    ctx = record.context
    rows = [int(r) for r in ctx.robot_rows]
    tasks = [int(t) for t in ctx.task_ids]
    task_of = {rows[i]: tasks[k] for i, k in record.assigned}
    robot_of = {tasks[k]: rows[i] for i, k in record.assigned}
    who, task, status = row["robot"], row["task"], row["status"]
    name = robot_label(who)
    view = policy_view(record)
    if status == "infeasible":
        return (
            f"not allowed for {name}: its battery would not cover the task and the way to a charger "
            f"(Eq. 4), or the shelf is away, or {name} holds another shelf."
        )
    if status == "accepted, dropped":
        other = robot_of.get(task)
        if other is not None:
            return f"the policy accepted it, but {robot_label(other)} got task {task} (one robot per task)."
        return "the policy accepted it, but Eq. 2-4 did not allow it (energy budget or shelf unavailable)."
    if status == "refused":
        if who in task_of:
            return f"{name} got another task ({task_of[who]}){_better(record, view, who, task_of[who], row)}."
        if task in robot_of:
            return f"task {task} went to {robot_label(robot_of[task])}."
        if view == "q" and row.get("advantage") is not None and row["advantage"] < 0:
            return "refusing scores higher than accepting (negative advantage)."
        return "not chosen this time; the task stays open."
    # assigned
    if view == "greedy":
        return f"the oldest open task that {name} could take; {name} was the nearest free robot to its shelf."
    if view == "hungarian":
        return "part of the matching with the least total task time."
    if view == "queue_aware":
        return "part of the matching with the least total cost (drive + station wait)."
    if view == "q":
        info = record.decision.info or {}
        i = rows.index(who)
        if i in set(info.get("forced") or ()):
            return f"{name} had refused for too long; the idle guard made it take its best task."
        adv = row.get("advantage")
        if adv is not None and adv < 0:
            return (
                f"refusing scores {-adv:.3g} higher, but a free robot takes its best feasible task "
                "(work-conserving): this pair is in the best joint assignment by Q(accept)."
            )
        return (
            "accepting beats refusing; the pair is in the joint assignment with the largest summed advantage."
        )
    if view == "planner":
        return f"the first task of {name}'s auctioned sequence."
    if view == "random":
        return "drawn at random among the feasible tasks."
    return "accepted by the policy and allowed by Eq. 2-4."


def _better(record: DecisionRecord, view: str, who: int, won: int, row: dict[str, Any]) -> str:
    """``", with a higher Q(accept)"`` (or the policy's own measure) when the won task scores better."""
    ctx = record.context
    i = [int(r) for r in ctx.robot_rows].index(who)
    k = [int(t) for t in ctx.task_ids].index(won)
    if view == "q":
        q = (record.decision.info or {}).get("q_accept")
        if isinstance(q, np.ndarray) and row.get("q_accept") is not None and q[i, k] > row["q_accept"]:
            return ", with a higher Q(accept)"
        return ""
    if view == "greedy" and won < int(row["task"]):
        return ", an older one"
    scores = record.decision.scores
    if (
        view in ("hungarian", "queue_aware")
        and isinstance(scores, np.ndarray)
        and row.get("score") is not None
    ) and scores[i, k] > row["score"]:
        return ", a cheaper one"
    return ""


#: Plain words for the scalar entries of ``decision.info`` (the jargon of the learning policies).
_SCALAR_TEXT: dict[str, str] = {
    "greedy_prob": (
        "probability of taking the best-scored action; 1 - greedy_prob is the chance to explore at random "
        "(1 when not training: no exploration)"
    ),
    "demonstrated": (
        "whether these actions were queue_aware's demonstrations (the warm start of training) rather than "
        "the network's own"
    ),
}


def scalar_notes(info: dict[str, Any] | None) -> list[str]:
    """The scalar entries of ``decision.info`` as ``"name = value (what it means)"``."""
    out = []
    for key, value in (info or {}).items():
        if isinstance(value, bool | int | float | str):
            shown = f"{value:.3g}" if isinstance(value, float) else str(value)
            meaning = _SCALAR_TEXT.get(str(key))
            out.append(f"{key} = {shown}" + (f" ({meaning})" if meaning else ""))
    return out
