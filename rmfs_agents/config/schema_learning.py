"""The learning sections of the config: what a learning policy is paid, and the DQN hyperparameters."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator, model_validator

from rmfs_agents.config.base import _Strict


class RewardConfig(_Strict):
    """What a learning policy is paid: Eq. 7 (``objective = "paper"``) or the time it costs (``"time"``).

    Eq. 7: r = omega_k * alpha - (G_k / omega_k) * beta for an accepted, feasible task; it is computed and
    reported for every decision whatever the objective. ``docs/learning.md`` writes out both objectives.
    """

    objective: Literal["paper", "time"] = Field(
        "time",
        description=(
            "What the learner is paid: 'paper' (Eq. 7, gamma per decision, for reproduction) or 'time' (a "
            "semi-MDP: minus the seconds of empty drive, station wait and idling a decision causes, per "
            "tau_s, discounted gamma ** (dt / tau_s) over the seconds between decisions)."
        ),
    )
    tau_s: float = Field(
        100.0,
        gt=0,
        le=1e6,
        description="Time unit of the 'time' objective: rewards in units of tau_s, gamma per tau_s (s).",
    )

    alpha: float = Field(1.0, ge=0, le=1e6, description="Normalised gain index alpha (dimensionless).")
    beta: float = Field(
        1.0,
        ge=0,
        le=1e6,
        description="Normalised loss index beta; G_k is in percent of battery (dimensionless).",
    )
    energy_weight: float = Field(
        0.0,
        ge=0,
        le=100,
        description="'time' objective: an accept also pays energy_weight * the charger time its energy G_k "
        "costs the fleet (G_k / (charge_pct_per_s * chargers) seconds of energy-neutral makespan, counted in "
        "robot-seconds: times the number of robots); 1: the energy-neutral makespan's own price, 0: off, the "
        "rewards as before (dimensionless).",
    )
    priority_weight: float = Field(
        0.0,
        ge=0,
        le=100,
        description="Order priority in the reward (orders.priority_classes, orders.due_s): 'paper' pays "
        "omega_k * w_k ** priority_weight in Eq. 7's gain; 'time' adds priority_weight * w_k * the predicted "
        "lateness of the pick to the time cost; 0: off, the rewards are exactly those without priority "
        "(dimensionless).",
    )
    refusal_until: Literal["next_epoch", "next_accept"] = Field(
        "next_epoch",
        description="'time' objective: a refusal's transition closes at the robot's next decision epoch "
        "(one step, as an accept's), or at its next accept (the idle seconds of the whole chain of refusals "
        "in one reward, bootstrapped from the state it accepts in: a multi-step target).",
    )


class TrainingConfig(_Strict):
    """DQN / improved-DQN hyperparameters; defaults are the paper's Table 1."""

    learning_rate: float = Field(1e-3, gt=0, le=1, description="Adam learning rate (per gradient step).")
    replay_size: int = Field(10_000, gt=0, le=10_000_000, description="Experience pool size D (transitions).")
    greedy_prob_start: float = Field(
        0.7,
        ge=0,
        le=1,
        description="Initial greedy probability: the probability of taking the greedy action (a robot "
        "explores otherwise); the paper calls it epsilon, 'exploration value' 0.7 in Table 1 (probability).",
    )
    greedy_prob_end: float = Field(0.9995, ge=0, le=1, description="Final greedy probability (probability).")
    greedy_prob_increment: float = Field(
        1e-5, ge=0, le=1, description="Greedy probability added per decision epoch (probability per step)."
    )
    gamma: float = Field(0.9, ge=0, le=1, description="Discount (attenuation) coefficient (dimensionless).")
    batch_size: int = Field(
        128, gt=0, le=100_000, description="Sample size of a gradient step (transitions)."
    )
    learning_starts: int = Field(
        128, ge=0, le=10_000_000, description="Samples in the pool before training starts (transitions)."
    )
    train_every: int = Field(
        1,
        gt=0,
        le=10_000,
        description="A gradient step every this many decision steps; the paper trains the online net every "
        "step (decision steps).",
    )
    target_update: int = Field(
        200, gt=0, le=10_000_000, description="Steps between target-network copies (gradient steps)."
    )
    episodes: int = Field(
        6000, gt=0, le=10_000_000, description="Training episodes, one allocation cycle each (episodes)."
    )
    hidden: list[int] = Field(
        default_factory=lambda: [64, 64], description="Hidden layer sizes of the Q-network (units per layer)."
    )
    utilitarian: bool = Field(True, description="Improved-DQN switch: shared utilitarian selection (Eq. 12).")
    prioritized: bool = Field(True, description="Improved-DQN switch: prioritized replay (Eq. 13-14).")
    per_alpha: float = Field(
        1.0, ge=0, le=10, description="Priority exponent; the paper's Eq. 14 is alpha = 1 (dimensionless)."
    )
    per_beta0: float = Field(
        0.4, ge=0, le=1, description="Initial importance-sampling exponent, annealed to 1 (dimensionless)."
    )
    per_eps: float = Field(
        1e-3, gt=0, le=1, description="Small constant added to |delta|, Eq. 13 (dimensionless)."
    )
    max_next: int = Field(
        16, gt=0, le=1024, description="Candidate pairs kept for a transition's next state (pairs)."
    )
    torch_threads: int = Field(
        1, gt=0, le=256, description="torch.set_num_threads during training (threads)."
    )
    warm_start_episodes: int = Field(
        0,
        ge=0,
        le=10_000_000,
        description="Beyond the paper: the first episodes act like queue_aware (demonstrations the learner "
        "learns from, off-policy); 0 is the paper's protocol (episodes).",
    )
    work_conserving: bool = Field(
        False,
        description="Beyond the paper: a robot with a feasible task it can get never refuses; the selection "
        "(utilitarian matching or per-robot argmax) ranks tasks by Q(accept) alone and the target bootstraps "
        "from Q(accept) of the next state's candidates. False is the paper's accept/refuse choice.",
    )
    joint_target: bool = Field(
        False,
        description="Beyond the paper, with work_conserving: the improved DQN's target values the robot's "
        "pair in the greedy utilitarian joint action of its next epoch (chosen by the online network, "
        "valued by the target network) instead of the max over its stored next candidates.",
    )
    q_residual: bool = Field(
        False,
        description="Beyond the paper, reward.objective = 'time' only: Q(accept) = the accept's own time "
        "cost (its reward, -(empty drive + predicted wait) / tau_s, known in closed form) + what the "
        "network learns, which is then only the discounted value of what follows. False: the network "
        "learns all of Q.",
    )
    obs_version: Literal[2, 3] = Field(
        3,
        description="Observation schema a new training observes (rmfs_agents/mdp.py: OBS_SCHEMAS): 3 adds "
        "battery against remaining work, the charger backlog, the open work and the congestion near the task "
        "and replaces f_i by the fleet's busy share; 2 is the schema of the shipped checkpoints. A loaded "
        "checkpoint always observes its own schema (version).",
    )
    n_step: int = Field(
        1,
        ge=1,
        le=100_000,
        description="Beyond the paper: each robot's transitions are stored as n-step ones, the rewards of "
        "its next n decisions discounted as paid (gamma ** (dt / tau_s) per second under the time objective) "
        "plus the discounted value of its state n decisions later, truncated at the cycle's end (a large n: "
        "Monte-Carlo returns); 1 is the one-step target, bit for bit (decisions).",
    )
    updates_per_step: int = Field(
        1,
        gt=0,
        le=1000,
        description="Gradient steps taken each time training happens (every train_every decision steps); "
        "1 is the paper's (gradient steps).",
    )
    actors: int = Field(
        0,
        ge=0,
        le=64,
        description="Worker processes that simulate episodes side by side with a frozen copy of the weights "
        "and ship their transitions to the learner (rmfs train --actors); 0: the episodes run in the "
        "training process and learn online, the paper's loop (processes).",
    )
    device: Literal["cpu", "cuda"] = Field(
        "cpu", description="Where the learner's networks live and train (rmfs train --device)."
    )
    inference: Literal["numpy", "torch"] = Field(
        "numpy",
        description="How the Q-network is evaluated for acting: a numpy copy of the MLP (faster for its "
        "small batches) or torch.",
    )
    eval_every: int = Field(
        0,
        ge=0,
        le=10_000_000,
        description="A greedy evaluation on the held-out seeds every this many training episodes, written "
        "to eval.csv; 0: none (episodes).",
    )
    eval_early_every: int = Field(
        0,
        ge=0,
        le=10_000_000,
        description="A greedy evaluation every this many episodes up to episode eval_early_until as well "
        "(e.g. 5 up to 50, then every eval_every), so that the early part of the learning curve is seen; "
        "0: none besides eval_every's (episodes).",
    )
    eval_early_until: int = Field(
        0,
        ge=0,
        le=10_000_000,
        description="The last episode of the early evaluations every eval_early_every episodes; 0 with "
        "eval_early_every = 0 (episodes).",
    )
    eval_seeds: int = Field(
        5,
        gt=0,
        le=1000,
        description="Held-out simulation seeds of each evaluation; they never equal a training episode's "
        "seed (seeds).",
    )

    @field_validator("hidden")
    @classmethod
    def _hidden(cls, v: list[int]) -> list[int]:
        if not v or any(h <= 0 for h in v):
            raise ValueError(f"hidden must be a non-empty list of positive sizes, got {v}")
        return v

    @model_validator(mode="after")
    def _eval_schedule(self) -> TrainingConfig:
        early, until = self.eval_early_every, self.eval_early_until
        if (early == 0) != (until == 0):
            raise ValueError(
                f"eval_early_every = {early} and eval_early_until = {until}: give both (an early evaluation "
                "every eval_early_every episodes up to episode eval_early_until) or neither"
            )
        if early > until:
            raise ValueError(
                f"eval_early_every = {early} is more than eval_early_until = {until}: no early evaluation "
                "would run"
            )
        return self

    def evaluates_after(self, done: int) -> bool:
        """Whether a greedy evaluation runs once ``done`` training episodes are done (eval_* fields)."""
        if done <= 0:
            return False
        regular = self.eval_every > 0 and done % self.eval_every == 0
        early = (
            self.eval_early_every > 0 and done <= self.eval_early_until and done % self.eval_early_every == 0
        )
        return regular or early

    @property
    def evaluates(self) -> bool:
        """Whether the run makes greedy evaluations at all (``eval.csv``)."""
        return self.eval_every > 0 or self.eval_early_every > 0

    @model_validator(mode="after")
    def _joint_target(self) -> TrainingConfig:
        if self.joint_target and not self.work_conserving:
            raise ValueError(
                "joint_target = true needs work_conserving = true (the joint action's value of a robot is "
                "the Q(accept) of the pair it gets)"
            )
        return self
