"""Kind "arm-grasp": two arms with wrist force/torque sensors holding a box; the squeeze
direction identified, then the decentralized move (the rigid-grasp paper's experiment)."""

from __future__ import annotations

from coforce.errors import ScenarioError
from coforce.kinds.arm_grasp.schema import ArmGraspScenario
from coforce.kinds.base import ExperimentKind, register


def _build(sc, *, path, source):
    return sc  # built when run (the run measures its build time)


def _controllers(sc, *, source: str) -> list:
    raise ScenarioError(
        "the dual-arm experiment runs a squeeze identification before its move (a supervisor's procedure); "
        "run it with `coforce run`",
        source=source,
        field="scenario.kind",
    )


def _run(sc, raw, *, out_dir, figures, path, source, build_s, remote=None):
    from coforce.kinds.arm_grasp.run import run_arm_grasp

    return run_arm_grasp(sc, raw, out_dir=out_dir, figures=figures, source=str(path))


KIND = register(
    ExperimentKind(
        name="arm-grasp",
        schema=ArmGraspScenario,
        build=_build,
        run=_run,
        controllers=_controllers,
        description="two arms with wrist F/T sensors holding a box: identification, then the move",
    )
)
