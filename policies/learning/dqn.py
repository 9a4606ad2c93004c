"""The paper's learning policies by name: ``dqn`` (the baseline) and ``improved_dqn`` (Yuan et al. 2023).

Both are :class:`~policies.learning.learner.DQNLearner` with other switches, the variants of Section 4:

==================  =============  ============  =================================================
policy              utilitarian    prioritized   joint action / replay
==================  =============  ============  =================================================
``dqn``             False          False         independent argmax per robot (Eq. 8), uniform replay
``improved_dqn``    True           True          shared utilitarian selection (Eq. 10-12), PER (Eq. 13-14)
ablations           True / False   False / True  ``--set training.utilitarian=false`` etc.
==================  =============  ============  =================================================

Built with ``learning=False`` (the default) a policy only acts, on its checkpoint or, without one, on the
shipped pretrained file of its class (:attr:`~policies.learning.acting.QPolicy.pretrained_file` in
:data:`PRETRAINED_DIR`, ``rmfs_agents/data/README.md``); with ``learning=True`` it trains.

Where the parts live: acting (the Q network over the pairs, the selections, exploration, the idle guard) in
:mod:`policies.learning.acting`; learning (replay, the TD target, gradient steps, actors) in
:mod:`policies.learning.learner`; transitions in :mod:`policies.learning.transitions`; checkpoint files and
their checks in :mod:`policies.learning.checkpoint`. This module registers the two policies (loaded by name
by :mod:`policies.base`) and re-exports the names earlier code imports from it.
"""

from __future__ import annotations

from policies.base import register_policy
from policies.learning.acting import PRETRAINED_DIR, QPolicy
from policies.learning.checkpoint import (
    CHECKPOINT_KIND,
    FORMAT_VERSION,
    MAX_HIDDEN_LAYERS,
    MAX_HIDDEN_WIDTH,
    MAX_REPLAY_BYTES,
    CheckpointError,
    check_checkpoint,
    check_sizes,
    load_checkpoint,
    pack,
    replay_bytes,
    save_atomic,
    unpack,
)
from policies.learning.learner import DQNLearner, td_target
from policies.learning.transitions import Transition

__all__ = [
    "CHECKPOINT_KIND",
    "FORMAT_VERSION",
    "MAX_HIDDEN_LAYERS",
    "MAX_HIDDEN_WIDTH",
    "MAX_REPLAY_BYTES",
    "PRETRAINED_DIR",
    "CheckpointError",
    "DQNLearner",
    "DQNPolicy",
    "ImprovedDQNPolicy",
    "QPolicy",
    "Transition",
    "check_checkpoint",
    "check_sizes",
    "load_checkpoint",
    "pack",
    "replay_bytes",
    "save_atomic",
    "td_target",
    "unpack",
]


@register_policy("improved_dqn")
class ImprovedDQNPolicy(DQNLearner):
    """Improved DQN: shared utilitarian selection + prioritized replay (ablations via the training config).

    Without a checkpoint it loads the shipped pretrained one (``rmfs_agents/data/improved_dqn_wc300.pt``:
    time objective, warm start, work-conserving, 300 episodes; ``rmfs_agents/data/README.md``).
    """

    pretrained_file = "improved_dqn_wc300.pt"


@register_policy("dqn")
class DQNPolicy(DQNLearner):
    """Original DQN: each robot takes its own argmax (conflicts happen), uniform replay.

    Without a checkpoint it loads the shipped pretrained one (``rmfs_agents/data/dqn_wc600.pt``: time
    objective, warm start, work-conserving, 600 episodes; ``rmfs_agents/data/README.md``).
    """

    default_switches = {"utilitarian": False, "prioritized": False}
    pretrained_file = "dqn_wc600.pt"
