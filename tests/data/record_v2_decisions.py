"""Record ``v2_decisions.json``: the shipped v2 checkpoints' decisions on the code before schema 3 existed.

``tests/test_observation_v3.py::test_shipped_v2_checkpoints_decide_as_before`` replays them on today's
code. The file is recorded on a checkout of the code before observation schema 3 (commit 00f9950, branch
``eneval``), which does not know the two training fields that schema 3 added; so the shipped checkpoints
are first copied without them (``obs_version`` 2 and ``n_step`` 1 are what that code does anyway)::

    .venv/bin/python tests/data/record_v2_decisions.py strip /tmp/v2old        # on today's code
    git worktree add /tmp/before 00f9950
    PYTHONPATH=/tmp/before .venv/bin/python tests/data/record_v2_decisions.py record /tmp/v2old \\
        > tests/data/v2_decisions.json
"""

from __future__ import annotations

import collections
import json
import sys
from pathlib import Path

#: The fields of the training config that the code before schema 3 does not know.
NEW_FIELDS = ("obs_version", "n_step")
FILES = {"improved_dqn": "improved_dqn_wc300.pt", "dqn": "dqn_wc600.pt"}


def strip(out: Path) -> None:
    """Copy the shipped checkpoints into ``out`` without :data:`NEW_FIELDS`."""
    from policies.learning.checkpoint import load_checkpoint, save_atomic
    from policies.learning.dqn import PRETRAINED_DIR

    out.mkdir(parents=True, exist_ok=True)
    for name in FILES.values():
        state = load_checkpoint(PRETRAINED_DIR / name)
        assert state["training"].get("obs_version", 2) == 2 and state["training"].get("n_step", 1) == 1
        for config in (state["training"], state["scenario"]["training"]):
            for field in NEW_FIELDS:
                config.pop(field, None)
        save_atomic(state, out / name)


def record(folder: Path) -> dict:
    """Each policy's decisions (seed 3, 60 tasks) with the checkpoints in ``folder``."""
    import torch

    from rmfs_agents import RMFSModel

    torch.set_num_threads(1)
    result = {}
    for policy, name in FILES.items():
        model = RMFSModel(policy=policy, checkpoint=str(folder / name), seed=3, n_tasks=60)
        model.picking.decisions = collections.deque(maxlen=100_000)
        model.run()
        decisions = []
        for r in model.picking.decisions:
            ctx = r.context
            pairs = [[int(ctx.robot_ids[i]), int(ctx.task_ids[k])] for i, k in r.assigned]
            decisions.append([int(ctx.step), pairs])
        result[policy] = {"makespan": float(model.time_s), "decisions": decisions}
    return result


if __name__ == "__main__":
    command, folder = sys.argv[1], Path(sys.argv[2])
    if command == "strip":
        strip(folder)
    else:
        print(json.dumps(record(folder), separators=(",", ":")))
