"""Write docs/scenario-format.md: the scenario and sweep file format, from the pydantic models.

Every field's type, allowed values, unit, default and description is read from the models that
validate the files: src/coforce/kinds/*/schema.py (the shared parts in
src/coforce/scenarios/fields.py) and src/coforce/sweep.py. A field's description is the string literal under it (pydantic's
``use_attribute_docstrings``); its unit is the ``[...]`` at the end of the description or else the
suffix of its name (``_s``, ``_m``, ``_N``, ...). Nothing is written by hand here, so the document
cannot drift from the code: tests/test_scenario_doc.py checks that the file equals :func:`render`,
that every field has a description (and every number a unit) and that every key of every shipped
scenario and sweep file is documented.

Run:  python tools/make_scenario_doc.py        (--check: exit 1 if the file is out of date)
"""

from __future__ import annotations

import inspect
import json
import re
import sys
import tomllib
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin

import annotated_types as at
from pydantic import BaseModel
from pydantic.fields import FieldInfo

from coforce.scenarios.fields import unwrap_annotated

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "scenario-format.md"
LIBRARY = ROOT / "src" / "coforce" / "scenarios" / "library"
SWEEPS = ROOT / "src" / "coforce" / "sweeps"

#: unit of a field from the end of its name, longest first (used when the description gives none)
SUFFIX_UNITS = (
    ("_kgm2", "kg·m²"),
    ("_N_m_s", "N·m·s"),
    ("_N_s_m", "N·s/m"),
    ("_rad_s", "rad/s"),
    ("_per_s", "1/s"),
    ("_N_m", "N/m"),
    ("_rad", "rad"),
    ("_deg", "deg"),
    ("_hz", "Hz"),
    ("_Nm", "N·m"),
    ("_kg", "kg"),
    ("_N", "N"),
    ("_s", "s"),
    ("_m", "m"),
)
_UNIT_AT_END = re.compile(r"\s*\[([^\[\]]+)\](?=\.?$)")

#: [scenario] keys that only document a run (left out of the minimal examples)
DOC_ONLY = ("description", "citation", "notes", "paper")


@dataclass(frozen=True)
class Kind:
    kind: str  # the value of [scenario] kind ("sweep": sweep files)
    title: str
    model: type[BaseModel]
    folder: Path  # where the shipped files of this kind are
    label: str = ""  # the section's name in the list of sections (empty: the kind)


def kinds() -> list[Kind]:
    """The scenario kinds, from the kinds' registry (coforce.kinds.base, in registration order:
    the default kind first), and the sweep file (not a kind)."""
    from coforce.kinds import base
    from coforce.scenarios.files import DEFAULT_KIND
    from coforce.sweep import SweepFile

    out = []
    for name in base.names():
        k = base.get(name)
        default = " (the default)" if name == DEFAULT_KIND else ""
        out.append(Kind(name, f'`kind = "{name}"`{default} — {k.description}', k.schema, LIBRARY))
    return [*out, Kind("sweep", "Sweep files", SweepFile, SWEEPS, "sweep files")]


def file_kind(data: dict, folder: Path) -> str:
    """The kind of a parsed shipped file (as parse_scenario picks it)."""
    from coforce.scenarios.files import DEFAULT_KIND

    if folder == SWEEPS:
        return "sweep"
    meta = data.get("scenario", {})
    return meta.get("kind", DEFAULT_KIND) if isinstance(meta, dict) else DEFAULT_KIND


# ----------------------------------------------------------------------------- types
def _members(tp) -> list:
    """The members of a union, None dropped (TOML has no null: None only means "left out")."""
    if get_origin(tp) in (Union, types.UnionType):
        return [a for a in get_args(tp) if a is not type(None)]
    return [tp]


def _is_model(tp) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def table_kind(tp) -> tuple[str, Any]:
    """("table", [models]) | ("array", [models]) | ("dict", (keys, value type)) | ("value", None)."""
    base, _ = unwrap_annotated(tp)
    ms = [unwrap_annotated(m)[0] for m in _members(base)]
    if ms and all(_is_model(m) for m in ms):
        return "table", ms
    if len(ms) == 1 and get_origin(ms[0]) is list:
        items = [unwrap_annotated(m)[0] for m in _members(unwrap_annotated(get_args(ms[0])[0])[0])]
        if items and all(_is_model(i) for i in items):
            return "array", items
    if len(ms) == 1 and get_origin(ms[0]) is dict:
        key, value = get_args(ms[0])
        key = unwrap_annotated(key)[0]
        if get_origin(key) is Literal:
            return "dict", (get_args(key), value)
    return "value", None


def _g(x) -> str:
    return f"{x:g}"


def _bounds(meta: list, tp) -> str:
    lo = hi = None
    for m in meta:
        if isinstance(m, at.Gt):
            lo = ("(", m.gt)
        elif isinstance(m, at.Ge):
            lo = ("[", m.ge)
        elif isinstance(m, at.Lt):
            hi = (")", m.lt)
        elif isinstance(m, at.Le):
            hi = ("]", m.le)
    if lo and hi:
        s = f" in {lo[0]}{_g(lo[1])}, {_g(hi[1])}{hi[0]}"
    elif lo:
        s = f" {'>' if lo[0] == '(' else '≥'} {_g(lo[1])}"
    elif hi:
        s = f" {'<' if hi[0] == ')' else '≤'} {_g(hi[1])}"
    else:
        s = ""
    finite = any(getattr(m, "allow_inf_nan", None) is False for m in meta)
    if tp is float and not finite and not (lo and hi):
        s += " (inf and nan allowed)"
    return s


def _count(meta: list) -> str:
    lo = next((m.min_length for m in meta if isinstance(m, at.MinLen)), None)
    hi = next((m.max_length for m in meta if isinstance(m, at.MaxLen)), None)
    if lo is not None and lo == hi:
        return f" ({lo})"
    if lo is not None and hi is not None:
        return f" ({lo}–{hi})"
    if lo is not None:
        return f" (≥ {lo})"
    if hi is not None:
        return f" (≤ {hi})"
    return ""


def _literal(v) -> str:
    return f"`{json.dumps(v)}`" if isinstance(v, str) else f"`{v}`"


def describe(tp, meta=()) -> str:
    """The "type / allowed" text of a type with its constraints."""
    tp, more = unwrap_annotated(tp)
    meta = [*meta, *more]
    ms = _members(tp)
    if len(ms) > 1:
        return " or ".join(describe(m) for m in ms)
    tp, more = unwrap_annotated(ms[0])
    meta = [*meta, *more]
    origin = get_origin(tp)
    if origin is Literal:
        vals = [_literal(v) for v in get_args(tp)]
        return vals[0] if len(vals) == 1 else "one of " + ", ".join(vals)
    if origin is list:
        return f"list{_count(meta)} of {describe(get_args(tp)[0])}"
    if origin is dict or _is_model(tp):
        return "table"
    if tp is Any:
        return "any TOML value"
    if tp is bool:
        return "boolean"
    if tp is str:
        pattern = next(
            (getattr(m, "pattern", None) for m in meta if getattr(m, "pattern", None)), None
        )
        return "string" + (f" matching `{pattern}`" if pattern else "")
    if tp is int:
        return "integer" + _bounds(meta, tp)
    if tp is float:
        return "number" + _bounds(meta, tp)
    raise TypeError(f"make_scenario_doc: no text for the type {tp!r}")


def is_numeric(tp) -> bool:
    """Whether a value of this type holds a number (so it needs a unit)."""
    tp, _ = unwrap_annotated(tp)
    if tp is bool:
        return False
    if tp in (int, float, Any):  # Any: a TOML value, maybe a number
        return True
    if get_origin(tp) is Literal:
        return any(isinstance(v, (int, float)) and not isinstance(v, bool) for v in get_args(tp))
    return any(is_numeric(a) for a in get_args(tp))


def split_unit(name: str, description: str, numeric: bool) -> tuple[str | None, str]:
    """(unit, description without a trailing "[unit]") of a field: the description's unit, else the
    name's suffix; "—" for a field that holds no number; None for a number without a unit."""
    if not numeric:
        return "—", description
    m = _UNIT_AT_END.search(description)
    if m:
        return m.group(1), description[: m.start()] + description[m.end() :]
    for suffix, unit in SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit, description
    return None, description


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"make_scenario_doc: no TOML for {v!r}")


def _text(s: str | None) -> str:
    """One markdown paragraph (a table cell): whitespace collapsed, RST ``code`` as `code`."""
    s = " ".join(inspect.cleandoc(s or "").split())
    return s.replace("``", "`").replace("|", "\\|")


# ----------------------------------------------------------------------------- tables
@dataclass
class Row:
    name: str
    type: str
    unit: str | None
    default: str
    description: str


@dataclass
class Table:
    path: str  # dotted TOML path ("" = the file's top level)
    array: bool  # [[path]]
    model: type[BaseModel] | None  # None: a dict table (its keys are a Literal)
    variant: str | None  # 'type = "tilting_plane"' for one member of a union
    presence: str
    description: str
    rows: list[Row] = field(default_factory=list)

    @property
    def heading(self) -> str:
        name = f"[[{self.path}]]" if self.array else f"[{self.path}]"
        return f"`{name}`" + (f" with {self.variant}" if self.variant else "")


def _default(f: FieldInfo) -> str:
    if f.is_required():
        return "required"
    if f.default is None:
        return "not set"
    if isinstance(f.default, BaseModel):
        return "defaults"
    return f"`{toml_value(f.default)}`"


def _presence(f: FieldInfo, kind: str) -> str:
    if kind == "array":
        return "required, repeatable (at least one)" if f.is_required() else "optional, repeatable"
    if f.is_required():
        return "required"
    if f.default is None:
        return "optional (left out: none)"
    return "optional (left out: the defaults)"


def _row(name: str, f: FieldInfo) -> Row:
    unit, desc = split_unit(name, f.description or "", is_numeric(f.annotation))
    return Row(name, describe(f.annotation, f.metadata), unit, _default(f), desc)


def _variant_label(model: type[BaseModel], discriminator: str) -> str | None:
    f = model.model_fields.get(discriminator)
    if f is None or get_origin(unwrap_annotated(f.annotation)[0]) is not Literal:
        return None
    vals = get_args(unwrap_annotated(f.annotation)[0])
    return f"{discriminator} = {json.dumps(vals[0])}" if len(vals) == 1 else None


def collect(
    model: type[BaseModel],
    path: str = "",
    *,
    array: bool = False,
    variant: str | None = None,
    presence: str = "required",
    description: str = "",
) -> list[Table]:
    """The table of ``model`` at ``path``, then every table nested in it (depth first)."""
    table = Table(path, array, model, variant, presence, description)
    nested: list[Table] = []
    for name, f in model.model_fields.items():
        kind, arg = table_kind(f.annotation)
        sub = f"{path}.{name}" if path else name
        if kind == "value":
            table.rows.append(_row(name, f))
            continue
        if path:  # a table inside a table: a row pointing to it, too
            table.rows.append(Row(name, "table (below)", "—", _default(f), f.description or ""))
        if kind == "dict":
            keys, value_type = arg
            t = Table(sub, False, None, None, _presence(f, kind), f.description or "")
            numeric = is_numeric(value_type)
            for key in keys:
                unit, desc = split_unit(key, f.description or "", numeric)
                if desc.startswith(
                    f"{key}: "
                ):  # the description of a one-key table starts with the key
                    desc = desc[len(key) + 2 :][:1].upper() + desc[len(key) + 3 :]
                default = (
                    f"`{toml_value(f.default[key])}`"
                    if isinstance(f.default, dict) and key in f.default
                    else "required"
                )
                t.rows.append(Row(key, describe(value_type), unit, default, desc))
            nested.append(t)
            continue
        discriminator = f.discriminator if isinstance(f.discriminator, str) else "type"
        for m in arg:
            label = _variant_label(m, discriminator) if len(arg) > 1 else None
            nested += collect(
                m,
                sub,
                array=kind == "array",
                variant=label,
                presence=_presence(f, kind),
                description=f.description or "",
            )
    return [table, *nested]


def models() -> list[type[BaseModel]]:
    """Every model reachable from the kinds' root models."""
    seen: list[type[BaseModel]] = []

    def walk(m):
        if m in seen:
            return
        seen.append(m)
        for f in m.model_fields.values():
            kind, arg = table_kind(f.annotation)
            if kind in ("table", "array"):
                for x in arg:
                    walk(x)

    for k in kinds():
        walk(k.model)
    return seen


def problems() -> list[str]:
    """Fields without a description, and numeric fields without a unit."""
    out = []
    for m in models():
        for name, f in m.model_fields.items():
            where = f"{m.__module__}.{m.__name__}.{name}"
            if not (f.description or "").strip():
                out.append(
                    f"{where}: no description (write a string literal on the line under the field)"
                )
                continue
            kind, arg = table_kind(f.annotation)
            if kind == "value":
                numeric, names = is_numeric(f.annotation), [name]
            elif kind == "dict":
                numeric, names = is_numeric(arg[1]), list(arg[0])
            else:
                continue
            for n in names:
                if split_unit(n, f.description, numeric)[0] is None:
                    out.append(
                        f"{where}: a number without a unit (end the description with [unit], [1] if dimensionless)"
                    )
    return out


# ----------------------------------------------------------------------------- examples
def _variant_for(models_: list, value: dict, f: FieldInfo):
    if len(models_) == 1:
        return models_[0]
    disc = f.discriminator if isinstance(f.discriminator, str) else "type"
    for m in models_:
        if _variant_label(m, disc) == f"{disc} = {json.dumps(value.get(disc))}":
            return m
    raise ValueError(f"no variant of {f} for {value!r}")


def reduce(data: dict, model: type[BaseModel]) -> dict:
    """``data`` without the keys at their default, optional arrays of tables ([[claims]]) and the
    [scenario] keys that only document the run: the same scenario, minimal."""
    from coforce.scenarios.fields import MetaBase

    out = {}
    for key, value in data.items():
        f = model.model_fields[key]
        kind, arg = table_kind(f.annotation)
        if issubclass(model, MetaBase) and key in DOC_ONLY:
            continue
        if kind == "array":
            if f.is_required():
                out[key] = [reduce(v, _variant_for(arg, v, f)) for v in value]
            continue
        if kind == "table":
            sub = reduce(value, _variant_for(arg, value, f))
            if (
                sub or f.is_required() or f.default is None
            ):  # an optional table's presence can matter ([identify])
                out[key] = sub
            continue
        if not f.is_required() and value == f.default:
            continue
        out[key] = value
    return out


def dump_toml(data: dict, prefix: str = "") -> str:
    """A small TOML writer for the examples: keys first, then tables, then arrays of tables."""
    lines = [
        f"{k} = {toml_value(v)}"
        for k, v in data.items()
        if not isinstance(v, dict) and not _is_array_of_tables(v)
    ]
    for k, v in data.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            lines += ["", f"[{name}]", dump_toml(v, f"{name}.")]
        elif _is_array_of_tables(v):
            for item in v:
                lines += ["", f"[[{name}]]", dump_toml(item, f"{name}.")]
    return "\n".join(x for x in lines).strip("\n")


def _is_array_of_tables(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def shipped_files(kind: Kind) -> list[Path]:
    return [
        p
        for p in sorted(kind.folder.glob("*.toml"))
        if file_kind(tomllib.loads(p.read_text()), kind.folder) == kind.kind
    ]


def minimal_example(kind: Kind) -> tuple[Path, str]:
    """(the shipped file of this kind whose reduced form is the shortest, that form as TOML)."""
    best = None
    for p in shipped_files(kind):
        text = dump_toml(reduce(tomllib.loads(p.read_text()), kind.model)) + "\n"
        if best is None or len(text) < len(best[1]):
            best = (p, text)
    if best is None:
        raise ValueError(f"no shipped file of kind {kind.kind!r} in {kind.folder}")
    return best


# ----------------------------------------------------------------------------- the document
def _rel(p: Path) -> str:
    return p.resolve().relative_to(ROOT).as_posix()


def _field_table(t: Table) -> list[str]:
    lines = ["| field | type / allowed | unit | default | description |", "|---|---|---|---|---|"]
    for r in t.rows:
        lines.append(
            f"| `{r.name}` | {r.type} | {r.unit or '?'} | {r.default} | {_text(r.description)} |"
        )
    return lines


def _how_to_read() -> list[str]:
    from coforce.kinds import base
    from coforce.scenarios.fields import METRIC_NAMES
    from coforce.scenarios.files import DEFAULT_KIND

    suffixes = ", ".join(f"`{s}` {u}" for s, u in SUFFIX_UNITS)
    names = ", ".join(
        f'`"{n}"`' + (" (the default when `kind` is left out)" if n == DEFAULT_KIND else "")
        for n in base.names()
    )
    return [
        "## How to read this",
        "",
        f"- A scenario file is TOML. `[scenario] kind` selects its schema, one section below each: {names}. "
        "Sweep files (`coforce sweep`) have their own section at the end.",
        "- Each section starts with a minimal example (a shipped file with every key at its default left out), "
        "then the file's tables, required or optional, then one table per TOML table: `[name]` is a table, "
        '`[[name]]` an array of tables (repeat it), and `[name] with type = "x"` lists the fields of `[name]` '
        'when its `type` is `"x"`.',
        "- **type / allowed**: `number` is a TOML float or integer (integers are accepted for numbers; strings "
        'and booleans are never converted); `integer`, `string`, `boolean`; `"x"` is exactly that string; '
        "`list (3)` has exactly 3 items, `list (≥ 2)` at least 2, `list (1–6)` 1 to 6; bounds are "
        "`> 0`, `≥ 0`, `in (0, 1]` (round bracket: bound excluded). Numbers are finite (inf and nan are "
        "rejected) unless marked.",
        f"- **unit**: SI. From the end of the field's name ({suffixes}) unless the table gives another; "
        "several units are per element, in order; `1` is a pure number (a count, a ratio, a unit vector); "
        "`—` is not a quantity.",
        "- **default**: the value when the key is left out; **required**: the key must be given; "
        "**not set**: left out means none (the description says what that does).",
        "- A misspelt or unknown key, a wrong type and an out-of-range value are errors naming the file and "
        "the dotted field (`gains.lam`). Rules between fields (one value per joint, per robot, per constraint; "
        "a field only one controller uses) are in the descriptions; breaking one is an error too.",
        "- Every field can be changed for one run on the command line: `coforce run NAME --set gains.lam=0.02` "
        "(a dotted key, a TOML value); a sweep varies them.",
        "- The metrics a `[[claims]]` table may name: "
        + ", ".join(f"`{m}`" for m in METRIC_NAMES)
        + ".",
    ]


def _section(kind: Kind) -> list[str]:
    from coforce.scenarios.files import DEFAULT_KIND

    root = kind.model
    tables = collect(root)
    top, sub = tables[0], tables[1:]
    if kind.kind == DEFAULT_KIND:  # parse_scenario accepts and drops [scenario] kind for this kind
        for t in sub:
            if t.path == "scenario":
                t.rows.insert(
                    0,
                    Row(
                        "kind",
                        f'`"{DEFAULT_KIND}"`',
                        "—",
                        f'`"{DEFAULT_KIND}"`',
                        "Selects this schema; may be left out (the default kind).",
                    ),
                )
    files = shipped_files(kind)
    path, example = minimal_example(kind)
    what = "scenario" if kind.kind != "sweep" else "sweep"
    lines = [f'<a id="kind-{kind.kind}"></a>', "", f"## {kind.title}", ""]
    doc = _text(root.__dict__.get("__doc__"))
    lines += [
        f"{doc} Model: `{root.__module__}.{root.__name__}`. Shipped {what} files: "
        + ", ".join(f"`{p.stem}`" for p in files)
        + ".",
        "",
    ]
    lines += ["### Minimal example", ""]
    left_out = (
        "the keys at their default, the notes, description, citation, paper table and claims"
        if kind.kind != "sweep"
        else "the keys at their default"
    )
    lines += [
        f"`{_rel(path)}`, the shortest shipped file of this kind with {left_out} left out "
        f"(the same {'run' if kind.kind != 'sweep' else 'sweep'}):",
        "",
        "```toml",
        example.rstrip("\n"),
        "```",
        "",
    ]
    lines += ["### Tables", "", "| table | presence | description |", "|---|---|---|"]
    shown = set()
    for t in sub:
        if "." in t.path or (t.path, t.array) in shown:
            continue
        shown.add((t.path, t.array))
        name = f"[[{t.path}]]" if t.array else f"[{t.path}]"
        variants = [x.variant.split(" = ")[1] for x in sub if x.path == t.path and x.variant]
        presence = t.presence + (
            f"; `type` is one of {', '.join(f'`{v}`' for v in variants)}" if variants else ""
        )
        desc = _UNIT_AT_END.sub("", t.description)
        lines.append(f"| `{name}` | {presence} | {_text(desc)} |")
    lines.append("")
    if top.rows:
        lines += ["### Top-level keys", "", *_field_table(top), ""]
    for t in sub:
        lines += [f"### {t.heading}", ""]
        intro = _text(t.description if t.model is None else t.model.__dict__.get("__doc__"))
        if t.model is not None and intro:
            lines += [intro, ""]
        lines += [*_field_table(t), ""]
    return lines


def render() -> str:
    """The whole of docs/scenario-format.md."""
    lines = [
        "# Scenario and sweep file format",
        "",
        "<!-- Generated by tools/make_scenario_doc.py from the pydantic models: do not edit by hand. -->",
        "",
        "Every field of every scenario kind and of the sweep files: its type and allowed values, its unit, its "
        "default and what it does. This file is generated from the models that validate the files "
        "(`src/coforce/kinds/*/schema.py`, their shared parts in `src/coforce/scenarios/fields.py`, and "
        "`src/coforce/sweep.py`); a field's description is the docstring under it. After changing a model, run "
        "`python tools/make_scenario_doc.py`: `tests/test_scenario_doc.py` fails while this file is out of date.",
        "",
        *_how_to_read(),
        "",
        "Sections: " + " · ".join(f"[{k.label or k.kind}](#kind-{k.kind})" for k in kinds()) + ".",
        "",
    ]
    for k in kinds():
        lines += _section(k)
    return "\n".join(lines).rstrip("\n") + "\n"


def main(argv: list[str]) -> int:
    bad = problems()
    if bad:
        print("\n".join(bad), file=sys.stderr)
        return 1
    text = render()
    if "--check" in argv:
        if not OUT.exists() or OUT.read_text(encoding="utf-8") != text:
            print(
                f"{_rel(OUT)} is out of date: run python tools/make_scenario_doc.py",
                file=sys.stderr,
            )
            return 1
        return 0
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(text, encoding="utf-8")
    print(f"wrote {_rel(OUT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
