"""Kind "cooperation": L arms holding one object, each under Liu & Arimoto's cooperative law
on its own signals (Theorem 4)."""

from coforce.kinds.base import ExperimentKind, register
from coforce.kinds.cooperation.run import (
    build_coop_setup,
    coop_controllers,
    coop_figures,
    coop_run_metrics,
    execute_cooperation,
)
from coforce.kinds.cooperation.scene import coop_scene
from coforce.kinds.cooperation.schema import CoopScenario

KIND = register(
    ExperimentKind(
        name="cooperation",
        schema=CoopScenario,
        build=build_coop_setup,
        execute=execute_cooperation,
        metrics=coop_run_metrics,
        figures=coop_figures,
        controllers=coop_controllers,
        scene=coop_scene,
        description="arms holding one object, Liu & Arimoto's cooperative law per arm",
    )
)
