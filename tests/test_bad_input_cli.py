"""Bad input on the command line: options, ``--set`` values, bounds, ``train`` and ``compare``, plugins.

Each case: the prepared inputs, the arguments (``{d}`` is the case folder), the words the message must
contain (the field or option, and the value) and the exit status; :func:`check_cli` holds the rule
(status 2: one paragraph, no traceback, nothing touched; status 4: a plugin failed, one line naming the
policy and the call, then the plugin's traceback).
"""

from __future__ import annotations

import os

import pytest
from test_bad_input_common import (
    COMPARE,
    IMPORT_PLUGINS,
    PLUGINS,
    RUN,
    TRAIN,
    check_cli,
    prepare,
)


def _c(case_id: str, argv: list[str], words: list[str], prep: tuple = (), status: int = 2) -> tuple:
    return (case_id, list(prep), argv, words, status)


#: Deep JSON for ``--set policy_kwargs=...``: too deep for Python's JSON parser.
_DEEP = '{"a":' * 3000 + "1" + "}" * 3000
#: Parsed fine, but nested past MAX_KWARGS_DEPTH.
_NESTED = '{"a":' * 12 + "1" + "}" * 12
#: More values than MAX_KWARGS_ITEMS.
_WIDE = "{" + ",".join(f'"k{i}": {i}' for i in range(10_001)) + "}"

#: ``--set`` names of whole-number settings: ``true`` (or a JSON text) for one is refused.
_INT_SETTINGS = [
    ("n_robots", "fleet.n_robots"),
    ("n_tasks", "orders.n_tasks"),
    ("n_stations", "stations.n_stations"),
    ("block_rows", "layout.block_rows"),
    ("block_cols", "layout.block_cols"),
    ("max_ticks", "max_ticks"),
    ("history_size", "history_size"),
    ("collect_every", "collect_every"),
    ("stations.queue_length", "stations.queue_length"),
    ("energy.n_chargers", "energy.n_chargers"),
    ("training.batch_size", "training.batch_size"),
    ("max_candidates_per_robot", "max_candidates_per_robot"),
]

CASES = [
    # ----------------------------------------------------------------------- rmfs run: options and --set
    _c("run-set-invalid", ["run", "--set", "n_robots=0"], ["fleet.n_robots", "0"]),
    _c("run-unknown-policy", ["run", "--policy", "nope"], ["policy", "nope"]),
    _c("run-unknown-key", ["run", "--set", "wheels=4"], ["wheels", "4"]),
    _c("run-set-no-equals", ["run", "--set", "nonsense"], ["key=value", "nonsense"]),
    _c("run-set-empty-key", ["run", "--set", "=5"], ["--set", "'=5'"]),
    _c("run-seed-text", ["run", "--seed", "abc"], ["--seed", "abc"]),
    _c("run-seed-fraction", ["run", "--seed", "1.5"], ["--seed", "1.5"]),
    _c("run-seed-negative", ["run", "--seed", "-1"], ["seed", "-1"]),
    _c("run-seed-huge", ["run", "--seed", str(2**64)], ["seed", str(2**64)]),
    _c("run-bogus-option", ["run", "--bogus"], ["--bogus"]),
    _c("run-fps-zero", [*RUN, "--fps", "0"], ["--fps", "'0'"]),
    _c("run-frames-negative", [*RUN, "--frames", "-3"], ["--frames", "'-3'"]),
    _c("run-every-text", [*RUN, "--every", "x"], ["--every", "'x'"]),
    _c(
        "run-policy-kwargs-unknown",
        [*RUN, "--set", 'policy_kwargs={"foo": 1}'],
        ["policy_kwargs.foo", "improved_dqn"],  # rmfs run's default policy
    ),
    _c("run-policy-kwargs-list", [*RUN, "--set", "policy_kwargs=[1,2]"], ["policy_kwargs", "[1, 2]"]),
    _c(
        "run-policy-kwargs-type",
        [*RUN, "--policy", "random", "--set", 'policy_kwargs={"seed": "x"}'],
        ["random", "policy_kwargs", "'x'"],
    ),
    _c("run-policy-kwargs-deep", [*RUN, "--set", f"policy_kwargs={_DEEP}"], ["policy_kwargs", "too deep"]),
    _c(
        "run-policy-kwargs-nested",
        [*RUN, "--set", f"policy_kwargs={_NESTED}"],
        ["policy_kwargs", "8 levels", "MAX_KWARGS_DEPTH"],
    ),
    _c(
        "run-policy-kwargs-wide",
        [*RUN, "--set", f"policy_kwargs={_WIDE}"],
        ["policy_kwargs", "10,000 values", "MAX_KWARGS_ITEMS"],
    ),
    _c("run-policy-kwargs-text", [*RUN, "--set", "policy_kwargs=abc"], ["policy_kwargs", "'abc'"]),
    # bounds where a value would exhaust memory or time: the field and the limit are named
    _c(
        "run-n-tasks-million",
        ["run", "--set", "n_tasks=1000000", "--set", "max_ticks=3"],
        ["orders.n_tasks", "1000000", "100000"],
    ),
    _c("run-n-tasks-over", ["run", "--set", "n_tasks=100001"], ["orders.n_tasks", "100001", "100000"]),
    _c(
        "run-burst-huge",
        [*RUN, "--set", 'faults.order_bursts=[{"start_s": 1, "n_lines": 1000000}]'],
        ["faults.order_bursts", "n_lines", "100000"],
    ),
    _c(
        "run-pairs-huge",
        ["run", "--set", "n_robots=20000", "--set", "n_tasks=2000", "--set", "block_rows=100"],
        ["fleet.n_robots", "orders.n_tasks", "MAX_PAIRS", "max_candidates_per_robot"],
    ),
    _c("run-tick-tiny", [*RUN, "--set", "tick_s=1e-300"], ["tick_s", "1e-300", "0.001"]),
    _c("run-tick-zero", [*RUN, "--set", "tick_s=0"], ["tick_s", "0"]),
    _c("run-tick-negative", [*RUN, "--set", "tick_s=-1"], ["tick_s", "-1"]),
    _c("run-tick-huge", [*RUN, "--set", "tick_s=1e9"], ["tick_s", "1000000000"]),
    _c("run-max-ticks-zero", [*RUN, "--set", "max_ticks=0"], ["max_ticks", "0"]),
    _c("run-max-ticks-fraction", [*RUN, "--set", "max_ticks=2.5"], ["max_ticks", "2.5"]),
    _c("run-block-width-3", [*RUN, "--set", "block_width=3"], ["layout.block_width", "3", "MAX_BLOCK_WIDTH"]),
    _c("run-block-width-20", [*RUN, "--set", "block_width=20"], ["layout.block_width", "20"]),
    _c("layout-block-width-3", ["layout", "--set", "block_width=3"], ["layout.block_width", "3"]),
    _c("run-map-empty", [*RUN, "--set", "ascii_map="], ["layout.ascii_map", "''", "empty"]),
    _c("run-map-blank", [*RUN, "--set", "ascii_map=   "], ["layout.ascii_map", "empty"]),
    _c("layout-map-empty", ["layout", "--set", "ascii_map="], ["layout.ascii_map", "empty"]),
    _c("layout-map-newlines", ["layout", "--set", "ascii_map=\n\n\n"], ["layout.ascii_map", "empty"]),
    _c("layout-bad-map", ["layout", "--set", "ascii_map=xyz"], ["ascii_map", "'x'"]),
    _c(
        "layout-map-r-cells-block",
        ["layout", "--set", "ascii_map=.......\n.S.S.S.\n.......\nRRRRRRR\n.S.....\n.......\n..P..C."],
        ["loaded robot", "R cell", "closed to loaded robots"],
    ),
    _c(
        "run-map-r-cells-block",
        [
            "run",
            "--set",
            "ascii_map=.......\n.S.S.S.\n.......\nRRRRRRR\n.S.....\n.......\n..P..C.",
            "--set",
            "n_robots=2",
            "--set",
            "n_stations=1",
        ],
        ["loaded robot", "R cell", "closed to loaded robots"],
    ),
    # strict kinds: true is no whole number, a JSON text is no number, a text is no switch
    *[
        _c(f"run-{key}-true", [*RUN, "--set", f"{key}=true"], [field, "True", "boolean"])
        for key, field in _INT_SETTINGS
    ],
    *[
        _c(f"run-{key}-json-text", [*RUN, "--set", f'{key}="4"'], [field, "'4'", "text"])
        for key, field in _INT_SETTINGS[:4]
    ],
    _c("run-tick-true", [*RUN, "--set", "tick_s=true"], ["tick_s", "True", "boolean"]),
    _c("run-threshold-text", [*RUN, "--set", 'energy.threshold_pct="20"'], ["energy.threshold_pct", "'20'"]),
    _c("run-merge-lines-text", [*RUN, "--set", "orders.merge_lines=yes"], ["orders.merge_lines", "'yes'"]),
    _c("run-merge-lines-number", [*RUN, "--set", "orders.merge_lines=2"], ["orders.merge_lines", "2"]),
    _c("run-hidden-bools", [*RUN, "--set", "training.hidden=[true, 8]"], ["training.hidden", "boolean"]),
    _c(
        "run-positions-bool",
        [*RUN, "--set", "fleet.positions=[[1, true], [2, 2], [3, 3]]"],
        ["fleet.positions", "boolean"],
    ),
    # the checkpoint's algorithm must be the policy's
    _c(
        "run-dqn-with-improved-checkpoint",
        [*RUN, "--policy", "dqn", "--checkpoint", "rmfs_agents/data/improved_dqn_wc300.pt"],
        ["improved_dqn_wc300.pt", "trained by improved_dqn", "not by dqn"],
    ),
    _c(
        "run-improved-with-dqn-checkpoint",
        [*RUN, "--policy", "improved_dqn", "--checkpoint", "rmfs_agents/data/dqn_wc600.pt"],
        ["dqn_wc600.pt", "trained by dqn", "not by improved_dqn"],
    ),
    _c(
        "run-set-policy-dqn-with-improved-checkpoint",
        [*RUN, "--set", "policy=dqn", "--checkpoint", "rmfs_agents/data/improved_dqn_wc300.pt"],
        ["improved_dqn_wc300.pt", "trained by improved_dqn"],
    ),
    # ----------------------------------------------------------------------- rmfs config / rmfs layout
    _c("config-set-bad", ["config", "--set", "n_tasks=abc"], ["orders.n_tasks", "abc"]),
    _c("config-set-true", ["config", "--set", "n_robots=true"], ["fleet.n_robots", "True"]),
    _c("config-bogus-option", ["config", "--bogus"], ["--bogus"]),
    _c("layout-set-no-equals", ["layout", "--set", "nonsense"], ["key=value", "nonsense"]),
    _c("layout-unknown-key", ["layout", "--set", "n_robot=4"], ["n_robot", "n_robots"]),
    # ----------------------------------------------------------------------- rmfs train
    _c("train-bad-algo", ["train", "--algo", "ppo", "--out", "{d}/run"], ["--algo", "ppo"]),
    _c("train-out-is-file", [*TRAIN, "--out", "{d}/file.txt"], ["--out", "file.txt", "is a file"], ["file"]),
    _c("train-out-under-file", [*TRAIN, "--out", "{d}/file.txt/run"], ["--out", "file.txt"], ["file"]),
    _c(
        "train-out-is-the-config",
        [*TRAIN, "--config", "{d}/c.json", "--out", "{d}/c.json"],
        ["--out", "c.json", "is a file"],
        ["cfg:good"],
    ),
    _c(
        "train-results-without-checkpoint",
        [*TRAIN, "--out", "{d}/res"],
        ["res", "history.csv", "loss.png", "no checkpoint.pt"],
        ["results"],
    ),
    _c(
        "train-baselines-without-checkpoint",
        [*TRAIN, "--out", "{d}/bl"],
        ["bl", "eval_baselines.csv", "no checkpoint.pt"],
        ["baselines"],
    ),
    _c(
        "train-results-without-checkpoint-resume",
        [*TRAIN, "--out", "{d}/res", "--resume"],
        ["res", "history.csv", "no checkpoint.pt"],
        ["results"],
    ),
    _c(
        "train-history-without-lock",  # what kill -9 leaves, but its lock deleted by hand: not recognised
        [*TRAIN, "--out", "{d}/h"],
        ["history.csv", "no checkpoint.pt"],
        [("h/history.csv", "episode,total_revenue\n")],
    ),
    _c(
        "train-checkpoint-without-resume",
        [*TRAIN, "--out", "{d}/run"],
        ["checkpoint.pt", "--resume"],
        ["run"],
    ),
    _c("train-episodes-zero", [*TRAIN, "--episodes", "0", "--out", "{d}/run"], ["--episodes", "'0'"]),
    _c("train-episodes-negative", [*TRAIN, "--episodes", "-3", "--out", "{d}/run"], ["--episodes", "'-3'"]),
    _c("train-episodes-text", [*TRAIN, "--episodes", "many", "--out", "{d}/run"], ["--episodes", "'many'"]),
    _c(
        "train-checkpoint-every-zero",
        [*TRAIN, "--checkpoint-every", "0", "--out", "{d}/run"],
        ["--checkpoint-every", "'0'"],
    ),
    _c(
        "train-hidden-wide",
        [*TRAIN, "--set", "training.hidden=[5000]", "--out", "{d}/run"],
        ["training.hidden", "5000", "MAX_HIDDEN_WIDTH"],
    ),
    _c(
        "train-hidden-deep",
        [*TRAIN, "--set", f"training.hidden={[8] * 20}", "--out", "{d}/run"],
        ["training.hidden", "20 hidden layers", "MAX_HIDDEN_LAYERS"],
    ),
    _c(
        "train-hidden-zero",
        [*TRAIN, "--set", "training.hidden=[0]", "--out", "{d}/run"],
        ["training.hidden", "[0]"],
    ),
    _c(
        "train-replay-huge",
        [*TRAIN, "--set", "training.replay_size=10000000", "--out", "{d}/run"],
        ["training.replay_size", "10000000", "MAX_REPLAY_BYTES"],
    ),
    _c("train-gamma", [*TRAIN, "--set", "training.gamma=7", "--out", "{d}/run"], ["training.gamma", "7"]),
    _c(
        "train-actors-true",
        [*TRAIN, "--set", "training.actors=true", "--out", "{d}/run"],
        ["training.actors"],
    ),
    _c("train-seed-negative", [*TRAIN, "--seed", "-1", "--out", "{d}/run"], ["seed", "-1"]),
    _c("train-set-no-equals", [*TRAIN, "--set", "nonsense", "--out", "{d}/run"], ["key=value", "nonsense"]),
    _c("train-config-missing", [*TRAIN, "--config", "{d}/none.yaml", "--out", "{d}/run"], ["none.yaml"]),
    _c(
        "train-config-folder",
        [*TRAIN, "--config", "{d}/conf", "--out", "{d}/run"],
        ["conf", "is a folder"],
        ["dir:conf"],
    ),
    _c(
        "train-locked-by-live-process",
        [*TRAIN, "--out", "{d}/run", "--resume"],
        ["run", "PID", str(os.getpid()), ".rmfs-train.lock"],
        ["run:lock"],
    ),
    _c(
        "train-resume-bitflip",
        [*TRAIN, "--out", "{d}/run", "--resume"],
        ["checkpoint.pt", "SHA-256"],
        ["run:bitflip"],
    ),
    _c(
        "train-resume-policy-checkpoint",
        [*TRAIN, "--out", "{d}/run", "--resume"],
        ["checkpoint.pt", "training state"],
        ["run:policy"],
    ),
    _c("train-resume-bad-rng", [*TRAIN, "--out", "{d}/run", "--resume"], ["rng_states.torch"], ["run:rng"]),
    _c("train-resume-bad-replay", [*TRAIN, "--out", "{d}/run", "--resume"], ["replay.obs"], ["run:replay"]),
    _c(
        "train-resume-bad-optimizer",
        [*TRAIN, "--out", "{d}/run", "--resume"],
        ["optimizer.state[0].exp_avg"],
        ["run:optimizer"],
    ),
    _c(
        "train-resume-fewer-episodes",
        [*TRAIN, "--episodes", "2", "--out", "{d}/run", "--resume"],
        ["episodes = 2", "5 episodes"],
        ["run:episode"],
    ),
    _c(
        "train-resume-incompatible",
        [*TRAIN, "--set", "n_robots=4", "--out", "{d}/run", "--resume"],
        ["fleet.n_robots", "3", "4"],
        ["run"],
    ),
    _c(
        "train-resume-other-algo",
        [*TRAIN, "--algo", "improved_dqn", "--out", "{d}/run", "--resume"],
        ["--algo 'dqn'", "improved_dqn"],
        ["run"],
    ),
    _c(
        "train-resume-bad-history",
        [*TRAIN, "--out", "{d}/run", "--resume"],
        ["history.csv", "episode", "'x'"],
        ["run:csv"],
    ),
    _c(
        "train-resume-history-columns",
        [*TRAIN, "--out", "{d}/run", "--resume"],
        ["history.csv", "columns"],
        ["run:csv_cols"],
    ),
    # ----------------------------------------------------------------------- rmfs compare
    _c(
        "compare-reference-missing",
        [*COMPARE, "--policies", "greedy,hungarian", "--reference", "market", "--out", "{d}/cmp"],
        ["reference", "market", "greedy, hungarian"],
    ),
    _c("compare-unknown-policy", [*COMPARE, "--policies", "greedy,nope", "--out", "{d}/cmp"], ["nope"]),
    _c("compare-no-policies", [*COMPARE, "--policies", ",", "--out", "{d}/cmp"], ["at least one policy"]),
    _c(
        "compare-duplicate-policy",
        [*COMPARE, "--policies", "greedy,greedy", "--out", "{d}/cmp"],
        ["greedy", "twice"],
    ),
    _c("compare-tasks-text", [*COMPARE, "--tasks", "a,b", "--out", "{d}/cmp"], ["--tasks", "a,b"]),
    _c("compare-tasks-zero", [*COMPARE, "--tasks", "0", "--out", "{d}/cmp"], ["n_tasks", "0"]),
    _c("compare-tasks-million", [*COMPARE, "--tasks", "1000000", "--out", "{d}/cmp"], ["n_tasks", "1000000"]),
    _c(
        "compare-seed-start-negative",
        [*COMPARE, "--seed-start", "-1", "--out", "{d}/cmp"],
        ["--seed-start", "-1"],
    ),
    _c("compare-jobs-zero", [*COMPARE, "--jobs", "0", "--out", "{d}/cmp"], ["--jobs", "'0'"]),
    _c(
        "compare-n-seeds-zero",
        ["compare", "--no-progress", "--tasks", "5", "--n-seeds", "0", "--out", "{d}/cmp"],
        ["--n-seeds", "'0'"],
    ),
    _c("compare-max-steps-zero", [*COMPARE, "--max-steps", "0", "--out", "{d}/cmp"], ["--max-steps", "'0'"]),
    _c(
        "compare-out-is-file",
        [*COMPARE, "--policies", "greedy", "--out", "{d}/file.txt"],
        ["--out", "file.txt", "is a file"],
        ["file"],
    ),
    _c(
        "compare-out-under-file",
        [*COMPARE, "--policies", "greedy", "--out", "{d}/file.txt/cmp"],
        ["--out", "file.txt"],
        ["file"],
    ),
    *[
        _c(
            f"compare-out-holds-{name.split('.')[0]}",
            [*COMPARE, "--policies", "greedy", "--out", "{d}/cmp"],
            ["cmp", "another comparison", name, "--resume"],
            [f"comparison:{name}"],
        )
        for name in ("runs.csv", "summary.csv", "summary.md", "figure8.png", "runs.partial.csv")
    ],
    _c("compare-set-swept", [*COMPARE, "--set", "seed=1", "--out", "{d}/cmp"], ["seed", "swept"]),
    _c("compare-set-invalid", [*COMPARE, "--set", "n_robots=0", "--out", "{d}/cmp"], ["fleet.n_robots", "0"]),
    _c(
        "compare-set-true",
        [*COMPARE, "--set", "n_robots=true", "--out", "{d}/cmp"],
        ["fleet.n_robots", "True"],
    ),
    _c(
        "compare-policy-kwargs",
        [*COMPARE, "--policies", "greedy", "--set", 'policy_kwargs={"foo": 1}', "--out", "{d}/cmp"],
        ["policy_kwargs.foo", "greedy"],
    ),
    _c(
        "compare-set-no-equals",
        [*COMPARE, "--set", "nonsense", "--out", "{d}/cmp"],
        ["key=value", "nonsense"],
    ),
    _c("compare-no-out", [*COMPARE], ["--out"]),
    _c(
        "compare-block-width",
        [*COMPARE, "--set", "block_width=4", "--out", "{d}/cmp"],
        ["layout.block_width", "4"],
    ),
]

#: The words of each plugin failure: the policy, the call, the exception.
_PLUGIN_WORDS = {
    "decide_value": ["decide()", "ValueError", "no task suits me"],
    "decide_runtime": ["decide()", "RuntimeError", "the plugin broke"],
    "decide_exit": ["decide()", "SystemExit", "sys.exit()"],
    "decide_key": ["decide()", "KeyError"],
    "decide_type": ["decide()", "TypeError"],
    "observe": ["observe()", "ValueError"],
    "reset": ["reset()", "OSError", "gone"],
    "end_episode": ["end_episode()", "RuntimeError", "cannot stop"],
    "init": ["construction", "RuntimeError", "cannot start"],
    "init_exit": ["construction", "SystemExit"],
    "import_exit": ["import", "SystemExit"],
    "import_kbi": ["import", "KeyboardInterrupt"],
    "import_runtime": ["import", "RuntimeError", "broken on purpose"],
    "import_dependency": ["import", "ModuleNotFoundError", "rmfs_no_such_dependency_xyz"],
    "import_syntax": ["import", "SyntaxError"],
}
assert set(_PLUGIN_WORDS) == set(PLUGINS) | set(IMPORT_PLUGINS)

PLUGIN_CASES = [
    *[
        _c(
            f"plugin-run-{key}",
            [*RUN, "--policy", f"rmfs_bad_{key}:P"],
            [f"rmfs_bad_{key}:P", *w],
            [f"plugin:{key}"],
            4,
        )
        for key, w in _PLUGIN_WORDS.items()
    ],
    _c(
        "plugin-compare-decide",
        [*COMPARE, "--policies", "greedy,rmfs_bad_decide_value:P", "--out", "{d}/cmp"],
        ["rmfs_bad_decide_value:P", "decide()", "ValueError"],
        ["plugin:decide_value"],
        4,
    ),
    _c(
        "plugin-compare-import",
        [*COMPARE, "--policies", "greedy,rmfs_bad_import_exit:P", "--out", "{d}/cmp"],
        ["rmfs_bad_import_exit:P", "import", "SystemExit"],
        ["plugin:import_exit"],
        4,
    ),
    _c(  # not the plugin's fault: a module that is not there is the user's bad input
        "plugin-no-such-module",
        [*RUN, "--policy", "rmfs_bad_nowhere:P"],
        ["rmfs_bad_nowhere", "no module"],
    ),
    _c(
        "plugin-no-such-class",
        [*RUN, "--policy", "rmfs_bad_decide_value:Q"],
        ["no attribute 'Q'"],
        ["plugin:decide_value"],
    ),
]


@pytest.mark.parametrize(
    ("prep", "argv", "words", "status"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_cli_refuses_cleanly(prep, argv, words, status, tmp_path, assets, capsys) -> None:
    d = tmp_path / "case"
    d.mkdir()
    prepare(d, prep, assets)
    check_cli(d, argv, words, status, capsys)


@pytest.mark.parametrize(
    ("prep", "argv", "words", "status"), [c[1:] for c in PLUGIN_CASES], ids=[c[0] for c in PLUGIN_CASES]
)
def test_plugin_failures_are_reported_as_such(prep, argv, words, status, plugin_path, capsys) -> None:
    prepare(plugin_path, prep, None)
    check_cli(plugin_path, argv, words, status, capsys)


def test_cli_corpus_size() -> None:
    assert len(CASES) + len(PLUGIN_CASES) >= 140
