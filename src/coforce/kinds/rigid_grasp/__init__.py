"""Kind "rigid-grasp": N robots rigidly holding a planar load, decentralized PD motion and
integral squeeze-force control (or the centralized law, leader/follower, the identification)."""

from __future__ import annotations

from pathlib import Path

from coforce.errors import ScenarioError
from coforce.kinds.base import ExperimentKind, register
from coforce.kinds.rigid_grasp.schema import GraspScenario


def _build(sc, *, path: Path, source: str):
    from coforce.scenarios.grasp_build import build_grasp

    return build_grasp(sc, source=source)


def _controllers(setup, *, source: str) -> list:
    from coforce.control.rigid_grasp import RobotBank

    if setup.scenario.sim.engine == "mujoco":
        raise ScenarioError(
            "the MuJoCo cross-check runs in one process; run it with `coforce run`",
            source=source,
            field="sim.engine",
        )
    if not isinstance(setup.controller, RobotBank):
        why = (
            "squeeze identification is a supervisor's procedure"
            if setup.controller is None
            else "the centralized law needs every robot's force in one place"
        )
        raise ScenarioError(
            f"cannot run one process per robot: {why}", source=source, field="scenario.controller"
        )
    return list(setup.controller.controllers)


def _run(setup, raw, *, out_dir, figures, path, source, build_s, remote=None):
    from coforce.kinds.rigid_grasp.run import run_grasp

    if setup.scenario.sim.engine == "mujoco":  # the independent plant, side by side with coforce's
        from coforce.kinds.crosscheck import run_mujoco_grasp

        return run_mujoco_grasp(setup, raw, out_dir=out_dir, figures=figures)
    if remote is not None:
        from coforce.control.rigid_grasp import desired_robot_states
        from coforce.signals import StackedMeasurements

        bank = setup.controller

        def local_info(ys):  # the logged desired states, from the shared plan, as the bank does
            x_des, v_des = desired_robot_states(bank.plan, bank.r, StackedMeasurements.stack(ys).t)
            return {"x_des": x_des, "v_des": v_des}

        setup.controller = remote.wrap(bank, local_info=local_info)
    return run_grasp(setup, raw, out_dir=out_dir, figures=figures, build_s=build_s)


KIND = register(
    ExperimentKind(
        name="rigid-grasp",
        schema=GraspScenario,
        build=_build,
        run=_run,
        controllers=_controllers,
        description="robots rigidly grasping a planar load: PD motion and integral squeeze force",
    )
)
