"""What the bad-input corpus shares: the tiny scenario, the prepared inputs, and the one CLI check.

The corpus (``tests/test_bad_input_cli.py``, ``test_bad_input_files.py``, ``test_bad_input_python.py``) is
table-driven: a case is its prepared inputs (:func:`prepare`), the arguments or the call, the words its
message must contain (the field or the file, and the value) and, for the CLI, the exit status. The rule
checked (:func:`check_cli`):

* status 2 (bad input): one paragraph on stderr (one line), no traceback, before any work, and every file
  in the case's folder byte-for-byte unchanged, nothing added or removed;
* status 4 (a plugin policy failed): the first line names the policy and the call, the plugin's traceback
  follows it, and no file that was there is changed or removed.

This module holds no tests; the test modules import its helpers.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import sys
import textwrap
from pathlib import Path
from typing import Any

import torch

from policies.learning.checkpoint import load_checkpoint, pack, save_atomic
from rmfs_agents.cli import main

torch.set_num_threads(1)

TINY = {"n_robots": 3, "n_tasks": 5, "block_rows": 2, "block_cols": 3, "n_stations": 2}
FAST = {"training.learning_starts": 16, "training.batch_size": 16, "training.target_update": 20}
SET = [x for k, v in TINY.items() for x in ("--set", f"{k}={v}")]
TRAIN_SET = SET + [x for k, v in FAST.items() for x in ("--set", f"{k}={v}")]
TRAIN = ["train", "--algo", "dqn", "--episodes", "1", "--no-progress", *TRAIN_SET]
CMP_SET = [x for k, v in TINY.items() if k != "n_tasks" for x in ("--set", f"{k}={v}")]
COMPARE = ["compare", "--no-progress", "--tasks", "5", "--seeds", "0-0", *CMP_SET]
RUN = ["run", "--quiet", *SET]
DQN_RUN = [*RUN, "--policy", "dqn", "--checkpoint"]
#: The shipped checkpoints (always there): one of each learning policy.
SHIPPED = Path(__file__).resolve().parents[1] / "rmfs_agents" / "data"


# ------------------------------------------------------------------------------------------ assets
def train_assets(tmp_path_factory) -> Path:
    """One real 1-episode training (checkpoint.pt, policy.pt, history.csv, plots) to derive inputs from.

    Each test module makes it its ``assets`` fixture (module scope).
    """
    from rmfs_agents.config import build_config
    from rmfs_agents.experiments.training import train

    base = tmp_path_factory.mktemp("assets")
    train(build_config(None, **TINY, **FAST), "dqn", 1, base / "run", progress=False)
    return base


def flip(data: bytes, at: int) -> bytes:
    """``data`` with the lowest bit of byte ``at`` flipped."""
    b = bytearray(data)
    b[at] ^= 0x01
    return bytes(b)


def policy_variant(name: str, state: dict[str, Any]) -> Any:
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


def make_checkpoint(name: str, path: Path, assets: Path) -> None:
    """A checkpoint file ``path`` derived from the trained one, with the defect ``name``."""
    good = assets / "run" / "policy.pt"
    data = good.read_bytes()
    if name == "good":
        shutil.copy(good, path)
    elif name == "bitflip":
        path.write_bytes(flip(data, len(data) - 50))
    elif name == "bitflip_header":
        path.write_bytes(flip(data, data.index(b'"sha256": "') + 14))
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
        save_atomic(policy_variant(name, load_checkpoint(good)), path)


def make_run(name: str, run: Path, assets: Path) -> None:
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
        ckpt.write_bytes(flip(data, len(data) // 2))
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


#: A plugin's ``decide`` that accepts nothing (for the cases that fail in another call).
_NOTHING = "def decide(self, ctx):\n    return Decision([])\n\n"
#: Plugin modules that fail on purpose, by the call that fails: the policy is ``rmfs_bad_<key>:P``.
PLUGINS = {
    "decide_value": "def decide(self, ctx):\n    raise ValueError('no task suits me')",
    "decide_runtime": "def decide(self, ctx):\n    raise RuntimeError('the plugin broke')",
    "decide_exit": "def decide(self, ctx):\n    sys.exit(0)",
    "decide_key": "def decide(self, ctx):\n    return {}['accepts']",
    "decide_type": "def decide(self, ctx):\n    return len(None)",
    "observe": "learning = True\n\n" + _NOTHING + "def observe(self, record):\n    raise ValueError('x')",
    "reset": _NOTHING + "def reset(self, scenario):\n    raise OSError('gone')",
    "end_episode": (
        "def decide(self, ctx):\n    taken, accepts = set(), []\n    for i in range(ctx.n_robots):\n"
        "        for k in range(ctx.n_tasks):\n            if ctx.feasible[i, k] and k not in taken:\n"
        "                accepts.append((i, k))\n                taken.add(k)\n                break\n"
        "    return Decision(accepts)\n\ndef end_episode(self):\n    raise RuntimeError('cannot stop')"
    ),
    "init": "def __init__(self):\n    raise RuntimeError('cannot start')\n\ndef decide(self, ctx):\n    pass",
    "init_exit": "def __init__(self):\n    sys.exit(0)\n\ndef decide(self, ctx):\n    pass",
}
#: Plugin modules that fail while they are imported.
IMPORT_PLUGINS = {
    "import_exit": "import sys\nsys.exit(0)\n",
    "import_kbi": "raise KeyboardInterrupt\n",
    "import_runtime": "raise RuntimeError('broken on purpose')\n",
    "import_dependency": "import rmfs_no_such_dependency_xyz\n",
    "import_syntax": "def (:\n",
}


def _plugin_source(key: str) -> str:
    if key in IMPORT_PLUGINS:
        return IMPORT_PLUGINS[key]
    body = textwrap.indent(PLUGINS[key], "    ")
    return (
        "import sys\n\nfrom policies.base import BasePolicy\nfrom rmfs_agents.decision import Decision\n\n\n"
        f"class P(BasePolicy):\n    '''A plugin that fails on purpose ({key}).'''\n\n{body}\n"
    )


def prepare(d: Path, prep: list[Any], assets: Path | None) -> None:
    """Create a case's inputs in the folder ``d``.

    Items: ``"file"`` (``file.txt``), ``"results"``, ``"baselines"``, ``"ckpt:NAME"``, ``"run:NAME"``,
    ``"cfg:NAME"``, ``"comparison:FILE,..."`` (a folder ``cmp`` holding those files of a comparison),
    ``"plugin:KEY"`` (the module ``rmfs_bad_KEY``), ``"fifo:NAME"``, ``"dir:NAME"``, ``"link:LINK=TARGET"``
    and ``(name, bytes or text)`` for a file with those contents.
    """
    for item in prep:
        if isinstance(item, tuple):
            name, data = item
            (d / name).parent.mkdir(parents=True, exist_ok=True)
            if isinstance(data, bytes):
                (d / name).write_bytes(data)
            else:
                (d / name).write_text(data)
            continue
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
            make_checkpoint(name, d / f"{name}.pt", assets)
        elif kind == "run":
            make_run(name or "ok", d / "run", assets)
        elif kind == "cfg":
            files = {
                "txt": ("scenario.txt", "n_robots = 3\n"),
                "malformed": ("bad.json", "{not json"),
                "list": ("list.json", "[1, 2]"),
                "badvalue": ("neg.json", '{"fleet": {"n_robots": -2}}'),
                "good": ("c.json", json.dumps({"fleet": {"n_robots": 3}})),
                "good_toml": ("c.toml", "seed = 1\n"),
            }
            fname, text = files[name]
            (d / fname).write_text(text)
        elif kind == "comparison":
            (d / "cmp").mkdir(exist_ok=True)
            for fname in name.split(","):
                (d / "cmp" / fname).write_text("policy,n_tasks,seed\ngreedy,5,0\n")
        elif kind == "plugin":
            (d / f"rmfs_bad_{name}.py").write_text(_plugin_source(name))
        elif kind == "fifo":
            os.mkfifo(d / name)
        elif kind == "dir":
            (d / name).mkdir()
        elif kind == "link":
            link, _, target = name.partition("=")
            (d / link).symlink_to(d / target)
        else:  # pragma: no cover
            raise KeyError(item)


def snapshot(d: Path) -> dict[str, bytes | str | None]:
    """Every path under ``d`` with its contents (files), its target (links) or ``None`` (others)."""
    out: dict[str, bytes | str | None] = {}
    for p in sorted(d.rglob("*")):
        mode = p.lstat().st_mode
        if stat.S_ISLNK(mode):
            out[str(p.relative_to(d))] = f"-> {os.readlink(p)}"
        elif stat.S_ISREG(mode):
            out[str(p.relative_to(d))] = p.read_bytes()
        else:
            out[str(p.relative_to(d))] = None
    return out


def forget_plugins() -> None:
    """Drop the case plugins from ``sys.modules`` and the policy cache (each case imports afresh)."""
    import policies.base as base

    for name in [m for m in sys.modules if m.startswith("rmfs_bad_")]:
        del sys.modules[name]
    for spec in [s for s in base._SPECS if s.startswith("rmfs_bad_")]:
        del base._SPECS[spec]


def check_cli(d: Path, argv: list[str], words: list[str], status: int, capsys) -> None:
    """Run ``rmfs`` on ``argv`` (``{d}`` is the case folder) and check the rule of its ``status``."""
    before = snapshot(d)
    capsys.readouterr()
    try:
        rc = main([a.replace("{d}", str(d)) for a in argv])
    except SystemExit as exc:  # pragma: no cover - a parser that exits instead of reporting
        rc = exc.code
    finally:
        forget_plugins()
    err = capsys.readouterr().err.strip()
    assert rc == status, err
    first = err.splitlines()[0] if err else ""
    for w in words:
        assert w.replace("{d}", str(d)) in first, (w, err)
    assert first and "Traceback" not in first, err
    after = snapshot(d)
    if status == 2:
        assert "Traceback" not in err and "\n" not in err, err  # one paragraph, one line
        assert after == before, "a refused command changed, added or removed files"
    else:
        assert "Traceback" in err.split("\n", 1)[1], err  # the plugin's own traceback, below the line
        assert {k: v for k, v in after.items() if k in before} == before, "files that were there changed"
        assert set(before) <= set(after)


def plugin_folder(tmp_path: Path, monkeypatch) -> Path:
    """The case folder ``tmp_path/case``, on ``sys.path`` for plugins, without writing ``__pycache__``.

    The modules with plugin cases make it their ``plugin_path`` fixture (and call :func:`forget_plugins`).
    """
    d = tmp_path / "case"
    d.mkdir()
    monkeypatch.syspath_prepend(str(d))
    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    return d
