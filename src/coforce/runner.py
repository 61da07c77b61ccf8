"""Run one scenario into its run folder: build → simulate → store → metrics → figures."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from coforce import interrupts
from coforce.report.plots import plot_run
from coforce.results.atomic import check_writable
from coforce.results.metrics import compute_metrics
from coforce.results.run_folder import RunFolder, read_meta
from coforce.scenarios.build import load_and_build
from coforce.sim.guards import guard_meta
from coforce.sim.simulate import simulate

__all__ = ["RunResult", "run_scenario", "load_run"]


@dataclass
class RunResult:
    name: str
    folder: Path
    status: str
    diagnosis: str | None
    metrics: dict
    scenario: object


def run_scenario(
    name_or_file: str,
    *,
    out_dir: Path = Path("coforce-out"),
    duration_s: float | None = None,
    overrides: list[str] | None = None,
    figures: bool = True,
    remote=None,
) -> RunResult:
    """Run a library scenario or TOML file; write ``out_dir/<name>/``. Bad input raises
    :class:`ScenarioError` before anything is written. ``remote`` (coforce.runtime.nodes.Remote):
    run the controllers in other processes, through proxies, with the same loop. An output folder
    that cannot be written is refused (StoreError) before anything is built or run."""
    interrupts.check()  # a stop (Ctrl-C, SIGTERM) was asked for: start nothing new
    check_writable(out_dir)
    overrides = list(overrides or [])
    if duration_s is not None:
        overrides.append(f"scenario.duration_s={float(duration_s)!r}")
    t_build = time.perf_counter()
    setup, raw = load_and_build(name_or_file, overrides)
    build_s = time.perf_counter() - t_build
    from coforce.kinds.arm_grasp.schema import ArmGraspScenario
    from coforce.kinds.cooperation.schema import CoopScenario
    from coforce.scenarios.build import resolve_scenario

    if isinstance(setup, CoopScenario):  # cooperating arms
        from coforce.coop_runner import run_cooperation

        return run_cooperation(
            setup,
            raw,
            out_dir=Path(out_dir),
            figures=figures,
            source=str(resolve_scenario(name_or_file)),
            remote=remote,
        )
    if remote is not None:
        from coforce.runtime.nodes import local_controllers

        local_controllers(
            setup, source=str(resolve_scenario(name_or_file))
        )  # refuses what cannot be distributed, in one line
    if isinstance(setup, ArmGraspScenario):  # the dual-arm box experiment
        from coforce.arm_grasp_runner import run_arm_grasp

        return run_arm_grasp(
            setup,
            raw,
            out_dir=Path(out_dir),
            figures=figures,
            source=str(resolve_scenario(name_or_file)),
        )
    if not hasattr(setup, "robot"):  # a rigid-grasp scenario
        from coforce.grasp_runner import run_grasp

        if (
            setup.scenario.sim.engine == "mujoco"
        ):  # the independent plant, side by side with coforce's
            from coforce.mujoco_runner import run_mujoco_grasp

            return run_mujoco_grasp(setup, raw, out_dir=Path(out_dir), figures=figures)
        if remote is not None:
            setup.controller = remote.wrap_bank(setup.controller)
        return run_grasp(setup, raw, out_dir=Path(out_dir), figures=figures, build_s=build_s)
    sc = setup.scenario
    if sc.sim.engine == "mujoco":
        from coforce.mujoco_runner import run_mujoco_arm

        path = resolve_scenario(name_or_file)
        return run_mujoco_arm(
            sc, raw, out_dir=Path(out_dir), figures=figures, base_dir=path.parent, source=str(path)
        )
    controller = setup.controller if remote is None else remote.wrap_single(setup.controller)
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


def load_run(folder: Path, scenario=None) -> RunResult:
    """A run read back from its folder (meta.json and metrics.json; nothing is simulated), e.g.
    a finished run that ``coforce reproduce`` skips. ``scenario``: the parsed scenario, for its
    claims (default: the folder's scenario.toml)."""
    folder = Path(folder)
    meta = read_meta(folder)
    metrics_path = folder / "metrics.json"
    metrics = json.loads(metrics_path.read_text()) if metrics_path.exists() else {}
    if scenario is None:
        from coforce.scenarios.files import load_scenario

        scenario = load_scenario(folder / "scenario.toml")[0]
    return RunResult(
        meta.get("scenario", folder.name),
        folder,
        meta["status"],
        meta.get("diagnosis"),
        metrics,
        scenario,
    )
