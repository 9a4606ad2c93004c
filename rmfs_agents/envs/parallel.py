"""``RMFSParallelEnv``: a PettingZoo ``ParallelEnv`` whose agents are the robots.

At each decision epoch of the model every robot ``R{row}`` observes its ``k`` candidate tasks with the
project's pair features and answers, all at once: refuse or accept one of them, under an action mask.
The scheduling layer still enforces Eq. 2-4 on the joint answer and counts the conflicts (two robots that
accept one task). ``docs/rl.md`` has the definitions and a usage snippet.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from rmfs_agents.config import ScenarioConfig
from rmfs_agents.envs.core import N_FEATURES, OBS_HIGH, OBS_LOW, Epoch, EpochDriver


class RMFSParallelEnv(ParallelEnv):
    """The robots of an RMFS allocation cycle as PettingZoo agents (``"R0"``, ``"R1"``, ...).

    * Observation of a robot: ``{"observation": Box (k, F) float32, "action_mask": Box (k + 1,) int8}``,
      the PettingZoo convention for masks: its candidates (cheapest first by empty drive plus predicted
      station wait), zeros where there is none; a robot that is not free in the epoch may only refuse.
    * Action: ``Discrete(k + 1)``: 0 refuses, ``j`` accepts candidate ``j - 1``. A masked choice is a
      refusal, counted in ``infos[agent]["invalid"]``.
    * Reward of a robot: :meth:`EpochDriver.rewards` under ``reward.objective`` (``"time"`` or ``"paper"``).
    * Every robot stays an agent for the whole cycle; at its end all are terminated (cycle complete) or
      truncated (stall, ``max_ticks``, ``max_epochs`` or ``max_cycles``).

    Args:
        config: A :class:`~rmfs_agents.config.ScenarioConfig`, a dict, a TOML/YAML/JSON path or ``None``.
        k: Candidate tasks per robot.
        max_epochs: Optional truncation after this many epochs (``max_cycles`` is the PettingZoo alias).
        **overrides: Flat or dotted config overrides (``n_robots=4``, ``objective="paper"``).

    Raises:
        ValueError: A bad ``k`` or ``max_epochs``, or an invalid setting (named).
    """

    metadata = {"name": "rmfs_parallel_v0", "render_modes": []}

    def __init__(
        self,
        config: ScenarioConfig | dict | str | Path | None = None,
        *,
        k: int = 4,
        max_epochs: int | None = None,
        **overrides: Any,
    ) -> None:
        self.driver = EpochDriver(config, k=k, max_epochs=max_epochs, **overrides)
        n, k = self.driver.n_robots, self.driver.k
        self.possible_agents = [f"R{r}" for r in range(n)]
        self.agents: list[str] = []
        self.render_mode = None
        self.max_cycles: int | None = None
        self._index = {a: r for r, a in enumerate(self.possible_agents)}
        self._obs_spaces = {
            a: spaces.Dict(
                {
                    "observation": spaces.Box(OBS_LOW, OBS_HIGH, shape=(k, N_FEATURES), dtype=np.float32),
                    "action_mask": spaces.Box(0, 1, shape=(k + 1,), dtype=np.int8),
                }
            )
            for a in self.possible_agents
        }
        self._act_spaces = {a: spaces.Discrete(k + 1) for a in self.possible_agents}

    @property
    def model(self):
        """The :class:`~rmfs_agents.model.RMFSModel` of the current episode."""
        return self.driver.model

    def observation_space(self, agent: str) -> spaces.Dict:
        """The observation space of robot ``agent`` (the same object on every call)."""
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        """The action space of robot ``agent`` (the same object on every call)."""
        return self._act_spaces[agent]

    def _observations(self, epoch: Epoch | None) -> dict[str, dict[str, np.ndarray]]:
        k = self.driver.k
        out = {}
        for a in self.agents:
            r = self._index[a]
            if epoch is None:
                mask = np.zeros(k + 1, dtype=np.int8)
                mask[0] = 1
                out[a] = {"observation": np.zeros((k, N_FEATURES), dtype=np.float32), "action_mask": mask}
            else:
                out[a] = {"observation": epoch.obs[r].copy(), "action_mask": epoch.mask[r].astype(np.int8)}
        return out

    def _in_epoch(self, epoch: Epoch | None) -> set[int]:
        return set() if epoch is None else {int(r) for r in epoch.ctx.robot_rows}

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Start a cycle: ``seed`` seeds the model (else the config's seed, then one more per episode)."""
        epoch = self.driver.reset(seed)
        self.agents = list(self.possible_agents)
        rows = self._in_epoch(epoch)
        infos = {a: {"in_epoch": self._index[a] in rows, "time_s": epoch.ctx.time_s} for a in self.agents}
        return self._observations(epoch), infos

    def step(self, actions: dict[str, int]) -> tuple[dict, dict, dict, dict, dict]:
        """Answer the current epoch with every robot's action (a missing robot refuses)."""
        choices = np.zeros(len(self.possible_agents), dtype=np.int64)
        for a, act in actions.items():
            if a not in self._index:
                known = ", ".join(self.possible_agents)
                raise ValueError(f"actions: unknown agent {a!r}; the agents are {known}")
            choices[self._index[a]] = int(act)
        rewards, record, info = self.driver.answer(choices)
        assigned = {int(record.context.robot_rows[i]) for i, _ in record.assigned}
        done = info["terminated"] or info["truncated"]
        if self.max_cycles is not None and self.driver.epochs >= self.max_cycles and not done:
            info["truncated"], done = True, True
            self.driver.epoch = None
        epoch = self.driver.epoch
        obs = self._observations(epoch)
        rows = self._in_epoch(epoch)
        rew = {a: float(rewards[self._index[a]]) for a in self.agents}
        term = dict.fromkeys(self.agents, bool(info["terminated"]))
        trunc = dict.fromkeys(self.agents, bool(info["truncated"]))
        shared = {key: info[key] for key in ("conflicts", "infeasible", "invalid", "dt_s", "discount")}
        infos = {
            a: {
                **shared,
                "assigned": self._index[a] in assigned,
                "in_epoch": self._index[a] in rows,
                "time_s": self.model.time_s,
            }
            for a in self.agents
        }
        if done:
            self.agents = []
        return obs, rew, term, trunc, infos

    def render(self) -> None:
        """No rendering (use ``env.model.explain()`` or ``rmfs viz``)."""
        return None

    def close(self) -> None:
        """Release the model."""
        self.driver.close()
