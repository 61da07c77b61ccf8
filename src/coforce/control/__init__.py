"""Control laws. Each is a small class under the controller contract (coforce.control.base)."""

from coforce.control.base import Controller
from coforce.control.liu_arimoto import (
    ExplicitForceController,
    ExplicitGains,
    ExplicitMemory,
    ImplicitForceController,
    ImplicitGains,
)
from coforce.control.projection import Projectors, pinv_and_rate, projectors

__all__ = [
    "Controller",
    "ImplicitForceController",
    "ImplicitGains",
    "ExplicitForceController",
    "ExplicitGains",
    "ExplicitMemory",
    "Projectors",
    "projectors",
    "pinv_and_rate",
]
