"""Allocation policies.

The protocol and registry (:mod:`.base`), heuristics, the market mechanism (:mod:`.market`) and the
learning policies (:mod:`.learning`).
"""

from __future__ import annotations

from rmfs_agents import _moved

_moved.install()  # policies.dqn and the other paths of release 0.1, for one more release
