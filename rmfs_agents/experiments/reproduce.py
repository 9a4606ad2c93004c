"""Reproducible shipping: a shipped checkpoint's training logs, and a retrained prefix compared with them.

A shipped checkpoint ``rmfs_agents/data/<name>.pt`` comes with the logs of the run that made it, next to
it: ``<name>.history.csv`` (one row per training episode, :data:`~rmfs_agents.experiments.run_folder.
CSV_FIELDS`) and ``<name>.eval.csv`` (its held-out evaluations; :func:`shipped_logs`). The checkpoint
stores the recipe itself: the algorithm and the whole scenario and training config, seed included
(:func:`recipe`). :func:`retrain_prefix` runs that recipe again for its first ``N`` episodes on this
machine and :func:`compare_logs` compares the per-episode rows, every column but ``wall_s``, as the CSV
files hold them (losses to 8 decimals, revenues to 6, makespans, conflicts, greedy probability and the
gradient-step count): the same recipe on the same code gives the same text, bit for bit.

What reproduces across machines and what need not (``rmfs_agents/data/README.md``): the simulation and
every seed are pure functions of the config (numpy's generators are platform-independent), so the cycles
of the first episodes, which the warm start's demonstrations or the first weights decide, are the same
everywhere; torch's float sums are not (another CPU's vector width, another BLAS or thread count sums in
another order), so the weights drift by rounding after many gradient steps and, once a greedy decision
flips, the rest of the history differs. :func:`compare_logs` names the first episodes and columns that
differ, so a drift can be told from a change of recipe or code.

``python -m rmfs_agents.experiments.reproduce CHECKPOINT --episodes N [--out DIR]`` retrains the prefix
and compares it with the shipped history (exit status 0: identical, 1: different, 2: bad input).
"""

from __future__ import annotations

import csv
import sys
import tempfile
from pathlib import Path
from typing import Any

from rmfs_agents.overrides import UsageError

__all__ = [
    "LOGS_NOT_SHIPPED",
    "compare_logs",
    "main",
    "recipe",
    "retrain_prefix",
    "shipped_logs",
]

#: Shipped checkpoints whose logs were not kept: none since the checkpoints were trained anew on 2026-12-24
#: (``rmfs_agents/data/README.md``); a checkpoint shipped without its logs would have to be named here.
LOGS_NOT_SHIPPED: frozenset[str] = frozenset()
#: Columns never compared: the wall time of an episode or evaluation.
_UNCOMPARED = frozenset({"wall_s"})


def shipped_logs(checkpoint: str | Path) -> dict[str, Path | None]:
    """The training logs shipped next to ``checkpoint``: ``{"history": path or None, "eval": path or None}``.

    For ``data/<name>.pt`` they are ``data/<name>.history.csv`` and ``data/<name>.eval.csv``.
    """
    path = Path(checkpoint)
    logs = {kind: path.with_suffix(f".{kind}.csv") for kind in ("history", "eval")}
    return {kind: (p if p.is_file() else None) for kind, p in logs.items()}


def recipe(checkpoint: str | Path) -> tuple[Any, str, int]:
    """The recipe stored in ``checkpoint``: ``(scenario config, algorithm, episodes)``.

    Raises:
        CheckpointError: The file is not a readable checkpoint, or stores no scenario or algorithm.
    """
    from policies.learning.checkpoint import CheckpointError, load_checkpoint
    from rmfs_agents.config import build_config

    state = load_checkpoint(checkpoint)
    if not state.get("scenario") or not state.get("algo"):
        raise CheckpointError(f"checkpoint {str(checkpoint)!r} stores no scenario or algorithm to retrain")
    schema = state.get("observation_schema") or {}
    if "obs_version" not in state["scenario"].get("training", {}) and "version" in schema:
        # trained before training.obs_version existed: it observed the schema it stores
        config = build_config(state["scenario"], **{"training.obs_version": int(schema["version"])})
    else:
        config = build_config(state["scenario"])
    return config, str(state["algo"]), int(config.training.episodes)


def retrain_prefix(
    checkpoint: str | Path, episodes: int, out_dir: str | Path, *, seed: int | None = None
) -> Path:
    """Run the recipe stored in ``checkpoint`` for its first ``episodes`` episodes into ``out_dir``.

    The run is the recipe's own (the stored config, its seed, its actor count), cut after ``episodes``
    episodes; an episode's cycle and learning do not depend on the run's length, so its history is the
    first rows of the full run's. (The held-out seeds of its evaluations skip the seeds of the prefix's
    training episodes only, not the full run's: they differ only if one of the full run's later training
    seeds collided with a held-out one.)

    Args:
        checkpoint: A checkpoint with its stored scenario (a shipped ``policy.pt``).
        episodes: How many of the first episodes to run.
        out_dir: A new output folder (see :func:`~rmfs_agents.experiments.training.train`).
        seed: Another run seed instead of the recipe's (to see that a history is not the same for all).

    Returns:
        The folder, holding ``history.csv`` (and ``eval.csv`` if the recipe evaluates in the prefix).
    """
    from rmfs_agents.config import build_config
    from rmfs_agents.experiments.training import train

    config, algo, _ = recipe(checkpoint)
    if seed is not None:
        config = build_config(config, seed=seed)
    train(config, algo, episodes, out_dir, progress=False, checkpoint_every=episodes)
    return Path(out_dir)


def _rows(path: Path, episodes: int, offset: int) -> dict[int, dict[str, str]]:
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {int(r["episode"]): r for r in rows if int(r["episode"]) < episodes + offset}


def compare_logs(
    reference: str | Path, retrained: str | Path, episodes: int, *, limit: int = 10
) -> list[str]:
    """Differences between two logs of the same kind over the first ``episodes`` episodes (``[]``: none).

    Both files are ``history.csv`` (rows of episodes ``0 .. episodes - 1``) or both ``eval.csv`` (rows
    after ``1 .. episodes`` episodes). Every column both files have is compared as text, except
    ``wall_s``; a column only one of them has (a file of an earlier version) is named once.

    Args:
        reference: The shipped (or first) log.
        retrained: The log of the retrained prefix.
        episodes: The episodes of the prefix.
        limit: At most this many differences are listed (the first, in episode order).

    Returns:
        Lines such as ``"episode 12: mean_loss 0.00123456 != 0.00123457"``.
    """
    reference, retrained = Path(reference), Path(retrained)
    with reference.open(newline="") as fh:
        is_eval = "return" in (csv.DictReader(fh).fieldnames or [])
    offset = 1 if is_eval else 0
    ref, new = _rows(reference, episodes, offset), _rows(retrained, episodes, offset)
    out: list[str] = []
    first_ref, first_new = next(iter(ref.values()), {}), next(iter(new.values()), {})
    columns = [c for c in first_ref if c in first_new and c not in _UNCOMPARED]
    for c in sorted(set(first_ref) ^ set(first_new)):
        out.append(f"column {c}: only in {reference.name if c in first_ref else retrained.name}")
    for e in sorted(set(ref) | set(new)):
        if e not in ref or e not in new:
            out.append(f"episode {e}: a row only in {reference.name if e in ref else retrained.name}")
            continue
        out += [f"episode {e}: {c} {ref[e][c]} != {new[e][c]}" for c in columns if ref[e][c] != new[e][c]]
        if len(out) >= limit:
            break
    return out[:limit]


def main(argv: list[str] | None = None) -> int:
    """Retrain a checkpoint's prefix and compare it with the history shipped next to it."""
    from rmfs_agents.overrides import CommandParser, positive_int

    p = CommandParser(
        prog="python -m rmfs_agents.experiments.reproduce", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("checkpoint", type=Path, help="a checkpoint with its logs next to it (<name>.history.csv)")
    p.add_argument("--episodes", type=positive_int, default=20, help="episodes of the prefix (default 20)")
    p.add_argument("--out", type=Path, default=None, help="where the prefix is trained (default: a temp dir)")
    try:
        args = p.parse_args(argv)
        logs = shipped_logs(args.checkpoint)
        if logs["history"] is None:
            raise UsageError(
                f"{str(args.checkpoint)!r} has no {args.checkpoint.with_suffix('.history.csv').name} next to "
                "it to compare with"
            )
        with tempfile.TemporaryDirectory(prefix="rmfs-reproduce-") as tmp:
            out = retrain_prefix(args.checkpoint, args.episodes, args.out or Path(tmp) / "prefix")
            diffs = compare_logs(logs["history"], out / "history.csv", args.episodes)
            if logs["eval"] is not None and (out / "eval.csv").is_file():
                diffs += compare_logs(logs["eval"], out / "eval.csv", args.episodes)
    except ValueError as exc:
        print(f"reproduce: error: {exc}", file=sys.stderr)
        return 2
    for line in diffs:
        print(line)
    print(
        f"first {args.episodes} episodes: {'identical' if not diffs else 'DIFFERENT'} (wall_s not compared)"
    )
    return 1 if diffs else 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
