"""coforce — model-based motion and force control of constrained robots.

Liu & Arimoto (1996) implicit/explicit force control on moving surfaces, with a
constrained-dynamics simulator built on Pinocchio. See README.md.
"""

from coforce.control import (
    ExplicitForceController,
    ExplicitGains,
    ImplicitForceController,
    ImplicitGains,
)
from coforce.errors import CoforceError, ConstraintError, ModelError, NumericalError, ScenarioError
from coforce.models import MovingSphere, Robot, Surface, TiltingPlane
from coforce.sim import ConstrainedPlant, ForceSensor, PlantOptions, simulate
from coforce.version import __version__

__all__ = [
    "__version__",
    "Robot",
    "Surface",
    "TiltingPlane",
    "MovingSphere",
    "ImplicitForceController",
    "ImplicitGains",
    "ExplicitForceController",
    "ExplicitGains",
    "ConstrainedPlant",
    "PlantOptions",
    "ForceSensor",
    "simulate",
    "CoforceError",
    "ScenarioError",
    "ModelError",
    "ConstraintError",
    "NumericalError",
]
