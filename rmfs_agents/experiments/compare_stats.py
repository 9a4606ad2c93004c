"""The numbers of a policy comparison: t intervals, paired differences, the summary table and its text.

:func:`summarise` turns the tidy run rows of a comparison (``runs.csv``, :mod:`.compare`) into one row per
policy and order size: means with 95 % t confidence intervals (:func:`t_interval`), and the paired
difference against the reference policy with the paper's picking-efficiency improvement
``(T_ref - T_policy) / T_ref``. :func:`summary_markdown` writes those rows as the markdown table of
``summary.md``; :func:`incomplete_warning` names the runs left out of the statistics. Pure functions of
the rows: nothing here runs a model or writes a file.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["SUMMARY_COLUMNS", "incomplete_warning", "summarise", "summary_markdown", "t_interval"]

#: Columns of ``summary.csv``.
SUMMARY_COLUMNS = [
    "policy",
    "n_tasks",
    "n",
    "incomplete",
    "makespan_mean",
    "makespan_ci95",
    "bound_mean",
    "gap_mean",
    "gap_ci95",
    "throughput_mean",
    "revenue_mean",
    "utilisation_mean",
    "conflicts_mean",
    "reference",
    "diff_mean",
    "diff_ci95",
    "improvement_mean",
    "improvement_ci95",
    "improvement_of_means",
    "en_makespan_mean",
    "en_makespan_ci95",
    "en_diff_mean",
    "en_diff_ci95",
    "en_improvement_mean",
    "en_improvement_ci95",
    "en_improvement_of_means",
    "borrowed_mean",
]

#: The energy-neutral makespan of a run (``energy_neutral_makespan_s``: the makespan plus the charger time to
#: give back what the cycle borrowed from the fleet's batteries); the ``en_`` columns are over it.
EN_KEY = "energy_neutral_makespan_s"


def t_interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float]:
    """Mean and half-width of the two-sided t confidence interval of ``values``.

    Args:
        values: The sample; NaN values are left out.
        level: The confidence level (0.95: a 95 % interval).

    Returns:
        ``(mean, half_width)``; the half-width is NaN for fewer than two values, both are NaN for none.
    """
    from scipy import stats

    x = np.asarray([v for v in values if v == v], dtype=np.float64)  # drop NaN
    if len(x) == 0:
        return float("nan"), float("nan")
    mean = float(x.mean())
    if len(x) < 2:
        return mean, float("nan")
    half = float(stats.t.ppf(0.5 + level / 2, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x)))
    return mean, half


def summarise(runs: list[dict[str, Any]], reference: str = "market") -> list[dict[str, Any]]:
    """Per policy and order size: means, 95 % t-CIs, and the paired comparison with ``reference``.

    The paired comparison matches runs by seed: ``diff = T_ref - T_policy`` and the paper's
    picking-efficiency improvement ``(T_ref - T_policy) / T_ref``, each with its mean and CI over seeds;
    ``improvement_of_means`` is ``(mean T_ref - mean T_policy) / mean T_ref``. The same figures over the
    energy-neutral makespan (:data:`EN_KEY`) are the ``en_`` columns: a policy cannot win those by
    draining the fleet (``borrowed_mean``: the battery %-points the cycle borrowed, summed over robots).

    Incomplete runs (``complete`` false) have no makespan: they are counted in ``incomplete`` (``n``
    counts every run) and left out of every per-cycle statistic; a seed enters the paired comparison
    only when both its runs are complete. The lower bound, a property of the scenario, is over all runs.

    Args:
        runs: Tidy run rows (as in ``runs.csv``); rows without ``complete`` count as complete, rows
            without an energy-neutral makespan (files of an older version) give NaN ``en_`` figures.
        reference: The policy of the paired differences (the first policy if it is absent).

    Returns:
        One row per policy and order size, with the :data:`SUMMARY_COLUMNS`.
    """
    policies = list(dict.fromkeys(r["policy"] for r in runs))
    if reference not in policies:
        reference = policies[0] if policies else reference
    cell: dict[tuple[str, int], dict[int, dict[str, Any]]] = {}
    for r in runs:
        cell.setdefault((r["policy"], r["n_tasks"]), {})[r["seed"]] = r
    out = []
    for n in sorted({r["n_tasks"] for r in runs}):
        ref = cell.get((reference, n), {})
        for p in policies:
            rs = cell.get((p, n))
            if not rs:
                continue
            every = list(rs.values())
            vals = [v for v in every if _complete(v)]
            m, mci = t_interval([v["makespan_s"] for v in vals])
            em, emci = t_interval([_nan(v.get(EN_KEY)) for v in vals])
            g, gci = t_interval([_nan(v["gap"]) for v in vals])
            seeds = sorted(s for s in set(rs) & set(ref) if _complete(rs[s]) and _complete(ref[s]))
            plain = _paired([ref[s] for s in seeds], [rs[s] for s in seeds], "makespan_s")
            neutral = _paired([ref[s] for s in seeds], [rs[s] for s in seeds], EN_KEY)
            out.append(
                {
                    "policy": p,
                    "n_tasks": n,
                    "n": len(every),
                    "incomplete": len(every) - len(vals),
                    "makespan_mean": m,
                    "makespan_ci95": mci,
                    "bound_mean": t_interval([v["bound_s"] for v in every])[0],
                    "gap_mean": g,
                    "gap_ci95": gci,
                    "throughput_mean": t_interval([v["throughput_tasks_per_h"] for v in vals])[0],
                    "revenue_mean": t_interval([v["revenue"] for v in vals])[0],
                    "utilisation_mean": t_interval([v["utilisation"] for v in vals])[0],
                    "conflicts_mean": t_interval([v["conflicts"] for v in vals])[0],
                    "reference": reference,
                    **plain,
                    "en_makespan_mean": em,
                    "en_makespan_ci95": emci,
                    **{f"en_{k}": v for k, v in neutral.items()},
                    "borrowed_mean": t_interval([_nan(v.get("energy_borrowed_pct")) for v in vals])[0],
                }
            )
    return out


def _paired(ref: list[dict[str, Any]], pol: list[dict[str, Any]], key: str) -> dict[str, float]:
    """``diff``, ``improvement`` (means and CIs) and ``improvement_of_means`` of ``key``, run by run."""
    a = np.array([_nan(r.get(key)) for r in ref], dtype=float)
    b = np.array([_nan(r.get(key)) for r in pol], dtype=float)
    d, dci = t_interval(list(a - b))
    i, ici = t_interval([x / y for x, y in zip(a - b, a, strict=True) if y > 0])
    ref_mean = float(np.mean(a)) if len(a) else float("nan")
    pol_mean = float(np.mean(b)) if len(b) else float("nan")
    return {
        "diff_mean": d,
        "diff_ci95": dci,
        "improvement_mean": i,
        "improvement_ci95": ici,
        "improvement_of_means": (ref_mean - pol_mean) / ref_mean if ref_mean > 0 else float("nan"),
    }


def _complete(run: dict[str, Any]) -> bool:
    return bool(run.get("complete", True)) and run.get("makespan_s") is not None


def _nan(x: Any) -> float:
    return float("nan") if x is None else float(x)


def incomplete_warning(runs: list[dict[str, Any]]) -> str | None:
    """A one-paragraph warning naming the incomplete runs per policy and order size (``None``: none).

    Args:
        runs: Tidy run rows (as in ``runs.csv``).

    Returns:
        E.g. ``"warning: 2 of 12 runs did not complete and are left out of the makespan statistics:
        greedy, 300 tasks: 2 (seed 1: hit max_ticks = 200000; seed 4: ...)."``, or ``None``.
    """
    bad = [r for r in runs if not _complete(r)]
    if not bad:
        return None
    cells: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for r in bad:
        cells.setdefault((r["policy"], r["n_tasks"]), []).append(r)
    parts = []
    for (p, n), rs in cells.items():
        why = "; ".join(f"seed {r['seed']}: {r.get('incomplete_reason') or 'incomplete'}" for r in rs)
        parts.append(f"{p}, {n} tasks: {len(rs)} ({why})")
    return (
        f"warning: {len(bad)} of {len(runs)} runs did not complete and are left out of the makespan "
        f"statistics (and of every other per-cycle mean): {'; '.join(parts)}."
    )


def _fmt(x: Any, digits: int = 1, pct: bool = False) -> str:
    if x is None or (isinstance(x, float) and x != x):
        return "-"
    if pct:
        return f"{100 * x:.{digits}f} %"
    return f"{x:.{digits}f}" if isinstance(x, float) else str(x)


def summary_markdown(summary: list[dict[str, Any]], warning: str | None = None) -> str:
    """The summary as a markdown table (mean +- 95 % CI half-width).

    Args:
        summary: Rows of :func:`summarise`.
        warning: A paragraph printed under the table (:func:`incomplete_warning`), if any.

    Returns:
        The markdown text.
    """
    ref = summary[0]["reference"] if summary else "market"
    lines = [
        f"| policy | tasks | n | incomplete | energy-neutral makespan s (95 % CI) | improvement vs {ref}, "
        f"energy-neutral (95 % CI) | makespan s (95 % CI) | bound s | gap | T_{ref} - T (95 % CI) | "
        f"improvement vs {ref} (95 % CI) | borrowed % |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in summary:
        lines.append(
            f"| {r['policy']} | {r['n_tasks']} | {r['n']} | {r.get('incomplete', 0)} | "
            f"{_fmt(r.get('en_makespan_mean'))} +- {_fmt(r.get('en_makespan_ci95'))} | "
            f"{_fmt(r.get('en_improvement_mean'), 2, True)} +- "
            f"{_fmt(r.get('en_improvement_ci95'), 2, True)} | "
            f"{_fmt(r['makespan_mean'])} +- {_fmt(r['makespan_ci95'])} | "
            f"{_fmt(r['bound_mean'])} | {_fmt(r['gap_mean'], pct=True)} | {_fmt(r['diff_mean'])} +- "
            f"{_fmt(r['diff_ci95'])} | {_fmt(r['improvement_mean'], 2, True)} +- "
            f"{_fmt(r['improvement_ci95'], 2, True)} | {_fmt(r.get('borrowed_mean'))} |"
        )
    lines += [
        "",
        "Energy-neutral makespan: the makespan plus the charger time to give back what the cycle borrowed "
        "from the fleet's batteries (docs/scenario.md); compare policies on it first.",
    ]
    if warning:
        lines += ["", f"**{warning}**"]
    return "\n".join(lines) + "\n"
