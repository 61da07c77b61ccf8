"""Run one scenario of any registered kind into its run folder, the one pipeline of every kind:
load → the kind's build (before any folder exists) → folder → the kind's execute (the one loop)
→ trajectory → metrics → figures → meta.json (docs/architecture.md)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, NamedTuple

from coforce import interrupts
from coforce.errors import ScenarioError
from coforce.kinds import kind_of, load_scenario
from coforce.kinds.base import ExperimentKind, RunResult
from coforce.kinds.crosscheck import CrossCheck
from coforce.results.atomic import check_writable
from coforce.results.run_folder import RunFolder, read_meta
from coforce.scenarios.library import resolve_scenario, scenario_source

__all__ = [
    "RunResult",
    "Prepared",
    "run_scenario",
    "run_prepared",
    "load_run",
    "prepare",
    "load_and_build",
    "local_controllers",
]


class Prepared(NamedTuple):
    """A scenario read and built, nothing written yet."""

    kind: ExperimentKind
    setup: Any  # what kind.build made
    raw: dict  # the file as run (overrides applied)
    path: Path
    source: str  # the name errors give it
    scenario: Any  # the parsed file (kind.schema)


def prepare(name_or_file: str, overrides: list[str] | None = None) -> Prepared:
    """A library name or a TOML file of any registered kind, read and built. Bad input raises
    ScenarioError; nothing is written."""
    path = resolve_scenario(name_or_file)
    sc, raw = load_scenario(path, overrides)
    source = scenario_source(path, overrides=bool(overrides))
    kind = kind_of(sc)
    return Prepared(kind, kind.build(sc, path=path, source=source), raw, path, source, sc)


def load_and_build(name_or_file: str, overrides: list[str] | None = None):
    """(the built experiment, raw dict as run): :func:`prepare` without the rest."""
    p = prepare(name_or_file, overrides)
    return p.setup, p.raw


def local_controllers(kind, setup, *, source: str) -> list:
    """The per-robot laws the distributed runtime runs, one process each, in robot order;
    ScenarioError (one line, why) for what cannot be distributed."""
    if kind.controllers is None:
        raise ScenarioError(
            f"kind {kind.name!r} cannot run one process per robot",
            source=source,
            field="scenario.kind",
        )
    return kind.controllers(setup, source=source)


def run_scenario(
    name_or_file: str,
    *,
    out_dir: Path = Path("coforce-out"),
    duration_s: float | None = None,
    overrides: list[str] | None = None,
    figures: bool = True,
    remote=None,
    before=None,
) -> RunResult:
    """Run a library scenario or TOML file of any registered kind; write ``out_dir/<name>/``.
    Bad input raises :class:`ScenarioError` before anything is written. ``remote``
    (coforce.runtime.nodes.Remote): run the controllers in other processes, through proxies,
    with the same loop. An output folder that cannot be written is refused (StoreError) before
    anything is built or run. ``before(prepared)``: called once the experiment is built, before
    it runs."""
    interrupts.check()  # a stop (Ctrl-C, SIGTERM) was asked for: start nothing new
    check_writable(out_dir)
    overrides = list(overrides or [])
    if duration_s is not None:
        overrides.append(f"scenario.duration_s={float(duration_s)!r}")
    t_build = time.perf_counter()
    p = prepare(name_or_file, overrides)
    build_s = time.perf_counter() - t_build
    if before is not None:  # e.g. the CLI's warnings, before anything runs
        before(p)
    if remote is not None:  # refuses what cannot be distributed, in one line
        local_controllers(p.kind, p.setup, source=str(p.path))
    return run_prepared(p, out_dir=Path(out_dir), figures=figures, build_s=build_s, remote=remote)


def _stopped_meanwhile(out) -> None:
    """A run whose loop finished but that a Ctrl-C or SIGTERM reached during its final writes
    (taken after them: coforce.interrupts.deferred) ends "interrupted", with its samples."""
    if interrupts.requested() and out.status == "complete":
        out.status, out.diagnosis = "interrupted", interrupts.describe()


def run_prepared(
    p: Prepared, *, out_dir: Path, figures: bool = True, build_s: float = 0.0, remote=None
) -> RunResult:
    """Write ``out_dir/<name>/`` for a prepared scenario: the folder, then the kind's execute,
    the trajectory (also when the run stopped early), the kind's metrics, its figures and the
    final meta.json. Ctrl-C, SIGTERM and errors leave the folder's meta.json truthful
    (coforce.results.run_folder.RunFolder.guard)."""
    sc, setup = p.scenario, p.setup
    steps = CrossCheck if isinstance(setup, CrossCheck) else p.kind  # both plants, side by side
    folder = RunFolder.create(out_dir, sc.name, scenario_raw=p.raw, seed=sc.scenario.seed)
    with folder.guard():
        out = steps.execute(setup, remote=remote)
        tr = out.trajectory
        tr.attrs.setdefault("scenario", sc.name)
        # the samples and their metrics are written whole: a Ctrl-C or SIGTERM meanwhile is
        # taken after them (the run ends "interrupted" with its samples), never inside a write
        with interrupts.deferred():
            folder.write_trajectory(tr)
            for name, obj in out.files.items():
                if isinstance(obj, bytes):  # a file as it is (e.g. a simulator's own record)
                    folder.write_bytes(name, obj)
                else:
                    folder.write_json(name, obj)
            enough = len(tr) >= out.min_samples
            metrics = steps.metrics(setup, out) if enough else {}
            _stopped_meanwhile(out)
            metrics["status"] = out.status
            folder.write_json("metrics.json", metrics)
        # an interrupted run stops now: its figures (seconds for a long run) are left out
        _stopped_meanwhile(out)
        if figures and enough and steps.figures is not None and out.status != "interrupted":
            with folder.figures() as figdir:
                steps.figures(setup, out, figdir)
        extra = {"build_time_s": build_s}
        if out.simulated:
            extra["simulated_s"] = float(tr.t[-1]) if len(tr) else 0.0
        with interrupts.deferred():
            folder.finish(
                status=out.status,
                diagnosis=out.diagnosis,
                wall_time_s=out.wall_time_s,
                extra={**extra, **out.meta},
            )
    return RunResult(
        sc.name, folder.path, folder.meta["status"], folder.meta["diagnosis"], metrics, sc
    )


def load_run(folder: Path, scenario=None) -> RunResult:
    """A run read back from its folder (meta.json and metrics.json; nothing is simulated), e.g.
    a finished run that ``coforce reproduce`` skips. ``scenario``: the parsed scenario, for its
    claims (default: the folder's scenario.toml)."""
    folder = Path(folder)
    meta = read_meta(folder)
    metrics_path = folder / "metrics.json"
    metrics = json.loads(metrics_path.read_text()) if metrics_path.exists() else {}
    if scenario is None:
        scenario = load_scenario(folder / "scenario.toml")[0]
    return RunResult(
        meta.get("scenario", folder.name),
        folder,
        meta["status"],
        meta.get("diagnosis"),
        metrics,
        scenario,
    )
