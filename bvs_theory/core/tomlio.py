"""TOML out: configuration, spec and design tables written as TOML text (read back with :mod:`tomllib`).

The standard library reads TOML but does not write it; the tables this package writes (a sweep's
stored spec, a run's config, a design's result) are sections of scalars, lists and inline tables,
which :func:`to_toml` writes exactly (floats with ``repr``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["plain_value", "to_toml", "toml_key", "toml_value"]


def plain_value(value: Any) -> Any:
    """NumPy scalars and arrays to Python floats and lists (for TOML and validation)."""
    if isinstance(value, np.ndarray | list | tuple):
        return [plain_value(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"cannot write {value!r} to TOML")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{toml_key(k)} = {toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def toml_key(key: str) -> str:
    return key if key.replace("_", "").replace("-", "").isalnum() else json.dumps(key)


def to_toml(table: Mapping[str, Any], header: Sequence[str] = ()) -> str:
    """A table of sections (scalars, lists, sub-tables, inline tables) as TOML text.

    ``tomllib.loads(to_toml(t)) == t`` for config and spec tables (floats written with ``repr``,
    exact; dotted keys quoted).
    """
    lines = [f"# {h}" for h in header]
    for section, body in table.items():
        scalars = {k: v for k, v in body.items() if not isinstance(v, Mapping)}
        lines += ["", f"[{section}]", *(f"{toml_key(k)} = {toml_value(plain_value(v))}" for k, v in scalars.items())]
        for sub, sub_body in body.items():
            if isinstance(sub_body, Mapping):
                lines += ["", f"[{section}.{toml_key(sub)}]",
                          *(f"{toml_key(k)} = {toml_value(plain_value(v))}" for k, v in sub_body.items())]
    return "\n".join(lines).lstrip("\n") + "\n"

