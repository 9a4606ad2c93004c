"""The ``rmfs`` command line.

``rmfs run`` runs one allocation cycle and prints the KPIs; ``rmfs train``, ``rmfs compare`` and
``rmfs viz`` train the learning policies, compare policies and start the teaching app. Bad input
exits with status 2 and one readable paragraph (no traceback); nothing already written is lost.

Exit statuses: 0 success; 2 bad input (:data:`EXIT_USAGE`); 3 ``rmfs run`` whose cycle did not
complete, because it hit ``max_ticks`` or stalled (:data:`EXIT_INCOMPLETE`): the KPIs and ``--json``
are still written, and one paragraph on stderr says what was left undone; 4 a plugin policy failed
(:data:`EXIT_PLUGIN`): its import, construction, ``reset``, ``decide``, ``observe`` or ``end_episode``
raised; one line names the policy and the call, the plugin's own traceback follows.

Bad input is refused before any work is done: the ``--set`` pairs (one parser for every command,
:mod:`rmfs_agents.overrides`), the scenario, the policy and its checkpoint, and every output path
(``--json``, ``--animate``, ``--out``: a parent that is a file, a folder where a file is wanted, a device
such as ``/dev/full``, a full disk, or an output that is one of the command's inputs is refused up front,
not after the run). A write that still fails at the end (the disk filled up meanwhile) is one paragraph
naming the file.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from rmfs_agents.overrides import (
    CLIError,
    CommandParser,
    check_not_inputs,
    check_output_file,
    paragraph,
    parse_overrides,
    positive_int,
)

EXIT_USAGE = 2
EXIT_INCOMPLETE = 3
#: A plugin policy's own code failed (not the user's input): :class:`policies.base.PolicyError`.
EXIT_PLUGIN = 4

#: Settings that do not change the scenario (the warehouse, fleet and orders): ``--set`` on these,
#: like ``--seed`` and ``--policy``, still runs the "paper scenario" in the run header.
NON_SCENARIO_KEYS = frozenset({"seed", "policy"})
#: The policy ``rmfs run`` (and ``scripts/run.sh``) uses when neither ``--policy``, ``--set policy=`` nor
#: the config file names one: the config's own default (``ScenarioConfig.policy``, the one place it is
#: set), so ``rmfs run``, ``RMFSModel()``, ``rmfs config --out`` and the app agree.
RUN_DEFAULT_POLICY = "improved_dqn"


#: Commands with their own argument parser: name -> (module, entry point taking argv).
DELEGATES: dict[str, tuple[str, str, str]] = {
    "train": (
        "rmfs_agents.experiments.training",
        "train_main",
        "train dqn / improved_dqn inside the simulation",
    ),
    "compare": (
        "rmfs_agents.experiments.compare",
        "compare_main",
        "compare policies over order sizes and seeds (Fig. 8)",
    ),
    "viz": ("rmfs_agents.viz.launcher", "viz_main", "start the SolaraViz teaching app in the browser"),
    "train-sweep": (
        "rmfs_agents.experiments.sweep",
        "sweep_main",
        "train variants x seeds, locally or on Ray",
    ),
    "charging-rules": (
        "rmfs_agents.experiments.charging_rules",
        "charging_rules_main",
        "each heuristic's best fixed charging rule on validation seeds, then every policy on test seeds",
    ),
    "charge-teacher": (
        "rmfs_agents.experiments.charge_teacher",
        "charge_teacher_main",
        "the rollout planner as teacher of the learners' charge decisions: collect, fit, evaluate",
    ),
    "protocol": (
        "rmfs_agents.experiments.figures",
        "protocol_main",
        "the training protocol: every variant x seed with held-out evaluations, then Figures 5-7",
    ),
    "figures": (
        "rmfs_agents.experiments.figures",
        "main",
        "Figures 5-7 and the convergence table of a training sweep",
    ),
}


def build_scenario(args: argparse.Namespace):
    """The scenario config of a command.

    Read from the ``--config`` file, then ``--set`` overrides, ``--policy``, ``--seed``.
    """
    from rmfs_agents.config import ScenarioConfig, build_config

    for option in ("config", "checkpoint", "json", "animate", "out"):  # an empty path is no path
        value = getattr(args, option, None)
        if isinstance(value, str) and not value.strip():
            raise CLIError(f"rmfs: --{option} {value!r}: expected a path, got an empty one")
    overrides = parse_overrides(getattr(args, "set", []))
    if getattr(args, "policy", None):
        overrides["policy"] = args.policy
    if getattr(args, "seed", None) is not None:
        overrides["seed"] = args.seed
    if getattr(args, "config", None):
        return ScenarioConfig.load(args.config, **overrides)
    return build_config(None, **overrides)


def scenario_label(args: argparse.Namespace) -> str:
    """The scenario's name in the ``rmfs run`` header.

    ``"paper scenario"`` when nothing changed the paper's scenario (no ``--config``, no ``--set``
    other than seed or policy; ``--seed``, ``--policy`` and ``--checkpoint`` never count), else
    ``"custom scenario (...)"`` naming the config file and the overrides, in the order given.

    Args:
        args: The parsed ``rmfs run`` arguments.

    Returns:
        The label, e.g. ``"custom scenario (from big.toml, n_robots=40, n_tasks=200)"``.
    """
    parts = []
    if getattr(args, "config", None):
        parts.append(f"from {Path(args.config).name}")
    for pair in getattr(args, "set", None) or []:
        key, _, value = pair.partition("=")
        if key.strip() not in NON_SCENARIO_KEYS:
            parts.append(f"{key.strip()}={value.strip()}")
    return f"custom scenario ({', '.join(parts)})" if parts else "paper scenario"


def _add_scenario_args(p: argparse.ArgumentParser, policy: bool = True) -> None:
    p.add_argument(
        "--config",
        metavar="FILE",
        help="scenario file (.toml, .yaml or .json); default: the paper's scenario",
    )
    if policy:
        p.add_argument(
            "--policy",
            metavar="NAME",
            help="allocation policy: a name from 'rmfs policies' (built-in or an installed plugin) or a "
            f"class of your own as package.module:ClassName; default: the config's, {RUN_DEFAULT_POLICY}",
        )
    p.add_argument("--seed", type=int, metavar="N", help="the one seed all randomness flows from")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a setting: a flat name (n_robots=50, n_tasks=300, batching=shelf_affinity) "
        "or a dotted path (energy.threshold_pct=20); repeatable",
    )


def _seconds(x: Any, missing: str = "n/a") -> str:
    return missing if x is None or x != x else f"{x:.0f} s"


def _kpi_table(summary: dict[str, Any]) -> str:
    complete = summary.get("complete", True)
    throughput = (
        f"{summary['throughput_tasks_per_h']:.1f} tasks/h, {summary['throughput_lines_per_h']:.1f} lines/h"
    )
    if not complete:
        throughput += f" (over the elapsed {_seconds(summary.get('elapsed_s'))})"
    status = "complete" if complete else f"INCOMPLETE ({summary.get('incomplete_reason') or 'tasks open'})"
    rows = [
        ("policy", summary["policy"]),
        ("seed", summary["seed"]),
        ("robots / stations", f"{summary['n_robots']} / {summary['n_stations']}"),
        ("cycle", status),
        (
            "tasks done",
            f"{summary['completed_tasks']} / {summary['n_tasks']} ({summary['n_order_lines']} order lines)",
        ),
        ("makespan", _seconds(summary["makespan_s"], "n/a (incomplete)")),
        ("throughput", throughput),
        (
            "task cycle time",
            f"mean {summary['cycle_time_mean_s']:.0f} s, p95 {summary['cycle_time_p95_s']:.0f} s",
        ),
        ("robot utilisation", f"{100 * summary['utilisation']:.1f} %"),
        ("station idle share", f"{100 * summary['station_idle_share']:.1f} %"),
        (
            "distance / energy",
            f"{summary['distance_cells']} cells / {summary['energy_used_pct']:.1f} % battery",
        ),
        (
            "charging events",
            f"{summary['charging_events']}"
            + (f" ({n} ordered by the policy)" if (n := summary.get("charge_orders")) else ""),
        ),
        *(
            [
                (
                    "energy-neutral makespan",
                    f"{_seconds(summary['energy_neutral_makespan_s'])} (the fleet ends "
                    f"{summary['energy_borrowed_pct']:.1f} battery-%-points short: "
                    f"{summary['energy_payback_s']:.0f} s at the chargers to give back)",
                )
            ]
            if summary.get("energy_neutral_makespan_s") is not None
            else []
        ),
        *(
            [
                (
                    "breakdowns / energy stops",
                    f"{summary['breakdowns']} / {summary['energy_stops']} "
                    f"({summary['fault_robot_h']:.2f} robot-hours lost)",
                )
            ]
            if summary.get("breakdowns") or summary.get("energy_stops")
            else []
        ),
        *(
            [
                (
                    "late lines",
                    f"{summary['late_lines']} / {summary['lines_with_due']} "
                    f"({100 * (summary['late_share'] or 0):.1f} %), "
                    f"mean tardiness {summary['tardiness_mean_s']:.0f} s",
                )
            ]
            if summary.get("lines_with_due")
            else []
        ),
        ("total revenue (Eq. 7)", f"{summary['total_revenue']:.2f}"),
        ("waits / livelocks", f"{summary['waits']} / {summary.get('livelocks', 0)}"),
        ("conflicts", summary["conflicts"]),
        (
            "decision time",
            f"{summary['decision_ms_per_epoch']:.3f} ms per epoch ({summary['decision_epochs']} epochs)",
        ),
        *([("candidate pruning", summary["candidate_pruning"])] if "candidate_pruning" in summary else []),
        ("invariant violations", summary["invariant_violations"]),
        ("wall time", f"{summary['wall_s']:.2f} s"),
    ]
    if "lower_bound_s" in summary:
        gap = summary.get("gap")
        gap_text = "n/a" if gap is None or gap != gap else f"{100 * gap:.1f} %"
        rows.insert(6, ("lower bound / gap", f"{_seconds(summary['lower_bound_s'])} / {gap_text}"))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)


def incomplete_paragraph(summary: dict[str, Any]) -> str:
    """One paragraph saying in words what an incomplete cycle left undone (for stderr).

    Args:
        summary: A KPI summary (:func:`rmfs_agents.measures.metrics.compute_summary`) with ``complete`` false.

    Returns:
        E.g. ``"incomplete cycle: 44 of 180 tasks done, 136 open, 12 orders open; stalled: no task
        finished for 6000 s. ..."``, on one line.
    """
    reason = summary.get("incomplete_reason") or "the run stopped with tasks open"
    return (
        f"rmfs run: incomplete cycle: {summary['completed_tasks']} of {summary['n_tasks']} tasks done, "
        f"{summary['open_tasks']} open, {summary['open_orders']} of {summary['n_orders']} orders open; "
        f"{reason} (after {_seconds(summary.get('elapsed_s'))}, {summary['ticks']} ticks). No makespan "
        f"or lower-bound gap is reported; throughput is over the elapsed time. Exit status {EXIT_INCOMPLETE}."
    )


def cmd_run(args: argparse.Namespace) -> int:
    """``rmfs run``: one allocation cycle.

    Args:
        args: The parsed arguments.

    Returns:
        0 when the cycle completed; :data:`EXIT_INCOMPLETE` when it hit ``max_ticks`` or stalled (the
        KPI table and ``--json`` are still written, and a paragraph on stderr says what is undone).
    """
    from rmfs_agents.model import RMFSModel

    if args.json is not None:
        check_output_file(args.json, "--json")
    if args.animate is not None:
        check_output_file(args.animate, "--animate")
    check_not_inputs(
        {"--json": args.json, "--animate": args.animate},
        {"--config": args.config, "--checkpoint": args.checkpoint},
    )
    from policies.base import PolicyUnavailable
    from rmfs_agents.config import ConfigError

    cfg = build_scenario(args)
    default = "policy" not in cfg.model_fields_set  # neither --policy, --set nor the config file chose one
    if default:
        cfg = cfg.model_copy(update={"policy": RUN_DEFAULT_POLICY})
    try:
        model = RMFSModel(cfg, checkpoint=args.checkpoint)
    except PolicyUnavailable as exc:  # e.g. the default learning policy without torch
        if not default:
            raise
        raise CLIError(
            f"rmfs run: no policy was named, so rmfs run uses its default, {RUN_DEFAULT_POLICY}. {exc}"
        ) from None
    except ConfigError as exc:
        raise ConfigError(map_hint(str(exc), cfg)) from None
    if not args.quiet:
        print(f"rmfs run: {scenario_label(args)}, {cfg.policy} policy, seed {cfg.seed}", flush=True)
    from rmfs_agents.experiments.progress import Progress

    show = args.progress or (not args.quiet and sys.stderr.isatty())
    bar = Progress(cfg.orders.n_tasks, "rmfs run", "tasks", enabled=show)

    def progress(m) -> None:
        total = len(m.tasks) if m.order_processing.all_released else None  # order bursts add tasks
        bar.set(m.picking.completed, total=total, t=f"{m.time_s:.0f}s")

    if args.animate:
        from rmfs_agents.viz.animate import animate

        with _writing("--animate", args.animate):
            animate(model, args.animate, fps=args.fps, max_frames=args.frames, every=args.every)
        summary = model.run(progress=progress)  # the animation may stop early: finish the cycle
    else:
        summary = model.run(progress=progress)
    bar.close()
    if not args.quiet:  # first: a --json that cannot be written does not lose the KPIs
        print(_kpi_table(summary), flush=True)
    if args.json:
        write_output(args.json, json.dumps(summary, indent=2), "--json")
    if not summary["complete"]:
        print(incomplete_paragraph(summary), file=sys.stderr)
        return EXIT_INCOMPLETE
    return 0


#: Words of a layout error about where a loaded robot cannot drive (see :func:`map_hint`).
_LOADED_WORDS = ("loaded robot", "cannot be reached", "cannot reach", "no way")


def map_hint(message: str, cfg: Any) -> str:
    """``message`` with a note on ``R`` cells, if a hand-drawn map has them and the error is about reaching.

    A hand-drawn map's ``R`` cells (robot starts) are floor closed to loaded robots: a robot carrying a
    shelf never drives through one. A row of them can cut shelves or stations off; the layout check then
    names the cell, and this note says why.

    Args:
        message: The layout error's message.
        cfg: The scenario config (its ``layout.ascii_map``).

    Returns:
        The message, with the note when it applies.
    """
    ascii_map = getattr(getattr(cfg, "layout", None), "ascii_map", None)
    if not ascii_map or "R" not in ascii_map or not any(w in message for w in _LOADED_WORDS):
        return message
    n = ascii_map.count("R")
    return (
        f"{message.rstrip('.')}. Note: layout.ascii_map has {n} R cell(s); R (a robot start) is floor "
        "closed to loaded robots, like '_': a robot carrying a shelf never drives through it. If an R cell "
        "is in the way, move the robot starts off the loaded robots' way or draw them as '.' and give "
        "fleet.positions"
    )


class _writing:
    """Context manager: an ``OSError`` while writing an output becomes one paragraph naming the file."""

    def __init__(self, option: str, path: str | Path) -> None:
        self.option, self.path = option, path

    def __enter__(self) -> None:
        return None

    def __exit__(self, kind: Any, exc: BaseException | None, tb: Any) -> bool:
        if isinstance(exc, OSError) and not isinstance(exc, BrokenPipeError):
            raise CLIError(
                f"rmfs: {self.option} {str(self.path)!r} could not be written: {exc.strerror or exc} "
                f"(errno {exc.errno}); the command's work is done, only this output is missing"
            ) from None
        return False


def write_output(path: str | Path, text: str, option: str) -> None:
    """Write an output file: atomically if it is a regular file (or new), else straight (a pipe, a tty).

    Raises:
        CLIError: the write failed (``ENOSPC``: the disk filled up during the run); the message names the
            option and the file. A regular file that was there is left as it was.
    """
    from rmfs_agents.files import atomic_write

    p = Path(path)
    with _writing(option, p):
        if p.exists() and not p.is_file():
            with open(p, "a") as fh:
                fh.write(text)
        else:
            atomic_write(p, text)


def cmd_policies(args: argparse.Namespace) -> int:
    """``rmfs policies``: one line per registered policy, its name and the first line of its docstring.

    Built-in policies and installed plugins (entry points) are listed; a plugin that cannot be loaded gets
    its error as its line (the others still work), and is named again on stderr.
    """
    from policies.base import PolicyError, policy_summary, registered_policies

    names = registered_policies()
    width = max(map(len, names))
    lines, broken = [], []
    for name in names:
        try:
            text = policy_summary(name)
        except (ValueError, PolicyError) as exc:  # a broken plugin: its line says why
            text = f"UNUSABLE: {paragraph(exc)}"
            broken.append(name)
        lines.append(f"{name:<{width}}  {text}")
    print("\n".join(lines))
    if broken:
        print(f"rmfs policies: plugins that cannot be loaded: {', '.join(broken)}", file=sys.stderr)
    return 0


def cmd_config(args: argparse.Namespace) -> int:
    """``rmfs config``: print or write the (validated) scenario config, or list the flat override names."""
    if args.keys:
        from rmfs_agents.config import flat_keys_help

        print(flat_keys_help(every=args.all))
        return 0
    if args.out is not None:
        check_output_file(args.out, "--out")
        if Path(args.out).suffix.lower() not in (".toml", ".yaml", ".yml", ".json"):
            raise CLIError(
                f"rmfs config: --out {args.out!r}: unsupported suffix {Path(args.out).suffix!r} "
                f"(use .toml, .yaml or .json)"
            )
        check_not_inputs({"--out": args.out}, {"--config": args.config})
    cfg = build_scenario(args)
    if args.out:
        with _writing("--out", args.out):
            cfg.save(args.out, commented=True)
    else:
        print(json.dumps(cfg.to_dict(), indent=2))
    return 0


def cmd_layout(args: argparse.Namespace) -> int:
    """``rmfs layout``: print the scenario's ASCII map."""
    from rmfs_agents.config import ConfigError
    from rmfs_agents.warehouse.layout import LayoutError
    from rmfs_agents.warehouse.layout_ascii import LEGEND
    from rmfs_agents.warehouse.layout_generator import build_layout

    if args.out is not None:
        check_output_file(args.out, "--out")
        check_not_inputs({"--out": args.out}, {"--config": args.config})
    cfg = build_scenario(args)
    try:
        text = build_layout(cfg).to_ascii()
    except LayoutError as exc:
        raise ConfigError(map_hint(str(exc), cfg)) from None
    if args.out:
        write_output(args.out, text, "--out")
    else:
        print(text, end="")
        print("\nlegend: " + LEGEND.replace("\n", "\n        "))
        print("        R robot start: closed to loaded robots, like _ (docs/scenario.md, hand-drawn maps)")
    return 0


#: Packages of an extra (``pip install -e '.[extra]'``) that a command may need: top module -> extra.
EXTRA_OF_MODULE = {"torch": "learn", "solara": "viz", "ipyvuetify": "viz", "altair": "viz"}


def _delegate(module: str, func: str, argv: list[str]) -> int:
    import importlib

    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name == module:
            raise CLIError(f"this command needs {module}, which is not installed in this version") from None
        top = (exc.name or "").partition(".")[0]
        if top in EXTRA_OF_MODULE:
            from policies.base import TORCH_INSTALL

            extra = EXTRA_OF_MODULE[top]
            how = TORCH_INSTALL if top == "torch" else f"pip install -e '.[{extra}]' (in the repository root)"
            command = next((k for k, v in DELEGATES.items() if v[0] == module), module)
            raise CLIError(
                f"rmfs {command}: this command needs {top} (the '{extra}' extra), which is not installed. "
                f"Install it: {how}"
            ) from None
        raise
    return int(getattr(mod, func)(argv) or 0)


def make_parser() -> argparse.ArgumentParser:
    """The argument parser of ``rmfs`` (every option documented in ``--help``)."""
    p = CommandParser(
        prog="rmfs",
        description="Multi-robot task allocation in Robotic Mobile Fulfillment Systems. Exit statuses: 0 "
        f"success; {EXIT_USAGE} bad input (one paragraph naming the field or file, before any work); "
        f"{EXIT_INCOMPLETE} rmfs run whose cycle did not complete; {EXIT_PLUGIN} a plugin policy failed (its "
        "import, construction or a call such as decide(); one line naming the policy and the call, then the "
        "plugin's traceback); 130 rmfs train interrupted (Ctrl-C).",
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=CommandParser)
    r = sub.add_parser("run", help="run one allocation cycle and print its KPIs")
    _add_scenario_args(r)
    r.description = (
        "Run one allocation cycle and print its KPIs. The header names the scenario: 'paper scenario' "
        "unless --config or a --set (other than seed or policy) changed it, then 'custom scenario (...)' "
        "listing the file and the overrides; --seed and --policy do not change the scenario. Exit status "
        f"0: the cycle completed; {EXIT_INCOMPLETE}: it did not (hit max_ticks or stalled), the KPIs and "
        f"--json are still written and stderr says what was left undone; {EXIT_USAGE}: bad input (one "
        f"paragraph naming the field or file); {EXIT_PLUGIN}: a plugin policy failed (one line naming the "
        "policy and the call, then the plugin's traceback)."
    )
    r.add_argument("--checkpoint", metavar="PATH", help="checkpoint of a learning policy (improved_dqn, dqn)")
    r.add_argument("--json", metavar="PATH", help="also write the KPI summary as JSON")
    r.add_argument("--animate", metavar="GIF", help="write an animation of the run (matplotlib + Pillow)")
    r.add_argument("--fps", type=positive_int, default=10, help="animation frames per second (default 10)")
    r.add_argument("--frames", type=positive_int, default=300, help="animation frames at most (default 300)")
    r.add_argument(
        "--every", type=positive_int, default=10, help="model steps per animation frame (default 10)"
    )
    r.add_argument(
        "--progress",
        action="store_true",
        help="show the progress on stderr even when it is not a terminal (then a line every few seconds)",
    )
    r.add_argument(
        "--quiet",
        action="store_true",
        help="print nothing on stdout (use with --json); an incomplete cycle is still reported on stderr",
    )
    r.set_defaults(func=cmd_run)
    pol = sub.add_parser("policies", help="list the registered allocation policies")
    pol.set_defaults(func=cmd_policies)
    c = sub.add_parser("config", help="print or save the scenario config with all defaults")
    _add_scenario_args(c)
    c.add_argument(
        "--out",
        metavar="FILE",
        help="write it (.toml, .yaml or .json) instead of printing; TOML gets each field's description",
    )
    c.add_argument(
        "--keys",
        action="store_true",
        help="list the flat override names (for --set and batch_run) with defaults and descriptions",
    )
    c.add_argument(
        "--all", action="store_true", help="with --keys: every dotted setting, not only the flat names"
    )
    c.set_defaults(func=cmd_config)
    lay = sub.add_parser("layout", help="print the scenario's warehouse map as ASCII")
    _add_scenario_args(lay, policy=False)
    lay.add_argument("--out", metavar="FILE", help="write the map to a file")
    lay.set_defaults(func=cmd_layout)
    for name, (module, func, text) in DELEGATES.items():
        d = sub.add_parser(name, help=text, add_help=False)
        d.set_defaults(func=None, delegate=(module, func))
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``rmfs`` console script."""
    from pydantic import ValidationError

    from policies.base import PolicyError
    from rmfs_agents.config import ConfigError, format_validation_error

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = make_parser()
    try:
        if argv and argv[0] in DELEGATES:
            module, func, _ = DELEGATES[argv[0]]
            return _delegate(module, func, argv[1:])
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return EXIT_USAGE
        return args.func(args)
    except PolicyError as exc:  # the plugin's own code failed: not the user's input
        return _report_plugin_failure(exc)
    except CLIError as exc:
        message = str(exc)
    except ConfigError as exc:
        message = f"rmfs: {exc}"
    except ValidationError as exc:
        message = f"rmfs: {format_validation_error(exc)}"
    except BrokenPipeError:  # the reader stopped early (``rmfs config --keys | head``): not an error
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # nothing more to flush into the closed pipe at exit
        return 0
    except OSError as exc:  # a file that vanished or could not be written after the checks
        where = f": {exc.filename!r}" if exc.filename else " (writing an output)"
        message = f"rmfs: {exc.strerror or exc}{where}"
    except ValueError as exc:  # e.g. an unknown policy name, an output path, an incompatible checkpoint
        message = f"rmfs: {exc}"
    print(paragraph(message), file=sys.stderr)
    return EXIT_USAGE


def console_main() -> int:
    """The ``rmfs`` console script: :func:`main` in a process of its own, the collector frozen after start-up.

    The process is the command's, so it asks for ``gc.freeze()`` once its first model is built
    (:mod:`rmfs_agents.process`); :func:`main` called from Python (tests, notebooks) leaves the caller's
    collector alone.
    """
    from rmfs_agents.process import freeze_after_startup

    freeze_after_startup()
    return main()


def _report_plugin_failure(exc: BaseException) -> int:
    """Print a plugin's failure: one line naming the policy and the call, then the plugin's traceback."""
    import traceback

    import policies.base

    cause = exc.__cause__
    follows = "; its traceback follows" if cause is not None else ""
    print(paragraph(f"rmfs: {exc}{follows}"), file=sys.stderr)
    if cause is not None:
        tb, guard = cause.__traceback__, policies.base.__file__
        while tb is not None and tb.tb_next is not None and tb.tb_frame.f_code.co_filename == guard:
            tb = tb.tb_next  # start at the plugin's own frames, not at the guard that caught them
        print("--- the policy's traceback ---", file=sys.stderr)
        traceback.print_exception(type(cause), cause, tb, file=sys.stderr)
    return EXIT_PLUGIN


if __name__ == "__main__":  # pragma: no cover
    sys.exit(console_main())
