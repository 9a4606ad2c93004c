"""The PNG plots of a training run: loss and revenue per episode (``history.csv``), greedy evaluations.

The figures are drawn on their own Agg canvas (``matplotlib.figure.Figure``), not through pyplot:
matplotlib's global backend, and so the plots of a notebook, are left alone.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

__all__ = ["plot_eval", "plot_history"]


def plot_eval(csv_path: Path, out_dir: Path, algo: str) -> Path:
    """Write ``eval.png``: the held-out greedy return, the plain makespan's dotted, the Eq. 7 revenue beside.

    The return is minus the energy-neutral makespan; an ``eval.csv`` written before that column existed
    is drawn with the plain makespan, and the legend says so.

    Args:
        csv_path: An ``eval.csv`` of :func:`~rmfs_agents.experiments.training.train` (at least one row).
        out_dir: Where the PNG goes.
        algo: Algorithm name for the title.

    Returns:
        The path of ``eval.png``.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    with open(csv_path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    ep = np.array([int(r["episode"]) for r in rows])
    plain = -np.array([float(r["makespan_s"]) for r in rows])
    neutral = np.array(
        [
            -float(r["energy_neutral_makespan_s"]) if r.get("energy_neutral_makespan_s") else np.nan
            for r in rows
        ]
    )
    fig = Figure(figsize=(7, 4))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    if np.isfinite(neutral).any():
        ax.plot(ep, neutral, marker="o", lw=1.2, label="return = - energy-neutral makespan (s)")
        ax.plot(ep, plain, color="tab:blue", lw=1, ls=":", label="- makespan, plain (s)")
    else:
        ax.plot(
            ep, plain, marker="o", lw=1.2, label="return = - makespan, plain (eval.csv has no energy-neutral)"
        )
    ax.set_xlabel("training episodes")
    ax.set_ylabel("greedy return on held-out seeds (- s)")
    ax2 = ax.twinx()
    ax2.plot(
        ep,
        [float(r["total_revenue"]) for r in rows],
        color="tab:orange",
        lw=1,
        ls="--",
        label="Eq. 7 revenue",
    )
    ax2.set_ylabel("total revenue (sum of Eq. 7)")
    ax.set_title(f"{algo}: greedy evaluation on {rows[0]['seeds']} held-out seeds")
    lines = ax.get_lines() + ax2.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], loc="lower right", fontsize=8)
    fig.tight_layout()
    path = Path(out_dir) / "eval.png"
    fig.savefig(path, dpi=90)
    return path


def plot_history(csv_path: Path, out_dir: Path, algo: str, window: int = 100) -> list[Path]:
    """Write ``loss.png`` (Figure 5 for DQN, 6 for improved DQN) and ``revenue.png`` (Figure 7).

    Args:
        csv_path: A ``history.csv`` of :func:`~rmfs_agents.experiments.training.train`.
        out_dir: Where the PNGs go.
        algo: Algorithm name for the titles.
        window: Moving-average window drawn over the raw curves.

    Returns:
        The paths of the PNGs written (none for a CSV without rows).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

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
        fig = Figure(figsize=(7, 4))
        FigureCanvasAgg(fig)
        ax = fig.subplots()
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
        paths.append(path)
    return paths
