"""Readable views of the last tick, for Jupyter cells, the teaching demo and debugging."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rmfs_agents.model import RMFSModel


def explain(model: RMFSModel, max_messages: int = 12) -> str:
    """Text account of the last tick: each layer's messages and the allocation decision, if any."""
    lines = [f"step {model.steps} (t = {model.time_s:.0f} s): {model.picking.completed}/{len(model.tasks)} tasks done"]
    history = {m.seq: m for m in model.bus.history(step=model.steps)}
    for layer in model.layers:
        first, last = layer.last_events
        msgs = [history[s] for s in range(first, last + 1) if s in history]
        lines.append(f"  {layer.name} layer: {len(msgs)} messages")
        for m in msgs[:max_messages]:
            lines.append(f"    {m!r}")
        if len(msgs) > max_messages:
            lines.append(f"    ... {len(msgs) - max_messages} more")
    rec = model.decisions[-1] if model.decisions else None
    if rec is not None and rec.context.step == model.steps:
        ctx = rec.context
        lines.append(f"  decision by {rec.policy!r}: {ctx.n_robots} free robots x {ctx.n_tasks} open tasks")
        assigned = dict(rec.assigned)
        for i in range(ctx.n_robots):
            rid = int(ctx.robot_ids[i])
            if i in assigned:
                k = assigned[i]
                why = f"score {rec.decision.scores[i, k]:.3f}, " if rec.decision.scores is not None else ""
                lines.append(
                    f"    robot {rid} (battery {ctx.robot_battery[i]:.1f}%) ACCEPTS task {int(ctx.task_ids[k])}: "
                    f"{why}travel {ctx.travel_s[i, k]:.0f}s, G_k {ctx.energy[i, k]:.2f}%, Eq.7 reward "
                    f"{rec.rewards[i, k]:.3f}"
                )
            else:
                n = int(ctx.feasible[i].sum())
                lines.append(f"    robot {rid} (battery {ctx.robot_battery[i]:.1f}%) refuses all {n} feasible offers")
        if rec.conflicts:
            lines.append(f"    {rec.conflicts} conflicting accepts resolved (two robots, one task)")
    return "\n".join(lines)
