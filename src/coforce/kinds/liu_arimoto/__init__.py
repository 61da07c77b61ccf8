"""Kind "liu-arimoto": one arm on a (moving) surface under Liu & Arimoto's implicit or
explicit force controller (the default kind of a scenario file)."""

from coforce.kinds.base import ExperimentKind, register
from coforce.kinds.liu_arimoto.run import (
    build_liu_arimoto,
    execute_liu_arimoto,
    liu_arimoto_controllers,
    liu_arimoto_figures,
    liu_arimoto_metrics,
)
from coforce.kinds.liu_arimoto.scene import liu_arimoto_scene
from coforce.kinds.liu_arimoto.schema import Scenario

KIND = register(
    ExperimentKind(
        name="liu-arimoto",
        schema=Scenario,
        build=build_liu_arimoto,
        execute=execute_liu_arimoto,
        metrics=liu_arimoto_metrics,
        figures=liu_arimoto_figures,
        controllers=liu_arimoto_controllers,
        scene=liu_arimoto_scene,
        description="one arm on a moving surface, Liu & Arimoto's implicit or explicit law",
    )
)
