"""The paper's Figures 5-7 from a training sweep, and the convergence protocol by one command.

``rmfs protocol --episodes 6000 --seeds 0,1,2 --out DIR [--eval-every 50] [--eval-early-every 5
--eval-early-until 50] [--set KEY=VALUE ...] [--backend local|ray] [--address ADDR]`` trains DQN, the
improved DQN and both ablations (the variants of :data:`rmfs_agents.experiments.sweep.VARIANTS`) for every
seed, each with a greedy evaluation on held-out seeds every ``--eval-every`` episodes
(``training.eval_every``) and, early on, every ``--eval-early-every`` episodes up to episode
``--eval-early-until`` (``training.eval_early_every`` / ``eval_early_until``: by default every 5 episodes
up to 50, so that the start of the learning curve is seen), then draws the figures; finished runs are
skipped, so the same command resumes an interrupted protocol. ``rmfs figures DIR`` draws them again from
the sweep's folders alone. Into ``DIR`` (or ``--figures DIR2``):

* ``fig5_dqn_loss.png`` and ``fig6_improved_dqn_loss.png``: the training loss (Figures 5 and 6), mean
  over seeds of each episode's moving average, the band between the seeds' lowest and highest;
* ``fig7_return.png``: the held-out greedy return (top: minus the **energy-neutral makespan**, solid with
  the seeds' band, minus the plain makespan dotted) and the training episodes' Eq. 7 revenue (bottom,
  Figure 7's quantity), every variant, mean over seeds; a box says which variants can be told apart;
* ``convergence.csv`` / ``convergence.md``: per variant, the episode of convergence and the final values
  with their 95 % t interval over the training seeds, and how much faster than each baseline its final
  held-out makespan is (``vs_<policy>_pct`` energy-neutral, ``vs_<policy>_plain_pct`` plain);
* ``separation.csv`` (and a section of ``convergence.md``): every pair of variants, the difference of their
  final held-out makespans paired by training seed, its 95 % t interval, and whether the interval excludes
  zero ("told apart") or not ("cannot be told apart").

**Energy-neutral.** Every held-out figure is on the energy-neutral makespan (the makespan plus the charger
time to give back what the cycle borrowed from the batteries), with the plain makespan beside it. A sweep
with a run whose ``eval.csv`` predates that column (or whose ``history.csv`` does, for the training basis)
is drawn on the plain makespan for every variant, and the ``basis`` column, the figure and the report say
so.

**Baselines** (``--baselines``, default ``market,queue_aware``; ``""`` for none): each run's held-out seeds
are also run once with each baseline policy (the run's scenario, read from its ``policy.pt``), cached in
the run's ``eval_baselines.csv``. Figure 7 draws them as dashed lines (energy-neutral) and dotted ones
(plain), mean over the sweep's seeds, and the table compares each variant's final smoothed held-out
makespan with them seed by seed, on the same cycles.

**Converged** (the learning issue's rule, in the spirit of Figure 7): the mean over seeds of the held-out
return, smoothed by a trailing moving average over ``window`` episodes, stays from that evaluation on
within the between-seed noise band of its final value; the band is the standard deviation across seeds of
each seed's final smoothed return (with one seed: the standard deviation of its last points). Convergence
is never reported at the first evaluation: a curve inside its band from the first point on was never seen
outside it, so when it got there **cannot be told** (evaluate earlier, ``eval_early_every``); a curve
that enters its band only at its last point is **not converged**. A run without evaluations falls back to the
training episodes' makespans (``basis = "training"``).
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from rmfs_agents.overrides import UsageError

__all__ = [
    "DEFAULT_BASELINES",
    "Convergence",
    "convergence_episode",
    "load_sweep",
    "main",
    "plot_protocol",
    "protocol_main",
    "run_baselines",
    "separation",
]

_RUN = re.compile(r"^(?P<variant>.+)_s(?P<seed>\d+)$")
CONVERGENCE_FIELDS = (
    "variant",
    "seeds",
    "episodes",
    "basis",
    "converged_at",
    "convergence",
    "final_return",
    "band",
    "final_ci95",
    "final_plain_return",
    "final_makespan_s",
    "final_en_makespan_s",
    "final_revenue",
)
#: Columns of ``separation.csv``: a pair of variants, their final held-out makespans paired by seed.
SEPARATION_FIELDS = ("a", "b", "seeds", "basis", "a_minus_b_s", "ci95_s", "verdict")
#: Held-out makespan columns of ``eval.csv`` and ``eval_baselines.csv``: energy-neutral, plain.
EN, PLAIN = "energy_neutral_makespan_s", "makespan_s"
#: The policies run on every run's held-out seeds as references (``--baselines``).
DEFAULT_BASELINES = ("market", "queue_aware")
#: The per-run cache of the baselines' held-out results.
BASELINE_FILE = "eval_baselines.csv"
BASELINE_FIELDS = ("policy", "seed", "makespan_s", "energy_neutral_makespan_s", "total_revenue", "complete")


def _read(path: Path) -> dict[str, np.ndarray]:
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return {}
    out = {}
    for key in rows[0]:
        try:
            out[key] = np.array([float(r[key]) if r[key] not in ("", None) else np.nan for r in rows])
        except ValueError:
            continue
    return out


def load_sweep(sweep_dir: str | Path) -> dict[str, dict[int, dict[str, dict[str, np.ndarray]]]]:
    """The runs of a sweep folder: ``{variant: {seed: {"history": cols, "eval": cols}}}``.

    Raises:
        UsageError: The folder holds no ``<variant>_s<seed>/history.csv``.
    """
    root = Path(sweep_dir)
    runs: dict[str, dict[int, dict[str, dict[str, np.ndarray]]]] = {}
    for folder in sorted(root.iterdir()) if root.is_dir() else []:
        m = _RUN.match(folder.name)
        if not m or not (folder / "history.csv").is_file():
            continue
        run = {"history": _read(folder / "history.csv")}
        if (folder / "eval.csv").is_file():
            run["eval"] = _read(folder / "eval.csv")
        if run["history"]:
            runs.setdefault(m["variant"], {})[int(m["seed"])] = run
    if not runs:
        raise UsageError(f"figures: {str(root)!r} holds no training runs (<variant>_s<seed>/history.csv)")
    return runs


def run_baselines(
    run_dir: str | Path, policies: tuple[str, ...] | list[str], _memo: dict | None = None
) -> dict[str, dict[str, float]]:
    """Mean held-out makespans of each baseline policy on the held-out seeds of one training run.

    The seeds are those of the run's greedy evaluations
    (:func:`rmfs_agents.experiments.training.heldout_seeds` of
    the scenario stored in the run's ``policy.pt``, or ``checkpoint.pt``); an incomplete cycle counts with
    its elapsed time, as in ``eval.csv`` (:func:`~rmfs_agents.experiments.training.heldout_spans`). Results
    are cached in ``run_dir/eval_baselines.csv``: a policy and seed found there is not run again (a row of
    an older cache without the energy-neutral makespan is run again).

    Args:
        run_dir: A training run's folder (``rmfs train --set training.eval_every=...``).
        policies: Registered policy names (or ``package.module:Class``).
        _memo: Shared between runs of one sweep: runs whose scenario differs only in its training
            settings have the same baseline cycles.

    Returns:
        ``{policy: {"makespan_s": mean s, "energy_neutral_makespan_s": mean s}}``; empty if the run has no
        evaluations or no stored scenario.

    Raises:
        UsageError: A policy is not known (named with its value).
    """
    from policies.learning.checkpoint import load_checkpoint
    from rmfs_agents.config import build_config
    from rmfs_agents.experiments.training import heldout_seeds, heldout_spans
    from rmfs_agents.model import RMFSModel

    run = Path(run_dir)
    stored = next((run / f for f in ("policy.pt", "checkpoint.pt") if (run / f).is_file()), None)
    if not policies or stored is None or not (run / "eval.csv").is_file():
        return {}
    for name in policies:
        _check_baseline(name)
    scenario = load_checkpoint(stored)["scenario"]
    config = build_config(scenario)
    t = config.training
    seeds = heldout_seeds(config.seed, t.eval_seeds, t.episodes)
    cache = run / BASELINE_FILE
    rows: dict[tuple[str, int], dict[str, Any]] = {}
    if cache.is_file():
        with cache.open(newline="") as fh:
            rows = {(r["policy"], int(r["seed"])): r for r in csv.DictReader(fh) if r.get(EN)}
    memo = {} if _memo is None else _memo
    cycles = repr({k: v for k, v in sorted(scenario.items()) if k not in ("training", "policy")})
    fresh = False
    for name in policies:
        for s in seeds:
            if (name, s) in rows:
                continue
            memo_key = (cycles, name, s)
            if memo_key not in memo:
                summary = RMFSModel(config, policy=name, policy_kwargs={}, seed=s).run()
                span, neutral = heldout_spans(summary)
                memo[memo_key] = {
                    "policy": name,
                    "seed": s,
                    PLAIN: span,
                    EN: neutral,
                    "total_revenue": summary["total_revenue"],
                    "complete": bool(summary["complete"]),
                }
            rows[(name, s)] = memo[memo_key]
            fresh = True
    if fresh:
        with cache.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=BASELINE_FIELDS)
            writer.writeheader()
            writer.writerows(rows[k] for k in sorted(rows))
    return {
        name: {key: float(np.mean([float(rows[(name, s)][key]) for s in seeds])) for key in (PLAIN, EN)}
        for name in policies
    }


def _check_baseline(name: str) -> None:
    """Refuse a baseline that is not a policy this install can build (UsageError naming it)."""
    from policies.base import make_policy

    try:
        make_policy(name)
    except (ValueError, ImportError) as exc:
        raise UsageError(f"--baselines: {name!r} is not a policy that can run here ({exc})") from None


def _smooth(y: np.ndarray, window: float, x: np.ndarray | None = None) -> np.ndarray:
    """Trailing moving average (NaN-aware), same length as ``y``.

    Over the last ``window`` points, or, with ``x``, over the points less than ``window`` episodes before
    each one (so that a schedule with early evaluations every 5 episodes and later ones every 50 averages
    over the same span of training everywhere).
    """
    y = np.asarray(y, dtype=np.float64)
    xs = np.arange(len(y), dtype=np.float64) if x is None else np.asarray(x, dtype=np.float64)[: len(y)]
    out = np.empty_like(y)
    for i in range(len(y)):
        part = y[(xs > xs[i] - window) & (xs <= xs[i])]
        out[i] = np.nanmean(part) if np.isfinite(part).any() else np.nan
    return out


class Convergence(NamedTuple):
    """What :func:`convergence_episode` tells of a curve."""

    #: The episode of convergence; None when the curve is not converged or when it cannot be told.
    episode: float | None
    #: The mean smoothed curve's final value.
    final: float
    #: The between-seed band around it.
    band: float
    #: ``"converged"``, ``"not converged"`` (inside its band at its last point only: nothing shows that it
    #: stays) or ``"cannot be told"`` (inside its band from the first point on: never seen outside it).
    status: str


def convergence_episode(
    curves: np.ndarray, x: np.ndarray, window: float, *, by_episode: bool = False
) -> Convergence:
    """Where the mean smoothed curve enters, for good, the between-seed band of its final value.

    Convergence is never placed at the first point: a curve inside its band from its first point on was
    never seen outside it, so when it got there cannot be told (``status = "cannot be told"``). Nor at the
    last: a curve that enters its band only there is ``"not converged"``.

    Args:
        curves: One row per seed, one column per point (NaN where a seed has none).
        x: The episode of each point.
        window: Points of the moving average (with ``by_episode``: episodes, see :func:`_smooth`).
        by_episode: Average over ``window`` episodes of ``x`` rather than ``window`` points.

    Returns:
        A :class:`Convergence` (episode, final value, band, status).
    """
    grid = x if by_episode else None
    rows = np.atleast_2d(curves)
    smooth = np.array([_smooth(c, window, grid) for c in rows])
    mean = np.nanmean(smooth, axis=0)
    final = float(mean[-1])
    if len(smooth) > 1:
        band = float(np.nanstd(smooth[:, -1], ddof=1))
    else:
        tail = rows[0, -max(2, int(window)) :] if not by_episode else rows[0, np.asarray(x) > x[-1] - window]
        band = float(np.nanstd(tail, ddof=1)) if np.isfinite(tail).sum() > 1 else 0.0
    inside = np.abs(mean - final) <= band + 1e-12
    outside = np.flatnonzero(~inside)
    if len(outside) == 0:
        return Convergence(None, final, band, "cannot be told")
    first = int(outside[-1]) + 1
    if first >= len(mean) - 1:  # in its band at its last point only (or not even there): nothing stays
        return Convergence(None, final, band, "not converged")
    return Convergence(float(x[first]), final, band, "converged")


def separation(
    finals: dict[str, dict[int, float]], basis: str = "energy-neutral", level: float = 0.95
) -> list[dict[str, Any]]:
    """Can the variants be told apart? Every pair's final held-out makespans, paired by training seed.

    Runs of one training seed share their held-out seeds (:func:`~rmfs_agents.experiments.training.
    heldout_seeds` depends on the seed only), so the difference is paired seed by seed on the same cycles.

    Args:
        finals: ``{variant: {training seed: final smoothed held-out makespan (s)}}``.
        basis: What the makespans are (written into each row).
        level: Confidence level of the t interval.

    Returns:
        One row per pair (:data:`SEPARATION_FIELDS`): ``a_minus_b_s`` (the mean of a's makespan minus
        b's; negative: a is faster), ``ci95_s`` (the half-width; empty with fewer than 2 common seeds) and
        ``verdict``: "told apart" when the interval excludes zero, else "cannot be told apart".
    """
    from rmfs_agents.experiments.compare_stats import t_interval

    rows = []
    names = sorted(finals)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            common = sorted(set(finals[a]) & set(finals[b]))
            diffs = [finals[a][s] - finals[b][s] for s in common]
            mean, half = t_interval(diffs, level) if diffs else (float("nan"), float("nan"))
            told = bool(np.isfinite(half) and abs(mean) > half)
            rows.append(
                {
                    "a": a,
                    "b": b,
                    "seeds": len(common),
                    "basis": basis,
                    "a_minus_b_s": round(mean, 2) if np.isfinite(mean) else "",
                    "ci95_s": round(half, 2) if np.isfinite(half) else "",
                    "verdict": "told apart" if told else "cannot be told apart",
                }
            )
    return rows


def _stack(seq: list[np.ndarray]) -> np.ndarray:
    n = max(len(a) for a in seq)
    out = np.full((len(seq), n), np.nan)
    for i, a in enumerate(seq):
        out[i, : len(a)] = a
    return out


def _has(cols: dict[str, np.ndarray], key: str) -> bool:
    """Whether column ``key`` is known wherever the plain makespan is (an incomplete episode has neither)."""
    if key not in cols or not len(cols[key]):
        return False
    known = np.isfinite(cols[PLAIN]) if PLAIN in cols else np.ones(len(cols[key]), dtype=bool)
    return bool(np.isfinite(cols[key])[known].all())


def _basis(runs: dict[str, dict[int, dict[str, dict[str, np.ndarray]]]]) -> tuple[str, str]:
    """The sweep's basis: ``(source, makespan column)``, the same for every variant.

    Held-out evaluations if every run has them, else the training episodes; the energy-neutral makespan if
    every run's file has it, else the plain one.
    """
    every = [r for seeds in runs.values() for r in seeds.values()]
    source = "eval" if all("eval" in r and len(r["eval"].get("episode", [])) for r in every) else "history"
    key = EN if all(_has(r[source], EN) for r in every) else PLAIN
    return source, key


def _basis_name(source: str, key: str) -> str:
    where = "held-out" if source == "eval" else "training"
    return where if key == EN else f"{where}, plain (no energy-neutral column)"


def _curves(
    seeds: dict[int, dict[str, dict[str, np.ndarray]]], source: str, key: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One variant's return curves (minus the basis makespan) and plain ones: ``(x, curves, plain)``."""
    cols = [r[source] for r in seeds.values()]
    offset = 0 if source == "eval" else 1  # a training row is episode e, done after e + 1 episodes
    x = max((c["episode"] for c in cols), key=len) + offset
    return x, _stack([-c[key] for c in cols]), _stack([-c[PLAIN] for c in cols])


def plot_protocol(
    sweep_dir: str | Path,
    out_dir: str | Path | None = None,
    window: int = 100,
    baselines: tuple[str, ...] | list[str] = DEFAULT_BASELINES,
    progress: bool = False,
) -> dict[str, Any]:
    """Draw Figures 5-7 and write the convergence and separation tables of a sweep folder (module doc).

    Args:
        sweep_dir: A folder of ``<variant>_s<seed>/`` training runs (``rmfs train-sweep`` or
            ``rmfs protocol``).
        out_dir: Where the figures go (default: ``sweep_dir``).
        window: Episodes of the moving averages (loss, revenue and the return; the return's is at most a
            third of the evaluated span).
        baselines: Policies run on each run's held-out seeds (:func:`run_baselines`); their columns
            and lines appear when every run has evaluations and a stored scenario.
        progress: Count the runs whose baselines are done on stderr
            (:mod:`rmfs_agents.experiments.progress`).

    Returns:
        ``{"files": [paths], "convergence": [rows], "separation": [rows], "basis": str, "points":
        {figure: {variant: finite points drawn}}, "baselines": {policy: {column: mean held-out makespan
        over the sweep's seeds}}}`` (``fig7_revenue`` is the lower panel of ``fig7_return.png``).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rmfs_agents.experiments.compare_stats import t_interval
    from rmfs_agents.experiments.progress import Progress

    runs = load_sweep(sweep_dir)
    source, key = _basis(runs)
    basis = _basis_name(source, key)
    memo: dict = {}
    per_run: dict[str, dict[int, dict[str, dict[str, float]]]] = {}
    n_runs = sum(len(seeds) for seeds in runs.values())
    with Progress(n_runs, "rmfs figures: baselines", "runs", enabled=progress and bool(baselines)) as bar:
        for v, seeds in runs.items():
            per_run[v] = {}
            for seed in seeds:
                per_run[v][seed] = run_baselines(Path(sweep_dir) / f"{v}_s{seed}", tuple(baselines), memo)
                bar.update(1, last=f"{v}_s{seed}")
    names = [b for b in baselines if all(b in d for sd in per_run.values() for d in sd.values())]
    by_seed = {seed: d for sd in per_run.values() for seed, d in sd.items()}  # same cycles per seed
    reference = {
        b: {k: float(np.mean([d[b][k] for d in by_seed.values()])) for k in (PLAIN, EN)} for b in names
    }
    fields = CONVERGENCE_FIELDS + tuple(f"vs_{b}{s}_pct" for b in names for s in ("", "_plain"))
    out = Path(out_dir or sweep_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    points: dict[str, dict[str, int]] = {}  # figure -> variant -> finite points drawn

    def band_plot(ax, x, curves, label, w, figure, plain=None):
        smooth = np.array([_smooth(c, w, x) for c in curves])
        with np.errstate(all="ignore"):
            mean = np.nanmean(smooth, axis=0)
        (line,) = ax.plot(x[: len(mean)], mean, label=f"{label} ({len(curves)} seeds)")
        if len(curves) > 1:
            ax.fill_between(
                x[: len(mean)],
                np.nanmin(smooth, axis=0),
                np.nanmax(smooth, axis=0),
                color=line.get_color(),
                alpha=0.2,
            )
        if plain is not None:
            with np.errstate(all="ignore"):
                pm = np.nanmean(np.array([_smooth(c, w, x) for c in plain]), axis=0)
            ax.plot(x[: len(pm)], pm, color=line.get_color(), ls=":", lw=1)
        points.setdefault(figure, {})[label] = points.get(figure, {}).get(label, 0) + int(
            np.isfinite(mean).sum()
        )

    for name, variants, fig_no in (
        ("fig5_dqn_loss.png", ["dqn"], 5),
        ("fig6_improved_dqn_loss.png", ["improved_dqn", "utilitarian_only", "per_only"], 6),
    ):
        present = [v for v in variants if v in runs]
        if not present:
            continue
        fig, ax = plt.subplots(figsize=(7, 4))
        for v in present:
            hist = [r["history"] for r in runs[v].values()]
            x = max((h["episode"] for h in hist), key=len) + 1
            band_plot(ax, x, _stack([h["mean_loss"] for h in hist]), v, window, name)
        ax.set_xlabel("episode")
        ax.set_ylabel(f"loss (moving average, {window} episodes)")
        ax.set_yscale("log")
        ax.set_title(f"Figure {fig_no}: training loss")
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        files.append(out / name)

    rows, finals = [], {}
    fig, (ax_r, ax_v) = plt.subplots(2, 1, figsize=(7, 8), sharex=True)
    for v, seeds in sorted(runs.items()):
        x, curves, plain = _curves(seeds, source, key)
        first_step = float(x[1] - x[0]) if len(x) > 1 else 1.0
        w = max(1e-9, min(float(window), (float(x[-1] - x[0]) + first_step) / 3))
        band_plot(ax_r, x, curves, v, w, "fig7_return.png", plain if key == EN else None)
        conv = convergence_episode(curves, x, w, by_episode=True)
        ends = {seed: -_smooth(c, w, x)[-1] for seed, c in zip(seeds, curves, strict=True)}
        plain_ends = {seed: -_smooth(c, w, x)[-1] for seed, c in zip(seeds, plain, strict=True)}
        finals[v] = ends
        versus = {}
        for b in names:
            for suffix, col, got in (("", key, ends), ("_plain", PLAIN, plain_ends)):
                gain = [(per_run[v][s][b][col] - m) / per_run[v][s][b][col] * 100 for s, m in got.items()]
                versus[f"vs_{b}{suffix}_pct"] = round(float(np.mean(gain)), 2)
        hist = [r["history"] for r in seeds.values()]
        hx = max((h["episode"] for h in hist), key=len) + 1
        band_plot(ax_v, hx, _stack([h["total_revenue"] for h in hist]), v, window, "fig7_revenue")

        def last(h, col):
            y = h.get(col, np.array([np.nan]))
            return y[-min(window, len(y)) :]

        en_last = [np.nanmean(last(h, EN)) if _has(h, EN) else np.nan for h in hist]
        rows.append(
            {
                "variant": v,
                "seeds": len(seeds),
                "episodes": int(min(len(h["episode"]) for h in hist)),
                "basis": basis,
                "converged_at": "" if conv.episode is None else int(conv.episode),
                "convergence": conv.status,
                "final_return": round(conv.final, 3),
                "band": round(conv.band, 3),
                "final_ci95": _cell(t_interval(list(ends.values()))[1]),
                "final_plain_return": round(-float(np.mean(list(plain_ends.values()))), 3),
                "final_makespan_s": round(float(np.mean([np.nanmean(last(h, PLAIN)) for h in hist])), 1),
                "final_en_makespan_s": _cell(float(np.mean(en_last)), 1),
                "final_revenue": round(
                    float(np.mean([np.nanmean(last(h, "total_revenue")) for h in hist])), 3
                ),
                **versus,
            }
        )
    pairs = separation(finals, basis)
    for b, color in zip(names, ("black", "dimgray", "tab:brown", "tab:pink"), strict=False):
        ax_r.axhline(-reference[b][key], color=color, ls="--", lw=1, label=f"{b} (same held-out seeds)")
        if key == EN:
            ax_r.axhline(-reference[b][PLAIN], color=color, ls=":", lw=0.8)
    what = "energy-neutral makespan" if key == EN else "makespan (plain: eval.csv without energy-neutral)"
    ax_r.set_ylabel(f"greedy return = -{'energy-neutral ' if key == EN else ''}makespan (s)")
    ax_r.set_title(
        f"Figure 7: held-out greedy return (- {what}"
        + ("; dotted: plain" if key == EN else "")
        + ") and training revenue",
        fontsize=9,
    )
    ax_r.legend(fontsize=7, loc="best")
    footer = 0.0
    if pairs:  # below the panels, where no curve is: can the variants be told apart, with the numbers
        lines = ["final held-out makespans, paired by training seed (95 % t):", *map(_pair_text, pairs)]
        footer = 0.012 + 0.017 * len(lines)
        fig.text(0.01, 0.005, "\n".join(lines), fontsize=7, va="bottom", ha="left")
    ax_v.set_ylabel(f"Eq. 7 revenue (moving average, {window} ep.)")
    ax_v.set_xlabel("episode")
    fig.tight_layout(rect=(0, footer, 1, 1))
    fig.savefig(out / "fig7_return.png", dpi=110)
    plt.close(fig)
    files.append(out / "fig7_return.png")

    _write_csv(out / "convergence.csv", fields, rows)
    _write_csv(out / "separation.csv", SEPARATION_FIELDS, pairs)
    (out / "convergence.md").write_text(_convergence_md(fields, rows, pairs, basis))
    files += [out / "convergence.csv", out / "convergence.md", out / "separation.csv"]
    return {
        "files": [str(p) for p in files],
        "convergence": rows,
        "separation": pairs,
        "basis": basis,
        "points": points,
        "baselines": reference,
    }


def _cell(value: float, digits: int = 3) -> float | str:
    return round(value, digits) if np.isfinite(value) else ""


def _write_csv(path: Path, fields: tuple[str, ...], rows: list[dict[str, Any]]) -> None:
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)


def _pair_text(p: dict[str, Any]) -> str:
    """One line of Figure 7's box, e.g. ``dqn - improved_dqn: -12.3 s +- 40.1 s (3 seeds): told apart``."""
    if p["ci95_s"] == "":
        return f"{p['a']} - {p['b']}: {p['seeds']} common seed(s), too few to tell"
    diff = f"{p['a_minus_b_s']:+.1f} s +- {p['ci95_s']:.1f} s"
    return f"{p['a']} - {p['b']}: {diff} ({p['seeds']} seeds): {p['verdict']}"


def _convergence_md(fields: tuple[str, ...], rows: list[dict], pairs: list[dict], basis: str) -> str:
    md = [f"Basis: {basis} makespan.", ""]
    md += ["| " + " | ".join(fields) + " |", "|" + "---|" * len(fields)]
    md += ["| " + " | ".join(_md_cell(r, f) for f in fields) + " |" for r in rows]
    if any(r["convergence"] == "cannot be told" for r in rows):
        md += [
            "",
            '"cannot be told": the curve is inside its final band from the first evaluation on; it was never '
            "seen outside it, so when it converged cannot be told (not at the first point). Evaluate earlier "
            "(training.eval_early_every, training.eval_early_until) to see where.",
        ]
    if pairs:
        md += [
            "",
            "Can the variants be told apart? Final held-out makespans (s), a minus b, paired by training "
            "seed, 95 % t interval:",
            "",
            "| a | b | seeds | a - b (s) | 95 % CI (s) | verdict |",
            "|---|---|---|---|---|---|",
        ]
        md += [
            f"| {p['a']} | {p['b']} | {p['seeds']} | {p['a_minus_b_s']} | "
            f"{'+- ' + str(p['ci95_s']) if p['ci95_s'] != '' else '-'} | {p['verdict']} |"
            for p in pairs
        ]
    return "\n".join(md) + "\n"


def _md_cell(row: dict[str, Any], field: str) -> str:
    """One cell of ``convergence.md``: ``converged_at`` is "-" where the curve did not converge."""
    value = row[field]
    if field == "converged_at" and value == "":
        return "-"
    return str(value)


# ------------------------------------------------------------------------------------------------ CLI
def _parser(prog: str, protocol: bool) -> argparse.ArgumentParser:
    from rmfs_agents.overrides import CommandParser, positive_int

    p = CommandParser(prog=prog, description=__doc__.split("\n\n")[0])
    if protocol:
        p.add_argument("--episodes", type=positive_int, default=6000, help="episodes per run (Table 1: 6000)")
        p.add_argument(
            "--seeds",
            default="0,1,2",
            help="training seeds: a list 0,1,2 and/or ranges 0-19, as in compare and train-sweep "
            "(default 0,1,2)",
        )
        p.add_argument("--out", required=True, metavar="DIR", help="the sweep's folder")
        p.add_argument(
            "--eval-every", type=positive_int, default=50, help="episodes between held-out evaluations (50)"
        )
        p.add_argument(
            "--eval-early-every",
            type=int,
            default=5,
            metavar="J",
            help="early on, a held-out evaluation every J episodes as well (training.eval_early_every; "
            "default 5; 0: none)",
        )
        p.add_argument(
            "--eval-early-until",
            type=int,
            default=50,
            metavar="M",
            help="the last episode of the early evaluations (training.eval_early_until; default 50)",
        )
        p.add_argument(
            "--algos",
            default="improved_dqn,dqn,utilitarian_only,per_only",
            help="variants (default: all four)",
        )
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
        p.add_argument("--backend", default="local", help="local (default) or ray")
        p.add_argument("--address", default=None, help="Ray cluster address (HOST:PORT)")
        p.add_argument("--jobs", type=positive_int, default=None, help="parallel runs (default: backend's)")
    else:
        p.add_argument("sweep", metavar="DIR", help="a folder of <variant>_s<seed>/ training runs")
    p.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress on stderr (else a bar on a terminal, a line every few seconds in a log)",
    )
    p.add_argument("--figures", default=None, metavar="DIR", help="where the figures go (default: the sweep)")
    p.add_argument("--window", type=positive_int, default=100, help="moving-average episodes (default 100)")
    p.add_argument(
        "--baselines",
        default=",".join(DEFAULT_BASELINES),
        help="policies run on each run's held-out seeds as references, comma-separated "
        f"(default {','.join(DEFAULT_BASELINES)}; '' for none)",
    )
    return p


def _baselines(text: str) -> tuple[str, ...]:
    return tuple(b.strip() for b in text.split(",") if b.strip())


def _report(result: dict[str, Any]) -> None:
    print(f"basis: {result['basis']} makespan")
    for row in result["convergence"]:
        at = (
            f"converged at {row['converged_at']}" if row["convergence"] == "converged" else row["convergence"]
        )
        ci = f" +- {row['final_ci95']} (95 % t, seeds)" if row["final_ci95"] != "" else ""
        print(
            f"{row['variant']:<17} seeds {row['seeds']}  episodes {row['episodes']}  convergence: {at}  "
            f"final return {row['final_return']:.1f}{ci}, band {row['band']:.1f}"
        )
    for p in result["separation"]:
        print(_pair_text(p))
    for f in result["files"]:
        print(f"wrote {f}")


def main(argv: list[str] | None = None) -> int:
    """``rmfs figures DIR``: Figures 5-7 and the convergence table of an existing sweep.

    Bad input raises ``ValueError`` (the CLI prints one paragraph and exits with status 2).
    """
    args = _parser("rmfs figures", protocol=False).parse_args(argv)
    baselines = _baselines(args.baselines)
    _report(plot_protocol(args.sweep, args.figures, args.window, baselines, progress=not args.no_progress))
    return 0


def protocol_main(argv: list[str] | None = None) -> int:
    """``rmfs protocol``: train every variant x seed with held-out evaluations, then draw Figures 5-7."""
    from rmfs_agents.experiments.backends import make_backend, parse_seeds
    from rmfs_agents.experiments.sweep import run_sweep, sweep_jobs
    from rmfs_agents.experiments.training import require_torch
    from rmfs_agents.overrides import parse_overrides

    args = _parser("rmfs protocol", protocol=True).parse_args(argv)
    require_torch("rmfs protocol")
    seeds = parse_seeds(args.seeds, "rmfs protocol: --seeds")
    overrides = parse_overrides(args.set)
    overrides.setdefault("training.eval_every", args.eval_every)
    early = (args.eval_early_every, args.eval_early_until) if args.eval_early_every else (0, 0)
    overrides.setdefault("training.eval_early_every", early[0])
    overrides.setdefault("training.eval_early_until", early[1])
    variants = [v for v in args.algos.split(",") if v.strip()]
    baselines = _baselines(args.baselines)
    for name in baselines:  # checked before hours of training, not after
        _check_baseline(name)
    jobs = sweep_jobs(variants, seeds, args.episodes, args.out, overrides)  # every run checked first
    with make_backend(args.backend, args.address, args.jobs) as backend:
        run_sweep(jobs, backend, progress=not args.no_progress, desc="rmfs protocol")
    _report(plot_protocol(args.out, args.figures, args.window, baselines, progress=not args.no_progress))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
