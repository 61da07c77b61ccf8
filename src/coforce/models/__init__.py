"""Immutable models: robot (Pinocchio), moving surfaces."""

from coforce.models.robot import Robot, RobotTerms
from coforce.models.surfaces import (
    MovingSphere,
    StackedSurface,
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
    "StackedSurface",
    "constraint_terms",
]
