"""The MuJoCo cross-check of any kind: the same controllers against coforce's plant and against
an independent MuJoCo plant, side by side (the papers assume an exact model with rigid contact;
MuJoCo's contact is soft).

A kind's build returns a :class:`CrossCheck` when its scenario asks for ``[sim] engine =
"mujoco"``; the pipeline (coforce.kinds.pipeline) then runs it with :meth:`CrossCheck.execute`,
:meth:`CrossCheck.metrics` and :meth:`CrossCheck.figures` instead of the kind's own. The run
folder's ``trajectory.h5`` holds the MuJoCo run under the usual names (so the kind's usual
metrics apply to it) and coforce's under ``ref_<name>``; ``metrics.json`` adds the kind's
``crosscheck_*`` comparisons. A reference run that stopped early makes the side-by-side
shorter, and the folder carries its status and says why.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from coforce.control.base import as_group
from coforce.kinds.base import Outcome
from coforce.results.trajectory import Trajectory
from coforce.sim.loop import Log, Plant, SimulationResult, run_loop

__all__ = ["CrossCheck", "moving_average", "plot_pairs"]


@dataclass
class CrossCheck:
    """One experiment on two plants, the same controllers.

    Attributes:
        reference: runs the experiment on coforce's plant (the one loop) and returns its result.
        mujoco: the MuJoCo plant (a coforce.sim.loop.Plant), built before the run folder.
        controllers: the law(s) both runs use.
        log: ``log(duration_s)``: the Log of the MuJoCo run (the reference run's own kind).
        metrics_of: ``metrics_of(mujoco_only, merged, wall_time_s) -> dict``: the kind's usual
            metrics of the MuJoCo run and its ``crosscheck_*`` comparisons.
        pairs: ``pairs(merged) -> [(title, t, y_mujoco, y_coforce), …]``: the figure's panels.
        title: the figure's title.
        units: the MuJoCo signals' units (None: the reference run's).
        attrs: the trajectory's attributes.
        meta: more entries of meta.json.
        setup: the reference run's setup (its kind's scene draws the folder in 3-D).
    """

    reference: Callable[[], SimulationResult]
    mujoco: Plant
    controllers: Any
    log: Callable[[float], Log]
    metrics_of: Callable[[Trajectory, Trajectory, float], dict]
    pairs: Callable[[Trajectory], list]
    title: str
    units: dict | None = None
    attrs: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    setup: Any = None

    # -- the pipeline's three steps (coforce.kinds.base.ExperimentKind) --------------------
    @staticmethod
    def execute(cc: CrossCheck, *, remote=None) -> Outcome:
        """coforce's run, then MuJoCo's for as many samples as it kept."""
        ref_res = cc.reference()
        ref = ref_res.trajectory
        K = len(ref)
        T = as_group(cc.controllers).period_s
        res = run_loop(cc.mujoco, cc.controllers, duration_s=(K - 1) * T, log=cc.log((K - 1) * T))
        sig = {}
        for k, v in res.trajectory.signals.items():
            sig[k] = np.full((K, *v.shape[1:]), np.nan)
            sig[k][: len(v)] = v
        status, diagnosis = res.status, res.diagnosis
        if ref_res.status != "complete":
            status, diagnosis = ref_res.status, f"coforce's reference run: {ref_res.diagnosis}"
        units = cc.units if cc.units is not None else {k: ref.units.get(k, "") for k in sig}
        tr = _merge(sig, ref, units, dict(cc.attrs, engine="mujoco"))
        if len(res.trajectory) < K:
            tr = tr.truncated(len(res.trajectory))
        return Outcome(tr, status, diagnosis, res.wall_time_s, meta=dict(cc.meta), data=tuple(sig))

    @staticmethod
    def metrics(cc: CrossCheck, out: Outcome) -> dict:
        tr = out.trajectory
        mj = Trajectory(tr.t, {k: tr[k] for k in out.data}, {}, {})
        return cc.metrics_of(mj, tr, out.wall_time_s)

    @staticmethod
    def figures(cc: CrossCheck, out: Outcome, figdir: Path) -> None:
        plot_pairs(cc.pairs(out.trajectory), figdir / "crosscheck.png", cc.title)


def _merge(mj: dict, ref: Trajectory, units: dict, attrs: dict) -> Trajectory:
    sig = dict(mj)
    un = dict(units)
    for k, v in ref.signals.items():
        sig[f"ref_{k}"] = v
        un[f"ref_{k}"] = ref.units.get(k, "") + " (coforce's plant)"
    return Trajectory(ref.t, sig, un, attrs)


def moving_average(x: np.ndarray, w: int) -> np.ndarray:
    """The centred mean over ``w`` samples, along the first axis."""
    k = np.ones(w) / w
    return np.apply_along_axis(lambda c: np.convolve(c, k, mode="same"), 0, x)


def plot_pairs(pairs, path: Path, title: str) -> None:
    """One panel per (title, t, y_mujoco, y_coforce)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, len(pairs), figsize=(5 * len(pairs), 3.8), constrained_layout=True)
    for a, (name, t, y_mj, y_cf) in zip(np.atleast_1d(ax), pairs):
        a.plot(t, y_cf, lw=1.6, label="coforce (rigid)")
        a.plot(t, y_mj, lw=0.8, label="MuJoCo (soft)")
        a.set_title(name, fontsize=9)
        a.set_xlabel("t [s]")
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
