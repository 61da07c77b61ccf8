"""Simulation: constrained plant, sensors, the closed loop."""

from coforce.sim.plant import ConstrainedPlant, PlantOptions
from coforce.sim.sensors import ForceSensor
from coforce.sim.simulate import SimulationResult, simulate

__all__ = ["ConstrainedPlant", "PlantOptions", "ForceSensor", "simulate", "SimulationResult"]
