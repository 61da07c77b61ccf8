"""The vocabulary that control, sim and runtime share: measurements and commands.

This is the lowest layer: controllers import only this (and models), never the
simulator. A decentralized controller's :class:`Measurement` holds only that
robot's own signals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Measurement", "Command"]


@dataclass(frozen=True, slots=True)
class Measurement:
    """What one robot's controller sees at a sample instant.

    Attributes:
        t: the robot's own clock reading [s].
        q: joint angles [rad], shape (N,).
        dq: joint velocities [rad/s], shape (N,).
        f: measured contact force [N], shape (M,) (the force sensor; the implicit
            controller ignores it). For a normalised surface this is the normal force.
        robot: index of the robot this measurement belongs to.
    """

    t: float
    q: np.ndarray
    dq: np.ndarray
    f: np.ndarray
    robot: int = 0


@dataclass(frozen=True, slots=True)
class Command:
    """What one robot's controller sends: joint torques [N·m], shape (N,), held (ZOH)."""

    tau: np.ndarray
    robot: int = 0
