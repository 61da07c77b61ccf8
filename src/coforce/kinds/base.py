"""The experiment-kind contract and the registry (docs/architecture.md).

A kind is one package ``coforce.kinds.<kind>`` with its schema, build, execute, metrics and
figures, registered here once with :func:`register`. One pipeline
(:func:`coforce.kinds.pipeline.run_scenario`) writes the run folder of every kind. The CLI,
reproduce, the runtime, the doc generator and the fuzz test ask the registry (:func:`get`,
:func:`names`, :func:`schemas`) instead of listing kinds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coforce.errors import ScenarioError
from coforce.results.trajectory import Trajectory
from coforce.sim.guards import guard_meta
from coforce.sim.loop import SimulationResult

__all__ = [
    "RunResult",
    "Outcome",
    "ExperimentKind",
    "register",
    "get",
    "names",
    "schemas",
    "kind_of",
]


@dataclass
class RunResult:
    """What a run left: its folder, status, diagnosis, metrics and the scenario it ran."""

    name: str
    folder: Path
    status: str
    diagnosis: str | None
    metrics: dict
    scenario: object


@dataclass
class Outcome:
    """What a kind's ``execute`` produced, for the pipeline to write into the run folder.

    Attributes:
        trajectory: written as ``trajectory.h5`` (also when the run stopped early).
        status, diagnosis, wall_time_s: the run's, as ``meta.json`` keeps them.
        meta: more entries of ``meta.json`` (the guards' counts, notes…).
        files: more files of the folder, name → object (written as JSON) or bytes (as they are).
        min_samples: metrics and figures are made when the trajectory has this many samples.
        simulated: the trajectory's ``t`` is simulated time (``meta.json``'s ``simulated_s``).
        data: whatever the kind's metrics and figures need besides the trajectory.
    """

    trajectory: Trajectory
    status: str
    diagnosis: str | None
    wall_time_s: float
    meta: dict = field(default_factory=dict)
    files: dict = field(default_factory=dict)
    min_samples: int = 2
    simulated: bool = True
    data: Any = None

    @classmethod
    def of(cls, res: SimulationResult, **kw) -> Outcome:
        """The outcome of one run of the loop (its guards' counts in ``meta``)."""
        meta = {**guard_meta(res.guards), **kw.pop("meta", {})}
        return cls(res.trajectory, res.status, res.diagnosis, res.wall_time_s, meta=meta, **kw)


@dataclass(frozen=True)
class ExperimentKind:
    """One experiment kind.

    Attributes:
        name: the value of ``[scenario] kind`` in its files.
        schema: the pydantic model of its files.
        build: ``build(sc, *, path, source) -> setup``: everything that can be built before
            the run folder exists (bad input raises ScenarioError and writes nothing).
            ``path``: the scenario file (relative paths in it are relative to its folder);
            ``source``: the name errors give it. A scenario that asks for the MuJoCo
            cross-check builds a :class:`coforce.kinds.crosscheck.CrossCheck`, which the
            pipeline runs on both plants.
        execute: ``execute(setup, *, remote) -> Outcome``: the experiment, through the one
            loop (coforce.sim.loop); ``remote``: a coforce.runtime.nodes.Remote to run the
            controllers in other processes, or None.
        metrics: ``metrics(setup, outcome) -> dict`` (``metrics.json``; ``status`` is added).
        figures: ``figures(setup, outcome, figdir)`` writes the figures, or None.
        controllers: ``controllers(setup, *, source) -> list`` of the per-robot laws the
            distributed runtime runs, one process each; raises ScenarioError (one line, why)
            for what cannot be distributed. None: the kind cannot be distributed.
        scene: ``scene(setup, trajectory) -> coforce.results.scene.Scene``: the run in 3-D
            (``coforce view``, ``coforce export``), or None.
        description: one line for ``coforce list`` and the docs.
        metric_names: the metrics its runs write (claims may name them).
    """

    name: str
    schema: type
    build: Callable[..., Any]
    execute: Callable[..., Outcome]
    metrics: Callable[[Any, Outcome], dict]
    figures: Callable[[Any, Outcome, Path], None] | None = None
    controllers: Callable[..., list] | None = None
    scene: Callable[..., Any] | None = None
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
