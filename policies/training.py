"""The training loop: episodes of the real :class:`~rmfs_agents.model.RMFSModel` with a learning policy.

``rmfs train --algo improved_dqn|dqn [--episodes N] [--seed S] [--config FILE] [--set key=value ...]
--out DIR [--resume]`` (entry point :func:`train_main`; Python: :func:`train`) writes into ``DIR``:

* ``history.csv``: one row per episode (episode, total revenue, mean loss, epsilon, makespan, conflicts,
  wall seconds, ...), appended and flushed as the run goes;
* ``checkpoint.pt``: the full training state, written atomically (tmp file + ``os.replace``) every
  ``--checkpoint-every`` episodes and at the end: scenario config, observation schema, format version,
  networks, optimizer, replay buffer, RNG states (numpy, torch, python) and the episode counter;
* ``policy.pt``: the same without optimizer and replay (small; what ``RMFSModel(checkpoint=...)`` needs);
* ``loss.png`` and ``revenue.png``: the curves of the paper's Figures 5/6 (loss) and 7 (total revenue).

Episode ``e`` simulates the scenario with seed ``SeedSequence([seed, e])``, so every episode is a new
allocation cycle and a run is a pure function of ``(config, algo, episodes)``. ``--resume`` after a crash
or ``kill -9`` restarts from the last checkpoint, drops the CSV rows written after it and replays the
lost episodes; the final weights are identical to an uninterrupted run's.
"""

from __future__ import annotations

import argparse
import csv
import random
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from policies.dqn import DQNLearner, DQNPolicy, ImprovedDQNPolicy, load_checkpoint
from rmfs_agents.config import ConfigError, ScenarioConfig, build_config, parse_value

__all__ = ["ALGOS", "CSV_FIELDS", "check_compatible", "episode_seed", "plot_history", "train", "train_main"]

ALGOS: dict[str, type[DQNLearner]] = {"improved_dqn": ImprovedDQNPolicy, "dqn": DQNPolicy}
CSV_FIELDS = (
    "episode",
    "total_revenue",
    "mean_loss",
    "epsilon",
    "makespan_s",
    "conflicts",
    "wall_s",
    "complete",
    "decision_epochs",
    "updates",
)
#: Config keys that may differ between a checkpoint and the run resuming it.
_RESUMABLE = {"training.episodes", "policy", "policy_kwargs"}


def episode_seed(seed: int, episode: int) -> int:
    """The simulation seed of ``episode`` in a run seeded ``seed``."""
    return int(np.random.SeedSequence([seed, episode]).generate_state(1, dtype=np.uint32)[0])


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and key != "policy_kwargs":
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def check_compatible(saved: dict[str, Any], config: ScenarioConfig, algo: str, source: str) -> None:
    """Raise a ValueError naming every setting in which ``config``/``algo`` differ from a checkpoint's.

    Raises:
        ValueError: The algorithm or any scenario/training setting (except the episode count) differs.
    """
    if saved.get("algo") != algo:
        raise ValueError(f"{source}: was trained with --algo {saved.get('algo')!r}, not {algo!r}")
    old, new = _flatten(saved.get("scenario") or {}), _flatten(config.to_dict())
    diffs = [
        f"{k}: checkpoint {old.get(k)!r} != now {new.get(k)!r}"
        for k in sorted(set(old) | set(new))
        if k not in _RESUMABLE and old.get(k) != new.get(k)
    ]
    if diffs:
        raise ValueError(f"{source}: incompatible scenario: " + "; ".join(diffs))


def _rng_states() -> dict[str, Any]:
    return {
        "numpy": np.random.get_state(legacy=False),
        "torch": torch.get_rng_state(),
        "python": random.getstate(),
    }


def _set_rng_states(states: dict[str, Any]) -> None:
    np.random.set_state(states["numpy"])
    torch.set_rng_state(states["torch"])
    py = states["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))


def _read_rows(csv_path: Path, upto: int) -> list[dict[str, str]]:
    if not csv_path.is_file():
        return []
    with open(csv_path, newline="") as fh:
        return [row for row in csv.DictReader(fh) if int(row["episode"]) < upto]


def train(
    config: ScenarioConfig,
    algo: str,
    episodes: int,
    out_dir: Path,
    resume: bool = False,
    progress: bool = True,
    *,
    checkpoint_every: int = 10,
) -> dict[str, Any]:
    """Train ``algo`` on ``config`` for ``episodes`` episodes (in total, counting resumed ones).

    Args:
        config: The scenario; ``config.training`` holds the hyperparameters (Table 1 by default).
        algo: ``"improved_dqn"`` or ``"dqn"``.
        episodes: Total episodes of the run.
        out_dir: Output folder (CSV, checkpoints, plots).
        resume: Continue from ``out_dir/checkpoint.pt`` if it exists.
        progress: Show a progress bar (episode, revenue, loss, epsilon, ETA).
        checkpoint_every: Episodes between checkpoints (the final one is always written).

    Returns:
        A summary: paths, episodes run, updates, wall seconds and the last CSV row.

    Raises:
        ValueError: Unknown ``algo``; ``out_dir`` holds a checkpoint and ``resume`` is False; the
            checkpoint is incompatible with ``config``/``algo`` (the message names the mismatch).
    """
    if algo not in ALGOS:
        raise ValueError(f"train: unknown algo {algo!r}; choose one of {', '.join(ALGOS)}")
    config = build_config(config, **{"training.episodes": int(episodes)})
    torch.set_num_threads(config.training.torch_threads)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ckpt_path, policy_path, csv_path = (
        out_dir / "checkpoint.pt",
        out_dir / "policy.pt",
        out_dir / "history.csv",
    )
    learner = ALGOS[algo](
        learning=True, training=config.training, seed=config.seed, scenario=config.to_dict()
    )
    start, prior_wall = 0, 0.0
    if ckpt_path.is_file():
        if not resume:
            raise ValueError(
                f"train: {str(ckpt_path)!r} exists; pass resume=True (--resume) or use a new --out"
            )
        state = load_checkpoint(ckpt_path)
        check_compatible(state, config, algo, f"checkpoint {str(ckpt_path)!r}")
        learner.load_state_dict(state)
        _set_rng_states(state["rng_states"])
        start, prior_wall = int(state["episode"]), float(state.get("wall_s", 0.0))
    rows = _read_rows(csv_path, start)
    with open(csv_path, "w", newline="") as fh:  # drop rows of episodes lost after the checkpoint
        writer = csv.DictWriter(fh, fieldnames=CSV_FIELDS)
        writer.writeheader()
        writer.writerows(rows)

    def checkpoint(episode: int, wall: float) -> None:
        extra = {"episode": episode, "wall_s": wall}
        learner.save(ckpt_path, include_replay=True, rng_states=_rng_states(), **extra)
        learner.save(policy_path, include_replay=False, **extra)

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=episodes, initial=start, desc=f"train {algo}", unit="ep", dynamic_ncols=True)
    t_run = time.perf_counter()
    last: dict[str, Any] = {}
    from rmfs_agents.model import RMFSModel  # late: the model imports the policy registry

    with open(csv_path, "a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CSV_FIELDS)
        for episode in range(start, episodes):
            t0 = time.perf_counter()
            model = RMFSModel(config, policy=learner, seed=episode_seed(config.seed, episode))
            summary = model.run()
            model.close()
            losses = learner.pop_losses()
            last = {
                "episode": episode,
                "total_revenue": round(summary["total_revenue"], 6),
                "mean_loss": round(float(np.mean(losses)), 8) if losses else "",
                "epsilon": round(learner.greedy_prob, 6),
                "makespan_s": summary["makespan_s"],
                "conflicts": summary["conflicts"],
                "wall_s": round(time.perf_counter() - t0, 4),
                "complete": int(summary["complete"]),
                "decision_epochs": summary["decision_epochs"],
                "updates": learner.updates,
            }
            writer.writerow(last)
            fh.flush()
            done = episode + 1
            if done % checkpoint_every == 0 or done == episodes:
                checkpoint(done, prior_wall + time.perf_counter() - t_run)
            if bar is not None:
                bar.set_postfix(
                    revenue=f"{last['total_revenue']:.1f}",
                    loss=last["mean_loss"] or "-",
                    eps=f"{last['epsilon']:.4f}",
                    refresh=False,
                )
                bar.update(1)
    if bar is not None:
        bar.close()
    plots = plot_history(csv_path, out_dir, algo)
    return {
        "algo": algo,
        "episodes": episodes,
        "resumed_from": start,
        "updates": learner.updates,
        "wall_s": prior_wall + time.perf_counter() - t_run,
        "checkpoint": str(ckpt_path),
        "policy": str(policy_path),
        "csv": str(csv_path),
        "plots": [str(p) for p in plots],
        "last": last,
    }


def plot_history(csv_path: Path, out_dir: Path, algo: str, window: int = 100) -> list[Path]:
    """Write ``loss.png`` (Figure 5 for DQN, 6 for improved DQN) and ``revenue.png`` (Figure 7).

    Args:
        csv_path: A ``history.csv`` of :func:`train`.
        out_dir: Where the PNGs go.
        algo: Algorithm name for the titles.
        window: Moving-average window drawn over the raw curves.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(csv_path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return []
    ep = np.array([int(r["episode"]) for r in rows])
    curves = {
        "loss": np.array([float(r["mean_loss"]) if r["mean_loss"] else np.nan for r in rows]),
        "revenue": np.array([float(r["total_revenue"]) for r in rows]),
    }
    figure = {"loss": "Figure 6" if algo == "improved_dqn" else "Figure 5", "revenue": "Figure 7"}
    label = {"loss": "mean loss per episode", "revenue": "total revenue (sum of Eq. 7)"}
    paths = []
    for key, y in curves.items():
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.plot(ep, y, lw=0.6, alpha=0.5, label="per episode")
        w = min(window, len(y))
        if w > 1:
            valid = np.nan_to_num(y)
            ma = np.convolve(valid, np.ones(w) / w, mode="valid")
            ax.plot(ep[w - 1 :], ma, lw=1.5, label=f"{w}-episode moving average")
        ax.set_xlabel("episode")
        ax.set_ylabel(label[key])
        ax.set_title(f"{figure[key]}-style: {label[key]} of {algo}")
        ax.legend()
        fig.tight_layout()
        path = Path(out_dir) / f"{key}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths


def build_parser() -> argparse.ArgumentParser:
    """The ``rmfs train`` argument parser."""
    p = argparse.ArgumentParser(
        prog="rmfs train", description="Train DQN / improved DQN inside the RMFS model."
    )
    p.add_argument("--algo", required=True, choices=sorted(ALGOS), help="learning policy")
    p.add_argument("--episodes", type=int, default=None, help="total episodes (default: training.episodes)")
    p.add_argument("--seed", type=int, default=None, help="run seed (default: the config's)")
    p.add_argument("--config", type=Path, default=None, help="scenario file (TOML, YAML or JSON)")
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a setting, e.g. training.learning_rate=0.0005 or n_robots=20",
    )
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    p.add_argument("--checkpoint-every", type=int, default=10, help="episodes between checkpoints")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def train_main(argv: list[str] | None = None) -> int:
    """``rmfs train`` entry point; returns the exit status (2 on a usage or config error)."""
    args = build_parser().parse_args(argv)
    try:
        overrides: dict[str, Any] = {}
        for item in args.sets:
            key, sep, value = item.partition("=")
            if not sep:
                raise ConfigError(f"--set expects KEY=VALUE, got {item!r}")
            overrides[key.strip()] = parse_value(value.strip())
        if args.seed is not None:
            overrides["seed"] = args.seed
        config = (
            ScenarioConfig.load(args.config, **overrides) if args.config else build_config(None, **overrides)
        )
        episodes = args.episodes if args.episodes is not None else config.training.episodes
        result = train(
            config,
            args.algo,
            episodes,
            args.out,
            resume=args.resume,
            progress=not args.no_progress,
            checkpoint_every=max(1, args.checkpoint_every),
        )
    except ValueError as exc:
        print(f"rmfs train: error: {exc}", file=sys.stderr)
        return 2
    last = result["last"]
    print(
        f"trained {args.algo} for {result['episodes']} episodes ({result['updates']} updates, "
        f"{result['wall_s']:.1f} s); last revenue {last.get('total_revenue', '-')}; policy: {result['policy']}"
    )
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(train_main())
