"""Reinforcement-learning environments over the one RMFS model (``docs/rl.md``).

* :class:`RMFSDispatchEnv`: Gymnasium, one central dispatcher, with an action mask; registered as
  ``rmfs/Dispatch-v0`` on import of this package (``gymnasium.make("rmfs/Dispatch-v0", n_robots=4, ...)``).
* :class:`RMFSParallelEnv`: PettingZoo ``ParallelEnv``, one agent per robot, each with its action mask.

Both need the ``rl`` extra (gymnasium, pettingzoo; sb3-contrib for ``examples/sb3_maskable_ppo.py``).
"""

from __future__ import annotations

try:
    import gymnasium
    import pettingzoo  # noqa: F401  (checked here so that the message below covers both)
except ImportError as exc:  # pragma: no cover - depends on the installation
    raise ImportError(
        f"rmfs_agents.envs needs gymnasium and pettingzoo ({exc.name} is missing): "
        "pip install 'rmfs-agents[rl]'"
    ) from None

from rmfs_agents.envs.core import EpochDriver, ExternalPolicy
from rmfs_agents.envs.dispatch import RMFSDispatchEnv
from rmfs_agents.envs.parallel import RMFSParallelEnv

DISPATCH_ID = "rmfs/Dispatch-v0"

if DISPATCH_ID not in gymnasium.registry:
    gymnasium.register(id=DISPATCH_ID, entry_point="rmfs_agents.envs.dispatch:RMFSDispatchEnv")

__all__ = ["DISPATCH_ID", "EpochDriver", "ExternalPolicy", "RMFSDispatchEnv", "RMFSParallelEnv"]
