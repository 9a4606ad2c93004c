"""The text of ``rmfs config --keys``: every flat override name with its path, default and description."""

from __future__ import annotations

import json
import textwrap
from typing import Any

from pydantic import BaseModel

from rmfs_agents.config.names import FLAT_OVERRIDES, _section_model
from rmfs_agents.config.scenario import ScenarioConfig, setting_paths


def _show(value: Any) -> str:
    if value is None:
        return "unset"
    if isinstance(value, str):
        return value
    return json.dumps(value)


def flat_keys_help(*, every: bool = False, width: int = 110) -> str:
    """The text of ``rmfs config --keys``: each flat override name, its dotted path, default and description.

    Args:
        every: Also list every other setting by its dotted path (all of ``rmfs config``).
        width: Wrap the descriptions to this line width.

    Returns:
        A table, one setting per row (descriptions wrapped under their column), and a closing note.
    """
    defaults = ScenarioConfig()
    paths = setting_paths()

    def default_of(path: str) -> str:
        value: Any = defaults
        for part in path.split("."):
            value = getattr(value, part)
        if isinstance(value, BaseModel):
            return "-"
        if isinstance(value, list) and value and isinstance(value[0], BaseModel):
            return json.dumps([v.model_dump(mode="json") for v in value])
        return _show(value)

    rows = [(name, path) for name, path in FLAT_OVERRIDES.items()]
    rows += [
        (name, name)
        for name, field in ScenarioConfig.model_fields.items()
        if _section_model(field.annotation) is None
    ]
    if every:
        flat_paths = {path for _, path in rows}
        rows += [
            ("", path)
            for path, field in paths.items()
            if path not in flat_paths and "." in path and _section_model(field.annotation) is None
        ]
    lines = [
        "Settings for --set NAME=VALUE, also keyword arguments of RMFSModel and parameters of "
        "mesa.batch_run:",
        "NAME = default, its dotted path in a config file, then what it means and its unit.",
    ]
    for name, path in rows:
        head = f"{name or path} = {default_of(path)}"
        where = path if name and path != name else ""
        lines.append("")
        lines.append(f"{head:<38}  {where}".rstrip())
        wrapped = textwrap.wrap(paths[path].description or "", width - 4, break_on_hyphens=False)
        lines += ["    " + line for line in wrapped]
    lines += [
        "",
        "Values are JSON (numbers, true/false, lists) or plain text.",
        *([] if every else ["Any other setting works by its dotted path: --set energy.move_pct=0.02."]),
        "`rmfs config` prints every setting with its value; `rmfs config --out FILE.toml` writes them with",
        "these descriptions as comments.",
    ]
    return "\n".join(lines)
