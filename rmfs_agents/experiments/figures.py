"""The paper's Figures 5-7 from a training sweep, and the convergence protocol by one command.

``rmfs protocol --episodes 6000 --seeds 0,1,2 --out DIR [--eval-every 50] [--set KEY=VALUE ...]
[--backend local|ray] [--address ADDR]`` trains DQN, the improved DQN and both ablations (the variants of
:data:`rmfs_agents.experiments.sweep.VARIANTS`) for every seed, each with a greedy evaluation on held-out
seeds
every ``--eval-every`` episodes (``training.eval_every``), then draws the figures; finished runs are
skipped, so the same command resumes an interrupted protocol. ``rmfs figures DIR`` draws them again from
the sweep's folders alone. Into ``DIR`` (or ``--figures DIR2``):

* ``fig5_dqn_loss.png`` and ``fig6_improved_dqn_loss.png``: the training loss (Figures 5 and 6), mean
  over seeds of each episode's moving average, the band between the seeds' lowest and highest;
* ``fig7_return.png``: the held-out greedy return (minus the makespan, top) and the training episodes'
  Eq. 7 revenue (bottom, Figure 7's quantity), every variant, mean over seeds with the seeds' band;
* ``convergence.csv`` / ``convergence.md``: per variant, the episode of convergence and the final values,
  and how much faster than each baseline its final held-out makespan is (``vs_<policy>_pct``).

**Baselines** (``--baselines``, default ``market,queue_aware``; ``""`` for none): each run's held-out seeds
are also run once with each baseline policy (the run's scenario, read from its ``policy.pt``), cached in
the run's ``eval_baselines.csv``. Figure 7 draws them as dashed lines (mean over the sweep's seeds), and the
table compares each variant's final smoothed held-out makespan with them seed by seed, on the same cycles.

**Converged** (the learning issue's rule, in the spirit of Figure 7): the mean over seeds of the held-out
return, smoothed by a moving average over ``window`` evaluations, stays from that evaluation on within the
between-seed noise band of its final value; the band is the standard deviation across seeds of each seed's
final smoothed return (with one seed: the standard deviation of the last ``window`` evaluations). A run
without evaluations falls back to the training episodes' makespans (``basis = "training"``).
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from rmfs_agents.overrides import UsageError

__all__ = [
    "DEFAULT_BASELINES",
    "convergence_episode",
    "load_sweep",
    "main",
    "plot_protocol",
    "protocol_main",
    "run_baselines",
]

_RUN = re.compile(r"^(?P<variant>.+)_s(?P<seed>\d+)$")
CONVERGENCE_FIELDS = (
    "variant",
    "seeds",
    "episodes",
    "basis",
    "converged_at",
    "at_first_point",
    "final_return",
    "band",
    "final_makespan_s",
    "final_revenue",
)
#: The policies run on every run's held-out seeds as references (``--baselines``).
DEFAULT_BASELINES = ("market", "queue_aware")
#: The per-run cache of the baselines' held-out results.
BASELINE_FILE = "eval_baselines.csv"
BASELINE_FIELDS = ("policy", "seed", "makespan_s", "total_revenue", "complete")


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
) -> dict[str, float]:
    """Mean makespan of each baseline policy on the held-out seeds of one training run.

    The seeds are those of the run's greedy evaluations
    (:func:`rmfs_agents.experiments.training.heldout_seeds` of
    the scenario stored in the run's ``policy.pt``, or ``checkpoint.pt``); an incomplete cycle counts with
    its elapsed time, as in ``eval.csv``. Results are cached in ``run_dir/eval_baselines.csv``: a policy
    and seed found there is not run again.

    Args:
        run_dir: A training run's folder (``rmfs train --set training.eval_every=...``).
        policies: Registered policy names (or ``package.module:Class``).
        _memo: Shared between runs of one sweep: runs whose scenario differs only in its training
            settings have the same baseline cycles.

    Returns:
        ``{policy: mean makespan in s}``; empty if the run has no evaluations or no stored scenario.

    Raises:
        UsageError: A policy is not known (named with its value).
    """
    from policies.learning.checkpoint import load_checkpoint
    from rmfs_agents.config import build_config
    from rmfs_agents.experiments.training import heldout_seeds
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
            rows = {(r["policy"], int(r["seed"])): r for r in csv.DictReader(fh)}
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
                memo[memo_key] = {
                    "policy": name,
                    "seed": s,
                    "makespan_s": summary["makespan_s"] if summary["complete"] else summary["elapsed_s"],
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
    return {name: float(np.mean([float(rows[(name, s)]["makespan_s"]) for s in seeds])) for name in policies}


def _check_baseline(name: str) -> None:
    """Refuse a baseline that is not a policy this install can build (UsageError naming it)."""
    from policies.base import make_policy

    try:
        make_policy(name)
    except (ValueError, ImportError) as exc:
        raise UsageError(f"--baselines: {name!r} is not a policy that can run here ({exc})") from None


def _smooth(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average (NaN-aware), same length as ``y``."""
    y = np.asarray(y, dtype=np.float64)
    out = np.empty_like(y)
    for i in range(len(y)):
        part = y[max(0, i - window + 1) : i + 1]
        out[i] = np.nanmean(part) if np.isfinite(part).any() else np.nan
    return out


def convergence_episode(curves: np.ndarray, x: np.ndarray, window: int) -> tuple[float | None, float, float]:
    """Where the mean smoothed curve enters, for good, the between-seed band of its final value.

    Args:
        curves: One row per seed, one column per point (NaN where a seed has none).
        x: The episode of each point.
        window: Points of the moving average.

    Returns:
        ``(episode or None, final value, band)``; ``None`` if the curve leaves the band at its last point.
    """
    smooth = np.array([_smooth(c, window) for c in np.atleast_2d(curves)])
    mean = np.nanmean(smooth, axis=0)
    final = float(mean[-1])
    if len(smooth) > 1:
        band = float(np.nanstd(smooth[:, -1], ddof=1))
    else:
        band = float(np.nanstd(np.atleast_2d(curves)[0, -window:], ddof=1)) if window > 1 else 0.0
    inside = np.abs(mean - final) <= band + 1e-12
    if not inside[-1]:
        return None, final, band
    outside = np.flatnonzero(~inside)
    first = 0 if len(outside) == 0 else int(outside[-1]) + 1
    return float(x[first]), final, band


def _stack(seq: list[np.ndarray]) -> np.ndarray:
    n = max(len(a) for a in seq)
    out = np.full((len(seq), n), np.nan)
    for i, a in enumerate(seq):
        out[i, : len(a)] = a
    return out


def _curve(runs: dict[int, dict[str, dict[str, np.ndarray]]]) -> tuple[str, np.ndarray, np.ndarray]:
    """The return curves of one variant's seeds: held-out evaluations if every seed has them."""
    if all("eval" in r and len(r["eval"].get("return", [])) for r in runs.values()):
        evals = [r["eval"] for r in runs.values()]
        x = max((e["episode"] for e in evals), key=len)
        return "held-out", x, _stack([e["return"] for e in evals])
    hist = [r["history"] for r in runs.values()]
    x = max((h["episode"] for h in hist), key=len) + 1
    return "training", x, _stack([-h["makespan_s"] for h in hist])


def plot_protocol(
    sweep_dir: str | Path,
    out_dir: str | Path | None = None,
    window: int = 100,
    baselines: tuple[str, ...] | list[str] = DEFAULT_BASELINES,
    progress: bool = False,
) -> dict[str, Any]:
    """Draw Figures 5-7 and write the convergence table of a sweep folder (see the module docstring).

    Args:
        sweep_dir: A folder of ``<variant>_s<seed>/`` training runs (``rmfs train-sweep`` or
            ``rmfs protocol``).
        out_dir: Where the figures go (default: ``sweep_dir``).
        window: Episodes of the loss and revenue moving averages; the return's moving average spans
            ``max(1, window // eval_every)`` evaluations (at least 1, at most a third of them).
        baselines: Policies run on each run's held-out seeds (:func:`run_baselines`); their columns
            and lines appear when every run has evaluations and a stored scenario.
        progress: Count the runs whose baselines are done on stderr
            (:mod:`rmfs_agents.experiments.progress`).

    Returns:
        ``{"files": [paths], "convergence": [rows], "points": {figure: {variant: finite points drawn}},
        "baselines": {policy: mean held-out makespan over the sweep's seeds}}`` (``fig7_revenue`` is
        the lower panel of ``fig7_return.png``).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rmfs_agents.experiments.progress import Progress

    runs = load_sweep(sweep_dir)
    memo: dict = {}
    per_run: dict[str, dict[int, dict[str, float]]] = {}
    n_runs = sum(len(seeds) for seeds in runs.values())
    with Progress(n_runs, "rmfs figures: baselines", "runs", enabled=progress and bool(baselines)) as bar:
        for v, seeds in runs.items():
            per_run[v] = {}
            for seed in seeds:
                per_run[v][seed] = run_baselines(Path(sweep_dir) / f"{v}_s{seed}", tuple(baselines), memo)
                bar.update(1, last=f"{v}_s{seed}")
    names = [b for b in baselines if all(b in d for sd in per_run.values() for d in sd.values())]
    by_seed = {seed: d for sd in per_run.values() for seed, d in sd.items()}  # same cycles per seed
    reference = {b: float(np.mean([d[b] for d in by_seed.values()])) for b in names}
    fields = CONVERGENCE_FIELDS + tuple(f"vs_{b}_pct" for b in names)
    out = Path(out_dir or sweep_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    points: dict[str, dict[str, int]] = {}  # figure -> variant -> finite points drawn

    def band_plot(ax, x, curves, label, w, figure):
        smooth = np.array([_smooth(c, w) for c in curves])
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

    rows = []
    fig, (ax_r, ax_v) = plt.subplots(2, 1, figsize=(7, 7), sharex=True)
    for v, seeds in sorted(runs.items()):
        basis, x, curves = _curve(seeds)
        step = float(np.median(np.diff(x))) if len(x) > 1 else 1.0
        w = max(1, min(int(round(window / step)) if basis == "held-out" else window, max(1, len(x) // 3)))
        band_plot(ax_r, x, curves, v, w, "fig7_return.png")
        at, final, band = convergence_episode(curves, x, w)
        ends = [-_smooth(c, w)[-1] for c in curves]  # each seed's final smoothed makespan
        versus = {}
        for b in names:
            gain = [
                (per_run[v][seed][b] - m) / per_run[v][seed][b] * 100
                for seed, m in zip(seeds, ends, strict=True)
            ]
            versus[f"vs_{b}_pct"] = round(float(np.mean(gain)), 2)
        hist = [r["history"] for r in seeds.values()]
        hx = max((h["episode"] for h in hist), key=len) + 1
        band_plot(ax_v, hx, _stack([h["total_revenue"] for h in hist]), v, window, "fig7_revenue")
        last = [h["makespan_s"][-min(window, len(h["makespan_s"])) :] for h in hist]
        rev = [h["total_revenue"][-min(window, len(h["total_revenue"])) :] for h in hist]
        rows.append(
            {
                "variant": v,
                "seeds": len(seeds),
                "episodes": int(min(len(h["episode"]) for h in hist)),
                "basis": basis,
                "converged_at": "" if at is None else int(at),
                # converged at the first evaluation: no earlier point was measured, so "at" means "by"
                "at_first_point": at is not None and len(x) > 0 and at == float(x[0]),
                "final_return": round(final, 3),
                "band": round(band, 3),
                "final_makespan_s": round(float(np.mean([np.nanmean(m) for m in last])), 1),
                "final_revenue": round(float(np.mean([np.nanmean(r) for r in rev])), 3),
                **versus,
            }
        )
    for b, color in zip(names, ("black", "dimgray", "tab:brown", "tab:pink"), strict=False):
        ax_r.axhline(-reference[b], color=color, ls="--", lw=1, label=f"{b} (same held-out seeds)")
    ax_r.set_ylabel("greedy return = -makespan (s)")
    ax_r.set_title("Figure 7: held-out greedy return and training revenue")
    ax_r.legend(fontsize=8)
    ax_v.set_ylabel(f"Eq. 7 revenue (moving average, {window} ep.)")
    ax_v.set_xlabel("episode")
    fig.tight_layout()
    fig.savefig(out / "fig7_return.png", dpi=110)
    plt.close(fig)
    files.append(out / "fig7_return.png")

    with (out / "convergence.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    md = ["| " + " | ".join(fields) + " |", "|" + "---|" * len(fields)]
    md += ["| " + " | ".join(_md_cell(r, f) for f in fields) + " |" for r in rows]
    if any(r["at_first_point"] for r in rows):
        md += [
            "",
            "`<= N` (at_first_point): the curve is in its final band from the first evaluation on; no "
            "earlier point was measured, so it converged *by* episode N, not at it. Evaluate more often "
            "early on (training.eval_every) to see where.",
        ]
    (out / "convergence.md").write_text("\n".join(md) + "\n")
    files += [out / "convergence.csv", out / "convergence.md"]
    return {"files": [str(p) for p in files], "convergence": rows, "points": points, "baselines": reference}


def _md_cell(row: dict[str, Any], field: str) -> str:
    """One cell of ``convergence.md``: "not yet" for a curve still outside its band, "<= N" if censored."""
    value = row[field]
    if field == "converged_at":
        if value == "":
            return "not yet"
        return f"<= {value}" if row["at_first_point"] else str(value)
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
    for row in result["convergence"]:
        at = row["converged_at"] if row["converged_at"] != "" else "not yet"
        print(
            f"{row['variant']:<17} seeds {row['seeds']}  episodes {row['episodes']}  converged at {at} "
            f"({row['basis']})  final return {row['final_return']:.1f} +- {row['band']:.1f}"
        )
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
