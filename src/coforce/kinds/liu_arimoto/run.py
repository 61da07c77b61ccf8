"""Run one arm on a moving surface (Liu & Arimoto's laws) into its run folder."""

from __future__ import annotations

from pathlib import Path

from coforce.errors import ScenarioError
from coforce.kinds.base import RunResult
from coforce.report.plots import plot_run
from coforce.results.metrics import compute_metrics
from coforce.results.run_folder import RunFolder
from coforce.scenarios.build import Setup, build
from coforce.sim.guards import guard_meta
from coforce.sim.simulate import simulate

__all__ = ["build_liu_arimoto", "run_liu_arimoto", "liu_arimoto_controllers"]


def build_liu_arimoto(sc, *, path: Path, source: str):
    """The built experiment (a MuJoCo cross-check is built when it runs: it corrects the
    model for MuJoCo first)."""
    if sc.sim.engine == "mujoco":
        return sc
    return build(sc, base_dir=path.parent, source=source)


def liu_arimoto_controllers(setup, *, source: str) -> list:
    if not isinstance(setup, Setup):
        raise ScenarioError(
            "the MuJoCo cross-check runs in one process; run it with `coforce run`",
            source=source,
            field="sim.engine",
        )
    return [setup.controller]


def run_liu_arimoto(
    setup,
    raw: dict,
    *,
    out_dir: Path,
    figures: bool,
    path: Path,
    source: str,
    build_s: float,
    remote=None,
) -> RunResult:
    if not isinstance(setup, Setup):  # the independent plant, side by side with coforce's
        from coforce.kinds.crosscheck import run_mujoco_arm

        return run_mujoco_arm(
            setup, raw, out_dir=out_dir, figures=figures, base_dir=path.parent, source=str(path)
        )
    sc = setup.scenario
    controller = setup.controller if remote is None else remote.wrap(setup.controller)
    folder = RunFolder.create(out_dir, sc.name, scenario_raw=raw, seed=sc.scenario.seed)
    with folder.guard():
        res = simulate(
            setup.plant,
            controller,
            q0=setup.q0,
            dq0=setup.dq0,
            duration_s=sc.scenario.duration_s,
            desired=setup.desired,
            sensor=setup.sensor,
            tau_init=setup.tau_init,
            divergence_rad=sc.sim.divergence_rad,
            max_force_N=sc.sim.max_force_N,
        )
        tr = res.trajectory
        tr.attrs.update(
            {
                "scenario": sc.name,
                "controller": sc.scenario.controller,
                "force_logging": "f: true force after the torque update of the sample; f_meas: sensor, before it",
            }
        )
        folder.write_trajectory(tr)
        metrics = compute_metrics(tr, wall_time_s=res.wall_time_s) if len(tr) >= 2 else {}
        metrics["status"] = res.status
        folder.write_json("metrics.json", metrics)
        if figures and len(tr) >= 2:
            with folder.figures() as figdir:
                plot_run(tr, figdir, name=sc.name)
        folder.finish(
            status=res.status,
            diagnosis=res.diagnosis,
            wall_time_s=res.wall_time_s,
            extra={
                "build_time_s": build_s,
                "simulated_s": float(tr.t[-1]) if len(tr) else 0.0,
                **guard_meta(res.guards),
            },
        )
    return RunResult(
        sc.name, folder.path, folder.meta["status"], folder.meta["diagnosis"], metrics, sc
    )
