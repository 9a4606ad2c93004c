"""Checkpoint files of the learning policies: atomic writes, a format version, a checksum, a schema check.

A checkpoint file (format version 2) is a small text header followed by the payload::

    RMFS-CHECKPOINT
    {"format_version": 2, "kind": "rmfs-dqn", "payload_bytes": 46399, "sha256": "9f2c..."}
    <payload: torch.save of the state dict, numpy arrays packed as tensors>

:func:`save_atomic` writes it to ``PATH.tmp``, fsyncs and renames it over ``PATH``, so a kill never leaves
a half-written file. :func:`load_checkpoint` refuses, with a :class:`CheckpointError` (a ``ValueError``)
naming the file and the offending field or value:

* a file that is not a checkpoint, is truncated, or whose payload's SHA-256 differs from the header's (a
  flipped bit anywhere, in the header or the payload, is caught);
* a payload that is not a mapping, of another ``kind``, format version or observation schema;
* a missing or mistyped field, network weights whose names or shapes do not match the recorded
  ``training.hidden``, non-finite weights, negative or non-integer counters.

The payload is read with ``torch.load(weights_only=True)``: no code in a checkpoint is ever run.

Format version 1 (the plain ``torch.save`` file of earlier versions) had no checksum; it is read only for
the files whose SHA-256 is pinned in :data:`LEGACY_SHA256` (the shipped pretrained checkpoints). Any other
version-1 file is refused; :func:`upgrade_legacy` rewrites one you trust in the current format.

Settings renamed since a checkpoint was written (``training.epsilon_*``, now ``training.greedy_prob_*``; see
:data:`rmfs_agents.config.RENAMED_KEYS`) are migrated on load by :func:`_rename_legacy_keys`; the file
itself is left as it is.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = [
    "CHECKPOINT_KIND",
    "FORMAT_VERSION",
    "LEGACY_SHA256",
    "MAGIC",
    "CheckpointError",
    "check_checkpoint",
    "expected_network_shapes",
    "load_checkpoint",
    "pack",
    "save_atomic",
    "unpack",
    "upgrade_legacy",
]

#: Version of the checkpoint layout; a checkpoint with another version is refused.
FORMAT_VERSION = 2
CHECKPOINT_KIND = "rmfs-dqn"
#: First line of a checkpoint file.
MAGIC = b"RMFS-CHECKPOINT\n"
_MAX_HEADER = 4096
#: SHA-256 of the version-1 files (no checksum inside) that are still read: the shipped pretrained ones.
LEGACY_SHA256 = frozenset(
    {
        # rmfs_agents/data/dqn_paper.pt
        "de9429d39993acebafd9c795d8b30b0d97e40f1a7aa678ddd47bb88bf7b46d27",
        # rmfs_agents/data/improved_dqn_paper.pt
        "bb3a7654de589514d3ca7459a8315c716ac81d3934f9f2de18bde8cbad26f2ae",
    }
)
_ALGOS = ("dqn", "improved_dqn", "dqn_learner")


class CheckpointError(ValueError):
    """An unusable checkpoint: the message names the file and the offending field or value."""


# ---------------------------------------------------------------------------------- packing
def pack(obj: Any) -> Any:
    """Turn numpy arrays (recursively) into tensors so that ``torch.load(weights_only=True)`` reads them."""
    if isinstance(obj, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(obj).copy())
    if isinstance(obj, dict):
        return {k: pack(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return type(obj)(pack(v) for v in obj)
    return obj


def unpack(obj: Any) -> Any:
    """Inverse of :func:`pack`: tensors back to numpy arrays (recursively)."""
    if isinstance(obj, torch.Tensor):
        return obj.numpy()
    if isinstance(obj, dict):
        return {k: unpack(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return type(obj)(unpack(v) for v in obj)
    return obj


# ---------------------------------------------------------------------------------- file I/O
def _encode(state: dict[str, Any]) -> bytes:
    buf = io.BytesIO()
    torch.save(pack(state), buf)
    payload = buf.getvalue()
    header = {
        "format_version": FORMAT_VERSION,
        "kind": CHECKPOINT_KIND,
        "payload_bytes": len(payload),
        "sha256": hashlib.sha256(payload).hexdigest(),
    }
    return MAGIC + json.dumps(header, sort_keys=True).encode("ascii") + b"\n" + payload


def save_atomic(state: dict[str, Any], path: str | Path) -> Path:
    """Write ``state`` as a checksummed checkpoint: ``path.tmp``, fsync, then ``os.replace`` onto ``path``.

    Args:
        state: The checkpoint fields (numpy arrays are stored as tensors).
        path: The file; its folder is created if needed.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = _encode(state)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


def _torch_load(data: bytes, source: str) -> Any:
    try:
        return torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means "not our checkpoint"
        detail = " ".join(str(exc).split())[:300]
        raise CheckpointError(f"{source} cannot be read: {detail}") from None


def _decode(data: bytes, source: str) -> Any:
    """The payload of a checkpoint file's bytes, its header and checksum verified."""
    if not data.startswith(MAGIC):
        if data.startswith(b"PK\x03\x04"):  # a plain torch.save zip: format version 1, no checksum
            digest = hashlib.sha256(data).hexdigest()
            if digest in LEGACY_SHA256:
                return _torch_load(data, source)
            raise CheckpointError(
                f"{source} is in checkpoint format version 1, which carries no checksum (sha256 "
                f"{digest[:16]}...), "
                "and is not one of the shipped pretrained files; it is refused since corruption could not be "
                "detected. If you trust it, rewrite it with "
                "policies.learning.checkpoint.upgrade_legacy(path)"
            )
        raise CheckpointError(
            f"{source} cannot be read: not an rmfs checkpoint file (no {MAGIC.strip().decode()} header)"
        )
    end = data.find(b"\n", len(MAGIC), len(MAGIC) + _MAX_HEADER)
    if end < 0:
        raise CheckpointError(f"{source} cannot be read: the checkpoint header is cut off or corrupted")
    try:
        header = json.loads(data[len(MAGIC) : end].decode("ascii"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise CheckpointError(f"{source} cannot be read: the checkpoint header is corrupted") from None
    if not isinstance(header, dict):
        raise CheckpointError(f"{source} cannot be read: the checkpoint header is corrupted")
    version = header.get("format_version")
    if version != FORMAT_VERSION:
        raise CheckpointError(
            f"{source}: checkpoint format version {version!r} is not supported (this code reads version "
            f"{FORMAT_VERSION})"
        )
    if header.get("kind") != CHECKPOINT_KIND:
        raise CheckpointError(f"{source}: not an rmfs DQN checkpoint (kind {header.get('kind')!r})")
    payload = data[end + 1 :]
    size, digest = header.get("payload_bytes"), header.get("sha256")
    if not isinstance(size, int) or not isinstance(digest, str):
        raise CheckpointError(f"{source} cannot be read: the checkpoint header lacks payload_bytes or sha256")
    if len(payload) != size:
        raise CheckpointError(
            f"{source} is truncated or padded: the header says {size} payload bytes, the file holds "
            f"{len(payload)}"
        )
    actual = hashlib.sha256(payload).hexdigest()
    if actual != digest:
        raise CheckpointError(
            f"{source} is corrupted: the SHA-256 of its payload is {actual[:16]}..., the header records "
            f"{digest[:16]}... (a flipped bit or a damaged copy); it is refused"
        )
    return _torch_load(payload, source)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read, verify (checksum) and check (schema) a checkpoint file.

    Args:
        path: The checkpoint file.

    Returns:
        The checkpoint's fields (tensors as saved; the replay buffer packed, see :func:`unpack`).

    Raises:
        CheckpointError: The file is missing, unreadable, corrupted or incompatible; the message names why.
    """
    if not isinstance(path, str | os.PathLike):
        raise CheckpointError(f"checkpoint = {path!r}: expected a file path")
    path = Path(path)
    source = f"checkpoint {str(path)!r}"
    if path.is_dir():
        raise CheckpointError(f"{source} is a folder, not a checkpoint file")
    if not path.is_file():
        raise CheckpointError(f"{source} does not exist")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"{source} cannot be read: {exc.strerror}") from None
    state = _rename_legacy_keys(_decode(data, source))
    check_checkpoint(state, source)
    return state


def _rename_legacy_keys(state: Any) -> Any:
    """A checkpoint with the renamed training settings under their new names (old values kept).

    Checkpoints written before the rename store ``training.epsilon_start``, ``epsilon_end`` and
    ``epsilon_increment`` (in ``training`` and in ``scenario.training``); they become ``greedy_prob_start``,
    ``greedy_prob_end`` and ``greedy_prob_increment`` (:data:`rmfs_agents.config.RENAMED_KEYS`). Anything
    else, including a checkpoint that is not a mapping, is returned as it is for :func:`check_checkpoint`.

    Args:
        state: A decoded checkpoint.

    Returns:
        A shallow copy of ``state`` whose ``training`` mappings use the current names (``state`` itself
        when it is not a mapping).
    """
    from rmfs_agents.config import RENAMED_KEYS

    def renamed(training: Any) -> Any:
        if not isinstance(training, dict) or not RENAMED_KEYS.keys() & training.keys():
            return training
        return {RENAMED_KEYS.get(k, k): v for k, v in training.items()}

    if not isinstance(state, dict):
        return state
    out = dict(state)
    if "training" in state:
        out["training"] = renamed(state["training"])
    scenario = state.get("scenario")
    if isinstance(scenario, dict) and "training" in scenario:
        out["scenario"] = {**scenario, "training": renamed(scenario["training"])}
    return out


def upgrade_legacy(path: str | Path, out: str | Path | None = None) -> Path:
    """Rewrite a trusted version-1 checkpoint (no checksum) in the current format.

    Args:
        path: The version-1 file (a plain ``torch.save``), which you vouch for.
        out: Where to write (default: over ``path``, atomically).

    Returns:
        The file written.

    Raises:
        CheckpointError: The file is unreadable or fails the schema check.
    """
    source = f"checkpoint {str(path)!r}"
    state = _rename_legacy_keys(_torch_load(Path(path).read_bytes(), source))
    if isinstance(state, dict) and state.get("format_version") == 1:
        state = {**state, "format_version": FORMAT_VERSION}
    check_checkpoint(state, source)
    return save_atomic(state, out or path)


# ---------------------------------------------------------------------------------- schema
def expected_network_shapes(obs_dim: int, hidden: list[int] | tuple[int, ...]) -> dict[str, tuple[int, ...]]:
    """Parameter names and shapes of ``QNetwork(obs_dim, hidden)`` (computed, nothing allocated).

    Args:
        obs_dim: Observation length.
        hidden: Hidden layer widths.

    Returns:
        ``{"net.0.weight": (hidden[0], obs_dim), "net.0.bias": (hidden[0],), ...}`` up to the 2-unit output.
    """
    shapes: dict[str, tuple[int, ...]] = {}
    width = int(obs_dim)
    for i, h in enumerate([*hidden, 2]):
        shapes[f"net.{2 * i}.weight"] = (int(h), width)
        shapes[f"net.{2 * i}.bias"] = (int(h),)
        width = int(h)
    return shapes


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _check_weights(weights: Any, name: str, shapes: dict[str, tuple[int, ...]], source: str) -> None:
    if not isinstance(weights, Mapping):
        raise CheckpointError(
            f"{source}: {name} must be a mapping of weight tensors, got {type(weights).__name__}"
        )
    missing, extra = sorted(set(shapes) - set(weights)), sorted(set(weights) - set(shapes))
    if missing or extra:
        raise CheckpointError(
            f"{source}: {name} does not match training.hidden: missing weights {missing}, unexpected weights "
            f"{extra}"
        )
    for key, shape in shapes.items():
        t = weights[key]
        if not isinstance(t, torch.Tensor):
            raise CheckpointError(f"{source}: {name}.{key} must be a tensor, got {type(t).__name__}")
        if tuple(t.shape) != shape:
            raise CheckpointError(
                f"{source}: {name}.{key} has shape {tuple(t.shape)}, but training.hidden implies {shape}"
            )
        if not t.is_floating_point():
            raise CheckpointError(f"{source}: {name}.{key} has dtype {t.dtype}, expected a float tensor")
        if not bool(torch.isfinite(t).all()):
            raise CheckpointError(f"{source}: {name}.{key} holds non-finite values (NaN or infinity)")


def check_checkpoint(state: Any, source: str = "checkpoint") -> None:
    """Raise a :class:`CheckpointError` naming what makes ``state`` unusable with this code.

    Checks the kind, format version and observation schema, then every field the learner reads: ``algo``,
    the switches, ``training`` (a valid training config), ``obs_dim``, the ``online`` and ``target``
    weights (names, shapes from ``training.hidden``, finite), ``counters`` (non-negative integers) and,
    when present, ``idle_patience``, ``seed``, ``episode``, ``wall_s``, ``scenario`` and the training state
    (``optimizer``, ``replay``, ``rng``, ``rng_states``: mappings).

    Args:
        state: A loaded checkpoint.
        source: How to name it in the message.

    Raises:
        CheckpointError: The first problem found, naming the field and its value.
    """
    from pydantic import ValidationError

    from rmfs_agents.config import TrainingConfig
    from rmfs_agents.mdp import OBS_FEATURES, observation_schema

    if not isinstance(state, dict):
        raise CheckpointError(
            f"{source}: not an rmfs DQN checkpoint: it holds a {type(state).__name__}, not a mapping"
        )
    if state.get("kind") != CHECKPOINT_KIND:
        raise CheckpointError(f"{source}: not an rmfs DQN checkpoint (kind {state.get('kind')!r})")
    if state.get("format_version") not in (1, FORMAT_VERSION):
        raise CheckpointError(
            f"{source}: checkpoint format version {state.get('format_version')!r} is not supported "
            f"(this code reads version {FORMAT_VERSION})"
        )
    schema, mine = state.get("observation_schema"), observation_schema()
    if schema != mine:
        old = schema.get("version") if isinstance(schema, dict) else schema
        raise CheckpointError(
            f"{source}: trained on observation schema version {old!r}, this code observes version "
            f"{mine['version']} ({', '.join(mine['features'])}); a checkpoint cannot be used with other "
            "features: train a new one (rmfs train --algo improved_dqn --out DIR)"
        )
    required = ("algo", "utilitarian", "prioritized", "training", "obs_dim", "online", "target", "counters")
    missing = [k for k in required if k not in state]
    if missing:
        raise CheckpointError(f"{source}: missing field(s) {', '.join(missing)}")
    if state["algo"] not in _ALGOS:
        raise CheckpointError(f"{source}: algo = {state['algo']!r}, expected one of {', '.join(_ALGOS)}")
    for key in ("utilitarian", "prioritized"):
        if not isinstance(state[key], bool):
            raise CheckpointError(f"{source}: {key} = {state[key]!r}, expected true or false")
    if not isinstance(state["training"], dict):
        raise CheckpointError(f"{source}: training = {state['training']!r}, expected a mapping")
    try:
        training = TrainingConfig.model_validate(state["training"])
    except ValidationError as exc:
        parts = [
            f"training.{'.'.join(str(p) for p in e['loc'])} = {e.get('input')!r}: "
            + ("unknown key" if e["type"] == "extra_forbidden" else e["msg"].removeprefix("Value error, "))
            for e in exc.errors()
        ]
        raise CheckpointError(f"{source}: invalid training config: {'; '.join(parts)}") from None
    if state["obs_dim"] != len(OBS_FEATURES) or not _is_int(state["obs_dim"]):
        raise CheckpointError(f"{source}: obs_dim = {state['obs_dim']!r}, this code has {len(OBS_FEATURES)}")
    shapes = expected_network_shapes(len(OBS_FEATURES), training.hidden)
    for name in ("online", "target"):
        _check_weights(state[name], name, shapes, source)
    counters = state["counters"]
    if not isinstance(counters, dict):
        raise CheckpointError(
            f"{source}: counters = {counters!r}, expected a mapping of steps, updates, episodes"
        )
    for key in ("steps", "updates", "episodes"):
        value = counters.get(key)
        if not _is_int(value) or value < 0:
            raise CheckpointError(f"{source}: counters.{key} = {value!r}, expected an integer >= 0")
    for key in ("idle_patience", "seed", "episode"):
        if key in state and (not _is_int(state[key]) or state[key] < 0):
            raise CheckpointError(f"{source}: {key} = {state[key]!r}, expected an integer >= 0")
    if "wall_s" in state:
        w = state["wall_s"]
        if not isinstance(w, int | float) or isinstance(w, bool) or not math.isfinite(w) or w < 0:
            raise CheckpointError(f"{source}: wall_s = {w!r}, expected a finite number >= 0")
    if state.get("scenario") is not None and not isinstance(state["scenario"], dict):
        raise CheckpointError(f"{source}: scenario = {state['scenario']!r}, expected a mapping")
    for key in ("optimizer", "replay", "rng", "rng_states"):
        if key in state and not isinstance(state[key], dict):
            raise CheckpointError(f"{source}: {key} must be a mapping, got {type(state[key]).__name__}")
