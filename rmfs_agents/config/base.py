"""The base of every config section: strict pydantic models, the grid-cell type and the config error.

:class:`_Strict` refuses unknown keys, validates assignments, refuses values of the wrong kind that
pydantic would coerce (``true`` or ``"5"`` for a whole number, ``"0.5"`` for a number, ``"yes"`` for a
switch: :func:`strict_kind`), and writes each section's ``Attributes:`` docstring and JSON-schema
description from its fields' descriptions, so that they are written once.
"""

from __future__ import annotations

import inspect
import textwrap
import types
import typing
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationInfo, field_validator

#: A grid cell ``(x, y)``.
Cell = tuple[int, int]


def _wrong_kind(annotation: Any, value: Any) -> str | None:
    """What is wrong with ``value`` for ``annotation`` that pydantic's lax mode would let through, or None.

    A bool or a text for a whole number, a bool or a text for a number, a text or a number for a switch;
    lists and tuples (grid cells, ``training.hidden``) are checked item by item.
    """
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return None
        kinds = [a for a in typing.get_args(annotation) if a is not type(None)]
        found = [_wrong_kind(a, value) for a in kinds]
        return None if any(f is None for f in found) else found[0]
    if origin in (list, tuple) and isinstance(value, list | tuple):
        args = [a for a in typing.get_args(annotation) if a is not Ellipsis]
        for i, item in enumerate(value):
            if args:
                arg = args[0] if origin is list or len(args) == 1 else args[min(i, len(args) - 1)]
                wrong = _wrong_kind(arg, item)
                if wrong:
                    return wrong
        return None
    if annotation is bool and not isinstance(value, bool):
        if isinstance(value, str | int | float):
            return "expected true or false"
    elif annotation is int and isinstance(value, bool | str):
        return "expected a whole number, not " + ("a boolean" if isinstance(value, bool) else "text")
    elif annotation is float and isinstance(value, bool | str):
        return "expected a number, not " + ("a boolean" if isinstance(value, bool) else "text")
    return None


def strict_kind(annotation: Any, value: Any) -> Any:
    """``value`` if it is of the kind ``annotation`` asks for, else a ValueError saying what is expected.

    Pydantic's lax mode turns ``true`` into 1 and ``"5"`` into 5: a config file that writes
    ``n_robots = true`` would run one robot. Text on the command line (``--set n_robots=5``) is parsed
    before it gets here (:func:`rmfs_agents.config.parse_value`), so only true texts are refused.

    Raises:
        ValueError: ``value`` is a bool or a text for a number, or a text or a number for a switch.
    """
    wrong = _wrong_kind(annotation, value)
    if wrong:
        raise ValueError(wrong)
    return value


class _Strict(BaseModel):
    """Base of the config sections: unknown keys are errors, assignments are validated.

    A subclass whose docstring has no ``Attributes:`` section gets one generated from its fields'
    descriptions, so that the descriptions are written once.
    """

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    @field_validator("*", mode="before")
    @classmethod
    def _strict_kinds(cls, value: Any, info: ValidationInfo) -> Any:
        """Refuse a bool or a text for a number and a text for a switch (:func:`strict_kind`)."""
        field = cls.model_fields.get(info.field_name or "")
        return value if field is None else strict_kind(field.annotation, value)

    @classmethod
    def __pydantic_init_subclass__(cls, **kwargs: Any) -> None:
        super().__pydantic_init_subclass__(**kwargs)
        doc = cls.__doc__ or ""
        if cls.model_fields and "Attributes:" not in doc:
            items = []
            for name, field in cls.model_fields.items():
                text = textwrap.fill(
                    f"{name}: {field.description or ''}",
                    100,
                    initial_indent="        ",
                    subsequent_indent="            ",
                )
                items.append(text)
            cls.__doc__ = doc.rstrip() + "\n\n    Attributes:\n" + "\n".join(items) + "\n    "

    @classmethod
    def __get_pydantic_json_schema__(cls, core_schema: Any, handler: Any) -> dict[str, Any]:
        """The JSON schema with the docstring's summary as the model description (the fields have theirs)."""
        schema = handler(core_schema)
        target = handler.resolve_ref_schema(schema)
        summary = inspect.cleandoc(cls.__doc__ or "").split("Attributes:")[0].strip()
        if summary:
            target["description"] = summary
        return schema


class ConfigError(ValueError):
    """An invalid scenario: the message names the field and the offending value."""
