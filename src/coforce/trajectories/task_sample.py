"""One sample of a tool task: the pose and its first two time derivatives (what every task
returns and every desired-motion solver reads)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["TaskSample"]


@dataclass(frozen=True, slots=True)
class TaskSample:
    p: np.ndarray  # (3,) position [m]
    v: np.ndarray  # (3,) velocity [m/s]
    a: np.ndarray  # (3,) acceleration [m/s²]
    R: np.ndarray | None = None  # (3, 3) orientation, world ← tool
    w: np.ndarray | None = None  # (3,) angular velocity, world axes [rad/s]
    dw: np.ndarray | None = None  # (3,) angular acceleration [rad/s²]
