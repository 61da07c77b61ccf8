"""``coforce reproduce``: run the paper scenarios and check each published claim."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from coforce.kinds.liu_arimoto.figures import plot_comparison
from coforce.kinds.pipeline import RunResult, load_run, run_scenario
from coforce.results.atomic import check_writable, staged_file
from coforce.results.claims import judge
from coforce.results.run_folder import read_meta, read_trajectory, scenario_hash
from coforce.scenarios.fields import PaperFigure, paper_order
from coforce.scenarios.library import library_names

__all__ = [
    "ClaimResult",
    "check_claims",
    "judge",
    "reproduce",
    "reusable",
    "paper_scenarios",
    "missing_extras",
]


def _papers() -> dict[str, PaperFigure]:
    """Shipped scenario → its ``[scenario.paper]`` table (what it reproduces), for every shipped
    scenario that has one, in the papers' order (``order``; claims with ``other`` need that run
    too: :func:`reproduce` runs it first)."""
    from coforce.kinds import load_scenario
    from coforce.scenarios.library import library_path

    papers = {}
    for n in library_names():
        paper = load_scenario(library_path(n))[0].scenario.paper
        if paper is not None:
            papers[n] = paper
    return dict(sorted(papers.items(), key=lambda kv: paper_order(*kv)))


def paper_scenarios() -> list[str]:
    """The paper scenarios, in the order ``coforce reproduce`` runs them by default: the shipped
    scenarios with a ``[scenario.paper]`` table (those whose ``extra`` is not installed are
    skipped, see :func:`missing_extras`)."""
    return list(_papers())


def missing_extras(names) -> dict[str, str]:
    """{scenario: why it is skipped} for the paper scenarios whose ``[scenario.paper] extra`` is
    not installed."""
    papers = _papers()
    out = {}
    for n in names:
        extra = papers[n].extra if n in papers else None
        if extra and not extra_installed(extra):
            what = _EXTRA_PACKAGES.get(extra, extra)
            out[n] = f"skipped: needs {what} (pip install '.[{extra}]')"
    return out


def unchecked_claims(names) -> list[tuple[str, int, list[str]]]:
    """(extra, claims not checked, scenarios) for each optional extra that is not installed,
    among the paper scenarios ``names``: what a reproduction skipped."""
    from coforce.kinds import load_scenario
    from coforce.scenarios.library import library_path

    papers = _papers()
    by_extra: dict[str, list[str]] = {}
    for n in missing_extras(names):
        by_extra.setdefault(papers[n].extra, []).append(n)
    out = []
    for extra, scenarios in by_extra.items():
        count = sum(len(load_scenario(library_path(n))[0].claims) for n in scenarios)
        out.append((extra, count, scenarios))
    return out


#: the package each optional extra of a scenario stands for
_EXTRA_PACKAGES = {
    "mujoco": "mujoco",
    "robots": "example-robot-data",
    "franka": "pylibfranka and franky-sim",
}


def extra_installed(extra: str) -> bool:
    """Whether the optional extra ``extra`` ("mujoco", "robots", "franka") is installed."""
    if extra == "franka":
        return all(_importable(m) for m in ("pylibfranka", "franky_sim"))
    if extra == "robots":
        import importlib.metadata

        try:
            importlib.metadata.distribution("example-robot-data")
        except importlib.metadata.PackageNotFoundError:
            return False
        return True
    return _importable(extra)


def _importable(module: str) -> bool:
    try:
        __import__(module)
    except ImportError:
        return False
    return True


@dataclass
class ClaimResult:
    scenario: str
    id: str
    text: str
    source: str
    metric: str
    op: str
    measured: float | None
    reference: float | None
    reference_label: str
    passed: bool


def check_claims(run: RunResult, others: dict[str, RunResult]) -> list[ClaimResult]:
    other_metrics = {k: r.metrics for k, r in others.items()}
    out = []
    for c in run.scenario.claims:
        ok, measured, ref = judge(c, run.metrics, run.status, other_metrics)
        label = c.other if c.other is not None else f"{c.value:g}"
        out.append(
            ClaimResult(run.name, c.id, c.text, c.source, c.metric, c.op, measured, ref, label, ok)
        )
    return out


def reusable(
    folder: Path, scenario_hash_: str, files: tuple[str, ...] = ("metrics.json", "trajectory.h5")
) -> tuple[bool, str | None]:
    """Whether the run folder holds a finished run of exactly this scenario, made by this coforce
    version, with ``files`` readable: (True, why it is skipped) or (False, why it is run again,
    None if there is no folder)."""
    import json

    import h5py

    from coforce import __version__

    if not (folder / "meta.json").exists():
        return False, None
    try:
        meta = read_meta(folder)
        if not isinstance(meta, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError):
        return False, "re-running: its meta.json cannot be read"
    status = meta.get("status")
    if status != "complete":
        return False, f"re-running: the run in {folder} is {status}"
    if meta.get("scenario_hash") != scenario_hash_:
        return (
            False,
            f"re-running: {folder} holds another version of the scenario (edited, or another --duration)",
        )
    if meta.get("coforce_version") != __version__:
        return (
            False,
            f"re-running: {folder} was made by coforce {meta.get('coforce_version')}, this is {__version__}",
        )
    for name in files:
        try:
            if name.endswith(".h5"):
                with h5py.File(folder / name, "r"):
                    pass
            elif not isinstance(json.loads((folder / name).read_text()), dict):
                raise ValueError("not a JSON object")
        except (OSError, ValueError):
            return False, f"re-running: {folder / name} is missing or unreadable"
    return (
        True,
        f"skipped: complete in {folder}, same scenario and coforce version; --fresh runs it again",
    )


def reproduce(
    names: list[str] | None = None,
    *,
    out_dir: Path = Path("coforce-out"),
    duration_s: float | None = None,
    progress=None,
    fresh: bool = False,
) -> tuple[dict[str, RunResult], list[ClaimResult]]:
    """Run the named paper scenarios (default: all) and check their claims. Resumes: a scenario
    whose run folder is complete, of the same scenario as run (its hash) and coforce version, is
    not run again but read back (``fresh=True`` runs everything). ``progress(text)`` is told each
    scenario as it starts, with the reason in parentheses when it is skipped or run again."""
    names = list(names or paper_scenarios())
    skipped = missing_extras(names)
    if skipped and progress:
        for n, why in skipped.items():
            progress(f"{n} ({why})")
    names = [n for n in names if n not in skipped]
    unknown = [n for n in names if n not in library_names()]
    if unknown:
        from coforce.errors import ScenarioError
        from coforce.scenarios.library import unknown_scenario

        raise ScenarioError(unknown_scenario(unknown[0]))
    check_writable(out_dir)
    from coforce.kinds import load_scenario
    from coforce.scenarios.library import library_path

    ordered: list[str] = []
    for n in names:  # claims comparing with another scenario need that run too: run it first
        for c in load_scenario(library_path(n))[0].claims:
            if c.other and c.other not in ordered and c.other in library_names():
                ordered.append(c.other)
        if n not in ordered:
            ordered.append(n)
    names = ordered
    overrides = [f"scenario.duration_s={float(duration_s)!r}"] if duration_s is not None else []
    runs: dict[str, RunResult] = {}
    resumed: set[str] = set()
    for n in names:
        sc, raw = load_scenario(library_path(n), overrides)  # what run_scenario runs: the same hash
        ok, why = (False, None) if fresh else reusable(Path(out_dir) / n, scenario_hash(raw))
        if progress:
            progress(f"{n} ({why})" if why else n)
        if ok:
            runs[n] = load_run(Path(out_dir) / n, sc)
            resumed.add(n)
            continue
        runs[n] = run_scenario(n, out_dir=out_dir, duration_s=duration_s)
        if (
            runs[n].status == "interrupted"
        ):  # Ctrl-C or SIGTERM inside a run: keep its data, stop the rest
            from coforce import interrupts

            interrupts.check()
            raise KeyboardInterrupt
    claims: list[ClaimResult] = []
    for n in names:
        claims += check_claims(runs[n], runs)
    pair = [
        n
        for n in ("liu-arimoto-implicit", "liu-arimoto-explicit")
        if n in runs and runs[n].status == "complete"
    ]
    if len(pair) == 2:
        trs = {n: read_trajectory(runs[n].folder / "trajectory.h5") for n in pair}
        target = Path(out_dir) / "figures" / "liu-arimoto-figs2-3.png"
        try:
            with staged_file(target) as tmp:
                plot_comparison(
                    trs,
                    tmp,
                    title="Liu & Arimoto (1996) Figs. 2-3 on the PUMA 560 stand-in: implicit (left) vs explicit (right)",
                )
        except OSError as exc:  # a full disk: the file it could not write, in one line
            from coforce.results.atomic import StoreError, describe_os_error

            raise StoreError(f"{target}: cannot write: {describe_os_error(exc)}") from None
    study_runs = {"rigid-grasp-trapezoid", "rigid-grasp-leader-follower"}
    if study_runs <= set(runs):
        from coforce.studies import speed_study

        study = Path(out_dir) / "rigid-grasp-speed-study"
        ok, why = (
            (False, None)
            if fresh or not study_runs <= resumed
            else reusable(study, _speed_study_hash(), ("study.json",))
        )
        if progress:
            progress(
                f"rigid-grasp-speed-study ({why if ok else 'decentralized vs leader/follower; reported, not pass/fail'})"
            )
        if not ok:
            speed_study(Path(out_dir))
    return runs, claims


def _speed_study_hash() -> str:
    """The hash of what coforce.studies.speed_study stores as its scenario (its defaults)."""
    import inspect

    from coforce.studies import MOVE_TIMES_S, SCHEMES, speed_study

    band = inspect.signature(speed_study).parameters["force_band_N"].default
    return scenario_hash(
        {
            "study": {
                "move_times_s": list(MOVE_TIMES_S),
                "schemes": dict(SCHEMES),
                "force_band_N": band,
            }
        }
    )
