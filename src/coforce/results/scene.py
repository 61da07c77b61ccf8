"""What a run looked like in 3-D: the robots, the surface, the load, the forces and the desired
path over the run's time, in world axes (SI units).

A kind's ``scene(setup, trajectory)`` (coforce.kinds.base.ExperimentKind) makes one from its
run folder; ``coforce view`` draws it in the browser and ``coforce export`` writes it as ROS 2
messages. The scene is data only: positions and orientations are sampled at the trajectory's
times ``t`` (a surface's mesh at its own, sparser ``t``).

Conventions: quaternions are ``(w, x, y, z)``; a force is a vector in world axes applied at a
point in world coordinates; frame names follow ROS (``world`` is the fixed frame).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "Poses",
    "SceneRobot",
    "SceneBody",
    "SceneSurface",
    "SceneForce",
    "ScenePath",
    "Scene",
    "quat_from_matrix",
    "quats_from_matrices",
]


@dataclass
class Poses:
    """Poses over time: ``p`` (K, 3) [m] and ``quat`` (K, 4) ``(w, x, y, z)`` in world axes."""

    p: np.ndarray
    quat: np.ndarray

    def __post_init__(self):
        self.p = np.asarray(self.p, float).reshape(-1, 3)
        self.quat = np.asarray(self.quat, float).reshape(-1, 4)
        if len(self.p) != len(self.quat):
            raise ValueError(f"{len(self.p)} positions but {len(self.quat)} orientations")

    @classmethod
    def fixed(cls, p, R=None, k: int = 1) -> Poses:
        """One pose (position ``p``, rotation matrix ``R``, default identity), repeated k times."""
        q = quat_from_matrix(np.eye(3) if R is None else np.asarray(R, float))
        return cls(np.tile(np.asarray(p, float), (k, 1)), np.tile(q, (k, 1)))

    @classmethod
    def from_matrices(cls, p, R) -> Poses:
        """From positions (K, 3) and rotation matrices (K, 3, 3)."""
        return cls(np.asarray(p, float).reshape(-1, 3), quats_from_matrices(R))

    def __len__(self) -> int:
        return len(self.p)


@dataclass
class SceneRobot:
    """One robot.

    Attributes:
        name: ``robot1``, ``robot2``… (the topic prefix and the viewer's label).
        joint_names: its moving joints, in the order of ``q``'s columns.
        q, dq, tau: (K, n) joint positions [rad or m], rates and torques (``dq``, ``tau``: None
            when the run does not log them).
        base: (4, 4) world ← base placement.
        robot: its ``coforce.models.robot.Robot`` (Pinocchio model, ``visual_model()`` for its
            geometry), or None for a robot drawn as a point (the planar load's robots).
        tool: the tool frame's poses (K) in world axes, the frame ``<name>/tool``.
        point_radius_m: the sphere drawn at the tool for a robot without a model.
    """

    name: str
    joint_names: tuple[str, ...]
    q: np.ndarray
    base: np.ndarray
    tool: Poses
    robot: Any = None
    dq: np.ndarray | None = None
    tau: np.ndarray | None = None
    point_radius_m: float = 0.03


@dataclass
class SceneBody:
    """A rigid body (the load, the box): ``shape`` ``box`` (``size`` = full edge lengths, m),
    ``sphere`` (``size`` = (radius,)) or ``cylinder`` (``size`` = (radius, length), axis z),
    at ``pose`` (K) in world axes."""

    name: str
    shape: str
    size: tuple[float, ...]
    pose: Poses
    color: tuple[int, int, int] = (200, 160, 60)


@dataclass
class SceneSurface:
    """A surface the robot is held on, as a triangle mesh in world coordinates.

    Attributes:
        t: (S,) the times of the meshes [s] (a subset of the run's, or the whole run for a
            surface that does not move: one entry).
        vertices: (S, V, 3) [m].
        faces: (F, 3) vertex indices (the same triangles at every time).
        frame: (S) the surface frame ``surface``: at the patch's centre, z along the normal.
    """

    name: str
    t: np.ndarray
    vertices: np.ndarray
    faces: np.ndarray
    frame: Poses
    color: tuple[int, int, int] = (90, 140, 220)


@dataclass
class SceneForce:
    """A force (K, 3) [N] in world axes at ``point`` (K, 3) [m]: ``kind`` is ``measured``,
    ``true`` or ``desired``; ``robot``: the index of the robot it acts on, or None."""

    name: str
    kind: str
    point: np.ndarray
    vector: np.ndarray
    robot: int | None = None


@dataclass
class ScenePath:
    """A path (P, 3) [m] drawn as a polyline (the desired tool path, the load's)."""

    name: str
    points: np.ndarray
    color: tuple[int, int, int] = (40, 170, 80)


@dataclass
class Scene:
    """A run in 3-D (see the module docstring); ``t`` (K,) the trajectory's times [s]."""

    name: str
    t: np.ndarray
    robots: list[SceneRobot] = field(default_factory=list)
    bodies: list[SceneBody] = field(default_factory=list)
    surfaces: list[SceneSurface] = field(default_factory=list)
    forces: list[SceneForce] = field(default_factory=list)
    paths: list[ScenePath] = field(default_factory=list)
    planar: bool = False  # the experiment lives in the x–y plane (the planar load)


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """The unit quaternion ``(w, x, y, z)`` of a rotation matrix (Shepperd's method), w >= 0."""
    R = np.asarray(R, float)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = np.array(
            [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
        )
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = np.array(
            [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
        )
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = np.array(
            [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
        )
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = np.array(
            [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
        )
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def quats_from_matrices(R: np.ndarray) -> np.ndarray:
    """:func:`quat_from_matrix` of each of (K, 3, 3) rotation matrices, (K, 4), vectorised
    (each row takes the branch of Shepperd's method of its largest diagonal term)."""
    R = np.asarray(R, float).reshape(-1, 3, 3)
    d0, d1, d2 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    tr = d0 + d1 + d2
    q = np.empty((len(R), 4))
    choice = np.argmax(np.column_stack([tr, d0, d1, d2]), axis=1)
    r21, r12, r02, r20, r10, r01 = (
        R[:, 2, 1],
        R[:, 1, 2],
        R[:, 0, 2],
        R[:, 2, 0],
        R[:, 1, 0],
        R[:, 0, 1],
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        s = 2.0 * np.sqrt(np.maximum(1.0 + tr, 0.0))
        b = choice == 0
        q[b] = np.column_stack([0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s])[b]
        s = 2.0 * np.sqrt(np.maximum(1.0 + d0 - d1 - d2, 0.0))
        b = choice == 1
        q[b] = np.column_stack([(r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s])[b]
        s = 2.0 * np.sqrt(np.maximum(1.0 + d1 - d0 - d2, 0.0))
        b = choice == 2
        q[b] = np.column_stack([(r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s])[b]
        s = 2.0 * np.sqrt(np.maximum(1.0 + d2 - d0 - d1, 0.0))
        b = choice == 3
        q[b] = np.column_stack([(r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s])[b]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    return q
