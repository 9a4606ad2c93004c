"""Bad input in files: scenario files, checkpoints, and output paths that cannot or must not be written.

Each case: the prepared files, the arguments (``{d}`` is the case folder), the words the message must
contain (the file or option, and what is wrong) and the exit status 2; :func:`check_cli` holds the rule (one
paragraph, no traceback, every file in the case folder byte-for-byte unchanged, nothing added).
"""

from __future__ import annotations

import json

import pytest
from test_bad_input_common import (
    DQN_RUN,
    RUN,
    check_cli,
    prepare,
)


def _c(case_id: str, argv: list[str], words: list[str], prep: tuple = (), status: int = 2) -> tuple:
    return (case_id, list(prep), argv, words, status)


def _bomb(levels: int = 9, width: int = 9) -> str:
    """A YAML alias bomb: each level repeats the one below ``width`` times (``width ** levels`` values)."""
    lines = ["l0: &l0 [" + ", ".join(['"x"'] * width) + "]"]
    for i in range(1, levels):
        lines.append(f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * width) + "]")
    return "\n".join(["policy_kwargs:", *(f"  {ln}" for ln in lines)]) + "\n"


#: ``(suffix, text)`` of a file setting ``path`` (dotted, two levels) to ``value``, in each format.
def _file(fmt: str, section: str, key: str, value: object) -> tuple[str, str]:
    if fmt == "json":
        return "c.json", json.dumps({section: {key: value}})
    if fmt == "yaml":
        return "c.yaml", f"{section}:\n  {key}: {json.dumps(value)}\n"
    text = json.dumps(value) if not isinstance(value, bool) else str(value).lower()
    return "c.toml", f"[{section}]\n{key} = {text}\n"


#: Values of the wrong kind in a file: (section, key, value, words).
_KINDS = [
    ("fleet", "n_robots", True, ["fleet.n_robots", "True", "boolean"]),
    ("fleet", "n_robots", "5", ["fleet.n_robots", "'5'", "text"]),
    ("orders", "n_tasks", False, ["orders.n_tasks", "False"]),
    ("stations", "pick_s_per_item", "10", ["stations.pick_s_per_item", "'10'"]),
    ("orders", "merge_lines", "yes", ["orders.merge_lines", "'yes'"]),
    ("layout", "block_width", 3, ["layout.block_width", "3", "MAX_BLOCK_WIDTH"]),
    ("layout", "ascii_map", "   ", ["layout.ascii_map", "empty"]),
]

CONFIG_CASES = [
    _c("config-missing", ["run", "--config", "{d}/none.toml"], ["none.toml", "does not exist"]),
    _c("config-suffix", ["run", "--config", "{d}/scenario.txt"], ["scenario.txt", ".txt"], ["cfg:txt"]),
    _c("config-malformed", ["run", "--config", "{d}/bad.json"], ["bad.json", "malformed"], ["cfg:malformed"]),
    _c("config-list", ["run", "--config", "{d}/list.json"], ["list.json", "mapping"], ["cfg:list"]),
    _c("config-bad-value", ["run", "--config", "{d}/neg.json"], ["fleet.n_robots", "-2"], ["cfg:badvalue"]),
    _c(
        "config-folder", ["run", "--config", "{d}/conf.toml"], ["conf.toml", "is a folder"], ["dir:conf.toml"]
    ),
    _c("config-fifo", ["run", "--config", "{d}/pipe.toml"], ["pipe.toml", "named pipe"], ["fifo:pipe.toml"]),
    _c("config-fifo-layout", ["layout", "--config", "{d}/p.yaml"], ["p.yaml", "named pipe"], ["fifo:p.yaml"]),
    _c(
        "config-folder-config",
        ["config", "--config", "{d}/c.json"],
        ["c.json", "is a folder"],
        ["dir:c.json"],
    ),
    _c("config-device", ["run", "--config", "/dev/null"], ["/dev/null", "device"]),
    _c(
        "config-binary",
        ["run", "--config", "{d}/b.toml"],
        ["b.toml", "binary"],
        [("b.toml", bytes(range(256)))],
    ),
    _c(
        "config-utf16-bom",
        ["run", "--config", "{d}/u.json"],
        ["u.json", "UTF-16"],
        [("u.json", '{"seed": 1}'.encode("utf-16"))],
    ),
    _c(
        "config-utf16-be-bom",
        ["run", "--config", "{d}/u.yaml"],
        ["u.yaml", "UTF-16"],
        [("u.yaml", "\ufeffseed: 1\n".encode("utf-16-be"))],
    ),
    _c(
        "config-utf16-no-bom",
        ["run", "--config", "{d}/u.toml"],
        ["u.toml", "NUL bytes"],
        [("u.toml", "seed = 1\n".encode("utf-16-le"))],
    ),
    _c(
        "config-latin1",
        ["config", "--config", "{d}/l.toml"],
        ["l.toml", "not UTF-8", "0xc6"],
        [("l.toml", 'name = "\u00c6r\u00f8"\n'.encode("latin-1"))],
    ),
    _c(
        "config-nul-in-json",
        ["run", "--config", "{d}/n.json"],
        ["n.json", "NUL"],
        [("n.json", b'{"seed": 1}\x00')],
    ),
    _c(
        "config-too-large",
        ["run", "--config", "{d}/big.json"],
        ["big.json", "MAX_CONFIG_BYTES"],
        [("big.json", b'{"name": "' + b"x" * (16 * 2**20) + b'"}')],
    ),
    _c(
        "config-alias-bomb",
        ["run", "--config", "{d}/bomb.yaml"],
        ["bomb.yaml", "MAX_ITEMS"],
        [("bomb.yaml", _bomb())],
    ),
    _c(
        "config-many-aliases",
        ["run", "--config", "{d}/a.yaml"],
        ["a.yaml", "YAML aliases", "MAX_YAML_ALIASES"],
        [("a.yaml", "x: &x 1\npolicy_kwargs:\n" + "".join(f"  k{i}: *x\n" for i in range(101)))],
    ),
    _c(
        "config-deep-json",
        ["run", "--config", "{d}/deep.json"],
        ["deep.json", "32 levels", "MAX_DEPTH"],
        [("deep.json", '{"policy_kwargs": ' + '{"a":' * 40 + "1" + "}" * 40 + "}")],
    ),
    _c(
        "config-deep-json-recursion",
        ["run", "--config", "{d}/deeper.json"],
        ["deeper.json", "too deep"],
        [("deeper.json", "[" * 100_000 + "]" * 100_000)],
    ),
    _c(
        "config-deep-yaml",
        ["run", "--config", "{d}/deep.yaml"],
        ["deep.yaml", "MAX_DEPTH"],
        [("deep.yaml", "policy_kwargs: " + "[" * 40 + "]" * 40 + "\n")],
    ),
    _c(
        "config-deep-toml",
        ["run", "--config", "{d}/deep.toml"],
        ["deep.toml", "MAX_DEPTH"],
        [("deep.toml", "policy_kwargs = " + "{a = " * 40 + "1" + "}" * 40 + "\n")],
    ),
    _c(
        "config-deep-kwargs",
        ["run", "--config", "{d}/k.json"],
        ["policy_kwargs", "MAX_KWARGS_DEPTH"],
        [("k.json", json.dumps({"policy_kwargs": json.loads('{"a":' * 10 + "1" + "}" * 10)}))],
    ),
    _c("config-empty-json", ["run", "--config", "{d}/e.json"], ["e.json", "malformed"], [("e.json", "")]),
    _c(
        "config-empty-yaml",
        ["run", "--config", "{d}/e.yaml"],
        ["e.yaml", "mapping", "NoneType"],
        [("e.yaml", "")],
    ),
    _c(
        "config-yaml-list",
        ["run", "--config", "{d}/l.yaml"],
        ["l.yaml", "mapping", "list"],
        [("l.yaml", "- 1\n")],
    ),
    _c(
        "config-toml-syntax",
        ["run", "--config", "{d}/s.toml"],
        ["s.toml", "malformed"],
        [("s.toml", "a = = 1\n")],
    ),
    _c(
        "config-yaml-tag",
        ["run", "--config", "{d}/t.yaml"],
        ["t.yaml", "malformed"],
        [("t.yaml", "seed: !!python/object:os.system [echo]\n")],
    ),
    _c(
        "config-n-tasks-million",
        ["run", "--config", "{d}/n.toml"],
        ["orders.n_tasks", "1000000", "100000"],
        [("n.toml", "max_ticks = 3\n[orders]\nn_tasks = 1000000\n")],
    ),
    _c(
        "config-tick-tiny",
        ["run", "--config", "{d}/t.json"],
        ["tick_s", "1e-300"],
        [("t.json", '{"tick_s": 1e-300}')],
    ),
    *[
        _c(f"config-kind-{fmt}-{key}-{i}", ["run", "--config", f"{{d}}/{fname}"], words, [(fname, text)])
        for i, (section, key, value, words) in enumerate(_KINDS)
        for fmt in ("json", "yaml", "toml")
        for fname, text in [_file(fmt, section, key, value)]
        if not (fmt == "toml" and value is None)
    ],
    _c(
        "train-config-binary",
        ["train", "--algo", "dqn", "--config", "{d}/b.json", "--out", "{d}/r"],
        ["b.json"],
        [("b.json", b"\xff\xd8\xff\xe0")],
    ),
]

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

CHECKPOINT_CASES = [
    _c(
        "checkpoint-for-greedy",
        [*RUN, "--policy", "greedy", "--checkpoint", "{d}/good.pt"],
        ["checkpoint", "good.pt", "greedy", "takes no checkpoint"],
        ["ckpt:good"],
    ),
    _c("checkpoint-missing", [*DQN_RUN, "{d}/none.pt"], ["none.pt", "does not exist"]),
    _c(  # trained by dqn (the assets), run as improved_dqn
        "checkpoint-other-algo",
        [*RUN, "--policy", "improved_dqn", "--checkpoint", "{d}/good.pt"],
        ["good.pt", "trained by dqn", "not by improved_dqn"],
        ["ckpt:good"],
    ),
    *[
        _c(f"checkpoint-{v}", [*DQN_RUN, f"{{d}}/{v}.pt"], [f"{v}.pt", *w], [f"ckpt:{v}"])
        for v, w in _CKPT_WORDS.items()
    ],
]

OUTPUT_CASES = [
    # parents and kinds
    _c(
        "run-json-under-file",
        [*RUN, "--json", "{d}/file.txt/s.json"],
        ["--json", "file.txt", "is a file"],
        ["file"],
    ),
    _c("run-json-is-folder", [*RUN, "--json", "{d}"], ["--json", "folder"]),
    _c(
        "run-animate-under-file",
        [*RUN, "--animate", "{d}/file.txt/a.gif"],
        ["--animate", "file.txt"],
        ["file"],
    ),
    _c("config-out-under-file", ["config", "--out", "{d}/file.txt/c.toml"], ["--out", "file.txt"], ["file"]),
    _c("config-out-suffix", ["config", "--out", "{d}/c.txt"], ["--out", "c.txt", ".txt"]),
    _c("config-out-folder", ["config", "--out", "{d}"], ["--out", "folder"]),
    _c("layout-out-under-file", ["layout", "--out", "{d}/file.txt/m.txt"], ["--out", "file.txt"], ["file"]),
    _c("layout-out-folder", ["layout", "--out", "{d}"], ["--out", "folder"]),
    # devices: /dev/full takes nothing (ENOSPC), which would come only after the run
    _c("run-json-dev-full", [*RUN, "--json", "/dev/full"], ["--json", "/dev/full", "device"]),
    _c("run-animate-dev-full", [*RUN, "--animate", "/dev/full"], ["--animate", "/dev/full", "device"]),
    _c("layout-out-dev-full", ["layout", "--out", "/dev/full"], ["--out", "/dev/full", "device"]),
    _c("config-out-dev-full", ["config", "--out", "/dev/full"], ["--out", "/dev/full"]),
    # empty paths are no paths (they used to be skipped silently)
    _c("run-config-empty", [*RUN, "--config", ""], ["--config", "''", "empty"]),
    _c("run-json-empty", [*RUN, "--json", ""], ["--json", "''"]),
    _c("run-animate-empty", [*RUN, "--animate", ""], ["--animate", "''"]),
    _c("run-checkpoint-empty", [*RUN, "--policy", "dqn", "--checkpoint", ""], ["--checkpoint", "''"]),
    _c("config-out-empty", ["config", "--out", ""], ["--out", "''"]),
    _c("layout-out-empty", ["layout", "--out", ""], ["--out", "''"]),
    _c("layout-config-empty", ["layout", "--config", " "], ["--config", "' '"]),
    _c("run-checkpoint-fifo", [*DQN_RUN, "{d}/k.pt"], ["k.pt", "named pipe"], ["fifo:k.pt"]),
    # an output that is an input (resolved): the input would be replaced
    _c(
        "run-json-is-config",
        [*RUN, "--config", "{d}/c.json", "--json", "{d}/c.json"],
        ["--json", "c.json", "--config"],
        ["cfg:good"],
    ),
    _c(
        "run-json-is-config-resolved",
        [*RUN, "--config", "{d}/c.json", "--json", "{d}/sub/../c.json"],
        ["--json", "c.json", "--config"],
        ["cfg:good", "dir:sub"],
    ),
    _c(
        "run-json-is-config-symlink",
        [*RUN, "--config", "{d}/c.json", "--json", "{d}/link.json"],
        ["--json", "link.json", "--config"],
        ["cfg:good", "link:link.json=c.json"],
    ),
    _c(
        "run-animate-is-config",
        [*RUN, "--config", "{d}/c.json", "--animate", "{d}/c.json"],
        ["--animate", "c.json", "--config"],
        ["cfg:good"],
    ),
    _c(
        "run-json-is-checkpoint",
        [*RUN, "--policy", "dqn", "--checkpoint", "{d}/good.pt", "--json", "{d}/good.pt"],
        ["--json", "good.pt", "--checkpoint"],
        ["ckpt:good"],
    ),
    _c(
        "run-json-is-animate",
        [*RUN, "--json", "{d}/out.gif", "--animate", "{d}/out.gif"],
        ["--json", "--animate", "out.gif"],
    ),
    _c(
        "config-out-is-config",
        ["config", "--config", "{d}/c.toml", "--out", "{d}/c.toml"],
        ["--out", "c.toml", "--config"],
        ["cfg:good_toml"],
    ),
    _c(
        "config-out-is-config-relative",
        ["config", "--config", "{d}/c.toml", "--out", "{d}/./c.toml"],
        ["--out", "c.toml", "--config"],
        ["cfg:good_toml"],
    ),
    _c(
        "layout-out-is-config",
        ["layout", "--config", "{d}/c.toml", "--out", "{d}/c.toml"],
        ["--out", "c.toml", "--config"],
        ["cfg:good_toml"],
    ),
]

CASES = CONFIG_CASES + CHECKPOINT_CASES + OUTPUT_CASES


@pytest.mark.parametrize(
    ("prep", "argv", "words", "status"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_files_are_refused_cleanly(prep, argv, words, status, tmp_path, assets, capsys) -> None:
    d = tmp_path / "case"
    d.mkdir()
    prepare(d, prep, assets)
    check_cli(d, argv, words, status, capsys)


def test_files_corpus_size() -> None:
    assert len(CASES) >= 100
