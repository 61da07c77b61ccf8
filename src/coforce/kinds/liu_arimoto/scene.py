"""The scene of a liu-arimoto run (coforce.results.scene): the arm, the surface as it moves,
the contact force (true, measured, desired) along the surface normal at the tool, and the
desired tool path."""

from __future__ import annotations

import numpy as np

from coforce.models.scene import arm_robot, frame_poses, surface_patch, thin
from coforce.results.scene import Scene, SceneForce, ScenePath
from coforce.results.trajectory import Trajectory

__all__ = ["liu_arimoto_scene"]


def _normals(surface, p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The unit normal ∇φ/|∇φ| of the first constraint at each tool point (f > 0 pushes the
    tool along it)."""
    n = np.empty_like(p)
    for k in range(len(t)):
        g = np.atleast_2d(surface.grad_x(p[k], float(t[k])))[0]
        n[k] = g / np.linalg.norm(g)
    return n


def liu_arimoto_scene(setup, tr: Trajectory) -> Scene:
    """The run of ``setup`` (a Setup, its Franka or MuJoCo variant) whose log is ``tr``."""
    s = getattr(setup, "setup", None) or setup  # FrankaSetup, CrossCheck: the arm's Setup
    robot, surface, t = s.robot, s.surface, tr.t
    arm = arm_robot(
        "robot1",
        robot,
        tr["q"],
        dq=tr.signals.get("dq"),
        tau=tr.signals.get("tau"),
    )
    p = arm.tool.p
    n = _normals(surface, p, t)
    forces = [
        SceneForce(name, kind, p, tr[sig][:, :1] * n, robot=0)
        for name, kind, sig in (
            ("contact force", "true", "f"),
            ("sensor reading", "measured", "f_meas"),
            ("desired force", "desired", "f_d"),
        )
        if sig in tr
    ]
    paths = []
    if "q_d" in tr:
        paths.append(ScenePath("desired tool path", frame_poses(robot, tr["q_d"]).p))
    reach = float(np.max(np.linalg.norm(p - p.mean(axis=0), axis=1))) if len(p) else 0.0
    if paths:
        d = paths[0].points
        reach = max(reach, float(np.max(np.linalg.norm(d - p.mean(axis=0), axis=1))))
    k = thin(t)
    surf = surface_patch(surface, t[k], p.mean(axis=0), max(0.15, 1.4 * reach))
    return Scene(
        name=str(tr.attrs.get("scenario", "run")),
        t=t,
        robots=[arm],
        surfaces=[surf],
        forces=forces,
        paths=paths,
    )
