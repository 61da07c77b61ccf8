"""The scene of a rigid-grasp run (coforce.results.scene), in the plane z = 0: the robots as
points at their grasp points, the load as a disc through them (chosen: the load's shape is not
part of the model, only its grasp points, mass and inertia), each robot's force on the load
(true, measured, desired), and the load's desired path."""

from __future__ import annotations

import numpy as np

from coforce.results.scene import Poses, Scene, SceneBody, SceneForce, ScenePath, SceneRobot
from coforce.results.trajectory import Trajectory

__all__ = ["grasp_scene"]


def _planar(xy: np.ndarray) -> np.ndarray:
    return np.column_stack([xy, np.zeros(len(xy))])


def _about_z(theta: np.ndarray) -> np.ndarray:
    h = 0.5 * np.asarray(theta, float)
    return np.column_stack([np.cos(h), np.zeros_like(h), np.zeros_like(h), np.sin(h)])


def grasp_scene(setup, tr: Trajectory) -> Scene:
    """A run's scene; an identification's (no load motion: ``t`` counts experiments) shows
    the robots where each experiment settled (``x_star``), its setpoints as the path, and the
    PD's forces ``g``."""
    r = np.asarray(setup.grasp.r, float)
    N = len(r)
    ident = "x" not in tr and "x_star" in tr
    x = tr["x_star" if ident else "x"].reshape(len(tr.t), N, 2)
    radius = float(np.max(np.linalg.norm(r, axis=1)))
    robots = []
    for i in range(N):
        p = _planar(x[:, i])
        robots.append(
            SceneRobot(
                name=f"robot{i + 1}",
                joint_names=(f"robot{i + 1}_x", f"robot{i + 1}_y"),
                q=x[:, i],
                base=np.eye(4),
                tool=Poses(p, np.tile([1.0, 0.0, 0.0, 0.0], (len(p), 1))),
                point_radius_m=0.08 * radius,
            )
        )
    bodies = []
    if "x_c" in tr:
        xc = tr["x_c"]  # (θ, x, y)
        bodies.append(
            SceneBody(
                "load",
                "cylinder",
                (radius, 0.1 * radius),
                Poses(_planar(xc[:, 1:3]), _about_z(xc[:, 0])),
            )
        )
    forces = []
    for name, kind, sig in (
        ("force on the load", "true", "f"),
        ("sensor reading", "measured", "f_meas"),
        ("squeeze setpoint", "desired", "f_des"),
        ("PD force", "measured", "g"),
    ):
        if sig in tr:
            f = tr[sig].reshape(len(tr.t), N, 2)
            for i in range(N):
                forces.append(
                    SceneForce(f"robot{i + 1} {name}", kind, robots[i].tool.p, _planar(f[:, i]), i)
                )
    paths = []
    if "x_c_des" in tr:
        paths.append(ScenePath("desired load path", _planar(tr["x_c_des"][:, 1:3])))
    elif ident and "x_des" in tr:
        xd = tr["x_des"].reshape(len(tr.t), N, 2)
        paths += [ScenePath(f"robot{i + 1} setpoints", _planar(xd[:, i])) for i in range(N)]
    return Scene(
        name=str(tr.attrs.get("scenario", "run")),
        t=tr.t,
        robots=robots,
        bodies=bodies,
        forces=forces,
        paths=paths,
        planar=True,
    )
