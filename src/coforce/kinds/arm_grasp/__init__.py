"""Kind "arm-grasp": two arms with wrist force/torque sensors holding a box; the squeeze
direction identified, then the decentralized move (the rigid-grasp paper's experiment)."""

from coforce.kinds.arm_grasp.run import (
    arm_grasp_controllers,
    arm_grasp_figures,
    arm_grasp_metrics,
    build_arm_grasp_kind,
    execute_arm_grasp,
)
from coforce.kinds.arm_grasp.schema import ArmGraspScenario
from coforce.kinds.base import ExperimentKind, register

KIND = register(
    ExperimentKind(
        name="arm-grasp",
        schema=ArmGraspScenario,
        build=build_arm_grasp_kind,
        execute=execute_arm_grasp,
        metrics=arm_grasp_metrics,
        figures=arm_grasp_figures,
        controllers=arm_grasp_controllers,
        description="two arms with wrist F/T sensors holding a box: identification, then the move",
    )
)
