"""A small TOML writer for scenario dicts: what a run folder's ``scenario.toml`` is written with."""

from __future__ import annotations

import json
import re

import numpy as np

__all__ = ["toml_value", "write_toml"]


def toml_value(v) -> str:
    """One value (a scalar, an array or an inline table) in TOML syntax."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return repr(v)
    if isinstance(v, float):
        return (
            repr(v) if np.isfinite(v) else ("nan" if np.isnan(v) else ("inf" if v > 0 else "-inf"))
        )
    if isinstance(v, str):
        # JSON's escapes are TOML's, but JSON leaves DEL (U+007F) raw, which TOML forbids
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _key(k) -> str:
    """A key: bare when TOML allows it, else a quoted string."""
    k = str(k)
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else toml_value(k)


def write_toml(data: dict) -> str:
    """A small TOML writer for scenario dicts (tables, arrays of tables, scalars, arrays)."""
    lines: list[str] = []
    scalars = {
        k: v
        for k, v in data.items()
        if not isinstance(v, dict) and not (isinstance(v, list) and v and isinstance(v[0], dict))
    }
    for k, v in scalars.items():
        lines.append(f"{_key(k)} = {toml_value(v)}")
    for k, v in data.items():
        if isinstance(v, dict):
            lines += ["", f"[{_key(k)}]"] + [
                f"{_key(kk)} = {toml_value(vv)}" for kk, vv in v.items()
            ]
    for k, v in data.items():
        if isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines += ["", f"[[{_key(k)}]]"] + [
                    f"{_key(kk)} = {toml_value(vv)}" for kk, vv in item.items()
                ]
    return "\n".join(lines).lstrip("\n") + "\n"
