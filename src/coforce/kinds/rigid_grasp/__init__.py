"""Kind "rigid-grasp": N robots rigidly holding a planar load, decentralized PD motion and
integral squeeze-force control (or the centralized law, leader/follower, the identification)."""

from coforce.kinds.base import ExperimentKind, register
from coforce.kinds.rigid_grasp.run import (
    build_rigid_grasp,
    execute_grasp,
    grasp_controllers,
    grasp_figures,
    grasp_run_metrics,
)
from coforce.kinds.rigid_grasp.scene import grasp_scene
from coforce.kinds.rigid_grasp.schema import GraspScenario

KIND = register(
    ExperimentKind(
        name="rigid-grasp",
        schema=GraspScenario,
        build=build_rigid_grasp,
        execute=execute_grasp,
        metrics=grasp_run_metrics,
        figures=grasp_figures,
        controllers=grasp_controllers,
        scene=grasp_scene,
        description="robots rigidly grasping a planar load: PD motion and integral squeeze force",
    )
)
