"""User input shared by every ``rmfs`` command: argument parsing, ``--set KEY=VALUE`` and output paths.

The argument helpers (:class:`CommandParser`, :class:`CLIError`, :func:`positive_int`, :func:`paragraph`)
live here, below the CLI, so that the commands with their own parser (``rmfs train``, ``compare``,
``protocol``, ``train-sweep``) use them without importing :mod:`rmfs_agents.cli`: nothing imports the CLI.

``rmfs run``, ``rmfs config``, ``rmfs layout``, ``rmfs train`` and ``rmfs compare`` all read ``--set``
with :func:`parse_overrides`, so one rule holds everywhere: ``KEY=VALUE``, split at the first ``=``,
the key stripped and not empty, the value stripped and parsed by
:func:`rmfs_agents.config.parse_value` (JSON if it parses: numbers, booleans, lists, objects; else
the string). A key given twice keeps its last value, as on most command lines.

Every command checks its output paths with :func:`check_output_file` or :func:`check_output_dir`
*before* any work is done, so that a run is never lost at its end because its output cannot be
written (a parent that is a file, a folder where a file is wanted, no write permission, a device such
as ``/dev/full``, a full disk), and with :func:`check_not_inputs` that no output is one of the command's
inputs (``rmfs run --config c.json --json c.json`` would replace the scenario).

Errors are :class:`UsageError` (a ``ValueError``) naming the option and the value; the CLI prints
them as one paragraph and exits with status 2.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

__all__ = [
    "CLIError",
    "CommandParser",
    "OverrideError",
    "UsageError",
    "check_not_inputs",
    "check_output_dir",
    "check_output_file",
    "parse_override",
    "paragraph",
    "parse_overrides",
    "positive_int",
]


class UsageError(ValueError):
    """Bad user input that is not a scenario setting (an option, a path).

    The message names it and the value.
    """


class OverrideError(UsageError):
    """A malformed ``--set KEY=VALUE`` pair."""


class CLIError(UsageError):
    """A user error: printed as one paragraph, exit status 2 (a ``ValueError``)."""


class CommandParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one paragraph (:class:`CLIError`), not usage plus exit.

    ``rmfs`` and the commands it delegates to (``rmfs train``, ``rmfs compare``) all use it.
    """

    def error(self, message: str) -> None:  # type: ignore[override]  # argparse's default prints usage too
        """Raise :class:`CLIError` with argparse's message (exit status 2 in :func:`main`)."""
        raise CLIError(f"{self.prog}: {message}. See '{self.prog} --help'.")


def positive_int(text: str) -> int:
    """An argparse ``type``: a whole number >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return value


def paragraph(text: str) -> str:
    """``text`` on one line (an error message is printed as one paragraph)."""
    return " ".join(str(text).split())


def parse_override(pair: str, option: str = "--set") -> tuple[str, Any]:
    """Parse one ``KEY=VALUE`` pair.

    Args:
        pair: The text given to the option, e.g. ``"n_robots=20"`` or ``"training.hidden=[32, 32]"``.
        option: The option's name, for the message.

    Returns:
        ``(key, value)`` with the key stripped and the value parsed (JSON if it parses, else the string).

    Raises:
        OverrideError: ``pair`` is not a string, has no ``=``, or has an empty key.
    """
    from rmfs_agents.config import parse_value

    if not isinstance(pair, str):
        raise OverrideError(f"{option} expects KEY=VALUE text, got {pair!r} ({type(pair).__name__})")
    key, sep, value = pair.partition("=")
    key = key.strip()
    if not sep:
        raise OverrideError(f"{option} expects key=value (KEY=VALUE), got {pair!r}")
    if not key:
        raise OverrideError(f"{option} expects KEY=VALUE with a non-empty key, got {pair!r}")
    from rmfs_agents.config import ConfigError

    try:
        return key, parse_value(value.strip())
    except ConfigError as exc:  # too deep to parse: name the setting
        raise OverrideError(f"{option} {key}=...: {exc}") from None


def parse_overrides(pairs: Iterable[str] | None, option: str = "--set") -> dict[str, Any]:
    """Parse repeated ``--set KEY=VALUE`` pairs into an override dict (a repeated key keeps its last value).

    Args:
        pairs: The option's values in the order given (``None``: none).
        option: The option's name, for the message.

    Returns:
        The overrides for :func:`rmfs_agents.config.build_config`, in the order given.

    Raises:
        OverrideError: A pair is malformed; the message quotes it.
    """
    out: dict[str, Any] = {}
    for pair in pairs or []:
        key, value = parse_override(pair, option)
        out.pop(key, None)  # keep the order of the last occurrence
        out[key] = value
    return out


def _first_existing(path: Path) -> Path:
    """The path itself or its nearest ancestor that exists (``.`` at worst)."""
    for candidate in (path, *path.parents):
        if candidate.exists() or candidate.is_symlink():
            return candidate
    return Path(".")


def _check_ancestors(path: Path, option: str) -> None:
    """Refuse a path that cannot be created: an ancestor is a file, or the nearest folder is read-only."""
    parent = _first_existing(path.parent)
    if not parent.is_dir():
        raise UsageError(
            f"{option} {str(path)!r}: {str(parent)!r} is a file, not a folder, so nothing can be written "
            "under it"
        )
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {str(path)!r}: the folder {str(parent)!r} is not writable")


def _check_device(p: Path, option: str) -> None:
    """Refuse an existing output that is a device other than ``/dev/null`` or a terminal (``/dev/full``).

    Pipes (``--json >(jq .)``, ``/dev/stdout`` redirected) and regular files are fine.
    """
    import stat

    mode = p.stat().st_mode
    if not (stat.S_ISCHR(mode) or stat.S_ISBLK(mode)):
        return
    if os.path.realpath(p) == os.devnull:
        return
    try:
        fd = os.open(p, os.O_WRONLY | os.O_APPEND | os.O_NOCTTY | os.O_NONBLOCK)
    except OSError as exc:
        raise UsageError(
            f"{option} {str(p)!r}: the device cannot be opened for writing: {exc.strerror}"
        ) from None
    try:
        tty = os.isatty(fd)
    finally:
        os.close(fd)
    if not tty:
        raise UsageError(
            f"{option} {str(p)!r} is a device, not a file (only {os.devnull} and a terminal are written to); "
            "give a file path"
        )


def _check_space(folder: Path, option: str, path: Path) -> None:
    """Refuse an output on a file system with no free space left (``ENOSPC`` would come after the run)."""
    try:
        st = os.statvfs(folder)
    except (OSError, AttributeError):  # no statvfs (Windows) or an odd file system: the write will tell
        return
    free = st.f_bfree if getattr(os, "geteuid", lambda: -1)() == 0 else st.f_bavail  # root has the reserve
    if st.f_blocks and free == 0:
        raise UsageError(f"{option} {str(path)!r}: no space left on the file system of {str(folder)!r}")


def check_output_file(path: str | os.PathLike[str], option: str) -> Path:
    """Check, before any work, that a file can be written at ``path`` (its folders are created later).

    Args:
        path: The output file.
        option: The option or argument that named it (``--json``), for the message.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        UsageError: ``path`` is empty or a folder, an ancestor is a file, it is not writable, it is a
            device other than ``/dev/null`` or a terminal (``/dev/full``), or its file system is full.
    """
    if not isinstance(path, str | os.PathLike) or not str(path).strip():
        raise UsageError(f"{option} expects a file path, got {path!r}")
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{option} {str(p)!r} is a folder; give a file path")
    if p.exists() and not os.access(p, os.W_OK):
        raise UsageError(f"{option} {str(p)!r} exists and is not writable")
    if p.exists():
        _check_device(p, option)
        if p.is_file():
            _check_space(p.parent, option, p)
    else:
        _check_ancestors(p, option)
        _check_space(_first_existing(p.parent), option, p)
    return p


def _same_path(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` name the same file (resolved; hard links and symlinks count)."""
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
        return a.resolve() == b.resolve()
    except OSError:
        return False


def check_not_inputs(
    outputs: dict[str, str | os.PathLike[str] | None], inputs: dict[str, str | os.PathLike[str] | None]
) -> None:
    """Refuse an output path that is one of the inputs, or two outputs that are one file (resolved).

    Args:
        outputs: Option -> output path (``{"--json": ..., "--animate": ...}``); ``None`` values are skipped.
        inputs: Option -> input path (``{"--config": ..., "--checkpoint": ...}``); ``None`` values skipped.

    Raises:
        UsageError: naming both options and the path.
    """
    outs = [(o, Path(v)) for o, v in outputs.items() if v is not None and str(v).strip()]
    ins = [(o, Path(v)) for o, v in inputs.items() if v is not None and str(v).strip()]
    for i, (out_option, out) in enumerate(outs):
        for in_option, inp in ins:
            if _same_path(out, inp):
                raise UsageError(
                    f"{out_option} {str(out)!r} is the {in_option} file this command reads; writing it would "
                    f"replace that input: give {out_option} another path"
                )
        for other_option, other in outs[i + 1 :]:
            if _same_path(out, other):
                raise UsageError(
                    f"{out_option} and {other_option} are both {str(out)!r}; give each output its own path"
                )


def check_output_dir(path: str | os.PathLike[str], option: str) -> Path:
    """Check, before any work, that ``path`` is or can become a writable folder.

    Args:
        path: The output folder.
        option: The option or argument that named it (``--out``), for the message.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        UsageError: ``path`` is empty or an existing file, an ancestor is a file, or it is not writable.
    """
    if not isinstance(path, str | os.PathLike) or not str(path).strip():
        raise UsageError(f"{option} expects a folder path, got {path!r}")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{option} {str(p)!r} is a file, not a folder")
    if p.is_dir():
        if not os.access(p, os.W_OK | os.X_OK):
            raise UsageError(f"{option} {str(p)!r} is not writable")
    else:
        _check_ancestors(p, option)
    return p
