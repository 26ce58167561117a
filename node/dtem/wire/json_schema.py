"""The JSON Schema of every message (``schemas/``, ``dtem schemas``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from .messages import MESSAGE_TYPES, SCHEMA_VERSION

__all__ = ["check_json_schemas", "json_schemas", "write_json_schemas"]


def json_schemas() -> dict[str, dict[str, Any]]:
    """The JSON Schema of every message, by file name (``sample.schema.json`` ...)."""
    out: dict[str, dict[str, Any]] = {}
    for name, cls in MESSAGE_TYPES.items():
        schema = cls.model_json_schema()
        schema["$id"] = f"https://dtem.invalid/schemas/v{SCHEMA_VERSION}/{name}.schema.json"
        schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
        out[f"{name}.schema.json"] = schema
    return out


def _render(schema: dict[str, Any]) -> str:
    return json.dumps(schema, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def write_json_schemas(directory: str | Path) -> list[Path]:
    """Write :func:`json_schemas` into ``directory``; return the files written."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    written = []
    for name, schema in json_schemas().items():
        p = d / name
        p.write_text(_render(schema), encoding="utf-8")
        written.append(p)
    return written


def check_json_schemas(directory: str | Path) -> list[str]:
    """Names of the schema files in ``directory`` that differ from the models (or are
    missing, or are left over)."""
    d = Path(directory)
    want = {name: _render(s) for name, s in json_schemas().items()}
    drift = [
        name
        for name, text in want.items()
        if not (d / name).is_file() or (d / name).read_text(encoding="utf-8") != text
    ]
    drift += sorted(p.name for p in d.glob("*.schema.json") if p.name not in want)
    return drift
