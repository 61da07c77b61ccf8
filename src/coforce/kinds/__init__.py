"""Experiment kinds: one package each (schema, build, execute, metrics, figures), registered in
:mod:`coforce.kinds.base`. Importing this package registers the shipped kinds; a kind of your
own is one more :func:`register` call (docs/architecture.md, "How to add a kind")."""

# ruff: noqa: I001  (the order of the imports is the order of registration)
from __future__ import annotations

from pathlib import Path

import coforce.kinds.liu_arimoto  # noqa: F401  (the default kind: registered first)
import coforce.kinds.rigid_grasp  # noqa: F401
import coforce.kinds.cooperation  # noqa: F401
import coforce.kinds.arm_grasp  # noqa: F401
from coforce.kinds.base import (
    ExperimentKind,
    Outcome,
    RunResult,
    get,
    kind_of,
    names,
    register,
    schemas,
)
from coforce.scenarios import files as _files

__all__ = [
    "ExperimentKind",
    "Outcome",
    "RunResult",
    "register",
    "get",
    "names",
    "schemas",
    "kind_of",
    "load_scenario",
    "parse_scenario",
]


def parse_scenario(data: dict, *, source: str):
    """Validate a scenario dict against its kind's schema (the registry's)."""
    return _files.parse_scenario(data, source=source, schemas=schemas())


def load_scenario(path: str | Path, overrides: list[str] | None = None):
    """Read, override and validate a scenario file of any registered kind: (scenario, raw)."""
    return _files.load_scenario(path, overrides, schemas=schemas())
