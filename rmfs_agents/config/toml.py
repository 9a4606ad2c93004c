"""The TOML form of a config: every key with its description and unit as a comment above it.

This is ``rmfs config --out FILE.toml`` and ``ScenarioConfig.save(path, commented=True)``. The writer
walks down from the class of the config it is given, so that it needs no import of
:class:`~rmfs_agents.config.ScenarioConfig`, whose ``save`` calls it.
"""

from __future__ import annotations

import re
import textwrap
import typing
from typing import Any

from pydantic import BaseModel

from rmfs_agents.config.names import _model_at, _section_model

_KEY_LINE = re.compile(r"^([A-Za-z0-9_-]+) = ")
_TABLE_LINE = re.compile(r"^\[([A-Za-z0-9_.-]+)\]$")
_UNIT = re.compile(r"\(([^()]+)\)\.?$")


def _comment(text: str, width: int) -> list[str]:
    return ["# " + line for line in textwrap.wrap(text, width - 2, break_on_hyphens=False)]


def _field_comment(field: Any, width: int) -> list[str]:
    lines = _comment(field.description or "", width)
    item = _section_model(field.annotation)
    if item is not None and typing.get_origin(field.annotation) is list:
        keys = []
        for name, sub in item.model_fields.items():
            unit = _UNIT.search(sub.description or "")
            keys.append(f"{name} = ... ({unit.group(1)})" if unit else f"{name} = ...")
        lines += _comment("an item: {" + ", ".join(keys) + "}", width)
    return lines


def to_commented_toml(cfg: BaseModel, *, width: int = 100) -> str:
    """Render a config as TOML with each field's description (and unit) as a comment above its key.

    The keys and values are exactly those of ``cfg.save("x.toml")``, so the file loads back to ``cfg``;
    an unset optional field (``fleet.positions``) appears as a comment only. This is the output of
    ``rmfs config --out FILE.toml``.

    Args:
        cfg: The config, a :class:`~rmfs_agents.config.ScenarioConfig` (its sections are found by
            walking down from its own class).
        width: Wrap the comments at this many characters.

    Returns:
        The TOML text.
    """
    import tomli_w

    body = tomli_w.dumps(_drop_none(cfg.model_dump(mode="json"))).splitlines()  # = cfg.to_dict()
    out = _comment(
        "RMFS scenario: every setting with its description and unit. A key left out takes its default; "
        "load the file with `rmfs run --config FILE` or ScenarioConfig.load(FILE).",
        width,
    )
    out.append("")
    model: type[BaseModel] | None = type(cfg)
    values: Any = cfg
    done: set[str] = set()

    def unset_before(key: str | None) -> None:
        """Comments for the unset fields of the current table that come before ``key`` (all for None)."""
        if model is None:
            return
        for name, field in model.model_fields.items():
            if name == key:
                return
            if name not in done and getattr(values, name, 0) is None:
                out.extend(_field_comment(field, width))
                out.append(f"# {name}: unset")
                done.add(name)

    for line in body:
        table = _TABLE_LINE.match(line)
        key = _KEY_LINE.match(line)
        if table:
            if out and out[-1] == "":
                out.pop()
            unset_before(None)
            parts = table.group(1).split(".")
            parent = _model_at(type(cfg), parts[:-1])
            field = parent.model_fields.get(parts[-1]) if parent is not None else None
            out.append("")
            if field is not None:
                out.extend(_field_comment(field, width))
            out.append(line)
            model, done = _model_at(type(cfg), parts), set()
            values = cfg
            for p in parts:
                values = getattr(values, p, None)
        elif key and model is not None and key.group(1) in model.model_fields:
            unset_before(key.group(1))
            out.extend(_field_comment(model.model_fields[key.group(1)], width))
            done.add(key.group(1))
            out.append(line)
        else:
            out.append(line)
    unset_before(None)
    return "\n".join(out).rstrip("\n") + "\n"


def _drop_none(obj: Any) -> Any:
    """``obj`` without its ``None`` values, in dicts and lists at any depth (TOML has no null)."""
    if isinstance(obj, dict):
        return {k: _drop_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list):
        return [_drop_none(v) for v in obj]
    return obj
