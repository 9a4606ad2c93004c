"""The base of every config section: strict pydantic models, the grid-cell type and the config error.

:class:`_Strict` refuses unknown keys, validates assignments, and writes each section's ``Attributes:``
docstring and JSON-schema description from its fields' descriptions, so that they are written once.
"""

from __future__ import annotations

import inspect
import textwrap
from typing import Any

from pydantic import BaseModel, ConfigDict

#: A grid cell ``(x, y)``.
Cell = tuple[int, int]


class _Strict(BaseModel):
    """Base of the config sections: unknown keys are errors, assignments are validated.

    A subclass whose docstring has no ``Attributes:`` section gets one generated from its fields'
    descriptions, so that the descriptions are written once.
    """

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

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
