"""The Figure-8 plot of a policy comparison: completion time against order size, one line per policy.

:func:`plot_figure8` draws the summary rows of :func:`rmfs_agents.experiments.compare_stats.summarise`
(``summary.csv``) as ``figure8.png``: the mean energy-neutral makespan per policy with its 95 % confidence
band (a policy cannot look fast by draining the fleet), the plain makespan as a thin dashed line of the same
colour, and the mean lower bound of every order size. Summaries without energy-neutral figures (files of an
older version) are drawn on the plain makespan, and the axis says so.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_figure8"]


def plot_figure8(summary: list[dict[str, Any]], path: str | Path) -> Path:
    """Figure-8-style PNG: mean completion time against order size per policy, 95 % CI bands, the bound.

    Drawn on its own Agg canvas (``matplotlib.figure.Figure``), not through pyplot: matplotlib's global
    backend, and so the plots of a notebook, are left alone.

    Args:
        summary: Rows of :func:`rmfs_agents.experiments.compare_stats.summarise`.
        path: The PNG file to write.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4.5), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    policies = list(dict.fromkeys(r["policy"] for r in summary))
    neutral = any(np.isfinite(_num(r.get("en_makespan_mean"))) for r in summary)
    key = "en_makespan" if neutral else "makespan"
    for p in policies:
        rs = sorted((r for r in summary if r["policy"] == p), key=lambda r: r["n_tasks"])
        x = np.array([r["n_tasks"] for r in rs], dtype=float)
        y = np.array([_num(r.get(f"{key}_mean")) for r in rs])
        ci = np.nan_to_num(np.array([_num(r.get(f"{key}_ci95")) for r in rs]))
        (line,) = ax.plot(x, y, marker="o", label=p)
        ax.fill_between(x, y - ci, y + ci, color=line.get_color(), alpha=0.2, linewidth=0)
        if neutral:  # the plain makespan beside it
            plain = np.array([_num(r.get("makespan_mean")) for r in rs])
            ax.plot(x, plain, color=line.get_color(), linestyle=":", linewidth=1)
    ns = sorted({r["n_tasks"] for r in summary})
    bound = [np.nanmax([r["bound_mean"] for r in summary if r["n_tasks"] == n] + [np.nan]) for n in ns]
    if np.isfinite(bound).any():
        ax.plot(ns, bound, color="black", linestyle="--", linewidth=1, label="lower bound")
    ax.set_xlabel("order size (tasks per allocation cycle, orders.n_tasks)")
    ax.set_ylabel(
        "energy-neutral time to complete all tasks (s)\n(dotted: plain makespan)"
        if neutral
        else "time to complete all tasks (s)"
    )
    ax.set_title("Task allocation time by order size (cf. paper Fig. 8)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    return path


def _num(x: Any) -> float:
    """``x`` as a float; NaN for ``None`` or an empty CSV cell."""
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")
