"""Immutable models: robot (Pinocchio), moving surfaces."""

from coforce.models.robot import Robot, RobotTerms
from coforce.models.surfaces import (
    MovingSphere,
    Surface,
    SurfaceTerms,
    TiltingPlane,
    constraint_terms,
)

__all__ = [
    "Robot",
    "RobotTerms",
    "Surface",
    "SurfaceTerms",
    "TiltingPlane",
    "MovingSphere",
    "constraint_terms",
]
