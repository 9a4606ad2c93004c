"""Writing result files so that a kill never leaves half a file: the one atomic-write helper.

Every file a command writes as its result (checkpoints, ``history.csv``, ``eval.csv``, ``runs.csv``, the
files a sweep worker sends back) goes through :func:`atomic_write` or :func:`write_csv_atomic`: the
bytes go to a hidden temporary file beside the target (``.NAME.tmp``), are flushed to disk, and the
temporary file is renamed over the target. A reader sees the old file or the new one, never a mix.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["atomic_write", "csv_text", "write_csv_atomic"]


def atomic_write(path: str | os.PathLike[str], data: bytes | str) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, rename); the folder is created.

    Args:
        path: The target file.
        data: Bytes, or text (written as UTF-8).

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(raw)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def csv_text(fields: Sequence[str], rows: Iterable[Mapping[str, Any]], extrasaction: str = "raise") -> str:
    """``rows`` as CSV text with a header line of ``fields`` (``csv.DictWriter``'s rules)."""
    buf = io.StringIO(newline="")
    writer = csv.DictWriter(buf, fieldnames=list(fields), extrasaction=extrasaction)
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def write_csv_atomic(
    path: str | os.PathLike[str],
    fields: Sequence[str],
    rows: Iterable[Mapping[str, Any]],
    extrasaction: str = "raise",
) -> Path:
    """Write ``rows`` as a CSV file with a header atomically (see :func:`atomic_write`)."""
    return atomic_write(path, csv_text(fields, rows, extrasaction))
