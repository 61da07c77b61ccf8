"""docs/scenario-format.md: generated from the models, complete, and up to date with every shipped file."""

from __future__ import annotations

import importlib.util
import inspect
import re
import sys
import tomllib
from pathlib import Path
from typing import Literal

import pytest
from pydantic import BaseModel

from coforce.kinds import base as kinds
from coforce.scenarios.files import DEFAULT_KIND

ROOT = Path(__file__).resolve().parents[1]
TOOL = ROOT / "tools" / "make_scenario_doc.py"
DOC = ROOT / "docs" / "scenario-format.md"
#: the modules that define the schemas: the shared parts, each registered kind's, the sweep file's
SCHEMA_MODULES = (
    "coforce.scenarios.fields",
    *dict.fromkeys(kinds.get(n).schema.__module__ for n in kinds.names()),
    "coforce.sweep",
)


def _tool():
    if (
        "make_scenario_doc" not in sys.modules
    ):  # registered first: its dataclasses look their module up
        spec = importlib.util.spec_from_file_location("make_scenario_doc", TOOL)
        mod = importlib.util.module_from_spec(spec)
        sys.modules["make_scenario_doc"] = mod
        spec.loader.exec_module(mod)
    return sys.modules["make_scenario_doc"]


def documented(doc: str) -> dict[str, set[str]]:
    """Per kind (the doc's ``<a id="kind-...">`` sections): every table path and every dotted
    field path that has a row in one of its tables, read from the markdown."""
    out: dict[str, set[str]] = {}
    kind, table = None, None
    for line in doc.splitlines():
        m = re.match(r'<a id="kind-([a-z-]+)"></a>', line)
        if m:
            kind, table = m.group(1), None
            out[kind] = set()
            continue
        if kind is None:
            continue
        if line.startswith("### "):
            m = re.match(r"### `\[\[?([A-Za-z0-9_.]+)\]\]?`", line)
            table = m.group(1) if m else ("" if line.startswith("### Top-level keys") else None)
            if table:
                out[kind].add(table)
            continue
        m = re.match(r"\| `([A-Za-z0-9_]+)` \|", line)
        if m and table is not None:
            out[kind].add(f"{table}.{m.group(1)}" if table else m.group(1))
    return out


def key_paths(data, prefix: str = "") -> set[str]:
    """Every dotted key path of parsed TOML (tables, arrays of tables and their keys)."""
    paths = set()
    for k, v in data.items():
        p = f"{prefix}{k}"
        paths.add(p)
        if isinstance(v, dict):
            paths |= key_paths(v, f"{p}.")
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                paths |= key_paths(item, f"{p}.")
    return paths


def _shipped():
    tool = _tool()
    for folder in (tool.LIBRARY, tool.SWEEPS):
        for p in sorted(folder.glob("*.toml")):
            data = tomllib.loads(p.read_text())
            yield p, data, tool.file_kind(data, folder)


def test_doc_is_up_to_date():
    assert DOC.exists() and DOC.read_text(encoding="utf-8") == _tool().render(), (
        "docs/scenario-format.md is out of date: run python tools/make_scenario_doc.py"
    )


def test_every_model_is_walked():
    """No model of the schema modules is missed by the walk (else (b) and (c) would pass vacuously)."""
    import importlib

    walked = set(_tool().models())
    defined = {
        c
        for name in SCHEMA_MODULES
        for c in vars(importlib.import_module(name)).values()
        if inspect.isclass(c)
        and issubclass(c, BaseModel)
        and c.__module__ == name
        and not c.__name__.startswith("_")
    }
    covered = walked | {
        base for m in walked for base in m.__mro__
    }  # MetaBase, EngineSpec: their fields are inherited
    assert defined - covered == set(), "models not reachable from a kind's root model"
    assert len(walked) >= 40


def test_every_field_has_a_description_and_every_number_a_unit():
    tool = _tool()
    assert tool.problems() == []
    for m in tool.models():
        for name, f in m.model_fields.items():
            assert (f.description or "").strip(), f"{m.__name__}.{name}: no description"


def test_the_checks_can_fail():
    tool = _tool()
    from coforce.scenarios.fields import Strict

    class Bad(Strict):
        period_s: float = 1.0
        """Has its unit in its name."""
        gain: float = 2.0
        """A number with no unit."""
        flag: bool = True

    kinds = tool.kinds

    def with_bad():
        return [tool.Kind("bad", "Bad", Bad, tool.LIBRARY)]

    tool.kinds = with_bad
    try:
        found = tool.problems()
    finally:
        tool.kinds = kinds
    assert len(found) == 2 and "Bad.gain" in found[0] and "Bad.flag" in found[1]
    doc = documented(DOC.read_text(encoding="utf-8"))
    assert key_paths({"scenario": {"name": "x", "no_such_key": 1}}) - doc[DEFAULT_KIND] == {
        "scenario.no_such_key"
    }


def test_every_key_of_every_shipped_file_is_documented():
    doc = documented(DOC.read_text(encoding="utf-8"))
    assert set(doc) == {*kinds.names(), "sweep"}
    missing = []
    for path, data, kind in _shipped():
        missing += [f"{path.name}: {k}" for k in sorted(key_paths(data) - doc[kind])]
    assert missing == [], "keys of shipped files not in docs/scenario-format.md"


def test_every_key_a_shipped_sweep_varies_is_documented():
    """[[param]] key, [sweep] set and seeds are scenario keys of the sweep's scenario's kind."""
    from coforce.scenarios.library import library_names, library_path

    doc = documented(DOC.read_text(encoding="utf-8"))
    tool = _tool()
    checked = 0
    for path, data, kind in _shipped():
        if kind != "sweep":
            continue
        scen = data["sweep"]["scenario"]
        target = library_path(scen) if scen in library_names() else (path.parent / scen)
        skind = tool.file_kind(tomllib.loads(target.read_text()), tool.LIBRARY)
        keys = [p["key"] for p in data["param"]] + [
            s.split("=", 1)[0].strip() for s in data["sweep"].get("set", [])
        ]
        keys += ["scenario.seed"] if "seeds" in data["sweep"] else []
        for k in keys:
            assert k in doc[skind], f"{path.name}: {k} is not a documented field of kind {skind!r}"
            checked += 1
    assert checked >= 10


@pytest.mark.parametrize("kind", kinds.names())
def test_minimal_example_is_the_same_scenario(kind):
    """The doc's minimal example validates and is the shipped file's scenario (claims and notes aside)."""
    from coforce.kinds import parse_scenario

    tool = _tool()
    k = next(x for x in tool.kinds() if x.kind == kind)
    path, text = tool.minimal_example(k)
    assert f"```toml\n{text}```" in DOC.read_text(encoding="utf-8")
    full = parse_scenario(tomllib.loads(path.read_text()), source=str(path))
    small = parse_scenario(tomllib.loads(text), source="example")
    drop = {"claims": True, "scenario": set(tool.DOC_ONLY)}
    assert small.model_dump(exclude=drop) == full.model_dump(exclude=drop)
    assert len(text) < len(path.read_text())


def test_minimal_sweep_example_loads(tmp_path):
    from coforce.sweep import SweepFile, load_sweep_file

    tool = _tool()
    k = next(x for x in tool.kinds() if x.kind == "sweep")
    path, text = tool.minimal_example(k)
    SweepFile.model_validate(tomllib.loads(text))
    f = tmp_path / path.name
    f.write_text(text)
    a, b = load_sweep_file(f), load_sweep_file(path)
    assert (a.name, a.scenario, a.params, a.seeds, a.metrics, a.fixed) == (
        b.name,
        b.scenario,
        b.params,
        b.seeds,
        b.metrics,
        b.fixed,
    )


def test_sweep_doc_model_matches_the_loader(tmp_path):
    """load_sweep_file accepts exactly the [sweep] keys the doc model lists."""
    from coforce.errors import ScenarioError
    from coforce.sweep import SweepTable, load_sweep_file

    base = '[sweep]\nscenario = "liu-arimoto-explicit"\n{extra}\n[[param]]\nkey = "gains.lam"\nvalues = [0.01]\n'
    values = {
        "name": '"n"',
        "scenario": '"liu-arimoto-explicit"',
        "seeds": "2",
        "metrics": '["final_force_error_N"]',
        "set": '["scenario.duration_s=1.0"]',
        "text": '"t"',
    }
    assert set(values) == set(SweepTable.model_fields)
    for key, v in values.items():
        f = tmp_path / f"{key}.toml"
        f.write_text(base.format(extra="" if key == "scenario" else f"{key} = {v}"))
        load_sweep_file(f)
    f = tmp_path / "bad.toml"
    f.write_text(base.format(extra="seedz = 2"))
    with pytest.raises(ScenarioError, match="seedz"):
        load_sweep_file(f)


def test_types_constraints_and_units_are_read_from_the_models():
    """Spot checks of the walk against hand-known facts of the schema."""
    tool = _tool()
    from typing import Annotated

    from pydantic import Field

    assert (
        tool.describe(
            Annotated[list[Annotated[float, Field(gt=0)]], Field(min_length=2, max_length=2)]
        )
        == "list (2) of number > 0 (inf and nan allowed)"
    )
    assert tool.describe(Literal["a", "b"] | None) == 'one of `"a"`, `"b"`'
    assert tool.describe(Annotated[int, Field(ge=1, le=10)]) == "integer in [1, 10]"
    assert tool.split_unit("K_d_N_s_m", "x", True)[0] == "N·s/m"
    assert tool.split_unit("rot_damping_N_m_s", "x", True)[0] == "N·m·s"
    assert tool.split_unit("K_s", "Diagonal [N·m·s/rad].", True) == ("N·m·s/rad", "Diagonal.")
    text = DOC.read_text(encoding="utf-8")
    assert "| `accel_time_s` | number > 0 | s | required |" in text
    assert "| `max_residual_fraction` | number in (0, 1] | 1 | `0.05` |" in text
    assert '### `[surface]` with type = "moving_sphere"' in text
