"""``coforce reproduce``: run the paper scenarios and check each published claim."""

from __future__ import annotations

import operator
from dataclasses import dataclass
from pathlib import Path

from coforce.report.plots import plot_comparison
from coforce.results.store import read_trajectory
from coforce.runner import RunResult, run_scenario
from coforce.scenarios.build import library_names

__all__ = ["ClaimResult", "check_claims", "reproduce", "PAPER_SCENARIOS", "PAPER_FIGURES"]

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

#: what each paper scenario reproduces: (paper, figure(s) or section, what the paper shows there).
#: The report puts it beside coforce's figure; the README's scenario table is checked against it.
LIU = "Liu & Arimoto (1996)"
GRASP = "Rigid-grasp paper"
PAPER_FIGURES = {
    "liu-arimoto-implicit": (LIU, "Fig. 2", "implicit controller on the PUMA: joint errors and force error vs time"),
    "liu-arimoto-explicit": (LIU, "Fig. 3", "explicit controller on the PUMA: joint errors and force error vs time"),
    "cooperation-planar-implicit": (LIU, "Sec. 6, Theorem 4", "two planar arms holding one object, implicit law (no figure in the paper)"),
    "cooperation-planar-explicit": (LIU, "Sec. 6, Theorem 4", "two planar arms holding one object, explicit law (no figure in the paper)"),
    "cooperation-puma-implicit": (LIU, "Sec. 6, Theorem 4", "two PUMA 560 holding one object, implicit law (no figure in the paper)"),
    "cooperation-puma-explicit": (LIU, "Sec. 6, Theorem 4", "two PUMA 560 holding one object, explicit law (no figure in the paper)"),
    "cooperation-three-arms": (LIU, "Sec. 6, Theorem 4", "three planar arms holding one object (no figure in the paper)"),
    "rigid-grasp-squeeze-id": (GRASP, "Fig. 3", "singular values of the identification matrix over random moves (σ = 0.001)"),
    "rigid-grasp-trapezoid": (GRASP, "Figs. 4–6", "three robots move the load on a trapezoidal velocity profile: motion and contact forces"),
    "rigid-grasp-circle": (GRASP, "Figs. 7–9", "the load tracks a circle: motion and the induced force transient"),
    "rigid-grasp-async-0.4": (GRASP, "Fig. 10", "robot 1's desired trajectory 400 ms ahead of the others (trapezoid)"),
    "rigid-grasp-async-1.0": (GRASP, "Fig. 10", "robot 1's desired trajectory 1 s ahead of the others (trapezoid)"),
    "rigid-grasp-circle-async": (GRASP, "Figs. 11–12", "circle with robot 1's trajectory 1 s ahead: motion and contact forces"),
    "rigid-grasp-leader-follower": (GRASP, "Sec. III, conclusion", "the leader/follower baseline the paper compares with (no figure)"),
    "rigid-grasp-centralized": (GRASP, "Sec. III.B, (B18)", "the centralized squeeze law (no figure)"),
    "dual-puma-squeeze-id": (GRASP, "Fig. 15", "singular values over the identification experiments on the two PUMA 560: one squeeze direction"),
    "dual-puma-box-move": (GRASP, "Sec. IV, Fig. 13", "the two PUMA 560 move a box horizontally (the paper shows the set-up, not results)"),
    "dual-puma-box-move-tared": (GRASP, "Sec. IV", "the box move with wrist sensors tared before grasping (coforce's addition)"),
    "dual-puma-async": (GRASP, "Sec. IV", "the box move with the arms' clocks started apart (asynchronous operation)"),
    "mujoco-liu-arimoto-explicit": (LIU, "Fig. 3, cross-checked", "the explicit run in coforce's plant and in MuJoCo side by side"),
    "mujoco-rigid-grasp-trapezoid": (GRASP, "Figs. 4–6, cross-checked", "the trapezoid run in coforce's plant and in MuJoCo side by side"),
}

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
