"""Train sb3-contrib's MaskablePPO on ``rmfs/Dispatch-v0``; compare its makespan with the project's policies.

A policy trained by a well-known library on the Gymnasium environment of :mod:`rmfs_agents.envs` (one
central dispatcher; per robot refuse or accept one of its ``k`` cheapest candidates, under the action
mask). After training, the policy (deterministic, masked) and the policies ``greedy``, ``market`` and
``queue_aware`` run the same scenario on the same evaluation seeds; the script prints one row per seed and
the means. ``docs/rl.md`` explains the environment, ``docs/results.md`` records a run.

Run (the ``rl`` extra: gymnasium, pettingzoo, stable-baselines3, sb3-contrib)::

    .venv/bin/python examples/sb3_maskable_ppo.py --timesteps 20000 --seeds 100-109 --json out/ppo.json

The default scenario is small (4 robots, 30 tasks, a 3 x 4 block warehouse, 3 stations), so that training
takes minutes on a CPU; ``--set KEY=VALUE`` changes it like ``rmfs run --set``. Training episodes use
seeds ``--train-seed``, ``--train-seed + 1``, ...; keep the evaluation seeds apart from them. Bad input
exits with status 2 and one paragraph.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

SMALL = {"n_robots": 4, "n_tasks": 30, "block_rows": 3, "block_cols": 4, "n_stations": 3}
BASELINES = ("greedy", "market", "queue_aware")


class _Usage(ValueError):
    """Bad command-line input (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one paragraph, no usage dump
        raise _Usage(f"{self.prog}: {message}")


def parse_seeds(text: str) -> list[int]:
    """``"100-104"``, ``"1,2,5"`` or both (``"0-4,10"``) as a list of seeds, as ``rmfs compare`` reads them.

    Raises:
        ValueError: Not a range or list of whole numbers >= 0.
    """
    from rmfs_agents.experiments.backends import parse_seeds as seeds_of

    try:
        return seeds_of(text, "--seeds")
    except ValueError:
        raise _Usage(
            f"--seeds = {text!r}: expected a range like 100-109 or a list like 1,2,3 of seeds >= 0 (or both)"
        ) from None


def _progress_callback(bar):
    """A stable-baselines3 callback that counts the training's timesteps on ``bar``."""
    from stable_baselines3.common.callbacks import BaseCallback

    class _Progress(BaseCallback):
        def _on_step(self) -> bool:
            bar.set(min(self.num_timesteps, bar.total or self.num_timesteps))
            return True

    return _Progress()


def train(
    timesteps: int,
    *,
    k: int = 4,
    train_seed: int = 0,
    overrides: dict[str, Any] | None = None,
    n_steps: int = 256,
    verbose: int = 0,
    progress: bool = False,
):
    """A MaskablePPO policy trained for ``timesteps`` dispatcher steps (decision epochs) on the scenario.

    ``n_steps`` steps are collected per update (at least one rollout is collected whatever ``timesteps``).
    With ``progress``, the timesteps are counted on stderr (a bar on a terminal, a line every few seconds
    elsewhere: :mod:`rmfs_agents.experiments.progress`).
    """
    import gymnasium
    import torch
    from sb3_contrib import MaskablePPO

    import rmfs_agents.envs  # noqa: F401  (registers rmfs/Dispatch-v0)
    from rmfs_agents.experiments.progress import Progress

    torch.manual_seed(train_seed)
    env = gymnasium.make("rmfs/Dispatch-v0", k=k, **{**(overrides or {}), "seed": train_seed})
    model = MaskablePPO(
        "MlpPolicy",
        env,
        n_steps=n_steps,
        batch_size=min(64, n_steps),
        n_epochs=5,
        gamma=0.99,
        learning_rate=3e-4,
        seed=train_seed,
        device="cpu",
        verbose=verbose,
    )
    with Progress(timesteps, "sb3_maskable_ppo: training", "timesteps", enabled=progress) as bar:
        model.learn(total_timesteps=timesteps, callback=_progress_callback(bar) if progress else None)
    return model


def evaluate(
    policy, seeds: list[int], *, k: int = 4, overrides: dict[str, Any] | None = None, progress: bool = False
) -> list[dict]:
    """Makespan of the trained ``policy`` and of each baseline on every seed (one row per seed).

    With ``progress``, the finished seeds are counted on stderr.
    """
    from rmfs_agents import RMFSModel
    from rmfs_agents.envs import RMFSDispatchEnv
    from rmfs_agents.experiments.progress import Progress

    bar = Progress(len(seeds), "sb3_maskable_ppo: evaluation", "seeds", enabled=progress)

    overrides = dict(overrides or {})
    env = RMFSDispatchEnv(k=k, **overrides)
    rows = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            action, _ = policy.predict(obs, action_masks=env.action_masks(), deterministic=True)
            obs, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
        s = env.model.summary()
        row = {"seed": seed, "maskable_ppo": s["makespan_s"], "maskable_ppo_conflicts": s["conflicts"]}
        env.reset(seed=seed)  # reference without learning: every robot accepts its cheapest candidate
        done = False
        while not done:
            choices = env.action_masks().reshape(env.driver.n_robots, -1)[:, 1].astype(np.int64)
            done = any(env.step(choices)[2:4])
        row["cheapest_candidate"] = env.model.summary()["makespan_s"]
        for name in BASELINES:
            row[name] = RMFSModel(policy=name, seed=seed, **overrides).run()["makespan_s"]
        rows.append(row)
        bar.update(1, seed=seed)
    bar.close()
    env.close()
    return rows


def means(rows: list[dict]) -> dict[str, float | None]:
    """Mean makespan per policy (``None`` if a run of that policy did not complete)."""
    out: dict[str, float | None] = {}
    for name in ("maskable_ppo", "cheapest_candidate", *BASELINES):
        values = [r[name] for r in rows]
        out[name] = None if any(v is None for v in values) else float(np.mean(values))
    return out


def main(argv: list[str] | None = None) -> int:
    """Command line: train, evaluate, print the table (and write ``--json``); 2 on bad input."""
    parser = _Parser(prog="sb3_maskable_ppo.py", description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=20_000, help="training steps (decision epochs)")
    parser.add_argument("--seeds", default="100-109", help="evaluation seeds: 100-109 or 1,2,3")
    parser.add_argument("--train-seed", type=int, default=0, help="seed of training (model and episodes)")
    parser.add_argument("--k", type=int, default=4, help="candidate tasks per robot")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scenario override")
    parser.add_argument("--json", type=Path, help="write the rows, means and settings as JSON")
    parser.add_argument("--save", type=Path, help="save the trained policy (a .zip of stable-baselines3)")
    parser.add_argument("--load", type=Path, help="evaluate this saved policy instead of training one")
    parser.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress on stderr (else a bar on a terminal, a line every few seconds in a log)",
    )
    try:
        args = parser.parse_args(argv)
        from rmfs_agents.config import build_config
        from rmfs_agents.envs.core import check_k
        from rmfs_agents.overrides import check_output_file, parse_overrides

        if args.timesteps < 1:
            raise _Usage(f"--timesteps = {args.timesteps}: expected a whole number >= 1")
        if args.train_seed < 0:
            raise _Usage(f"--train-seed = {args.train_seed}: expected a whole number >= 0")
        check_k(args.k)
        seeds = parse_seeds(args.seeds)
        overrides = {**SMALL, **parse_overrides(args.set)}
        build_config(None, **overrides)  # refuse a bad setting before training
        for option, path in (("--json", args.json), ("--save", args.save)):
            if path is not None:
                check_output_file(path, option)
        if args.load is not None and not args.load.is_file():
            raise _Usage(f"--load = {str(args.load)!r}: no such file (a policy saved with --save)")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    if args.load is not None:
        from sb3_contrib import MaskablePPO

        policy = MaskablePPO.load(args.load, device="cpu")
        args.timesteps = int(policy.num_timesteps)
    else:
        policy = train(
            args.timesteps,
            k=args.k,
            train_seed=args.train_seed,
            overrides=overrides,
            progress=not args.no_progress,
        )
    train_s = time.perf_counter() - t0
    if args.save is not None:
        policy.save(args.save)
    rows = evaluate(policy, seeds, k=args.k, overrides=overrides, progress=not args.no_progress)
    avg = means(rows)
    names = ("maskable_ppo", "cheapest_candidate", *BASELINES)
    how = f"loaded from {args.load}" if args.load is not None else f"trained in {train_s:.0f} s"
    print(f"MaskablePPO, {args.timesteps} steps, {how}; makespan (s) per evaluation seed")
    print("seed  " + "  ".join(f"{n:>18}" for n in names))
    for r in rows:
        print(f"{r['seed']:>4}  " + "  ".join(f"{str(r[n]):>18}" for n in names))
    print("mean  " + "  ".join(f"{'-' if avg[n] is None else f'{avg[n]:.1f}':>18}" for n in names))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        settings = {"timesteps": args.timesteps, "train_seed": args.train_seed, "k": args.k, "seeds": seeds}
        payload = {"settings": settings, "scenario": overrides, "train_s": train_s, "rows": rows}
        args.json.write_text(json.dumps({**payload, "means": avg}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
