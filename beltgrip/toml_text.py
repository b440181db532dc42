"""TOML text from plain data, for the files the project writes for people to read and
for its own loaders (tomllib reads TOML; the standard library writes none): the router's
access-control table (security/acl.py) and a sweep's hand files (eval/sweep.py)."""

from __future__ import annotations

import json
import math
from typing import Any


def value(v: Any) -> str:
    """One value: a bool, a finite number, a string, an array, or an inline table."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        if not math.isfinite(v):
            raise ValueError(f"{v} is not a finite number (TOML writes only those here)")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"no TOML form for {type(v).__name__}")


def tables(tree: dict[str, Any], prefix: str = "") -> str:
    """A document: `tree`'s plain values, then each nested dict as a [table] of its own."""
    lines = [f"{k} = {value(v)}" for k, v in tree.items() if not isinstance(v, dict)]
    out = ("\n".join(lines) + "\n") if lines else ""
    for k, v in tree.items():
        if isinstance(v, dict):
            name = f"{prefix}.{k}" if prefix else k
            out += f"\n[{name}]\n" + tables(v, name)
    return out
