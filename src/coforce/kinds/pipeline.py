"""Run one scenario of any registered kind into its run folder: load → the kind's build →
the kind's run (the one loop, then store → metrics → figures)."""

from __future__ import annotations

import json
import time
from pathlib import Path

from coforce import interrupts
from coforce.errors import ScenarioError
from coforce.kinds import kind_of, load_scenario
from coforce.kinds.base import RunResult
from coforce.results.atomic import check_writable
from coforce.results.run_folder import read_meta
from coforce.scenarios.build import resolve_scenario

__all__ = [
    "RunResult",
    "run_scenario",
    "load_run",
    "prepare",
    "load_and_build",
    "local_controllers",
]


def prepare(name_or_file: str, overrides: list[str] | None = None):
    """(kind, the built experiment, raw dict as run, path, source) for a library name or a
    TOML file of any registered kind. Bad input raises ScenarioError; nothing is written."""
    path = resolve_scenario(name_or_file)
    sc, raw = load_scenario(path, overrides)
    source = str(path) if not overrides else f"{path} (with --set)"
    kind = kind_of(sc)
    return kind, kind.build(sc, path=path, source=source), raw, path, source


def load_and_build(name_or_file: str, overrides: list[str] | None = None):
    """(the built experiment, raw dict as run): :func:`prepare` without the rest."""
    _, setup, raw, _, _ = prepare(name_or_file, overrides)
    return setup, raw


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
) -> RunResult:
    """Run a library scenario or TOML file of any registered kind; write ``out_dir/<name>/``.
    Bad input raises :class:`ScenarioError` before anything is written. ``remote``
    (coforce.runtime.nodes.Remote): run the controllers in other processes, through proxies,
    with the same loop. An output folder that cannot be written is refused (StoreError) before
    anything is built or run."""
    interrupts.check()  # a stop (Ctrl-C, SIGTERM) was asked for: start nothing new
    check_writable(out_dir)
    overrides = list(overrides or [])
    if duration_s is not None:
        overrides.append(f"scenario.duration_s={float(duration_s)!r}")
    t_build = time.perf_counter()
    kind, setup, raw, path, source = prepare(name_or_file, overrides)
    build_s = time.perf_counter() - t_build
    if remote is not None:
        local_controllers(
            kind, setup, source=str(path)
        )  # refuses what cannot be distributed, in one line
    return kind.run(
        setup,
        raw,
        out_dir=Path(out_dir),
        figures=figures,
        path=path,
        source=source,
        build_s=build_s,
        remote=remote,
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
