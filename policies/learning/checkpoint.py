"""Checkpoint files of the learning policies and their checks: format version, checksum, schema, sizes.

A checkpoint file (format version 2) is a small text header followed by the payload::

    RMFS-CHECKPOINT
    {"format_version": 2, "kind": "rmfs-dqn", "payload_bytes": 46399, "sha256": "9f2c..."}
    <payload: torch.save of the state dict, numpy arrays packed as tensors>

:func:`save_atomic` writes it through :func:`rmfs_agents.files.atomic_write` (a hidden temporary file
beside ``PATH``, fsynced and renamed over it), so a kill never leaves a half-written file.
:func:`load_checkpoint` refuses, with a :class:`CheckpointError` (a ``ValueError``) naming the file and the
offending field or value:

* a file that is not a checkpoint, is truncated, or whose payload's SHA-256 differs from the header's (a
  flipped bit anywhere, in the header or the payload, is caught);
* a payload that is not a mapping, of another ``kind``, format version or observation schema;
* a missing or mistyped field, network weights whose names or shapes do not match the recorded
  ``training.hidden``, non-finite weights, negative or non-integer counters.

The payload is read with ``torch.load(weights_only=True)``: no code in a checkpoint is ever run.

Format version 1 (the plain ``torch.save`` file of earlier versions) had no checksum, so a version-1 file is
refused; :func:`upgrade_legacy` rewrites one you trust in the current format.

The checks a learner makes before it allocates or loads anything are here too: :func:`check_sizes` bounds
the network and the replay buffer a training config asks for (:data:`MAX_HIDDEN_LAYERS`,
:data:`MAX_HIDDEN_WIDTH`, :data:`MAX_REPLAY_BYTES`), :func:`check_replay_state` and
:func:`check_optimizer_state` compare a checkpoint's training state with the learner's, and
:func:`generator_from_state` checks a stored generator state.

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
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from rmfs_agents.files import atomic_write

if TYPE_CHECKING:
    from pydantic import ValidationError

    from rmfs_agents.config import TrainingConfig

__all__ = [
    "CHECKPOINT_KIND",
    "FORMAT_VERSION",
    "MAGIC",
    "MAX_HIDDEN_LAYERS",
    "MAX_HIDDEN_WIDTH",
    "MAX_REPLAY_BYTES",
    "CheckpointError",
    "check_algo",
    "check_checkpoint",
    "check_optimizer_state",
    "check_replay_state",
    "check_sizes",
    "expected_network_shapes",
    "generator_from_state",
    "load_checkpoint",
    "pack",
    "replay_bytes",
    "save_atomic",
    "to_cpu",
    "training_config_problems",
    "unpack",
    "upgrade_legacy",
]

#: Version of the checkpoint layout; a checkpoint with another version is refused.
FORMAT_VERSION = 2
CHECKPOINT_KIND = "rmfs-dqn"
#: First line of a checkpoint file.
MAGIC = b"RMFS-CHECKPOINT\n"
_MAX_HEADER = 4096
_ALGOS = ("dqn", "improved_dqn", "dqn_learner")

#: Upper bounds on what a training config (or a checkpoint) may ask the learner to allocate. The config
#: itself (``rmfs_agents.config.TrainingConfig``) bounds each number; these bound the memory they imply.
MAX_HIDDEN_LAYERS = 16
#: Widest hidden layer (units).
MAX_HIDDEN_WIDTH = 4096
#: Largest replay buffer, in bytes (its arrays are preallocated, see :func:`replay_bytes`).
MAX_REPLAY_BYTES = 4 * 2**30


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
    """Write ``state`` as a checksummed checkpoint, atomically (:func:`rmfs_agents.files.atomic_write`).

    Args:
        state: The checkpoint fields (numpy arrays are stored as tensors).
        path: The file; its folder is created if needed.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    return atomic_write(path, _encode(state))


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
            raise CheckpointError(
                f"{source} is in checkpoint format version 1, which carries no checksum; it is refused since "
                "corruption could not be detected. If you trust it, rewrite it with "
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
def training_config_problems(exc: ValidationError) -> str:
    """The problems of a refused training config, ``"training.KEY = VALUE: why"`` joined by ``"; "``.

    Args:
        exc: The :class:`pydantic.ValidationError` of ``TrainingConfig.model_validate``.
    """
    return "; ".join(
        f"training.{'.'.join(str(p) for p in e['loc'])} = {e.get('input')!r}: "
        + ("unknown key" if e["type"] == "extra_forbidden" else e["msg"].removeprefix("Value error, "))
        for e in exc.errors()
    )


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


def check_algo(state: dict[str, Any], policy: str, source: str = "checkpoint") -> None:
    """Refuse a checkpoint trained by another algorithm than the policy ``policy`` that is to act on it.

    ``--policy dqn`` with an improved-DQN checkpoint would act with the improved DQN's switches and be
    reported as ``dqn``. A checkpoint of the plain learner (``dqn_learner``) fits either.

    Args:
        state: A loaded checkpoint (:func:`load_checkpoint`).
        policy: The registered name of the learning policy (``"dqn"`` or ``"improved_dqn"``).
        source: How to name the checkpoint in the message.

    Raises:
        CheckpointError: ``state["algo"]`` is another policy's; the message names both.
    """
    algo = state.get("algo")
    if algo in ("dqn", "improved_dqn") and policy in ("dqn", "improved_dqn") and algo != policy:
        raise CheckpointError(
            f"{source} was trained by {algo} (its algo = {algo!r}), not by {policy}: use --policy {algo} "
            f"(policy = {algo!r}) with it, or a checkpoint trained with rmfs train --algo {policy}"
        )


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
    from rmfs_agents.mdp import OBS_SCHEMAS, observation_schema

    if not isinstance(state, dict):
        raise CheckpointError(
            f"{source}: not an rmfs DQN checkpoint: it holds a {type(state).__name__}, not a mapping"
        )
    if state.get("kind") != CHECKPOINT_KIND:
        raise CheckpointError(f"{source}: not an rmfs DQN checkpoint (kind {state.get('kind')!r})")
    if state.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{source}: checkpoint format version {state.get('format_version')!r} is not supported "
            f"(this code reads version {FORMAT_VERSION})"
        )
    schema = state.get("observation_schema")
    version = schema.get("version") if isinstance(schema, dict) else schema
    if not _is_int(version) or version not in OBS_SCHEMAS or schema != observation_schema(version):
        mine = observation_schema()
        raise CheckpointError(
            f"{source}: trained on observation schema version {version!r}, this code observes versions "
            f"{', '.join(map(str, sorted(OBS_SCHEMAS)))} (version {mine['version']}: "
            f"{', '.join(mine['features'])}); a checkpoint cannot be used with other features: train a new "
            "one (rmfs train --algo improved_dqn --out DIR)"
        )
    features = OBS_SCHEMAS[version]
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
        raise CheckpointError(f"{source}: invalid training config: {training_config_problems(exc)}") from None
    if state["obs_dim"] != len(features) or not _is_int(state["obs_dim"]):
        raise CheckpointError(
            f"{source}: obs_dim = {state['obs_dim']!r}, observation schema version {version} has "
            f"{len(features)}"
        )
    shapes = expected_network_shapes(len(features), training.hidden)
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


# ---------------------------------------------------------------------------------- the learner's parts
def replay_bytes(
    replay_size: int, obs_dim: int, max_next: int, prioritized: bool, known: bool = False
) -> int:
    """Bytes the preallocated replay buffer takes: observations, next candidates, masks, the sum tree.

    Args:
        replay_size: Capacity (``training.replay_size``).
        obs_dim: Observation length.
        max_next: Next-state candidates per transition (``training.max_next``).
        prioritized: Whether a sum tree of priorities comes with it.
        known: Whether it stores the next candidates' known ``Q(accept)`` (``training.q_residual``).
    """
    per = 4 * obs_dim * (1 + max_next) + max_next + 8 + 4 + 1  # obs, next_obs, mask, action, reward, done
    per += 4 + 4 * max_next * known  # discount, next_known
    tree = 8 * 2 * replay_size if prioritized else 0  # leaves plus inner levels (arity >= 8: < 2x)
    return int(replay_size) * per + tree


def check_sizes(training: TrainingConfig, obs_dim: int, prioritized: bool) -> None:
    """Refuse a network or replay buffer too large to build (before anything is allocated).

    Args:
        training: The training config.
        obs_dim: Observation length.
        prioritized: Whether the buffer is prioritized.

    Raises:
        ConfigError: More than :data:`MAX_HIDDEN_LAYERS` hidden layers, a layer wider than
            :data:`MAX_HIDDEN_WIDTH`, or a replay buffer over :data:`MAX_REPLAY_BYTES`; the message names the
            field, its value and the bound.
    """
    from rmfs_agents.config import ConfigError

    hidden = list(training.hidden)
    if len(hidden) > MAX_HIDDEN_LAYERS:
        raise ConfigError(
            f"training.hidden = {hidden}: {len(hidden)} hidden layers, at most MAX_HIDDEN_LAYERS = "
            f"{MAX_HIDDEN_LAYERS}"
        )
    wide = [h for h in hidden if h > MAX_HIDDEN_WIDTH]
    if wide:
        raise ConfigError(
            f"training.hidden = {hidden}: layer width {wide[0]} exceeds MAX_HIDDEN_WIDTH = "
            f"{MAX_HIDDEN_WIDTH} units"
        )
    need = replay_bytes(training.replay_size, obs_dim, training.max_next, prioritized, training.q_residual)
    if need > MAX_REPLAY_BYTES:
        raise ConfigError(
            f"training.replay_size = {training.replay_size} with training.max_next = {training.max_next}: "
            f"the replay buffer would take {need / 2**30:.1f} GiB, more than MAX_REPLAY_BYTES = "
            f"{MAX_REPLAY_BYTES / 2**30:.0f} GiB; lower replay_size or max_next"
        )


def generator_from_state(state: Any, source: str, name: str) -> np.random.Generator:
    """A fresh numpy generator set to a stored ``bit_generator.state`` (the global streams untouched).

    Args:
        state: The stored state.
        source: How to name the checkpoint in an error message.
        name: The field, e.g. ``"rng"`` or ``"replay.rng_state"``.

    Raises:
        CheckpointError: ``state`` is not a valid generator state.
    """
    rng = np.random.default_rng()
    try:
        rng.bit_generator.state = state
    except (TypeError, ValueError, KeyError) as exc:
        raise CheckpointError(f"{source}: {name} is not a valid generator state ({exc})") from None
    return rng


def check_replay_state(
    replay: dict[str, Any], mine: dict[str, Any], training: TrainingConfig, source: str
) -> None:
    """Refuse a replay state whose fields differ in name, type, shape or dtype from a buffer's.

    Args:
        replay: The checkpoint's replay state (unpacked: numpy arrays).
        mine: ``state_dict()`` of the learner's own buffer.
        training: The learner's training config (named in the message).
        source: How to name the checkpoint in an error message.

    Raises:
        CheckpointError: A missing or mistyped field, non-finite values, a size or position that does not
            fit the capacity, or an invalid generator state; the message names the field.
    """
    missing = sorted(set(mine) - set(replay))
    if missing:
        raise CheckpointError(f"{source}: replay lacks field(s) {', '.join(missing)}")

    def walk(a: Any, b: Any, name: str) -> None:
        if isinstance(a, np.ndarray):
            if not isinstance(b, np.ndarray) or b.shape != a.shape or b.dtype != a.dtype:
                what = f"{b.dtype}{list(b.shape)}" if isinstance(b, np.ndarray) else type(b).__name__
                raise CheckpointError(
                    f"{source}: replay.{name} is {what}, this learner's buffer has {a.dtype}{list(a.shape)} "
                    f"(training.replay_size {training.replay_size}, max_next {training.max_next})"
                )
            if a.dtype.kind == "f" and not np.isfinite(b).all():
                raise CheckpointError(f"{source}: replay.{name} holds non-finite values")
        elif isinstance(a, dict) and name != "rng_state":
            if not isinstance(b, dict):
                raise CheckpointError(f"{source}: replay.{name} must be a mapping, got {type(b).__name__}")
            for k in a:
                if k not in b:
                    raise CheckpointError(f"{source}: replay.{name}.{k} is missing")
                walk(a[k], b[k], f"{name}.{k}")
        elif (isinstance(a, int | float) and not isinstance(a, bool)) and (
            isinstance(b, bool) or not isinstance(b, int | float) or not np.isfinite(b)
        ):
            raise CheckpointError(f"{source}: replay.{name} = {b!r}, expected a number")

    for key in mine:
        walk(mine[key], replay[key], key)
    size, pos, cap = replay["size"], replay["pos"], mine["capacity"]
    if not (0 <= size <= cap and 0 <= pos < cap) or int(size) != size or int(pos) != pos:
        raise CheckpointError(f"{source}: replay size = {size!r}, pos = {pos!r} do not fit capacity {cap}")
    generator_from_state(replay["rng_state"], source, "replay.rng_state")


def check_optimizer_state(opt: dict[str, Any], params: list[torch.Tensor], source: str) -> None:
    """Refuse an optimizer state whose moment tensors do not match a network's parameters.

    Args:
        opt: The checkpoint's ``optimizer`` (an Adam ``state_dict``).
        params: The learner's online network parameters, in order.
        source: How to name the checkpoint in an error message.

    Raises:
        CheckpointError: The state does not cover these parameters or a moment tensor has another shape.
    """
    groups, per_param = opt.get("param_groups"), opt.get("state")
    if not isinstance(groups, list) or not isinstance(per_param, dict):
        raise CheckpointError(f"{source}: optimizer must hold param_groups (a list) and state (a mapping)")
    n = sum(len(g.get("params", [])) for g in groups if isinstance(g, dict))
    if n != len(params):
        raise CheckpointError(
            f"{source}: optimizer covers {n} parameter tensors, this network has {len(params)}"
        )
    for idx, st in per_param.items():
        if not isinstance(idx, int) or not 0 <= idx < len(params) or not isinstance(st, dict):
            raise CheckpointError(
                f"{source}: optimizer.state has an entry {idx!r} that is not a parameter index"
            )
        for key in ("exp_avg", "exp_avg_sq"):
            t = st.get(key)
            if t is not None and (not isinstance(t, torch.Tensor) or t.shape != params[idx].shape):
                got = tuple(t.shape) if isinstance(t, torch.Tensor) else type(t).__name__
                raise CheckpointError(
                    f"{source}: optimizer.state[{idx}].{key} has shape {got}, the parameter has "
                    f"{tuple(params[idx].shape)}"
                )


def to_cpu(obj: Any) -> Any:
    """``obj`` with every tensor in it (nested dicts and lists) on the CPU, so a checkpoint loads anywhere."""
    if isinstance(obj, torch.Tensor):
        return obj.detach().cpu() if obj.device.type != "cpu" else obj
    if isinstance(obj, dict):
        return {k: to_cpu(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [to_cpu(v) for v in obj]
    return obj
