"""``RMFSDispatchEnv``: a Gymnasium environment for one central dispatcher (``rmfs/Dispatch-v0``).

Each step is one decision epoch of the model. The dispatcher sees, for every robot ``R{row}`` of the
fleet, its ``k`` candidate tasks with the project's pair features (:data:`~rmfs_agents.mdp.OBS_FEATURES`),
and answers for every robot at once: refuse or accept one of its ``k`` candidates. ``docs/rl.md`` has
the definitions and a usage snippet; :mod:`rmfs_agents.envs.core` the shared rules.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rmfs_agents.config import ScenarioConfig
from rmfs_agents.envs.core import N_FEATURES, OBS_HIGH, OBS_LOW, EpochDriver


class RMFSDispatchEnv(gym.Env):
    """One dispatcher answers every decision epoch of an RMFS allocation cycle.

    * Observation: ``Box`` of shape ``(n_robots, k, F)``, float32: row ``r`` is robot ``R{r}``, column
      ``j`` its candidate ``j`` (its feasible tasks cheapest first by empty drive plus predicted station
      wait); zeros where a robot has no candidate ``j`` or is not free.
    * Action: ``MultiDiscrete([k + 1] * n_robots)``: per robot 0 refuses, ``j`` accepts candidate ``j - 1``.
    * Mask: :meth:`action_masks` (and ``info["action_mask"]``), the per-robot masks of ``k + 1`` choices
      concatenated, as sb3-contrib's ``MaskablePPO`` takes it. A masked choice counts in ``info["invalid"]``
      and is a refusal.
    * Reward: the sum over robots of :meth:`EpochDriver.rewards` under ``reward.objective`` (``"time"``:
      minus the seconds of empty drive, station wait and idling per ``tau_s``; ``"paper"``: Eq. 7).
      ``info["discount"]`` is the semi-MDP discount of the step for libraries that can use it.
    * Episode: ends (``terminated``) when the cycle is complete; ``truncated`` when the model stalls or
      reaches ``max_ticks``, or after ``max_epochs`` epochs.

    Args:
        config: A :class:`~rmfs_agents.config.ScenarioConfig`, a dict, a TOML/YAML/JSON path or ``None``.
        k: Candidate tasks per robot.
        max_epochs: Optional truncation after this many epochs.
        render_mode: ``None`` or ``"ansi"`` (:meth:`render` returns ``model.explain()``).
        **overrides: Flat or dotted config overrides (``n_robots=4``, ``n_tasks=30``, ``objective="paper"``).

    Raises:
        ValueError: A bad ``k``, ``max_epochs`` or ``render_mode``, or an invalid setting (named).
    """

    metadata = {"render_modes": ["ansi"]}

    def __init__(
        self,
        config: ScenarioConfig | dict | str | Path | None = None,
        *,
        k: int = 4,
        max_epochs: int | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r}: expected None or 'ansi'")
        self.render_mode = render_mode
        self.driver = EpochDriver(config, k=k, max_epochs=max_epochs, **overrides)
        n, k = self.driver.n_robots, self.driver.k
        self.observation_space = spaces.Box(OBS_LOW, OBS_HIGH, shape=(n, k, N_FEATURES), dtype=np.float32)
        self.action_space = spaces.MultiDiscrete(np.full(n, k + 1, dtype=np.int64))
        self._mask = np.zeros(n * (k + 1), dtype=bool)

    @property
    def model(self):
        """The :class:`~rmfs_agents.model.RMFSModel` of the current episode."""
        return self.driver.model

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Start a cycle: ``seed`` seeds the model (else the config's seed, then one more per episode)."""
        super().reset(seed=seed)
        epoch = self.driver.reset(seed)
        self._mask = epoch.mask.reshape(-1).copy()
        return epoch.obs.copy(), {"action_mask": self._mask.copy(), "time_s": epoch.ctx.time_s}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Answer the current epoch for every robot and run the model to the next one."""
        rewards, _, info = self.driver.answer(np.asarray(action, dtype=np.int64).reshape(-1))
        epoch = self.driver.epoch
        if epoch is None:
            obs = np.zeros(self.observation_space.shape, dtype=np.float32)
            self._mask = np.zeros_like(self._mask)
            self._mask[:: self.driver.k + 1] = True
        else:
            obs = epoch.obs.copy()
            self._mask = epoch.mask.reshape(-1).copy()
        info["action_mask"] = self._mask.copy()
        info["time_s"] = self.model.time_s
        return obs, float(rewards.sum()), info.pop("terminated"), info.pop("truncated"), info

    def action_masks(self) -> np.ndarray:
        """The allowed choices of the current epoch, flat: ``n_robots`` blocks of ``k + 1`` (refuse first)."""
        return self._mask.copy()

    def render(self) -> str | None:
        """``model.explain()`` of the last tick when ``render_mode == "ansi"``."""
        if self.render_mode == "ansi" and self.model is not None:
            return self.model.explain()
        return None

    def close(self) -> None:
        """Release the model."""
        self.driver.close()
