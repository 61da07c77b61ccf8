"""Property-based fuzzing of scenario files and ``--set`` overrides (hypothesis).

Every generated case starts from a shipped library file (of every registered kind) and breaks
it: wrong types, unknown keys at every level, missing required keys, NaN/Inf/negative/zero/huge numbers,
wrong vector lengths, unreachable or degenerate geometry, TOML syntax errors, empty files, binary
garbage, invalid UTF-8, deep nesting, bad overrides. For each one ``coforce run`` must answer
exit code 2 with exactly one line ``coforce: error: FILE: FIELD: what is allowed``, no traceback,
and write nothing.

A case is either invalid by construction (``must_fail``: if coforce accepts it, that is a bug)
or possibly valid (e.g. a huge but finite gain): those are first run through the whole
validation and build with the run folder's creation replaced by a sentinel, and skipped
(``assume``) when they would start a run, so no valid case ever simulates.

Examples: ``COFORCE_FUZZ_EXAMPLES`` (default 400, well under a minute on 2 cores) is the total over the
property tests, split by weight; CI runs are derandomized (reproducible). A long run:
``COFORCE_FUZZ_EXAMPLES=1500 python -m pytest -q -p no:cacheprovider tests/test_fuzz_scenarios.py``;
the number of malformed scenarios checked is printed at the end.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib.util
import json
import math
import os
import re
import shutil
import tempfile
import time
import tomllib
import types
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal, Union, get_args, get_origin
from unittest import mock

import annotated_types as at
import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, assume, given, note, settings
from hypothesis import strategies as st
from hypothesis.control import currently_in_test_context
from pydantic import BaseModel
from pydantic.fields import FieldInfo

from coforce.cli import main
from coforce.errors import CoforceError
from coforce.kinds import base as kinds
from coforce.results.run_folder import RunFolder
from coforce.results.toml_writer import write_toml
from coforce.scenarios.fields import unwrap_annotated
from coforce.scenarios.files import DEFAULT_KIND
from coforce.scenarios.library import library_names, library_path

ROOT = Path(__file__).resolve().parents[1]
#: kind → the model of its files: every registered kind (coforce.kinds.base)
MODELS: dict[str, type[BaseModel]] = {n: kinds.get(n).schema for n in kinds.names()}
NAMES = library_names()

# ----------------------------------------------------------------------------- settings
#: total examples of the property tests (split by WEIGHTS); raise it for a long local run
TOTAL = int(os.environ.get("COFORCE_FUZZ_EXAMPLES") or 400)
WEIGHTS = {
    "types": 3,
    "unknown_keys": 2,
    "missing": 2,
    "numbers": 3,
    "dimensions": 2,
    "geometry": 2,
    "text": 3,
    "overrides": 2,
}


def fuzz_settings(name: str):
    n = max(5, round(TOTAL * WEIGHTS[name] / sum(WEIGHTS.values())))
    return settings(
        max_examples=n,
        deadline=None,
        derandomize=True,
        database=None,
        print_blob=True,
        phases=[Phase.explicit, Phase.generate, Phase.shrink],
        suppress_health_check=[
            HealthCheck.function_scoped_fixture,
            HealthCheck.filter_too_much,
            HealthCheck.too_slow,
            HealthCheck.data_too_large,
            HealthCheck.large_base_example,
        ],
    )


#: malformed scenarios checked (run through `coforce run`), per test: printed at the end
CHECKED: dict[str, int] = {}


@pytest.fixture(scope="module", autouse=True)
def _report_counts(request):
    t0 = (
        time.perf_counter()
    )  # here, not at import: the module is imported at collection, before every other test runs
    yield
    tr = request.config.pluginmanager.get_plugin("terminalreporter")
    total = sum(CHECKED.values())
    line = (
        f"fuzz: {total} malformed scenarios checked in {time.perf_counter() - t0:.1f} s "
        f"(COFORCE_FUZZ_EXAMPLES={TOTAL}): " + ", ".join(f"{k} {v}" for k, v in CHECKED.items())
    )
    capman = request.config.pluginmanager.getplugin("capturemanager")
    workeroutput = getattr(request.config, "workeroutput", None)
    if workeroutput is not None:  # an xdist worker: its controller prints it (tests/conftest.py)
        workeroutput.setdefault("report_lines", []).append(line)
    elif tr is not None and capman is not None:
        with (
            capman.global_and_fixture_disabled()
        ):  # shown even though the test's output is captured
            tr.write_line("\n" + line)
    out = os.environ.get("COFORCE_FUZZ_REPORT")
    if out:
        Path(out).write_text(
            json.dumps(
                {
                    "total": total,
                    "per_test": CHECKED,
                    "examples_setting": TOTAL,
                    "seconds": time.perf_counter() - t0,
                },
                indent=1,
            )
        )


# ----------------------------------------------------------------------------- the shipped files
def kind_of(data) -> str:
    meta = data.get("scenario", {}) if isinstance(data, dict) else {}
    return meta.get("kind", DEFAULT_KIND) if isinstance(meta, dict) else DEFAULT_KIND


_BASES: dict[str, dict] = {}


def base(name: str) -> dict:
    """The library file ``name`` as data, with a short duration when that is still valid (so that
    builds are quick); a valid scenario by construction (checked once)."""
    if name not in _BASES:
        data = tomllib.loads(library_path(name).read_text())
        short = copy.deepcopy(data)
        period = (short.get("control") or {}).get("period_s", 1e-3)
        short["scenario"]["duration_s"] = 50 * period
        with tempfile.TemporaryDirectory() as tmp:
            p = Path(tmp) / f"{name}.toml"
            p.write_text(write_toml(short))
            if would_run(p, []) is not True:
                p.write_text(write_toml(data))
                assert would_run(p, []) is True, f"library file {name} does not validate"
                short = data
        _BASES[name] = short
    return copy.deepcopy(_BASES[name])


class _WouldRun(Exception):
    """Raised instead of creating a run folder: the case passed all validation."""


def would_run(path: Path, sets: list[str]):
    """True if ``coforce run path --set ...`` would get as far as making its run folder (the case
    is valid: nothing is run or written), else the CoforceError it stops with. Any other
    exception propagates: that is a bug (a raw error leaking from the build)."""
    from coforce.kinds.pipeline import run_scenario

    with (
        tempfile.TemporaryDirectory() as tmp,
        mock.patch.object(RunFolder, "create", side_effect=_WouldRun),
        np.errstate(all="ignore"),
    ):
        try:
            run_scenario(
                str(path), out_dir=Path(tmp) / "probe", overrides=list(sets), figures=False
            )
        except _WouldRun:
            return True
        except CoforceError as exc:
            return exc
    raise AssertionError("run_scenario returned without making a run folder")


# ----------------------------------------------------------------------------- the models' view of a path
def _members(tp) -> list:
    tp, meta = unwrap_annotated(tp)
    if get_origin(tp) in (Union, types.UnionType):
        out = []
        for a in get_args(tp):
            if a is not type(None):
                out += _members(a)
        return out
    return [Annotated[tp, *meta]] if meta else [tp]


def _field_type(f: FieldInfo):
    return Annotated[f.annotation, *f.metadata] if f.metadata else f.annotation


def _is_model(tp) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _model_for(tp, node) -> type[BaseModel] | None:
    """The model (union member, by its ``type`` tag) that validates the dict ``node``."""
    ms = [unwrap_annotated(m)[0] for m in _members(tp)]
    ms = [m for m in ms if _is_model(m)]
    if len(ms) > 1 and isinstance(node, dict):
        for m in ms:
            tag = m.model_fields.get("type")
            if tag is not None and node.get("type") in get_args(
                unwrap_annotated(tag.annotation)[0]
            ):
                return m
        return None
    return ms[0] if ms else None


def _child(tp, node, key):
    for m in _members(tp):
        b, _ = unwrap_annotated(m)
        if _is_model(b) and isinstance(node, dict) and isinstance(key, str):
            mdl = _model_for(tp, node)
            if mdl is not None and key in mdl.model_fields:
                return _field_type(mdl.model_fields[key])
        if get_origin(b) is list and isinstance(node, list) and isinstance(key, int):
            return get_args(b)[0]
        if get_origin(b) is dict and isinstance(node, dict) and isinstance(key, str):
            return get_args(b)[1]
    return None


def type_at(data: dict, path: tuple):
    """The annotation that validates ``data[path]`` (None if no field validates it)."""
    tp, node = MODELS[kind_of(data)], data
    for key in path:
        tp = _child(tp, node, key)
        if tp is None:
            return None
        node = node[key]
    return tp


def table_fields(data: dict, path: tuple) -> dict[str, bool] | None:
    """{key: required} of the table at ``path`` (a model, or a dict with Literal keys)."""
    tp = type_at(data, path) if path else MODELS[kind_of(data)]
    node = get(data, path)
    mdl = _model_for(tp, node) if path else tp
    if mdl is not None:
        return {k: f.is_required() for k, f in mdl.model_fields.items()}
    for m in _members(tp):
        b, _ = unwrap_annotated(m)
        if get_origin(b) is dict:
            k = unwrap_annotated(get_args(b)[0])[0]
            if get_origin(k) is Literal:
                return {
                    x: True for x in get_args(k)
                }  # a dict table given must hold its keys (see coforce.kinds.cooperation.schema)
    return None


def _lower_bounds(tp) -> list:
    """(bound, strict) of every numeric member of ``tp`` (None: unbounded below)."""
    out = []
    for m in _members(tp):
        b, meta = unwrap_annotated(m)
        if b in (int, float):
            lo = None
            for x in meta:
                if isinstance(x, at.Gt):
                    lo = (x.gt, True)
                elif isinstance(x, at.Ge):
                    lo = (x.ge, False)
            out.append(lo)
    return out


def rejects(tp, value: float) -> bool:
    """Whether every numeric member of ``tp`` has a lower bound that rejects ``value``."""
    lbs = _lower_bounds(tp)
    return bool(lbs) and all(
        lo is not None and (value <= lo[0] if lo[1] else value < lo[0]) for lo in lbs
    )


def fixed_length(tp) -> int | None:
    for m in _members(tp):
        b, meta = unwrap_annotated(m)
        if get_origin(b) is list:
            lo = next((x.min_length for x in meta if isinstance(x, at.MinLen)), None)
            hi = next((x.max_length for x in meta if isinstance(x, at.MaxLen)), None)
            if lo is not None and lo == hi:
                return lo
    return None


# ----------------------------------------------------------------------------- data paths
def get(data, path: tuple):
    for k in path:
        data = data[k]
    return data


def dotted(path: tuple) -> str:
    s = ""
    for k in path:
        s += f"[{k}]" if isinstance(k, int) else (f".{k}" if s else str(k))
    return s


def walk(obj, path: tuple = ()):
    yield path, obj
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from walk(v, path + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from walk(v, path + (i,))


def is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def toml_type(v) -> str:
    return (
        "bool"
        if isinstance(v, bool)
        else "number"
        if is_number(v)
        else "str"
        if isinstance(v, str)
        else "list"
        if isinstance(v, list)
        else "table"
    )


def put(data, path: tuple, value) -> None:
    get(data, path[:-1])[path[-1]] = value


# ----------------------------------------------------------------------------- a case
@dataclass
class Case:
    """One malformed input: a file (data re-serialised, or raw bytes) and ``--set`` options."""

    base: str  # the library file it came from
    what: str  # the mutation, in words
    field: str | None = None  # dotted path the error should name (or a prefix/extension of it)
    must_fail: bool = True  # invalid by construction (else: skipped when valid)
    data: dict | None = None
    raw: bytes | None = None
    sets: list[str] = dataclasses.field(default_factory=list)
    filename: str = "fuzz.toml"

    def text(self) -> bytes:
        return self.raw if self.raw is not None else write_toml(self.data).encode()

    def __repr__(self) -> str:
        sets = [
            s if len(s) < 120 else f"{s[:60]}...({len(s)} chars)...{s[-20:]}" for s in self.sets
        ]
        return (
            f"Case(base={self.base!r}, what={self.what!r}, field={self.field!r}, must_fail={self.must_fail}, "
            f"sets={sets!r})"
        )


#: words by which a message says what is allowed (or what is wrong with the value)
ALLOWED = re.compile(
    r"should|must|needs?\b|expected|allowed|required|unknown key|at least|at most|not valid|not a |not an |cannot|can only|only"
    r"|give |one of|are:|finite|greater|less|between|divide|reach|exceed|outside|too |coincide|distinct|missing|unknown|choose"
)

_FIELD = re.compile(r"^[A-Za-z0-9_\-]+(\[[0-9]+\])*(\.[A-Za-z0-9_\-]+(\[[0-9]+\])*)*$")


def related(a: str, b: str) -> bool:
    """Whether dotted paths a and b are the same field or one contains the other."""
    return a == b or b.startswith((a + ".", a + "[")) or a.startswith((b + ".", b + "["))


def _note(text: str) -> None:
    """hypothesis' note (printed with the failing example); print() outside a property."""
    if currently_in_test_context():
        note(text)
    else:
        print(text)


def check_rejected(case: Case, capfd, name: str) -> str:
    """Write the case, run ``coforce run`` on it and check the one-line refusal; returns the line."""
    tmp = Path(tempfile.mkdtemp(prefix="fuzz-"))
    t0 = time.perf_counter()
    try:
        path = tmp / case.filename
        path.write_bytes(case.text())
        _note(f"case: {case!r}")
        _note("file:\n" + case.text()[:4000].decode("utf-8", "replace"))
        verdict = would_run(path, case.sets)
        if verdict is True:
            assert not case.must_fail, f"accepted as valid, a run would start: {case!r}"
            assume(False)  # a valid edit (e.g. another positive gain): nothing to check
        out = tmp / "out"
        capfd.readouterr()
        args = ["run", str(path), "--out", str(out)] + [a for s in case.sets for a in ("--set", s)]
        rc = main(args)
        o, e = capfd.readouterr()
        CHECKED[name] = CHECKED.get(name, 0) + 1
        _note(f"exit code {rc}; stdout {o!r}; stderr {e!r}")
        assert "Traceback" not in o + e, f"a traceback: {e}"
        assert not o.strip(), (
            f"a refused run printed on stdout (e.g. a numerical library's complaint): {o!r}"
        )
        assert rc == 2, f"exit code {rc}, expected 2: {e!r}"
        lines = e.splitlines()
        # one line per mistake, at most five and a "… and N more" line (a random corruption can
        # make several real mistakes); the first is checked below, every one names the file
        assert 1 <= len(lines) <= 6 and e.endswith("\n"), f"not 1 to 6 lines on stderr: {e!r}"
        assert all(
            ln.startswith("coforce: error: ") and (str(path) in ln or path.name in ln)
            for ln in lines
        ), e
        line = lines[0]
        assert line.startswith("coforce: error: "), line
        assert str(path) in line or path.name in line, f"the file is not named: {line}"
        rest = line[len("coforce: error: ") :]
        rest = rest[rest.index(str(path)) + len(str(path)) :] if str(path) in rest else rest
        rest = rest.removeprefix(" (with --set)").removeprefix(": ")
        head, sep, msg = rest.partition(": ")
        got_field = head if sep and _FIELD.match(head) else None
        if case.field is not None:
            assert got_field is not None, f"no field named (expected {case.field}): {line}"
            if case.must_fail:
                leaf = case.field.split(".")[-1].split("[")[0]
                assert related(got_field, case.field) or leaf in msg, (
                    f"names {got_field}, expected {case.field}: {line}"
                )
        message = msg if got_field else rest
        assert ALLOWED.search(message), f"does not say what is allowed: {line}"
        assert not out.exists() or not any(out.iterdir()), (
            f"wrote {sorted(p.name for p in out.rglob('*'))} before refusing"
        )
        return line
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        if os.environ.get("COFORCE_FUZZ_LOG"):  # seconds per case, to find slow ones
            with open(os.environ["COFORCE_FUZZ_LOG"], "a") as log:
                log.write(f"{time.perf_counter() - t0:.3f} {case!r}\n")


# ----------------------------------------------------------------------------- strategies
names = st.sampled_from(NAMES)


def _pick(draw, seq, label="choice"):
    seq = list(seq)
    assert seq, label
    return draw(st.sampled_from(seq), label=label)


@st.composite
def wrong_types(draw) -> Case:
    """A value replaced by one of another TOML type (string/bool/table/list where a number is
    expected and vice versa): never valid (the models are strict)."""
    name = draw(names)
    data = base(name)
    paths = [p for p, v in walk(data) if p]
    path = _pick(draw, paths, "path")
    orig = get(data, path)
    t = toml_type(orig)
    candidates = {
        "str": "abc",
        "bool": True,
        "table": {"zz_q": 1},
        "strlist": ["x", "y"],
        "number": 1.5,
    }
    if t == "number" or t == "list":
        candidates.pop("number")
    if t == "list" and orig and all(isinstance(x, str) for x in orig):
        candidates.pop("strlist")
    kind = _pick(
        draw,
        [k for k in candidates if k != t and not (k == "strlist" and t == "list" and not orig)],
        "new type",
    )
    if path == ("scenario", "kind") and kind == "str":
        kind = "bool"
    if t == "str" and kind == "str":
        kind = "number"
    put(data, path, candidates[kind])
    if (
        isinstance(path[-1], int) and t == "table"
    ):  # an array of tables with a non-table in it: written as one inline array,
        arr = get(data, path[:-1])  # which write_toml does when its first item is not a table
        arr.insert(0, arr.pop(path[-1]))
        path = path[:-1] + (0,)
    return Case(
        name,
        f"{dotted(path)}: {t} {orig!r:.40} -> {kind} {candidates[kind]!r}",
        dotted(path),
        True,
        data,
    )


KEY = st.from_regex(r"[a-z][a-z0-9_]{0,14}", fullmatch=True) | st.sampled_from(
    [
        "Gain",
        "K_S",
        "duration",
        "seedd",
        "typo_s",
        "period",
        "__import__",
        "kind_",
        "radius_m_",
        "Name",
        "x-y",
        "0",
    ]
)


@st.composite
def unknown_keys(draw) -> Case:
    """A key no model knows, in any table (root, nested, arrays of tables, inline tables)."""
    name = draw(names)
    data = base(name)
    tables = [p for p, v in walk(data) if isinstance(v, dict)]
    path = _pick(draw, tables, "table")
    known = table_fields(data, path)
    assert known is not None, path
    key = draw(KEY.filter(lambda k: k not in known and k not in get(data, path)), label="key")
    value = draw(st.sampled_from([1, 1.0, "x", True, [1.0, 2.0], {"a": 1}]), label="value")
    get(data, path)[key] = value
    return Case(name, f"unknown key {key!r} in [{dotted(path)}]", dotted(path + (key,)), True, data)


@st.composite
def missing_keys(draw) -> Case:
    """A key (or a whole table's contents) removed; invalid by construction when the model
    requires it, else possibly valid (then skipped)."""
    name = draw(names)
    data = base(name)
    tables = [p for p, v in walk(data) if isinstance(v, dict) and v]
    path = _pick(draw, tables, "table")
    known = table_fields(data, path) or {}
    if draw(st.booleans(), label="empty the table"):
        table = get(data, path)
        required = [k for k in table if known.get(k)] or [k for k, r in known.items() if r]
        table.clear()
        return Case(
            name,
            f"[{dotted(path)}] emptied",
            dotted(path + ((required[0],) if required else ())),
            bool(required),
            data,
        )
    key = _pick(draw, sorted(get(data, path)), "key")
    del get(data, path)[key]
    return Case(
        name, f"{dotted(path + (key,))} removed", dotted(path + (key,)), bool(known.get(key)), data
    )


NUMBERS_MUST = [math.nan, math.inf, -math.inf]
NUMBERS_MAYBE = [-1.0, -1e-9, 0.0, 0, 1e308, -1e308, 10**30, -(10**30), 1e-308, 5e-324, 2**63, 1e15]


@st.composite
def bad_numbers(draw) -> Case:
    """NaN/Inf anywhere a number is (never valid); negative or zero where the field is positive
    only (never valid) or elsewhere (maybe); huge and tiny numbers (maybe)."""
    name = draw(names)
    data = base(name)
    paths = [p for p, v in walk(data) if p and is_number(v)]
    path = _pick(draw, paths, "number")
    tp = type_at(data, path)
    value = draw(
        st.sampled_from(NUMBERS_MUST + NUMBERS_MAYBE)
        | st.floats(allow_nan=False, allow_infinity=False, width=64)
        | st.integers(min_value=-(2**70), max_value=2**70),
        label="value",
    )
    must = (isinstance(value, float) and not math.isfinite(value)) or (
        tp is not None and rejects(tp, value)
    )
    put(data, path, value)
    return Case(name, f"{dotted(path)} = {value!r}", dotted(path), must, data)


@st.composite
def bad_dimensions(draw) -> Case:
    """A list one (or several) entries too long or too short, emptied, or an entry dropped from
    one row of a matrix: invalid when the length is fixed by the model or by the arm/robots."""
    name = draw(names)
    data = base(name)
    lists = [
        p
        for p, v in walk(data)
        if p
        and isinstance(v, list)
        and (not v or not isinstance(v[0], dict))
        and not (p[0] == "scenario" and p[-1] == "notes")
    ]
    path = _pick(draw, lists, "list")
    v = get(data, path)
    how = draw(st.sampled_from(["longer", "shorter", "empty", "double", "one"]), label="how")
    if how == "longer" and v:
        new = v + [copy.deepcopy(v[-1])] * draw(st.integers(1, 3))
    elif how == "shorter" and v:
        new = v[: -draw(st.integers(1, len(v)))]
    elif how == "double":
        new = v + copy.deepcopy(v)
    elif how == "one" and v:
        new = v[:1]
    else:
        new = []
    assume(new != v)
    put(data, path, new)
    tp = type_at(data, path)
    n = fixed_length(tp) if tp is not None else None
    must = n is not None and len(new) != n or dotted(path) in PER_JOINT.get(kind_of(data), ())
    return Case(name, f"{dotted(path)}: {len(v)} -> {len(new)} entries", dotted(path), must, data)


#: lists whose length is the arm's joint count (or fixed by another field): any other length is invalid
PER_JOINT = {
    "liu-arimoto": (
        "gains.K_s",
        "task.ik_guess_rad",
        "initial.joint_offset_rad",
        "task.f_d_N",
        "gains.K_f",
    ),
    "cooperation": (
        "gains.K_s",
        "arms.q_ref_rad[0]",
        "arms.q_ref_rad[1]",
        "arms.q_ref_rad[2]",
        "force.f_d",
        "arms.q_ref_rad",
    ),
    "arm-grasp": ("arms.q_seed_rad[0]", "arms.q_seed_rad[1]"),
    "rigid-grasp": ("force.f_d_N", "clocks.offset_s"),
}


@st.composite
def bad_geometry(draw) -> Case:
    """Trajectories the arms cannot follow (radius or centre out of reach) and degenerate set-ups
    (coincident grasp points, coincident bases, a zero or non-orthonormal plane normal)."""
    name = draw(names)
    data = base(name)
    kind = kind_of(data)
    far = draw(st.floats(3.0, 1e6), label="far")
    if kind == "liu-arimoto":
        how = draw(st.sampled_from(["radius", "centre", "normal", "tilt-axis"]), label="how")
        if how == "radius":
            data["task"]["radius_m"] = far
            return Case(name, f"task.radius_m = {far} (out of reach)", "task", True, data)
        if how == "centre":
            c = draw(
                st.sampled_from([[far, 0.0, 0.2], [0.0, 0.0, far], [-far, far, 0.0]]),
                label="centre",
            )
            data["surface"]["center_m"] = c
            return Case(name, f"surface.center_m = {c} (out of reach)", "task", True, data)
        if how == "normal":
            data["surface"]["n0"] = [0.0, 0.0, 0.0]
            return Case(name, "surface.n0 = 0", "surface", True, data)
        data["surface"]["b0"] = list(data["surface"].get("n0", [0.0, 0.0, 1.0]))
        return Case(name, "surface.b0 = n0 (no tilt axis)", "surface", True, data)
    if kind == "rigid-grasp":
        rb = data["robots"]
        how = draw(st.sampled_from(["all", "two"]), label="how")
        key = "grasp_angles_rad" if "grasp_angles_rad" in rb else "grasp_points_m"
        pts = rb[key]
        j = draw(st.integers(1, len(pts) - 1), label="robot")
        if how == "all":
            rb[key] = [copy.deepcopy(pts[0]) for _ in pts]
        else:
            pts[j] = (
                copy.deepcopy(pts[0])
                if key == "grasp_points_m"
                else pts[0] + 2 * math.pi * draw(st.sampled_from([0, 1, -1]))
            )
        return Case(
            name, f"robots.{key}: coincident grasp points ({how})", f"robots.{key}", True, data
        )
    if kind == "cooperation":
        how = draw(st.sampled_from(["radius", "bases"]), label="how")
        if how == "radius":
            data["path"]["radius_m"] = far
            return Case(name, f"path.radius_m = {far} (out of reach)", "path", True, data)
        b = data["arms"]["bases"]
        b[1] = copy.deepcopy(b[0])
        return Case(name, "arms.bases: arms 1 and 2 on the same base", "arms.bases", True, data)
    how = draw(st.sampled_from(["centre", "half_length", "coincident", "bases"]), label="how")
    if how == "centre":
        data["box"]["centre_m"] = [far, 0.0, 0.1]
        return Case(name, f"box.centre_m = [{far}, 0, 0.1] (out of reach)", "box", True, data)
    if how == "half_length":
        data["box"]["half_length_m"] = far
        return Case(name, f"box.half_length_m = {far} (out of reach)", "box", True, data)
    if how == "coincident":
        data["box"]["half_length_m"] = draw(
            st.sampled_from([1e-300, 1e-12, 1e-9]), label="half length"
        )
        data["box"]["misalignment_m"] = [0.0, 0.0, 0.0]
        return Case(name, "box: the two grasp points coincide", "box", True, data)
    data["arms"]["bases"][1] = copy.deepcopy(data["arms"]["bases"][0])
    return Case(name, "arms.bases: both arms on the same base", "arms.bases", True, data)


SYNTAX_ERRORS = [
    "x = ",
    "a = " + "9" * 5000,
    "= 1",
    "[unclosed",
    "[[claims]",
    'a = "unterminated',
    "a = [1, 2",
    "a = {b = 1",
    "a = 1 2",
    "a.b = ",
    "key = tru",
    "k = 0x",
    '"\\q" = 1',
    'a = """',
    "a = '''",
    "a = 1979-05-27T07:32:00Z junk",
    "[a]]",
    "a = [1,,2]",
    "a = {b = 1,}",
    "a = +nan.0",
    "a = 01",
    "a = 1__0",
    "a = .5",
    "a = 1e",
    "a = 'x' 'y'",
    "]",
    "a = \x01",
]


@st.composite
def bad_text(draw) -> Case:
    """Raw text: TOML syntax errors, duplicated keys and tables, empty or comment-only files,
    random bytes, invalid UTF-8, deeply nested arrays/tables, odd quoted keys."""
    name = draw(names)
    text = write_toml(base(name))
    lines = text.splitlines()
    how = draw(
        st.sampled_from(
            [
                "syntax",
                "duplicate-key",
                "duplicate-table",
                "empty",
                "garbage",
                "utf8",
                "corrupt",
                "deep",
                "quoted-key",
            ]
        ),
        label="how",
    )
    if how == "syntax":
        err = _pick(draw, SYNTAX_ERRORS, "error")
        i = draw(st.integers(0, len(lines)), label="line")
        return Case(
            name,
            f"syntax error {err!r} at line {i + 1}",
            None,
            True,
            raw="\n".join(lines[:i] + [err] + lines[i:]).encode(),
        )
    if how == "duplicate-key":
        i = _pick(
            draw, [i for i, ln in enumerate(lines) if re.match(r"^[A-Za-z_]+ = ", ln)], "line"
        )
        return Case(
            name,
            f"key of line {i + 1} given twice",
            None,
            True,
            raw="\n".join(lines[: i + 1] + lines[i:]).encode(),
        )
    if how == "duplicate-table":
        hdr = _pick(draw, [ln for ln in lines if re.match(r"^\[[^\[]", ln)], "table")
        return Case(
            name, f"table {hdr} given twice", None, True, raw=(text + "\n" + hdr + "\n").encode()
        )
    if how == "empty":
        raw = draw(
            st.sampled_from(
                [b"", b"\n", b"   \n\t\n", b"# only a comment\n", b"\xef\xbb\xbf", b"\r\n\r\n"]
            ),
            label="empty",
        )
        return Case(name, f"empty file {raw!r}", None, True, raw=raw)
    if how == "garbage":
        raw = draw(st.binary(min_size=1, max_size=2000), label="bytes")
        return Case(name, "random bytes", None, False, raw=raw)
    if how == "utf8":
        bad = draw(
            st.sampled_from(
                [
                    b"\xff",
                    b"\xc3\x28",
                    b"\xe2\x82",
                    b"\xed\xa0\x80",
                    b"\xf8\x88\x80\x80\x80",
                    b"\x80",
                ]
            ),
            label="bytes",
        )
        enc = text.encode()
        i = draw(st.integers(0, len(enc)), label="at")
        while i < len(enc) and (enc[i] & 0xC0) == 0x80:  # not inside a character
            i += 1
        return Case(
            name, f"invalid UTF-8 {bad!r} at byte {i}", None, True, raw=enc[:i] + bad + enc[i:]
        )
    if how == "corrupt":
        enc = bytearray(text.encode())
        for _ in range(draw(st.integers(1, 8), label="bytes changed")):
            i = draw(st.integers(0, len(enc) - 1))
            op = draw(st.sampled_from(["flip", "drop", "insert"]))
            if op == "flip":
                enc[i] = draw(st.integers(0, 255))
            elif op == "drop":
                del enc[i]
            else:
                enc.insert(i, draw(st.integers(0, 255)))
        assume(bytes(enc) != text.encode())
        return Case(name, "random bytes changed", None, False, raw=bytes(enc))
    if how == "deep":
        d = draw(st.integers(20, 200) | st.integers(200, 100_000), label="depth")
        form = draw(
            st.sampled_from(["array", "inline", "header", "dotted-key", "in-field"]), label="form"
        )
        if form == "array":
            nest = "zz_deep = " + "[" * d + "1" + "]" * d
        elif form == "inline":
            nest = "zz_deep = " + "{a = " * d + "1" + "}" * d
        elif form == "header":
            return Case(
                name,
                f"a table header {d} levels deep",
                None,
                True,
                raw=(text + "\n[" + ".".join(["zz"] * d) + "]\nx = 1\n").encode(),
            )
        elif form == "dotted-key":
            nest = ".".join(["zz"] * d) + " = 1"
        else:
            i = _pick(
                draw,
                [
                    i
                    for i, ln in enumerate(lines)
                    if re.match(r"^[A-Za-z_]+ = \[[-0-9.e, ]+\]$", ln)
                ],
                "line",
            )
            key = lines[i].split(" = ")[0]
            lines[i] = f"{key} = " + "[" * d + "1.0" + "]" * d
            return Case(
                name, f"{key} nested {d} levels deep", None, True, raw="\n".join(lines).encode()
            )
        return Case(
            name,
            f"a value nested {d} levels deep ({form})",
            None,
            True,
            raw=(nest + "\n" + text).encode(),
        )
    key = draw(
        st.sampled_from(["a b", "a\nb", "", "ключ", "a.b", "\u0000x", 'k"q', "\\"]), label="key"
    )
    tables = [i for i, ln in enumerate(lines) if re.match(r"^\[[^\[]", ln)]
    i = _pick(draw, [-1] + tables, "table")
    q = json.dumps(key)
    return Case(
        name,
        f"quoted unknown key {key!r}",
        None,
        True,
        raw="\n".join(lines[: i + 1] + [f"{q} = 1"] + lines[i + 1 :]).encode(),
    )


@st.composite
def bad_overrides(draw) -> Case:
    """--set options: an unknown key, a value that is not TOML, a value of the wrong type, no
    "=", an empty key, a sub-key of a number, a table replaced by a number, NaN."""
    name = draw(names)
    data = base(name)
    leaves = [
        p
        for p, v in walk(data)
        if p and not isinstance(v, (dict, list)) and all(isinstance(k, str) for k in p)
    ]
    numeric = [p for p in leaves if is_number(get(data, p))]
    tables = [
        p for p, v in walk(data) if p and isinstance(v, dict) and all(isinstance(k, str) for k in p)
    ]
    how = draw(
        st.sampled_from(
            [
                "unknown",
                "unknown-root",
                "not-toml",
                "wrong-type",
                "no-equals",
                "empty-key",
                "sub-key",
                "table",
                "nan",
                "deep",
                "after-good",
            ]
        ),
        label="how",
    )
    ok = []  # a valid --set before the bad one
    if how == "after-good":
        p = _pick(draw, numeric, "leaf")
        ok = [f"{'.'.join(p)}={get(data, p)!r}"]
        how = draw(st.sampled_from(["unknown", "wrong-type", "not-toml"]))
    if how == "unknown":
        t = _pick(draw, tables, "table")
        known = table_fields(data, t) or {}
        key = draw(KEY.filter(lambda k: k not in known and k not in get(data, t)), label="key")
        return Case(
            name,
            "--set an unknown key",
            ".".join(t + (key,)),
            True,
            data,
            sets=ok + [f"{'.'.join(t + (key,))}=1"],
        )
    if how == "unknown-root":
        key = draw(
            KEY.filter(lambda k: k not in MODELS[kind_of(data)].model_fields and k not in data),
            label="key",
        )
        return Case(name, "--set an unknown table", key, True, data, sets=ok + [f"{key}.x=1"])
    if how == "not-toml":
        p = _pick(draw, numeric, "leaf")
        v = draw(
            st.sampled_from(
                [
                    "[1,",
                    "1.0.0",
                    "{",
                    '"unterminated',
                    "",
                    "1 2",
                    "0x",
                    "1e",
                    "=1",
                    "[1, 'a'",
                    "nan nan",
                    "tru",
                ]
            ),
            label="value",
        )
        return Case(
            name,
            f"--set a value that is not TOML: {v!r}",
            ".".join(p),
            True,
            data,
            sets=ok + [f"{'.'.join(p)}={v}"],
        )
    if how == "wrong-type":
        p = _pick(draw, [q for q in leaves if not isinstance(get(data, q), str)], "leaf")
        v = draw(
            st.sampled_from(['"abc"', "true", '[1, "a"]', "{a = 1}", '"1.0"', "[]"]), label="value"
        )
        if isinstance(get(data, p), bool):
            v = draw(st.sampled_from(['"abc"', "1", "1.5", "[true]", "{a = 1}"]), label="value")
        return Case(
            name,
            f"--set a value of the wrong type: {v}",
            ".".join(p),
            True,
            data,
            sets=ok + [f"{'.'.join(p)}={v}"],
        )
    if how == "no-equals":
        p = _pick(draw, leaves, "leaf")
        return Case(name, "--set without =", None, True, data, sets=[".".join(p)])
    if how == "empty-key":
        s = draw(
            st.sampled_from(
                ["=1", " =1", ".=1", "gains.=1", ".gains.gamma=1", "scenario..name=x", "=", "..=2"]
            ),
            label="set",
        )
        return Case(name, f"--set with an empty key: {s!r}", None, True, data, sets=[s])
    if how == "sub-key":
        p = _pick(draw, numeric, "leaf")
        return Case(
            name,
            "--set a sub-key of a number",
            ".".join(p),
            True,
            data,
            sets=[f"{'.'.join(p)}.x=1"],
        )
    if how == "table":
        t = _pick(draw, [t for t in tables if len(t) == 1], "table")
        return Case(name, "--set a table to a number", t[0], True, data, sets=[f"{t[0]}=1"])
    if how == "deep":
        p = _pick(draw, numeric, "leaf")
        d = draw(st.integers(50, 50_000), label="depth")
        return Case(
            name,
            f"--set a value nested {d} deep",
            ".".join(p),
            True,
            data,
            sets=[f"{'.'.join(p)}=" + "[" * d + "1" + "]" * d],
        )
    p = _pick(draw, numeric, "leaf")
    v = draw(st.sampled_from(["nan", "inf", "-inf", "+nan"]), label="value")
    return Case(name, f"--set {v}", ".".join(p), True, data, sets=[f"{'.'.join(p)}={v}"])


# ----------------------------------------------------------------------------- the properties
@fuzz_settings("types")
@given(case=wrong_types())
def test_wrong_types_are_refused(case, capfd):
    check_rejected(case, capfd, "types")


@fuzz_settings("unknown_keys")
@given(case=unknown_keys())
def test_unknown_keys_are_refused(case, capfd):
    check_rejected(case, capfd, "unknown_keys")


@fuzz_settings("missing")
@given(case=missing_keys())
def test_missing_keys_are_refused(case, capfd):
    check_rejected(case, capfd, "missing")


@fuzz_settings("numbers")
@given(case=bad_numbers())
def test_bad_numbers_are_refused(case, capfd):
    check_rejected(case, capfd, "numbers")


@fuzz_settings("dimensions")
@given(case=bad_dimensions())
def test_wrong_lengths_are_refused(case, capfd):
    check_rejected(case, capfd, "dimensions")


@fuzz_settings("geometry")
@given(case=bad_geometry())
def test_unreachable_or_degenerate_geometry_is_refused(case, capfd):
    check_rejected(case, capfd, "geometry")


@fuzz_settings("text")
@given(case=bad_text())
def test_broken_files_are_refused(case, capfd):
    check_rejected(case, capfd, "text")


@fuzz_settings("overrides")
@given(case=bad_overrides())
def test_bad_overrides_are_refused(case, capfd):
    check_rejected(case, capfd, "overrides")


# ----------------------------------------------------------------------------- regressions (found by the properties)
def _edited(tmp_path: Path, name: str, edit, filename: str = "edited.toml") -> Path:
    data = base(name)
    edit(data)
    p = tmp_path / filename
    p.write_text(write_toml(data))
    return p


@pytest.mark.parametrize(
    "name, table, key",
    [
        ("cooperation-planar-explicit", "force", "f_d"),
        ("cooperation-puma-implicit", "control", "period_s"),
        ("dual-puma-box-move", "control", "period_s"),
        ("dual-puma-squeeze-id", "control", "period_s"),
    ],
)
def test_an_empty_table_names_its_missing_key(tmp_path, capfd, name, table, key):
    """[force] or [control] present but empty (it used to be a raw KeyError from the validator)."""
    case = Case(name, f"[{table}] empty", f"{table}.{key}", True, base(name))
    case.data[table] = {}
    line = check_rejected(case, capfd, "regressions")
    assert f"{table}.{key}: required field is missing" in line


@pytest.mark.skipif(
    importlib.util.find_spec("franky_sim") is None, reason="the FR3 comes with the franka extra"
)
def test_a_redundant_arms_seed_out_of_all_reach_is_one_line(tmp_path, capfd):
    """A 7-joint arm's IK seed of 1e300 rad: pink's QP finds no step within the joint limits
    (it used to be a raw pink.exceptions.NoSolutionFound from the build)."""
    case = Case("franka-dual-box", "q_seed_rad huge", "box.centre_m", True, base("franka-dual-box"))
    case.data["arms"]["q_seed_rad"][0][3] = 1e300
    line = check_rejected(case, capfd, "regressions")
    assert "found no step towards the task's start" in line


def test_a_built_in_task_on_a_user_surface_is_refused(tmp_path, capfd):
    """The built-in tasks are drawn in a built-in surface's task coordinates: on a surface of the
    user's own (complete and valid itself) the circle is refused, naming what works where."""
    case = Case(
        "liu-arimoto-explicit",
        "user surface with the circle task",
        "task.type",
        True,
        base("liu-arimoto-explicit"),
    )
    case.data["surface"] = {"type": "user", "code": "my_surface:RisingTable"}
    line = check_rejected(case, capfd, "regressions")
    assert (
        "task.type: task.type = 'circle' needs the task coordinates of a built-in surface" in line
    )
    assert "give task.type = 'user'" in line


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda d: d["robots"].update(grasp_angles_rad=[0.3, 0.3 + 2 * math.pi, 1.0]), "robots"),
        (lambda d: d["load"].update(radius_m=1e308), "load.radius_m"),
        (
            lambda d: d["sim"].update(engine="mujoco", mujoco_timestep_s=1e-310),
            "sim.mujoco_timestep_s",
        ),
        (
            lambda d: d["sim"].update(engine="mujoco", contact_dampratio=5e-324),
            "sim.contact_dampratio",
        ),
        (lambda d: d["sim"].update(dt_s=1e-3 / 2**40), "sim.dt_s"),
        (
            lambda d: (
                d["sensor"].update(delay_s=1e308)
                if "sensor" in d
                else d.update(sensor={"delay_s": 1e308})
            ),
            "sensor.delay_s",
        ),
    ],
)
def test_grasp_values_that_would_hang_or_crash_are_refused(capfd, edit, field):
    case = Case("rigid-grasp-trapezoid", field, field, True, base("rigid-grasp-trapezoid"))
    edit(case.data)
    assert f": {field}: " in check_rejected(case, capfd, "regressions")


def test_a_tag_that_selects_a_table_kind_says_the_kinds(capfd):
    case = Case(
        "rigid-grasp-trapezoid",
        "task.type removed",
        "task.type",
        True,
        base("rigid-grasp-trapezoid"),
    )
    del case.data["task"]["type"]
    line = check_rejected(case, capfd, "regressions")
    assert "task.type: required field is missing" in line and "'trapezoid'" in line


def test_a_missing_kind_is_named(capfd):
    case = Case(
        "cooperation-planar-explicit",
        "scenario.kind removed",
        "scenario.kind",
        True,
        base("cooperation-planar-explicit"),
    )
    del case.data["scenario"]["kind"]
    assert "scenario.kind: required field is missing" in check_rejected(case, capfd, "regressions")


# ----------------------------------------------------------------------------- no code from data
#: names that would run code or unpickle objects if given user data
_CODE_NAMES = {
    "eval",
    "exec",
    "pickle",
    "cPickle",
    "dill",
    "marshal",
    "shelve",
    "__import__",
    "compile",
    "import_module",
    "execfile",
}


def _loader_sources() -> list[Path]:
    src = ROOT / "src" / "coforce"
    results = ("atomic.py", "liveness.py", "run_folder.py", "toml_writer.py")
    return (
        sorted((src / "scenarios").glob("*.py"))
        # each kind's schema, build and run (the runners moved there), and the pipeline
        + sorted((src / "kinds").rglob("*.py"))
        + [src / "results" / name for name in results]
        + [src / "sweep.py"]
    )


#: the one place a scenario file may name code: a user surface or task, "package.module:Name",
#: imported (never evaluated from text) by coforce.scenarios.user_code.load_object
_USER_CODE = ("src/coforce/scenarios/user_code.py", "module = importlib.import_module(module_name)")


def test_no_code_is_executed_from_scenario_data():
    """Scenario files are data: the loaders and builders never eval/exec, unpickle, yaml.load or
    __import__ anything (code tokens only; comments and docstrings may mention them), except the
    one documented import of a user surface's or task's module (``surface.code``,
    ``task.code``), which imports by name and never evaluates text."""
    import io
    import tokenize

    found = []
    for path in _loader_sources():
        toks = list(tokenize.generate_tokens(io.StringIO(path.read_text()).readline))
        for i, tok in enumerate(toks):
            if tok.type != tokenize.NAME:
                continue
            nxt = toks[i + 1].string if i + 1 < len(toks) else ""
            after = toks[i + 2].string if i + 2 < len(toks) else ""
            prev = toks[i - 1].string if i else ""
            builtin_only = tok.string in (
                "eval",
                "exec",
                "compile",
                "execfile",
            )  # re.compile is no builtin compile()
            if (tok.string in _CODE_NAMES and not (builtin_only and prev == ".")) or (
                tok.string == "yaml"
                and nxt == "."
                and after in ("load", "unsafe_load", "full_load")
            ):
                where = (str(path.relative_to(ROOT)), tok.line.strip())
                if where != _USER_CODE:
                    found.append(f"{where[0]}:{tok.start[0]}: {where[1]}")
    assert not found, "code execution in a loader:\n" + "\n".join(found)
    callers = [
        p for p in _loader_sources() if "load_object(" in p.read_text() and p.name != "user_code.py"
    ]
    fields = set(re.findall(r'field="([a-z_.]+\.code)"', "".join(p.read_text() for p in callers)))
    assert fields == {"surface.code", "task.code"}, fields  # named code only from these fields
    text = "\n".join(p.read_text() for p in _loader_sources())
    assert "tomllib" in text and not re.search(
        r"\b(eval|exec|__import__)\(|pickle|yaml\.load\(",
        re.sub(r"#.*", "", text).replace("No code is executed from files", ""),
    )


PAYLOADS = [
    "__import__('os').system('touch PWNED')",
    "$(touch PWNED)",
    "`touch PWNED`",
    "; touch PWNED #",
    "{{ __import__('os').system('touch PWNED') }}",
    "!!python/object/apply:os.system ['touch PWNED']",
]


def _no_pwned(*folders: Path) -> None:
    for f in folders:
        assert not list(Path(f).rglob("PWNED")), f"a payload ran: {f}"


@pytest.mark.parametrize(
    "name",
    [
        "liu-arimoto-explicit",
        "rigid-grasp-trapezoid",
        "cooperation-planar-explicit",
        "dual-puma-box-move",
    ],
)
def test_code_in_string_fields_does_nothing(tmp_path, capfd, monkeypatch, name):
    """A payload in every string field of a file of each kind (and as a --set value) is a string:
    it is validated as data (refused where the field has allowed values) and never run."""
    monkeypatch.chdir(tmp_path)
    data = base(name)
    strings = [p for p, v in walk(data) if isinstance(v, str)]
    assert strings
    for i, path in enumerate(strings):
        case = Case(
            name,
            f"{dotted(path)} = payload",
            dotted(path),
            False,
            copy.deepcopy(data),
            filename=f"payload-{i}.toml",
        )
        put(case.data, path, PAYLOADS[i % len(PAYLOADS)])
        p = tmp_path / case.filename
        p.write_bytes(case.text())
        if (
            would_run(p, []) is not True
        ):  # a field with allowed values (a name, a kind, a metric ...): one clean line
            check_rejected(case, capfd, "payloads")
        _no_pwned(tmp_path, ROOT)
    for s in PAYLOADS:
        case = Case(
            name,
            "payload via --set",
            "scenario.name",
            True,
            copy.deepcopy(data),
            sets=[f"scenario.name={s}"],
        )
        check_rejected(case, capfd, "payloads")
        case = Case(
            name,
            "payload as an unknown key",
            None,
            True,
            copy.deepcopy(data),
            sets=[f"{json.dumps(s)}=1"],
        )
        check_rejected(case, capfd, "payloads")
    _no_pwned(tmp_path, ROOT)


def test_a_run_with_code_in_its_strings_runs_them_as_text(tmp_path, monkeypatch):
    """A short valid run whose free-text fields hold payloads: it runs, and the payloads are kept
    verbatim in the run folder's scenario.toml, never executed."""
    monkeypatch.chdir(tmp_path)
    data = base("rigid-grasp-trapezoid")
    data["scenario"].update(description=PAYLOADS[0], citation=PAYLOADS[1], notes=PAYLOADS[2:])
    data["claims"][0].update(text=PAYLOADS[4], source=PAYLOADS[5])
    p = tmp_path / "payload.toml"
    p.write_text(write_toml(data))
    rc = main(
        [
            "run",
            str(p),
            "--out",
            str(tmp_path / "out"),
            "--set",
            f"scenario.description={PAYLOADS[0]}",
        ]
    )
    assert rc == 0
    as_run = tomllib.loads(
        (tmp_path / "out" / "rigid-grasp-trapezoid" / "scenario.toml").read_text()
    )
    assert (
        as_run["scenario"]["description"] == PAYLOADS[0]
        and as_run["scenario"]["notes"] == PAYLOADS[2:]
    )
    _no_pwned(tmp_path, ROOT)
