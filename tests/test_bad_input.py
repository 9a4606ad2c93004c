"""A corpus of malformed inputs: each is refused cleanly, before any work, and nothing written is touched.

CLI cases run in-process through ``rmfs_agents.cli.main``: exit status 2, one paragraph on stderr (one line,
no traceback) naming the field or file and the value, and every file in the case's folder (inputs and
pre-existing outputs) byte-for-byte unchanged, with nothing added. Python cases raise a ``ValueError``
subclass naming the field and the value.

Also here: checkpoint checksums (every flipped bit refused), the output-folder lock, memory of finished
models, and matplotlib's backend left alone by the plots of ``train`` and ``compare``.
"""

from __future__ import annotations

import gc
import json
import math
import os
import shutil
import weakref
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from policies.learning.checkpoint import (
    MAGIC,
    CheckpointError,
    load_checkpoint,
    pack,
    save_atomic,
    upgrade_legacy,
)
from rmfs_agents.cli import main

torch.set_num_threads(1)

TINY = {"n_robots": 3, "n_tasks": 5, "block_rows": 2, "block_cols": 3, "n_stations": 2}
FAST = {"training.learning_starts": 16, "training.batch_size": 16, "training.target_update": 20}
SET = [x for k, v in TINY.items() for x in ("--set", f"{k}={v}")]
TRAIN_SET = SET + [x for k, v in FAST.items() for x in ("--set", f"{k}={v}")]
TRAIN = ["train", "--algo", "dqn", "--episodes", "1", "--no-progress", *TRAIN_SET]
CMP_SET = [x for k, v in TINY.items() if k != "n_tasks" for x in ("--set", f"{k}={v}")]
COMPARE = ["compare", "--no-progress", "--tasks", "5", "--seeds", "1", *CMP_SET]


# ------------------------------------------------------------------------------------------ assets
@pytest.fixture(scope="module")
def assets(tmp_path_factory) -> Path:
    """One real 1-episode training (checkpoint.pt, policy.pt, history.csv, plots) to derive inputs from."""
    from rmfs_agents.config import build_config
    from rmfs_agents.experiments.training import train

    base = tmp_path_factory.mktemp("assets")
    train(build_config(None, **TINY, **FAST), "dqn", 1, base / "run", progress=False)
    return base


def _flip(data: bytes, at: int) -> bytes:
    b = bytearray(data)
    b[at] ^= 0x01
    return bytes(b)


def _policy_variant(name: str, state: dict[str, Any]) -> Any:
    """The slim policy state with one defect."""
    s = {
        **state,
        "online": dict(state["online"]),
        "target": dict(state["target"]),
        "counters": dict(state["counters"]),
        "training": dict(state["training"]),
    }
    if name == "list":
        return [1, 2, 3]
    if name == "nokey":
        del s["online"]
    elif name == "nocounters":
        del s["counters"]
    elif name == "shape":
        s["online"]["net.0.weight"] = torch.zeros(3, 3)
    elif name == "extra_weight":
        s["online"]["net.9.weight"] = torch.zeros(1)
    elif name == "neg_counter":
        s["counters"]["steps"] = -1
    elif name == "str_counter":
        s["counters"]["updates"] = "many"
    elif name == "bool_flag":
        s["utilitarian"] = "yes"
    elif name == "nan":
        s["online"]["net.0.bias"] = torch.full_like(s["online"]["net.0.bias"], float("nan"))
    elif name == "kind":
        s["kind"] = "not-rmfs"
    elif name == "version":
        s["format_version"] = 99
    elif name == "schema":
        s["observation_schema"] = {"version": 0, "features": ["f_i"]}
    elif name == "algo":
        s["algo"] = "ppo"
    elif name == "training":
        s["training"]["gamma"] = 7
    elif name == "hidden_huge":  # consistent weights of a layer wider than MAX_HIDDEN_WIDTH
        s["training"]["hidden"] = [5000]
        d = s["obs_dim"]
        for net in ("online", "target"):
            s[net] = {
                "net.0.weight": torch.zeros(5000, d),
                "net.0.bias": torch.zeros(5000),
                "net.2.weight": torch.zeros(2, 5000),
                "net.2.bias": torch.zeros(2),
            }
    elif name == "obs_dim":
        s["obs_dim"] = 3
    elif name == "episode_neg":
        s["episode"] = -2
    elif name == "wall_nan":
        s["wall_s"] = float("nan")
    elif name == "scenario_list":
        s["scenario"] = [1]
    elif name == "reward_text":
        s["scenario"] = {**s["scenario"], "reward": {"alpha": "x", "beta": 1.0}}
    else:  # pragma: no cover
        raise KeyError(name)
    return s


def _make_checkpoint(name: str, path: Path, assets: Path) -> None:
    good = assets / "run" / "policy.pt"
    data = good.read_bytes()
    if name == "good":
        shutil.copy(good, path)
    elif name == "bitflip":
        path.write_bytes(_flip(data, len(data) - 50))
    elif name == "bitflip_header":
        path.write_bytes(_flip(data, data.index(b'"sha256": "') + 14))
    elif name == "truncated":
        path.write_bytes(data[:-100])
    elif name == "junk":
        path.write_bytes(b"not a checkpoint")
    elif name == "empty":
        path.write_bytes(b"")
    elif name == "legacy":  # a plain torch.save (format 1, no checksum): always refused
        torch.save(pack({**load_checkpoint(good), "format_version": 1}), path)
    elif name == "dir":
        path.mkdir()
    else:
        save_atomic(_policy_variant(name, load_checkpoint(good)), path)


def _make_run(name: str, run: Path, assets: Path) -> None:
    """A copy of the trained run folder, its checkpoint.pt or history.csv given one defect."""
    shutil.copytree(assets / "run", run)
    ckpt = run / "checkpoint.pt"
    if name == "ok":
        return
    if name == "lock":  # held by a live process (this one)
        (run / ".rmfs-train.lock").write_text(json.dumps({"pid": os.getpid(), "host": os.uname().nodename}))
        return
    if name == "bitflip":
        data = ckpt.read_bytes()
        ckpt.write_bytes(_flip(data, len(data) // 2))
        return
    if name == "policy":
        shutil.copy(run / "policy.pt", ckpt)
        return
    if name == "csv":
        (run / "history.csv").write_text((run / "history.csv").read_text() + "x," + "," * 8 + "\n")
        return
    if name == "csv_cols":
        (run / "history.csv").write_text("ep,revenue\n0,1.0\n")
        return
    state = load_checkpoint(ckpt)
    if name == "rng":
        state["rng_states"] = {**state["rng_states"], "torch": torch.zeros(3, dtype=torch.uint8)}
    elif name == "replay":
        state["replay"] = {**state["replay"], "obs": state["replay"]["obs"][:5]}
    elif name == "optimizer":
        opt = state["optimizer"]
        state["optimizer"] = {
            **opt,
            "state": {
                0: {"step": torch.tensor(1.0), "exp_avg": torch.zeros(2), "exp_avg_sq": torch.zeros(2)}
            },
        }
    elif name == "episode":
        state["episode"] = 5
    else:  # pragma: no cover
        raise KeyError(name)
    save_atomic(state, ckpt)


def _prepare(d: Path, prep: list[str], assets: Path) -> None:
    for item in prep:
        kind, _, name = item.partition(":")
        if kind == "file":
            (d / "file.txt").write_bytes(b"precious\n")
        elif kind == "results":  # a finished run's results, no checkpoint
            (d / "res").mkdir()
            shutil.copy(assets / "run" / "history.csv", d / "res" / "history.csv")
            shutil.copy(assets / "run" / "loss.png", d / "res" / "loss.png")
        elif kind == "baselines":  # only the baselines rmfs figures cached for another run
            (d / "bl").mkdir()
            (d / "bl" / "eval_baselines.csv").write_text("policy,seed,makespan_s,total_revenue,complete\n")
        elif kind == "ckpt":
            _make_checkpoint(name, d / f"{name}.pt", assets)
        elif kind == "run":
            _make_run(name or "ok", d / "run", assets)
        elif kind == "cfg":
            files = {
                "txt": ("scenario.txt", "n_robots = 3\n"),
                "malformed": ("bad.json", "{not json"),
                "list": ("list.json", "[1, 2]"),
                "badvalue": ("neg.json", '{"fleet": {"n_robots": -2}}'),
            }
            fname, text = files[name]
            (d / fname).write_text(text)
        else:  # pragma: no cover
            raise KeyError(item)


def _snapshot(d: Path) -> dict[str, bytes | None]:
    return {str(p.relative_to(d)): (p.read_bytes() if p.is_file() else None) for p in sorted(d.rglob("*"))}


# ------------------------------------------------------------------------------------------ CLI corpus
RUN = ["run", "--quiet", *SET]
DQN_RUN = [*RUN, "--policy", "dqn", "--checkpoint"]
_CKPT_WORDS = {
    "list": ["mapping"],
    "nokey": ["online"],
    "nocounters": ["counters"],
    "shape": ["net.0.weight", "(3, 3)"],
    "extra_weight": ["net.9.weight"],
    "neg_counter": ["counters.steps", "-1"],
    "str_counter": ["counters.updates", "many"],
    "bool_flag": ["utilitarian", "yes"],
    "nan": ["net.0.bias", "non-finite"],
    "kind": ["kind", "not-rmfs"],
    "version": ["format version 99"],
    "schema": ["observation schema"],
    "algo": ["algo", "ppo"],
    "training": ["training.gamma", "7"],
    "hidden_huge": ["training.hidden", "5000", "MAX_HIDDEN_WIDTH"],
    "obs_dim": ["obs_dim", "3"],
    "episode_neg": ["episode", "-2"],
    "wall_nan": ["wall_s", "nan"],
    "scenario_list": ["scenario", "[1]"],
    "reward_text": ["scenario.reward.alpha", "'x'"],
    "bitflip": ["corrupted", "SHA-256"],
    "bitflip_header": ["SHA-256"],
    "truncated": ["truncated"],
    "junk": ["cannot be read"],
    "empty": ["cannot be read"],
    "legacy": ["format version 1", "checksum"],
    "dir": ["folder"],
}

CLI_CASES: list[tuple[str, list[str], list[str], list[str]]] = [
    # (id, prepared inputs, argv with {d} for the case folder, words the message must contain)
    ("run-set-invalid", [], ["run", "--set", "n_robots=0"], ["fleet.n_robots", "0"]),
    ("run-unknown-policy", [], ["run", "--policy", "nope"], ["policy", "nope"]),
    ("run-unknown-key", [], ["run", "--set", "wheels=4"], ["wheels", "4"]),
    ("run-set-no-equals", [], ["run", "--set", "nonsense"], ["key=value", "nonsense"]),
    ("run-set-empty-key", [], ["run", "--set", "=5"], ["--set", "'=5'"]),
    ("run-seed-text", [], ["run", "--seed", "abc"], ["--seed", "abc"]),
    ("run-seed-fraction", [], ["run", "--seed", "1.5"], ["--seed", "1.5"]),
    ("run-seed-negative", [], ["run", "--seed", "-1"], ["seed", "-1"]),
    ("run-seed-huge", [], ["run", "--seed", str(2**64)], ["seed", str(2**64)]),
    ("run-config-missing", [], ["run", "--config", "{d}/none.toml"], ["none.toml", "does not exist"]),
    ("run-config-suffix", ["cfg:txt"], ["run", "--config", "{d}/scenario.txt"], ["scenario.txt", ".txt"]),
    (
        "run-config-malformed",
        ["cfg:malformed"],
        ["run", "--config", "{d}/bad.json"],
        ["bad.json", "malformed"],
    ),
    ("run-config-list", ["cfg:list"], ["run", "--config", "{d}/list.json"], ["list.json", "mapping"]),
    ("run-config-bad-value", ["cfg:badvalue"], ["run", "--config", "{d}/neg.json"], ["fleet.n_robots", "-2"]),
    ("run-bogus-option", [], ["run", "--bogus"], ["--bogus"]),
    (
        "run-json-under-file",
        ["file"],
        [*RUN, "--json", "{d}/file.txt/s.json"],
        ["--json", "file.txt", "is a file"],
    ),
    ("run-json-is-folder", [], [*RUN, "--json", "{d}"], ["--json", "folder"]),
    (
        "run-animate-under-file",
        ["file"],
        [*RUN, "--animate", "{d}/file.txt/a.gif"],
        ["--animate", "file.txt"],
    ),
    ("run-fps-zero", [], [*RUN, "--fps", "0"], ["--fps", "'0'"]),
    ("run-frames-negative", [], [*RUN, "--frames", "-3"], ["--frames", "'-3'"]),
    ("run-every-text", [], [*RUN, "--every", "x"], ["--every", "'x'"]),
    (
        "run-policy-kwargs-unknown",
        [],
        [*RUN, "--set", 'policy_kwargs={"foo": 1}'],
        ["policy_kwargs.foo", "improved_dqn"],  # rmfs run's default policy
    ),
    ("run-policy-kwargs-list", [], [*RUN, "--set", "policy_kwargs=[1,2]"], ["policy_kwargs", "[1, 2]"]),
    (
        "run-policy-kwargs-type",
        [],
        [*RUN, "--policy", "random", "--set", 'policy_kwargs={"seed": "x"}'],
        ["random", "policy_kwargs", "'x'"],
    ),
    (
        "run-checkpoint-for-greedy",
        ["ckpt:good"],
        [*RUN, "--policy", "greedy", "--checkpoint", "{d}/good.pt"],
        ["checkpoint", "good.pt", "greedy", "takes no checkpoint"],
    ),
    ("run-checkpoint-missing", [], [*DQN_RUN, "{d}/none.pt"], ["none.pt", "does not exist"]),
    *[
        (f"run-checkpoint-{v}", [f"ckpt:{v}"], [*DQN_RUN, f"{{d}}/{v}.pt"], [f"{v}.pt", *w])
        for v, w in _CKPT_WORDS.items()
    ],
    # rmfs config / rmfs layout
    ("config-out-under-file", ["file"], ["config", "--out", "{d}/file.txt/c.toml"], ["--out", "file.txt"]),
    ("config-out-suffix", [], ["config", "--out", "{d}/c.txt"], ["--out", "c.txt", ".txt"]),
    ("config-out-folder", [], ["config", "--out", "{d}"], ["--out", "folder"]),
    ("config-set-bad", [], ["config", "--set", "n_tasks=abc"], ["orders.n_tasks", "abc"]),
    ("layout-out-under-file", ["file"], ["layout", "--out", "{d}/file.txt/m.txt"], ["--out", "file.txt"]),
    ("layout-out-folder", [], ["layout", "--out", "{d}"], ["--out", "folder"]),
    ("layout-bad-map", [], ["layout", "--set", "ascii_map=xyz"], ["ascii_map", "'x'"]),
    # rmfs train
    ("train-no-algo", [], ["train", "--out", "{d}/run"], ["--algo"]),
    ("train-bad-algo", [], ["train", "--algo", "ppo", "--out", "{d}/run"], ["--algo", "ppo"]),
    ("train-no-out", [], ["train", "--algo", "dqn"], ["--out"]),
    ("train-out-is-file", ["file"], [*TRAIN, "--out", "{d}/file.txt"], ["--out", "file.txt", "is a file"]),
    ("train-out-under-file", ["file"], [*TRAIN, "--out", "{d}/file.txt/run"], ["--out", "file.txt"]),
    (
        "train-results-without-checkpoint",
        ["results"],
        [*TRAIN, "--out", "{d}/res"],
        ["res", "history.csv", "loss.png", "no checkpoint.pt"],
    ),
    (
        "train-baselines-without-checkpoint",
        ["baselines"],
        [*TRAIN, "--out", "{d}/bl"],
        ["bl", "eval_baselines.csv", "no checkpoint.pt"],
    ),
    (
        "train-results-without-checkpoint-resume",
        ["results"],
        [*TRAIN, "--out", "{d}/res", "--resume"],
        ["res", "history.csv", "no checkpoint.pt"],
    ),
    ("train-checkpoint-without-resume", ["run"], [*TRAIN, "--out", "{d}/run"], ["checkpoint.pt", "--resume"]),
    ("train-episodes-zero", [], [*TRAIN, "--episodes", "0", "--out", "{d}/run"], ["--episodes", "'0'"]),
    ("train-episodes-negative", [], [*TRAIN, "--episodes", "-3", "--out", "{d}/run"], ["--episodes", "'-3'"]),
    ("train-episodes-text", [], [*TRAIN, "--episodes", "many", "--out", "{d}/run"], ["--episodes", "'many'"]),
    (
        "train-checkpoint-every-zero",
        [],
        [*TRAIN, "--checkpoint-every", "0", "--out", "{d}/run"],
        ["--checkpoint-every", "'0'"],
    ),
    (
        "train-hidden-wide",
        [],
        [*TRAIN, "--set", "training.hidden=[5000]", "--out", "{d}/run"],
        ["training.hidden", "5000", "MAX_HIDDEN_WIDTH"],
    ),
    (
        "train-hidden-deep",
        [],
        [*TRAIN, "--set", f"training.hidden={[8] * 20}", "--out", "{d}/run"],
        ["training.hidden", "20 hidden layers", "MAX_HIDDEN_LAYERS"],
    ),
    (
        "train-hidden-zero",
        [],
        [*TRAIN, "--set", "training.hidden=[0]", "--out", "{d}/run"],
        ["training.hidden", "[0]"],
    ),
    (
        "train-replay-huge",
        [],
        [*TRAIN, "--set", "training.replay_size=10000000", "--out", "{d}/run"],
        ["training.replay_size", "10000000", "MAX_REPLAY_BYTES"],
    ),
    ("train-gamma", [], [*TRAIN, "--set", "training.gamma=7", "--out", "{d}/run"], ["training.gamma", "7"]),
    ("train-seed-negative", [], [*TRAIN, "--seed", "-1", "--out", "{d}/run"], ["seed", "-1"]),
    ("train-set-no-equals", [], [*TRAIN, "--set", "nonsense", "--out", "{d}/run"], ["key=value", "nonsense"]),
    ("train-config-missing", [], [*TRAIN, "--config", "{d}/none.yaml", "--out", "{d}/run"], ["none.yaml"]),
    (
        "train-locked-by-live-process",
        ["run:lock"],
        [*TRAIN, "--out", "{d}/run", "--resume"],
        ["run", "PID", str(os.getpid()), ".rmfs-train.lock"],
    ),
    (
        "train-resume-bitflip",
        ["run:bitflip"],
        [*TRAIN, "--out", "{d}/run", "--resume"],
        ["checkpoint.pt", "SHA-256"],
    ),
    (
        "train-resume-policy-checkpoint",
        ["run:policy"],
        [*TRAIN, "--out", "{d}/run", "--resume"],
        ["checkpoint.pt", "training state"],
    ),
    ("train-resume-bad-rng", ["run:rng"], [*TRAIN, "--out", "{d}/run", "--resume"], ["rng_states.torch"]),
    ("train-resume-bad-replay", ["run:replay"], [*TRAIN, "--out", "{d}/run", "--resume"], ["replay.obs"]),
    (
        "train-resume-bad-optimizer",
        ["run:optimizer"],
        [*TRAIN, "--out", "{d}/run", "--resume"],
        ["optimizer.state[0].exp_avg"],
    ),
    (
        "train-resume-fewer-episodes",
        ["run:episode"],
        [*TRAIN, "--episodes", "2", "--out", "{d}/run", "--resume"],
        ["episodes = 2", "5 episodes"],
    ),
    (
        "train-resume-incompatible",
        ["run"],
        [*TRAIN, "--set", "n_robots=4", "--out", "{d}/run", "--resume"],
        ["fleet.n_robots", "3", "4"],
    ),
    (
        "train-resume-other-algo",
        ["run"],
        [*TRAIN, "--algo", "improved_dqn", "--out", "{d}/run", "--resume"],
        ["--algo 'dqn'", "improved_dqn"],
    ),
    (
        "train-resume-bad-history",
        ["run:csv"],
        [*TRAIN, "--out", "{d}/run", "--resume"],
        ["history.csv", "episode", "'x'"],
    ),
    (
        "train-resume-history-columns",
        ["run:csv_cols"],
        [*TRAIN, "--out", "{d}/run", "--resume"],
        ["history.csv", "columns"],
    ),
    # rmfs compare
    (
        "compare-reference-missing",
        [],
        [*COMPARE, "--policies", "greedy,hungarian", "--reference", "market", "--out", "{d}/cmp"],
        ["reference", "market", "greedy, hungarian"],
    ),
    ("compare-unknown-policy", [], [*COMPARE, "--policies", "greedy,nope", "--out", "{d}/cmp"], ["nope"]),
    ("compare-no-policies", [], [*COMPARE, "--policies", ",", "--out", "{d}/cmp"], ["at least one policy"]),
    (
        "compare-duplicate-policy",
        [],
        [*COMPARE, "--policies", "greedy,greedy", "--out", "{d}/cmp"],
        ["greedy", "twice"],
    ),
    ("compare-tasks-text", [], [*COMPARE, "--tasks", "a,b", "--out", "{d}/cmp"], ["--tasks", "a,b"]),
    ("compare-tasks-zero", [], [*COMPARE, "--tasks", "0", "--out", "{d}/cmp"], ["n_tasks", "0"]),
    ("compare-seeds-zero", [], [*COMPARE, "--seeds", "0", "--out", "{d}/cmp"], ["--seeds", "'0'"]),
    (
        "compare-seed-start-negative",
        [],
        [*COMPARE, "--seed-start", "-1", "--out", "{d}/cmp"],
        ["--seed-start", "-1"],
    ),
    ("compare-jobs-zero", [], [*COMPARE, "--jobs", "0", "--out", "{d}/cmp"], ["--jobs", "'0'"]),
    (
        "compare-max-steps-zero",
        [],
        [*COMPARE, "--max-steps", "0", "--out", "{d}/cmp"],
        ["--max-steps", "'0'"],
    ),
    (
        "compare-out-is-file",
        ["file"],
        [*COMPARE, "--policies", "greedy", "--out", "{d}/file.txt"],
        ["--out", "file.txt", "is a file"],
    ),
    (
        "compare-out-under-file",
        ["file"],
        [*COMPARE, "--policies", "greedy", "--out", "{d}/file.txt/cmp"],
        ["--out", "file.txt"],
    ),
    ("compare-set-swept", [], [*COMPARE, "--set", "seed=1", "--out", "{d}/cmp"], ["seed", "swept"]),
    (
        "compare-set-invalid",
        [],
        [*COMPARE, "--set", "n_robots=0", "--out", "{d}/cmp"],
        ["fleet.n_robots", "0"],
    ),
    (
        "compare-policy-kwargs",
        [],
        [*COMPARE, "--policies", "greedy", "--set", 'policy_kwargs={"foo": 1}', "--out", "{d}/cmp"],
        ["policy_kwargs.foo", "greedy"],
    ),
    (
        "compare-set-no-equals",
        [],
        [*COMPARE, "--set", "nonsense", "--out", "{d}/cmp"],
        ["key=value", "nonsense"],
    ),
    ("compare-no-out", [], [*COMPARE], ["--out"]),
]


@pytest.mark.parametrize(("prep", "argv", "words"), [c[1:] for c in CLI_CASES], ids=[c[0] for c in CLI_CASES])
def test_cli_refuses_cleanly(prep, argv, words, tmp_path, assets, capsys) -> None:
    d = tmp_path / "case"
    d.mkdir()
    _prepare(d, prep, assets)
    before = _snapshot(d)
    capsys.readouterr()
    try:
        rc = main([a.replace("{d}", str(d)) for a in argv])
    except SystemExit as exc:  # pragma: no cover - a parser that exits instead of reporting
        rc = exc.code
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert err and "Traceback" not in err and "\n" not in err, err  # one paragraph, one line
    for w in words:
        assert w.replace("{d}", str(d)) in err, (w, err)
    assert _snapshot(d) == before, "a refused command changed, added or removed files"


# ------------------------------------------------------------------------------------------ Python API corpus
def _api_cases() -> list[tuple[str, list[str], Callable[[Path], Any], list[str]]]:
    from policies.base import make_policy
    from policies.heuristics import GreedyPolicy
    from policies.learning.dqn import DQNLearner
    from rmfs_agents.experiments.compare import run_compare
    from rmfs_agents.experiments.training import train
    from rmfs_agents.model import RMFSModel
    from rmfs_agents.overrides import parse_overrides

    def model(**kw):
        return lambda d: RMFSModel(**{**TINY, **kw})

    return [
        ("model-policy-int", [], model(policy=42), ["policy = 42"]),
        ("model-config-int", [], lambda d: RMFSModel(123), ["config = 123"]),
        ("model-seed-inf", [], model(seed=math.inf), ["seed = inf"]),
        ("model-seed-nan", [], model(seed=math.nan), ["seed = nan"]),
        ("model-seed-fraction", [], model(seed=1.7), ["seed = 1.7", "not truncated"]),
        ("model-seed-text", [], model(seed="3"), ["seed = '3'"]),
        ("model-seed-bool", [], model(seed=True), ["seed = True"]),
        ("model-seed-negative", [], model(seed=-5), ["seed", "-5"]),
        ("model-override-fraction", [], model(n_robots=1.7), ["fleet.n_robots", "1.7"]),
        ("model-unknown-override", [], model(wheels=4), ["wheels"]),
        ("model-config-file-missing", [], lambda d: RMFSModel(d / "none.toml"), ["none.toml"]),
        ("model-config-dict-bad", [], lambda d: RMFSModel({"fleet": 3}), ["fleet", "3"]),
        (
            "model-checkpoint-for-greedy",
            ["ckpt:good"],
            lambda d: RMFSModel(policy="greedy", checkpoint=d / "good.pt", **TINY),
            ["checkpoint", "good.pt", "greedy"],
        ),
        (
            "model-checkpoint-with-policy-object",
            ["ckpt:good"],
            lambda d: RMFSModel(policy=GreedyPolicy(), checkpoint=d / "good.pt", **TINY),
            ["checkpoint", "policy object"],
        ),
        ("model-checkpoint-int", [], model(policy="dqn", checkpoint=123), ["checkpoint = 123"]),
        (
            "model-checkpoint-bitflip",
            ["ckpt:bitflip"],
            lambda d: RMFSModel(policy="dqn", checkpoint=d / "bitflip.pt", **TINY),
            ["bitflip.pt", "SHA-256"],
        ),
        ("model-policy-kwargs-unknown", [], model(policy_kwargs={"foo": 1}), ["policy_kwargs.foo", "greedy"]),
        (
            "model-policy-kwargs-market",
            [],
            model(policy="market", policy_kwargs={"bogus": 1}),
            ["policy_kwargs.bogus", "market"],
        ),
        ("make-policy-kwarg", [], lambda d: make_policy("greedy", foo=1), ["foo", "greedy"]),
        ("make-policy-unknown", [], lambda d: make_policy("nope"), ["nope"]),
        (
            "learner-hidden-wide",
            [],
            lambda d: DQNLearner(training={"hidden": [5000]}),
            ["training.hidden", "MAX_HIDDEN_WIDTH"],
        ),
        (
            "learner-hidden-deep",
            [],
            lambda d: DQNLearner(training={"hidden": [4] * 17}),
            ["training.hidden", "MAX_HIDDEN_LAYERS"],
        ),
        (
            "learner-replay-huge",
            [],
            lambda d: DQNLearner(training={"replay_size": 10_000_000}),
            ["training.replay_size", "10000000"],
        ),
        ("learner-training-bad", [], lambda d: DQNLearner(training={"gamma": 7}), ["training.gamma", "7"]),
        ("learner-training-type", [], lambda d: DQNLearner(training=5), ["training = 5"]),
        ("learner-seed-fraction", [], lambda d: DQNLearner(seed=1.5), ["seed = 1.5"]),
        (
            "learner-checkpoint-list",
            ["ckpt:list"],
            lambda d: DQNLearner(d / "list.pt"),
            ["list.pt", "mapping"],
        ),
        (
            "load-checkpoint-shape",
            ["ckpt:shape"],
            lambda d: load_checkpoint(d / "shape.pt"),
            ["net.0.weight"],
        ),
        ("load-checkpoint-not-a-path", [], lambda d: load_checkpoint(42), ["checkpoint = 42"]),
        ("train-unknown-algo", [], lambda d: train(None, "ppo", 1, d / "r"), ["ppo"]),
        ("train-episodes-fraction", [], lambda d: train(None, "dqn", 1.5, d / "r"), ["episodes = 1.5"]),
        (
            "train-checkpoint-every-zero",
            [],
            lambda d: train(None, "dqn", 1, d / "r", checkpoint_every=0),
            ["checkpoint_every = 0"],
        ),
        ("train-config-int", [], lambda d: train(123, "dqn", 1, d / "r"), ["config = 123"]),
        (
            "train-out-is-file",
            ["file"],
            lambda d: train({"fleet": {"n_robots": 3}}, "dqn", 1, d / "file.txt"),
            ["out_dir", "file.txt"],
        ),
        (
            "compare-reference-missing",
            [],
            lambda d: run_compare(["greedy"], [5], [0], None, reference="market"),
            ["reference", "market"],
        ),
        ("compare-seed-fraction", [], lambda d: run_compare(["greedy"], [5], [1.5], None), ["seed = 1.5"]),
        (
            "compare-tasks-fraction",
            [],
            lambda d: run_compare(["greedy"], [5.5], [0], None),
            ["n_tasks = 5.5"],
        ),
        ("compare-jobs-zero", [], lambda d: run_compare(["greedy"], [5], [0], None, jobs=0), ["jobs = 0"]),
        (
            "compare-base-type",
            [],
            lambda d: run_compare(["greedy"], [5], [0], None, base_overrides=[1]),
            ["base_overrides"],
        ),
        (
            "compare-out-is-file",
            ["file"],
            lambda d: run_compare(["greedy"], [5], [0], d / "file.txt"),
            ["file.txt"],
        ),
        ("parse-overrides-no-equals", [], lambda d: parse_overrides(["x"]), ["'x'"]),
        ("parse-overrides-not-text", [], lambda d: parse_overrides([5]), ["5"]),
    ]


_API = _api_cases()


@pytest.mark.parametrize(("prep", "call", "words"), [c[1:] for c in _API], ids=[c[0] for c in _API])
def test_python_api_refuses_with_value_error(prep, call, words, tmp_path, assets) -> None:
    d = tmp_path / "case"
    d.mkdir()
    _prepare(d, prep, assets)
    before = _snapshot(d)
    with pytest.raises(ValueError) as info:
        call(d)
    message = str(info.value)
    for w in words:
        assert w in message, (w, message)
    assert "\n" not in message
    assert _snapshot(d) == before


def test_corpus_size() -> None:
    assert len(CLI_CASES) + len(_API) >= 60


# ------------------------------------------------------------------------------------------ checksums
def test_every_flipped_bit_is_refused(assets, tmp_path) -> None:
    data = (assets / "run" / "policy.pt").read_bytes()
    assert data.startswith(MAGIC)
    positions = sorted({*range(0, 200, 7), *np.linspace(200, len(data) - 1, 25).astype(int).tolist()})
    for at in positions:
        for bit in (0x01, 0x80):
            b = bytearray(data)
            b[at] ^= bit
            (tmp_path / "f.pt").write_bytes(bytes(b))
            with pytest.raises(CheckpointError):
                load_checkpoint(tmp_path / "f.pt")


def test_legacy_files_are_refused_until_upgraded_and_shipped_files_carry_a_checksum(assets, tmp_path) -> None:
    from policies.learning.dqn import PRETRAINED_DIR

    for name in ("dqn_wc600.pt", "improved_dqn_wc300.pt"):
        assert (PRETRAINED_DIR / name).read_bytes().startswith(MAGIC)
        assert load_checkpoint(PRETRAINED_DIR / name)["format_version"] == 2
    _make_checkpoint("legacy", tmp_path / "old.pt", assets)
    with pytest.raises(CheckpointError, match="no checksum"):
        load_checkpoint(tmp_path / "old.pt")
    upgrade_legacy(tmp_path / "old.pt", tmp_path / "new.pt")
    assert (tmp_path / "new.pt").read_bytes().startswith(MAGIC)
    assert load_checkpoint(tmp_path / "new.pt")["format_version"] == 2


# ------------------------------------------------------------------------------------------ lock
def test_stale_lock_of_a_dead_process_is_taken_over_and_released(assets, tmp_path) -> None:
    from rmfs_agents.experiments.training import LOCK_NAME, train_main

    run = tmp_path / "run"
    _make_run("ok", run, assets)
    (run / LOCK_NAME).write_text(json.dumps({"pid": 99_999_999, "host": os.uname().nodename}))
    assert train_main([*TRAIN[1:], "--episodes", "2", "--out", str(run), "--resume"]) == 0
    assert not (run / LOCK_NAME).exists()
    assert load_checkpoint(run / "checkpoint.pt")["episode"] == 2


# ------------------------------------------------------------------------------------------ memory
def test_finished_models_are_freed_without_close() -> None:
    import tracemalloc

    from mesa import batch_run

    from rmfs_agents.model import RMFSModel

    model = RMFSModel(seed=0, **TINY)
    summary = model.run()
    assert model.summary()["completed_tasks"] == summary["completed_tasks"]  # still inspectable
    assert len(model.datacollector.get_model_vars_dataframe()) > 0 and model.decisions
    ref = weakref.ref(model)
    del model
    gc.collect()
    assert ref() is None, "a finished model is kept alive"

    RMFSModel(seed=99, **TINY).run()  # warm caches
    gc.collect()
    tracemalloc.start()
    try:
        gc.collect()
        before = tracemalloc.get_traced_memory()[0]
        for seed in range(30):
            RMFSModel(seed=seed, **TINY).run()
        gc.collect()
        growth = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert growth < 2_000_000, f"30 finished models kept {growth / 1e6:.1f} MB"

    gc.collect()
    alive_before = {id(o) for o in gc.get_objects() if type(o) is RMFSModel}  # other tests' unfinished models
    rows = batch_run(
        RMFSModel,
        parameters={"seed": list(range(4)), **TINY},
        iterations=1,
        max_steps=50_000,
        number_processes=1,
        data_collection_period=-1,
        display_progress=False,
    )
    assert len(rows) == 4 and all(r["complete"] and r["makespan_s"] > 0 for r in rows)
    gc.collect()
    assert not [o for o in gc.get_objects() if type(o) is RMFSModel and id(o) not in alive_before]


# ----------------------------------------------------------------------------------------- matplotlib backend
def test_plots_leave_the_matplotlib_backend_alone(assets, tmp_path) -> None:
    import matplotlib

    from rmfs_agents.experiments.compare import plot_figure8
    from rmfs_agents.experiments.training import plot_history

    old = matplotlib.get_backend()
    matplotlib.use("svg")  # a notebook's backend stands in: any non-Agg one
    try:
        paths = plot_history(assets / "run" / "history.csv", tmp_path, "dqn")
        row = {
            "policy": "greedy",
            "n_tasks": 5,
            "makespan_mean": 10.0,
            "makespan_ci95": 1.0,
            "bound_mean": 8.0,
        }
        fig8 = plot_figure8([row, {**row, "n_tasks": 10, "makespan_mean": 20.0}], tmp_path / "f8.png")
        assert matplotlib.get_backend() == "svg"
        for p in [*paths, fig8]:
            assert Path(p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    finally:
        matplotlib.use(old)
