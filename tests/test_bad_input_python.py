"""Bad input from Python: each case raises a ``ValueError`` (a ``ConfigError``, ``UsageError`` or pydantic
``ValidationError``) naming the field and the value, on one line, before any work, with nothing touched;
a plugin's own failure raises :class:`policies.base.PolicyError` instead (not a ``ValueError``: the input
was fine), naming the policy and the call, with the plugin's exception as its cause.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError
from test_bad_input_common import (
    SHIPPED,
    TINY,
    forget_plugins,
    prepare,
    snapshot,
)

from policies.base import PolicyError
from policies.learning.checkpoint import CheckpointError, load_checkpoint


def _api_cases() -> list[tuple[str, list[Any], Callable[[Path], Any], list[str], type]]:
    from policies.base import make_policy
    from policies.heuristics import GreedyPolicy
    from policies.learning.dqn import DQNLearner
    from rmfs_agents.cli import write_output
    from rmfs_agents.config import ScenarioConfig, build_config
    from rmfs_agents.experiments.compare import run_compare
    from rmfs_agents.experiments.training import train
    from rmfs_agents.model import RMFSModel
    from rmfs_agents.overrides import check_not_inputs, check_output_file, parse_overrides

    def model(**kw):
        return lambda d: RMFSModel(**{"policy": "greedy", **TINY, **kw})

    def ran(**kw):  # a built model whose run() gets bad arguments
        return lambda d: RMFSModel(policy="greedy", **TINY).run(**kw)

    v = ValueError
    deep = json.loads('{"a":' * 12 + "1" + "}" * 12)
    return [
        ("model-policy-int", [], model(policy=42), ["policy = 42"], v),
        ("model-config-int", [], lambda d: RMFSModel(123), ["config = 123"], v),
        ("model-seed-inf", [], model(seed=math.inf), ["seed = inf"], v),
        ("model-seed-nan", [], model(seed=math.nan), ["seed = nan"], v),
        ("model-seed-fraction", [], model(seed=1.7), ["seed = 1.7", "not truncated"], v),
        ("model-seed-text", [], model(seed="3"), ["seed = '3'"], v),
        ("model-seed-bool", [], model(seed=True), ["seed = True"], v),
        ("model-seed-negative", [], model(seed=-5), ["seed", "-5"], v),
        ("model-override-fraction", [], model(n_robots=1.7), ["fleet.n_robots", "1.7"], v),
        ("model-n-robots-true", [], model(n_robots=True), ["fleet.n_robots", "True", "boolean"], v),
        ("model-n-robots-text", [], model(n_robots="3"), ["fleet.n_robots", "'3'", "text"], v),
        ("model-tick-text", [], model(tick_s="1"), ["tick_s", "'1'"], v),
        (
            "model-merge-lines-text",
            [],
            model(**{"orders.merge_lines": "no"}),
            ["orders.merge_lines", "'no'"],
            v,
        ),
        ("model-tick-tiny", [], model(tick_s=1e-300), ["tick_s", "1e-300", "0.001"], v),
        ("model-n-tasks-million", [], model(n_tasks=1_000_000, max_ticks=3), ["orders.n_tasks", "100000"], v),
        ("model-block-width-3", [], model(block_width=3), ["layout.block_width", "3"], v),
        ("model-map-empty", [], model(ascii_map=""), ["layout.ascii_map", "empty"], v),
        ("model-map-blank", [], model(ascii_map=" \n \n"), ["layout.ascii_map", "empty"], v),
        ("model-kwargs-deep", [], model(policy_kwargs=deep), ["policy_kwargs", "MAX_KWARGS_DEPTH"], v),
        (
            "model-kwargs-wide",
            [],
            model(policy_kwargs={f"k{i}": i for i in range(10_001)}),
            ["policy_kwargs", "MAX_KWARGS_ITEMS"],
            v,
        ),
        ("model-unknown-override", [], model(wheels=4), ["wheels"], v),
        ("model-config-file-missing", [], lambda d: RMFSModel(d / "none.toml"), ["none.toml"], v),
        (
            "model-config-file-folder",
            ["dir:c.toml"],
            lambda d: RMFSModel(d / "c.toml"),
            ["c.toml", "folder"],
            v,
        ),
        (
            "model-config-file-fifo",
            ["fifo:c.yaml"],
            lambda d: RMFSModel(d / "c.yaml"),
            ["c.yaml", "named pipe"],
            v,
        ),
        (
            "model-config-file-utf16",
            [("c.json", '{"seed": 2}'.encode("utf-16"))],
            lambda d: RMFSModel(d / "c.json"),
            ["c.json", "UTF-16"],
            v,
        ),
        ("model-config-dict-bad", [], lambda d: RMFSModel({"fleet": 3}), ["fleet", "3"], v),
        (
            "model-checkpoint-for-greedy",
            ["ckpt:good"],
            lambda d: RMFSModel(policy="greedy", checkpoint=d / "good.pt", **TINY),
            ["checkpoint", "good.pt", "greedy"],
            v,
        ),
        (
            "model-checkpoint-with-policy-object",
            ["ckpt:good"],
            lambda d: RMFSModel(policy=GreedyPolicy(), checkpoint=d / "good.pt", **TINY),
            ["checkpoint", "policy object"],
            v,
        ),
        ("model-checkpoint-int", [], model(policy="dqn", checkpoint=123), ["checkpoint = 123"], v),
        (
            "model-checkpoint-bitflip",
            ["ckpt:bitflip"],
            lambda d: RMFSModel(policy="dqn", checkpoint=d / "bitflip.pt", **TINY),
            ["bitflip.pt", "SHA-256"],
            v,
        ),
        (
            "model-checkpoint-other-algo",
            [],
            model(policy="dqn", checkpoint=SHIPPED / "improved_dqn_wc300.pt"),
            ["improved_dqn_wc300.pt", "trained by improved_dqn", "not by dqn"],
            CheckpointError,
        ),
        (
            "make-policy-checkpoint-other-algo",
            ["ckpt:good"],
            lambda d: make_policy("improved_dqn", checkpoint=d / "good.pt"),
            ["good.pt", "trained by dqn"],
            CheckpointError,
        ),
        (
            "model-policy-kwargs-unknown",
            [],
            model(policy_kwargs={"foo": 1}),
            ["policy_kwargs.foo", "greedy"],
            v,
        ),
        (
            "model-policy-kwargs-market",
            [],
            model(policy="market", policy_kwargs={"bogus": 1}),
            ["policy_kwargs.bogus", "market"],
            v,
        ),
        ("run-max-ticks-negative", [], ran(max_ticks=-5), ["max_ticks = -5"], v),
        ("run-max-ticks-fraction", [], ran(max_ticks=2.5), ["max_ticks = 2.5", "not truncated"], v),
        ("run-max-ticks-zero", [], ran(max_ticks=0), ["max_ticks = 0"], v),
        ("run-max-ticks-bool", [], ran(max_ticks=True), ["max_ticks = True"], v),
        ("run-max-ticks-text", [], ran(max_ticks="10"), ["max_ticks = '10'"], v),
        ("run-max-ticks-huge", [], ran(max_ticks=10**12), ["max_ticks", "100000000"], v),
        ("run-progress-not-callable", [], ran(progress=5), ["progress = 5"], v),
        ("config-block-width", [], lambda d: build_config(None, block_width=3), ["layout.block_width"], v),
        (
            "config-n-robots-true",
            [],
            lambda d: ScenarioConfig(fleet={"n_robots": True}),
            ["fleet.n_robots"],
            v,
        ),
        (
            "config-load-folder",
            ["dir:x.json"],
            lambda d: ScenarioConfig.load(d / "x.json"),
            ["x.json", "folder"],
            v,
        ),
        (
            "config-load-binary",
            [("x.toml", b"\x00\x01\x02")],
            lambda d: ScenarioConfig.load(d / "x.toml"),
            ["x.toml", "binary"],
            v,
        ),
        ("make-policy-kwarg", [], lambda d: make_policy("greedy", foo=1), ["foo", "greedy"], v),
        ("make-policy-unknown", [], lambda d: make_policy("nope"), ["nope"], v),
        (
            "learner-hidden-wide",
            [],
            lambda d: DQNLearner(training={"hidden": [5000]}),
            ["training.hidden", "MAX_HIDDEN_WIDTH"],
            v,
        ),
        (
            "learner-hidden-deep",
            [],
            lambda d: DQNLearner(training={"hidden": [4] * 17}),
            ["training.hidden", "MAX_HIDDEN_LAYERS"],
            v,
        ),
        (
            "learner-replay-huge",
            [],
            lambda d: DQNLearner(training={"replay_size": 10_000_000}),
            ["training.replay_size", "10000000"],
            v,
        ),
        ("learner-training-bad", [], lambda d: DQNLearner(training={"gamma": 7}), ["training.gamma", "7"], v),
        ("learner-training-type", [], lambda d: DQNLearner(training=5), ["training = 5"], v),
        ("learner-seed-fraction", [], lambda d: DQNLearner(seed=1.5), ["seed = 1.5"], v),
        (
            "learner-checkpoint-list",
            ["ckpt:list"],
            lambda d: DQNLearner(d / "list.pt"),
            ["list.pt", "mapping"],
            v,
        ),
        (
            "load-checkpoint-shape",
            ["ckpt:shape"],
            lambda d: load_checkpoint(d / "shape.pt"),
            ["net.0.weight"],
            v,
        ),
        ("load-checkpoint-not-a-path", [], lambda d: load_checkpoint(42), ["checkpoint = 42"], v),
        ("train-unknown-algo", [], lambda d: train(None, "ppo", 1, d / "r"), ["ppo"], v),
        ("train-episodes-fraction", [], lambda d: train(None, "dqn", 1.5, d / "r"), ["episodes = 1.5"], v),
        (
            "train-checkpoint-every-zero",
            [],
            lambda d: train(None, "dqn", 1, d / "r", checkpoint_every=0),
            ["checkpoint_every = 0"],
            v,
        ),
        ("train-config-int", [], lambda d: train(123, "dqn", 1, d / "r"), ["config = 123"], v),
        (
            "train-out-is-file",
            ["file"],
            lambda d: train({"fleet": {"n_robots": 3}}, "dqn", 1, d / "file.txt"),
            ["out_dir", "file.txt"],
            v,
        ),
        (
            "compare-reference-missing",
            [],
            lambda d: run_compare(["greedy"], [5], [0], None, reference="market"),
            ["reference", "market"],
            v,
        ),
        ("compare-seed-fraction", [], lambda d: run_compare(["greedy"], [5], [1.5], None), ["seed = 1.5"], v),
        (
            "compare-tasks-fraction",
            [],
            lambda d: run_compare(["greedy"], [5.5], [0], None),
            ["n_tasks = 5.5"],
            v,
        ),
        ("compare-jobs-zero", [], lambda d: run_compare(["greedy"], [5], [0], None, jobs=0), ["jobs = 0"], v),
        (
            "compare-base-type",
            [],
            lambda d: run_compare(["greedy"], [5], [0], None, base_overrides=[1]),
            ["base_overrides"],
            v,
        ),
        (
            "compare-out-is-file",
            ["file"],
            lambda d: run_compare(["greedy"], [5], [0], d / "file.txt"),
            ["file.txt"],
            v,
        ),
        (
            "compare-out-holds-comparison",
            ["comparison:runs.csv,summary.csv"],
            lambda d: run_compare(["greedy"], [5], [0], d / "cmp", base_overrides={"n_robots": 3}),
            ["cmp", "another comparison", "runs.csv", "summary.csv", "resume"],
            v,
        ),
        ("parse-overrides-no-equals", [], lambda d: parse_overrides(["x"]), ["'x'"], v),
        ("parse-overrides-not-text", [], lambda d: parse_overrides([5]), ["5"], v),
        (
            "parse-overrides-too-deep",
            [],
            lambda d: parse_overrides(["policy_kwargs=" + "[" * 5000 + "]" * 5000]),
            ["policy_kwargs", "too deep"],
            v,
        ),
        (
            "output-is-input",
            ["cfg:good"],
            lambda d: check_not_inputs({"--json": d / "c.json"}, {"--config": d / "c.json"}),
            ["--json", "c.json", "--config"],
            v,
        ),
        (
            "outputs-are-one",
            [],
            lambda d: check_not_inputs({"--json": d / "a", "--animate": d / "b/../a"}, {}),
            ["--json", "--animate"],
            v,
        ),
        (
            "output-dev-full",
            [],
            lambda d: check_output_file("/dev/full", "--json"),
            ["--json", "/dev/full"],
            v,
        ),
        (  # a write that fails after the checks (the disk filled up): one paragraph naming the file
            "write-output-enospc",
            [],
            lambda d: write_output("/dev/full", "{}", "--json"),
            ["--json", "/dev/full", "could not be written", "No space left"],
            v,
        ),
    ]


_API = _api_cases()


@pytest.mark.parametrize(("prep", "call", "words", "error"), [c[1:] for c in _API], ids=[c[0] for c in _API])
def test_python_api_refuses_with_value_error(prep, call, words, error, tmp_path, assets) -> None:
    d = tmp_path / "case"
    d.mkdir()
    prepare(d, prep, assets)
    before = snapshot(d)
    with pytest.raises(error) as info:
        call(d)
    assert isinstance(info.value, ValueError)
    message = str(info.value)
    for w in words:
        assert w in message, (w, message)
    assert "\n" not in message or isinstance(info.value, ValidationError)  # pydantic's own: one line a field
    assert snapshot(d) == before


#: Plugin failures in Python: (module key, the call, the exception class the plugin raised).
_PLUGIN_FAILURES = [
    ("decide_value", "decide()", ValueError),
    ("decide_exit", "decide()", SystemExit),
    ("observe", "observe()", ValueError),
    ("reset", "reset()", OSError),
    ("end_episode", "end_episode()", RuntimeError),
    ("init", "construction", RuntimeError),
    ("import_runtime", "import", RuntimeError),
    ("import_kbi", "import", KeyboardInterrupt),
]


@pytest.mark.parametrize(("key", "call", "cause"), _PLUGIN_FAILURES, ids=[k for k, _, _ in _PLUGIN_FAILURES])
def test_plugin_failures_are_policy_errors_not_value_errors(key, call, cause, plugin_path) -> None:
    from rmfs_agents.model import RMFSModel

    prepare(plugin_path, [f"plugin:{key}"], None)
    spec = f"rmfs_bad_{key}:P"
    try:
        with pytest.raises(PolicyError) as info:
            RMFSModel(policy=spec, **TINY).run()
    finally:
        forget_plugins()
    err = info.value
    assert not isinstance(err, ValueError)
    assert err.policy == spec and err.call == call and isinstance(err.__cause__, cause)
    assert spec in str(err) and call in str(err) and "\n" not in str(err)


def test_python_corpus_size() -> None:
    assert len(_API) + len(_PLUGIN_FAILURES) >= 80
