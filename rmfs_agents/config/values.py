"""Single values: a ``--set`` value parsed from text, and the project's one whole-number rule."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from rmfs_agents.config.base import ConfigError


def parse_value(text: str) -> Any:
    """Parse a ``--set key=value`` value: JSON if it parses (numbers, booleans, lists), else the string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        low = text.lower()
        if low in ("true", "false"):
            return low == "true"
        return text


#: The largest whole number any setting or argument may hold (what numpy and torch take as an int64).
MAX_WHOLE = 2**63 - 1


def whole_number(
    value: Any,
    name: str,
    minimum: int = 0,
    maximum: int = MAX_WHOLE,
    *,
    error: type[Exception] | None = None,
) -> int:
    """``value`` as an int if it is a whole number in ``[minimum, maximum]``: the one rule of the project.

    An ``int``, a numpy integer, or a finite float with no fraction (``3.0``) is whole; a bool, a
    fraction (nothing is truncated), NaN, inf or any other type is refused.

    Args:
        value: What was given.
        name: The field or argument, named in the error.
        minimum: The smallest value accepted.
        maximum: The largest value accepted (default :data:`MAX_WHOLE`).
        error: The exception class raised (default :class:`ConfigError`).

    Raises:
        ConfigError: (or ``error``) naming ``name`` and ``value``.
    """
    exc = error or ConfigError
    bounds = f">= {minimum}" if maximum == MAX_WHOLE else f"in [{minimum}, {maximum}]"
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise exc(f"{name} = {value!r}: expected a whole number {bounds}")
    if isinstance(value, float | np.floating) and not (math.isfinite(value) and float(value).is_integer()):
        raise exc(f"{name} = {value!r}: expected a whole number {bounds} (fractions are not truncated)")
    if not minimum <= value <= maximum:
        raise exc(f"{name} = {value!r}: expected a whole number {bounds}")
    return int(value)
