"""Single values: a ``--set`` value parsed from text, the project's one whole-number rule, nesting limits."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from rmfs_agents.config.base import ConfigError

#: How deep a config file's data may nest (mappings and lists; the scenario itself is 3 deep).
MAX_DEPTH = 32
#: How many values (mappings, lists and scalars together) a config file's data may hold.
MAX_ITEMS = 1_000_000
#: How deep ``policy_kwargs`` may nest, and how many values it may hold.
MAX_KWARGS_DEPTH = 8
MAX_KWARGS_ITEMS = 10_000


def check_nesting(
    data: Any,
    name: str,
    max_depth: int = MAX_DEPTH,
    max_items: int = MAX_ITEMS,
    *,
    limits: tuple[str, str] = ("MAX_DEPTH", "MAX_ITEMS"),
) -> None:
    """Refuse data nested deeper than ``max_depth`` or holding more than ``max_items`` values.

    The walk is iterative and stops at the first limit, so neither a deep nesting (a RecursionError) nor
    shared references (a YAML alias bomb, exponential when expanded) can exhaust the stack or the memory.

    Args:
        data: Parsed data (mappings, lists, tuples, scalars).
        name: The file or field, named in the error.
        max_depth: Levels of mappings and lists allowed.
        max_items: Values allowed in all.
        limits: The names of the two limits, for the message.

    Raises:
        ConfigError: naming ``name`` and the limit it passes.
    """
    stack: list[tuple[Any, int]] = [(data, 0)]
    count = 0
    while stack:
        value, depth = stack.pop()
        count += 1
        if count > max_items:
            raise ConfigError(
                f"{name}: holds more than {max_items:,} values ({limits[1]}); a scenario needs far "
                "fewer (is a YAML alias expanded many times over?)"
            )
        if isinstance(value, dict | list | tuple):
            if depth >= max_depth:
                raise ConfigError(
                    f"{name}: nested more than {max_depth} levels deep ({limits[0]}); a scenario needs "
                    "a few"
                )
            children = value.values() if isinstance(value, dict) else value
            stack.extend((child, depth + 1) for child in children)


def parse_value(text: str) -> Any:
    """Parse a ``--set key=value`` value: JSON if it parses (numbers, booleans, lists), else the string.

    Raises:
        ConfigError: The JSON value nests deeper than Python's parser can follow.
    """
    try:
        return json.loads(text)
    except RecursionError:
        raise ConfigError(
            f"a value nested too deep to read ({len(text):,} characters); at most {MAX_DEPTH} levels"
        ) from None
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
