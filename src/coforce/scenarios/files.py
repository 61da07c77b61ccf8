"""Scenario files: TOML text → checked data → a validated scenario of its kind. No code is
executed from files.

:func:`read_toml` refuses a file that is missing, not UTF-8, not TOML, too large or nested
absurdly deep; :func:`apply_overrides` applies ``--set dotted.key=value``; :func:`parse_scenario`
picks the schema by ``[scenario] kind`` (from the kinds' registry, passed in) and validates; :func:`load_scenario`
does all three. Every error is a :class:`ScenarioError` naming the file and the field (all the
file's validation errors at once, one per field; a shipped scenario is named by its name).
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from coforce.errors import ScenarioError
from coforce.scenarios.library import scenario_source
from coforce.scenarios.messages import close_match, validation_error

__all__ = [
    "DEFAULT_KIND",
    "MAX_DEPTH",
    "MAX_TEXT_BYTES",
    "read_toml",
    "check_depth",
    "apply_overrides",
    "parse_scenario",
    "load_scenario",
]


DEFAULT_KIND = "liu-arimoto"


def parse_scenario(data: dict, *, source: str, schemas: Mapping[str, type]):
    """Validate a scenario dict; raise :class:`ScenarioError` with file and field.

    ``[scenario] kind`` selects the schema from ``schemas`` (kind name → pydantic model: the
    kinds' registry, coforce.kinds.schemas()); a file without it is of kind
    :data:`DEFAULT_KIND`, whose schema has no ``kind`` field (it is accepted and dropped)."""
    names = tuple(schemas)
    meta = data.get("scenario") if isinstance(data, dict) else None
    kind = meta.get("kind", DEFAULT_KIND) if isinstance(meta, dict) else DEFAULT_KIND
    if not isinstance(kind, str):
        raise ScenarioError(
            f"must be a string, one of {', '.join(map(repr, names))}, got {kind!r:.60}",
            source=source,
            field="scenario.kind",
        )
    model = schemas.get(kind)
    if model is None:
        raise ScenarioError(
            f"unknown kind {kind!r:.60}; kinds are: {', '.join(names)}",
            source=source,
            field="scenario.kind",
        )
    if kind == DEFAULT_KIND and isinstance(meta, dict) and "kind" in meta:
        data = {**data, "scenario": {k: v for k, v in meta.items() if k != "kind"}}
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        if kind == DEFAULT_KIND and not (isinstance(meta, dict) and "kind" in meta):
            _kind_hint(data, source, schemas)
        raise validation_error(exc, source, model) from None


def _kind_hint(data: dict, source: str, schemas: Mapping[str, type]) -> None:
    """A file without ``scenario.kind`` is read as of the default kind; when its tables are
    another kind's, say that kind is missing instead of listing its tables as unknown keys
    (tables no kind has, e.g. a misspelt one, do not count; a close one is named)."""
    if not isinstance(data, dict):
        return
    default = schemas[DEFAULT_KIND]
    known = {k for m in schemas.values() for k in m.model_fields}
    foreign = [k for k in data if k not in default.model_fields and k in known]
    if not foreign:
        return
    for kind, model in schemas.items():
        if kind != DEFAULT_KIND and all(k in model.model_fields for k in data if k in known):
            tables = ", ".join(f"[{k}]" for k in foreign)
            strays = [
                f"[{k}]: did you mean [{g}]?"
                for k in data
                if k not in known and (g := close_match(str(k), model.model_fields)) is not None
            ]
            raise ScenarioError(
                f"required field is missing: without it the file is read as kind {DEFAULT_KIND!r}, which has no {tables}; "
                f"give kind = {kind!r} (kinds are: {', '.join(schemas)})"
                + "".join(f"; {x}" for x in strays[:3]),
                source=source,
                field="scenario.kind",
            )


#: tables and arrays may nest at most this deep (a scenario needs 4)
MAX_DEPTH = 32


def read_toml(path: Path) -> dict:
    """The TOML file as data: one ScenarioError (file, and line where TOML says it) for a file
    that is missing, not UTF-8 text, not TOML, or nested absurdly deep."""
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ScenarioError("file not found", source=str(path)) from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            f"not a text file: a scenario must be UTF-8 encoded TOML (invalid byte at offset {exc.start})",
            source=str(path),
        ) from None
    _check_text(text, source=str(path))
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(
            f"not valid TOML: {exc} (expected TOML key = value lines and [tables])",
            source=str(path),
        ) from None
    except RecursionError:
        raise ScenarioError(
            f"not a scenario: arrays or tables nested too deeply (at most {MAX_DEPTH} levels)",
            source=str(path),
        ) from None
    except ValueError as exc:  # e.g. an integer of thousands of digits
        raise ScenarioError(
            f"not valid TOML: {exc} (TOML integers are 64-bit)", source=str(path)
        ) from None
    check_depth(data, source=str(path))
    return data


#: a scenario file is a few kB; larger text is refused before it is parsed
MAX_TEXT_BYTES = 1 << 20
# a dotted key of more than MAX_DEPTH parts, where a key starts (line start, a [table] header, or
# inside an inline table): TOML parsers take quadratic time on thousands of parts
_DEEP_KEY = re.compile(
    r"(?:^|[{,])[ \t]*\[*[ \t]*(?:(?:[A-Za-z0-9_-]+|\"[^\"\n]*\"|'[^'\n]*')[ \t]*\.[ \t]*){%d,}"
    % MAX_DEPTH,
    re.MULTILINE,
)


def _check_text(text: str, *, source: str, field: str | None = None) -> None:
    """Refuse, before parsing, text that is too large or has absurdly deep dotted keys."""
    if len(text) > MAX_TEXT_BYTES:
        raise ScenarioError(
            f"too large for a scenario: {len(text)} characters, at most {MAX_TEXT_BYTES}",
            source=source,
            field=field,
        )
    m = _DEEP_KEY.search(text)
    if m:
        line = text.count("\n", 0, m.start() + 1) + 1
        raise ScenarioError(
            f"nested too deeply: a dotted key of more than {MAX_DEPTH} parts (line {line}); at most {MAX_DEPTH} levels "
            "of tables and arrays are read",
            source=source,
            field=field,
        )


def check_depth(data, *, source: str, where: str = "", depth: int = 0) -> None:
    """Refuse data nested deeper than MAX_DEPTH (no scenario field is), naming the deep field;
    ``where`` and ``depth``: the dotted path and depth of ``data`` itself."""
    stack = [(data, where, depth)]
    while stack:
        node, where, depth = stack.pop()
        if depth > MAX_DEPTH:  # named by its first keys (the field that holds it)
            shown = ".".join(where.split(".")[:4])[:120]
            raise ScenarioError(
                f"nested too deeply: at most {MAX_DEPTH} levels of tables and arrays are read (no scenario field nests more than 4)",
                source=source,
                field=shown or None,
            )
        if isinstance(node, dict):
            stack += [(v, f"{where}.{k}" if where else str(k), depth + 1) for k, v in node.items()]
        elif isinstance(node, list):
            stack += [(v, where, depth + 1) for v in node]


def apply_overrides(data: dict, overrides: list[str], *, source: str = "--set") -> dict:
    """Apply ``dotted.key=value`` overrides (value in TOML syntax; bare words are strings).
    ``source``: named in the errors (the file the overrides apply to)."""
    import copy

    check_depth(data, source=source)
    data = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise ScenarioError(f"--set expected dotted.key=value, got {item!r:.80}", source=source)
        key, raw = item.split("=", 1)
        key = key.strip()
        parts = key.split(".")
        if not all(p.strip() for p in parts):
            raise ScenarioError(
                f"--set expected dotted.key=value with no empty key part, got {item!r:.80}",
                source=source,
                field=key or None,
            )
        if len(parts) > MAX_DEPTH:
            raise ScenarioError(
                f"--set key nested too deeply: at most {MAX_DEPTH} parts, got {len(parts)}",
                source=source,
                field=".".join(parts[:4]),
            )
        _check_text(raw, source=source, field=key)
        try:
            doc = tomllib.loads(f"v = {raw}")
            value = doc["v"]
        except tomllib.TOMLDecodeError:
            doc, value = {"v": raw}, raw
        except RecursionError:
            raise ScenarioError(
                f"--set value nested too deeply (at most {MAX_DEPTH} levels)",
                source=source,
                field=key,
            ) from None
        except ValueError as exc:  # e.g. an integer of thousands of digits
            raise ScenarioError(
                f"--set value is not a valid TOML value: {exc} (TOML integers are 64-bit)",
                source=source,
                field=key,
            ) from None
        if len(doc) != 1 or "\n" in raw.strip() or "\r" in raw:
            raise ScenarioError(
                f"--set {key}: one value expected, got {raw!r:.80} (a value spans one line; give "
                "each field its own --set)",
                source=source,
                field=key,
            )
        check_depth(value, source=source, where=key, depth=len(parts))
        node = data
        for i, p in enumerate(parts[:-1]):
            if p not in node or not isinstance(node[p], dict):
                if p in node:
                    raise ScenarioError(
                        f"--set {key}: {'.'.join(parts[: i + 1])} is not a table, so it has no key {parts[i + 1]!r}",
                        source=source,
                        field=key,
                    )
                node[p] = {}
            node = node[p]
        node[parts[-1]] = value
    return data


def load_scenario(
    path: str | Path, overrides: list[str] | None = None, *, schemas: Mapping[str, type]
) -> tuple[Any, dict]:
    """Read, override and validate a scenario file with the kinds' ``schemas`` (use
    coforce.kinds.load_scenario, which passes the registry's). Returns (scenario, raw dict)."""
    path = Path(path)
    source = scenario_source(path, overrides=bool(overrides))
    data = apply_overrides(read_toml(path), overrides or [], source=source)
    return parse_scenario(data, source=source, schemas=schemas), data
