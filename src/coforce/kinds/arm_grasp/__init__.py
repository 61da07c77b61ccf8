"""Kind "arm-grasp": two arms with wrist force/torque sensors holding a box; the squeeze
direction identified, then the decentralized move (the rigid-grasp paper's experiment)."""

from coforce.kinds.arm_grasp.franka import FrankaGraspSetup, execute_franka_grasp, franka_grasp
from coforce.kinds.arm_grasp.run import (
    arm_grasp_controllers,
    arm_grasp_figures,
    arm_grasp_metrics,
    build_arm_grasp_kind,
    execute_arm_grasp,
)
from coforce.kinds.arm_grasp.scene import arm_grasp_scene
from coforce.kinds.arm_grasp.schema import ArmGraspScenario
from coforce.kinds.base import ExperimentKind, register


def _build(sc: ArmGraspScenario, *, path=None, source: str):
    """coforce's plant, or two Franka arms (``sim.engine = "franka"``)."""
    if sc.sim.engine == "franka":
        return franka_grasp(sc, source=source)
    return build_arm_grasp_kind(sc, path=path, source=source)


def _execute(setup, *, remote=None):
    if isinstance(setup, FrankaGraspSetup):
        return execute_franka_grasp(setup)
    return execute_arm_grasp(setup, remote=remote)


KIND = register(
    ExperimentKind(
        name="arm-grasp",
        schema=ArmGraspScenario,
        build=_build,
        execute=_execute,
        metrics=arm_grasp_metrics,
        figures=arm_grasp_figures,
        controllers=arm_grasp_controllers,
        scene=arm_grasp_scene,
        description="two arms with wrist F/T sensors holding a box: identification, then the move",
    )
)
