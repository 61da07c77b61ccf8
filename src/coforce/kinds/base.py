"""The experiment-kind contract and the registry (docs/architecture.md).

A kind is one package ``coforce.kinds.<kind>`` with its schema, its build and its run (which
writes the run folder through :mod:`coforce.kinds.pipeline`), registered here once with
:func:`register`. The CLI, reproduce, the runtime, the doc generator and the fuzz test ask the
registry (:func:`get`, :func:`names`, :func:`schemas`) instead of listing kinds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from coforce.errors import ScenarioError

__all__ = ["RunResult", "ExperimentKind", "register", "get", "names", "schemas"]


@dataclass
class RunResult:
    """What a run left: its folder, status, diagnosis, metrics and the scenario it ran."""

    name: str
    folder: Path
    status: str
    diagnosis: str | None
    metrics: dict
    scenario: object


@dataclass(frozen=True)
class ExperimentKind:
    """One experiment kind.

    Attributes:
        name: the value of ``[scenario] kind`` in its files.
        schema: the pydantic model of its files.
        build: ``build(sc, *, path, source) -> setup``: what can be built before the run
            folder exists (bad input raises ScenarioError and writes nothing). ``path``: the
            scenario file (relative paths in it are relative to its folder); ``source``: the
            name errors give it.
        run: ``run(setup, raw, *, out_dir, figures, path, source, build_s, remote) ->
            RunResult``: run the experiment through the one loop (coforce.sim.loop) and write
            its run folder (coforce.results.run_folder.RunFolder); ``remote``: a
            coforce.runtime.nodes.Remote to run the controllers in other processes, or None.
        controllers: ``controllers(setup, *, source) -> list`` of the per-robot laws the
            distributed runtime runs, one process each; raises ScenarioError (one line, why)
            for what cannot be distributed. None: the kind cannot be distributed.
        description: one line for ``coforce list`` and the docs.
        metric_names: the metrics its runs write (claims may name them).
    """

    name: str
    schema: type
    build: Callable[..., Any]
    run: Callable[..., RunResult]
    controllers: Callable[..., list] | None = None
    description: str = ""
    metric_names: tuple[str, ...] = ()


_REGISTRY: dict[str, ExperimentKind] = {}


def register(kind: ExperimentKind) -> ExperimentKind:
    """Add a kind (a new name; registering the same kind again replaces it)."""
    if not kind.name or not isinstance(kind.name, str):
        raise ValueError("a kind needs a name")
    _REGISTRY[kind.name] = kind
    return kind


def get(name: str, *, source: str = "scenario") -> ExperimentKind:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ScenarioError(
            f"unknown kind {name!r:.60}; kinds are: {', '.join(_REGISTRY)}",
            source=source,
            field="scenario.kind",
        ) from None


def names() -> tuple[str, ...]:
    return tuple(_REGISTRY)


def schemas() -> dict[str, type]:
    """Kind name → its schema, in registration order (the default kind first)."""
    return {k.name: k.schema for k in _REGISTRY.values()}


def kind_of(sc: Any) -> ExperimentKind:
    """The registered kind whose schema ``sc`` is an instance of."""
    for k in _REGISTRY.values():
        if type(sc) is k.schema:
            return k
    for k in _REGISTRY.values():
        if isinstance(sc, k.schema):
            return k
    raise ValueError(f"no registered kind has the schema {type(sc).__name__}")
