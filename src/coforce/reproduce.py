"""``coforce reproduce``: run the paper scenarios and check each published claim."""

from __future__ import annotations

import operator
from dataclasses import dataclass
from pathlib import Path

from coforce.report.plots import plot_comparison
from coforce.results.store import read_trajectory
from coforce.runner import RunResult, run_scenario
from coforce.scenarios.build import library_names

__all__ = ["ClaimResult", "check_claims", "reproduce", "PAPER_SCENARIOS"]

#: the paper scenarios, in the order they are run (claims with ``other`` need that run)
PAPER_SCENARIOS = (
    "liu-arimoto-implicit",
    "liu-arimoto-explicit",
    "rigid-grasp-squeeze-id",
    "rigid-grasp-trapezoid",
    "rigid-grasp-circle",
    "rigid-grasp-async-0.4",
    "rigid-grasp-async-1.0",
    "rigid-grasp-circle-async",
    "rigid-grasp-leader-follower",
    "rigid-grasp-centralized",
    "cooperation-planar-implicit",
    "cooperation-planar-explicit",
    "cooperation-puma-implicit",
    "cooperation-puma-explicit",
    "cooperation-three-arms",
    "dual-puma-squeeze-id",
    "dual-puma-box-move",
    "dual-puma-box-move-tared",
    "dual-puma-async",
)

#: scenarios that need an optional extra: run by ``reproduce`` when it is installed, else skipped
OPTIONAL_SCENARIOS = {"mujoco-liu-arimoto-explicit": "mujoco", "mujoco-rigid-grasp-trapezoid": "mujoco"}


def missing_extras(names) -> dict[str, str]:
    """{scenario: why it is skipped} for the optional scenarios whose extra is not installed."""
    out = {}
    for n in names:
        mod = OPTIONAL_SCENARIOS.get(n)
        if mod:
            try:
                __import__(mod)
            except ImportError:
                out[n] = f"skipped: needs {mod} (pip install 'coforce[{mod}]')"
    return out


_OPS = {"<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge, "==": operator.eq}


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
    out = []
    for c in run.scenario.claims:
        measured = run.metrics.get(c.metric)
        if c.other is not None:
            ref_run = others.get(c.other)
            ref = ref_run.metrics.get(c.metric) if ref_run else None
            label = f"{c.other}"
        else:
            ref, label = c.value, f"{c.value:g}"
        ok = run.status == "complete" and measured is not None and ref is not None and _OPS[c.op](measured, ref)
        out.append(ClaimResult(run.name, c.id, c.text, c.source, c.metric, c.op, measured, ref, label, bool(ok)))
    return out


def reproduce(names: list[str] | None = None, *, out_dir: Path = Path("coforce-out"), duration_s: float | None = None,
              progress=None) -> tuple[dict[str, RunResult], list[ClaimResult]]:
    """Run the named paper scenarios (default: all) and check their claims."""
    names = list(names or (*PAPER_SCENARIOS, *OPTIONAL_SCENARIOS))
    skipped = missing_extras(names)
    if skipped and progress:
        for n, why in skipped.items():
            progress(f"{n} ({why})")
    names = [n for n in names if n not in skipped]
    unknown = [n for n in names if n not in library_names()]
    if unknown:
        from coforce.errors import ScenarioError

        raise ScenarioError(f"unknown scenario {unknown[0]!r}; scenarios are: {', '.join(library_names())}")
    from coforce.scenarios.build import library_path
    from coforce.scenarios.schema import load_scenario

    ordered: list[str] = []
    for n in names:  # claims comparing with another scenario need that run too: run it first
        for c in load_scenario(library_path(n))[0].claims:
            if c.other and c.other not in ordered and c.other in library_names():
                ordered.append(c.other)
        if n not in ordered:
            ordered.append(n)
    names = ordered
    runs: dict[str, RunResult] = {}
    for n in names:
        if progress:
            progress(n)
        runs[n] = run_scenario(n, out_dir=out_dir, duration_s=duration_s)
        if runs[n].status == "interrupted":  # Ctrl-C inside a run: keep its data, stop the rest
            raise KeyboardInterrupt
    claims: list[ClaimResult] = []
    for n in names:
        claims += check_claims(runs[n], runs)
    pair = [n for n in ("liu-arimoto-implicit", "liu-arimoto-explicit") if n in runs and runs[n].status == "complete"]
    if len(pair) == 2:
        trs = {n: read_trajectory(runs[n].folder / "trajectory.h5") for n in pair}
        plot_comparison(trs, Path(out_dir) / "figures" / "liu-arimoto-figs2-3.png",
                        title="Liu & Arimoto (1996) Figs. 2-3 on the PUMA 560 stand-in: implicit (left) vs explicit (right)")
    if {"rigid-grasp-trapezoid", "rigid-grasp-leader-follower"} <= set(runs):
        from coforce.studies import speed_study

        if progress:
            progress("rigid-grasp-speed-study (decentralized vs leader/follower; reported, not pass/fail)")
        speed_study(Path(out_dir))
    return runs, claims
