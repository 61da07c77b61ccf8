"""Geometry the kinds' scenes share (coforce.results.scene): an arm's tool poses along a run,
a patch of a user surface as a triangle mesh, and a run's sample times thinned for drawing."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from coforce.models.robot import Robot
from coforce.models.surfaces import Surface
from coforce.results.scene import Poses, SceneRobot, SceneSurface

__all__ = ["arm_robot", "frame_poses", "surface_patch", "thin", "joint_names"]

#: at most this many surface meshes per second of run time (chosen: smooth enough to see a
#: surface tilt at 0.5 Hz, small enough for a browser and a bag, and a 20 s run's meshes in
#: well under a second)
SURFACE_RATE_HZ = 10.0


def joint_names(robot: Robot) -> tuple[str, ...]:
    """The moving joints' names, in the order of q's entries."""
    m = robot.model
    return tuple(m.names[j] for j in range(1, m.njoints))


def frame_poses(robot: Robot, q: np.ndarray, base: pin.SE3 | None = None, frame_id=None) -> Poses:
    """The poses of a frame (default: the tool) along q (K, n), in world axes (base applied)."""
    model, data = robot.model, robot.new_data()
    fid = robot.ee_id if frame_id is None else frame_id
    base = pin.SE3.Identity() if base is None else base
    q = np.asarray(q, float).reshape(len(q), -1)
    p, R = np.empty((len(q), 3)), np.empty((len(q), 3, 3))
    for k, qk in enumerate(q):
        pin.framesForwardKinematics(model, data, qk)
        M = base * data.oMf[fid]
        p[k], R[k] = M.translation, M.rotation
    return Poses.from_matrices(p, R)


def arm_robot(
    name: str, robot: Robot, q: np.ndarray, *, base: pin.SE3 | None = None, dq=None, tau=None
) -> SceneRobot:
    """A SceneRobot of an arm: its joints, its tool's poses along q, its model."""
    base = pin.SE3.Identity() if base is None else base
    return SceneRobot(
        name=name,
        joint_names=joint_names(robot),
        q=np.asarray(q, float),
        base=np.asarray(base.homogeneous, float),
        tool=frame_poses(robot, q, base),
        robot=robot,
        dq=None if dq is None else np.asarray(dq, float),
        tau=None if tau is None else np.asarray(tau, float),
    )


def thin(t: np.ndarray, rate_hz: float = SURFACE_RATE_HZ) -> np.ndarray:
    """Indices into ``t`` (ascending) at least ``1/rate_hz`` s apart, the first and the last
    sample included (the last takes the place of a kept sample less than half a step before
    it): the surface meshes' times, and the viewer's frames."""
    t = np.asarray(t, float)
    if len(t) == 0:
        return np.zeros(0, int)
    step = 1.0 / rate_hz
    keep = [0]
    for k in range(1, len(t)):
        if t[k] - t[keep[-1]] >= step - 1e-12:
            keep.append(k)
    if keep[-1] != len(t) - 1:
        if len(keep) > 1 and t[-1] - t[keep[-1]] < 0.5 * step:
            keep[-1] = len(t) - 1
        else:
            keep.append(len(t) - 1)
    return np.asarray(keep, int)


def _tangents(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, a)
    u /= np.linalg.norm(u)
    return u, np.cross(n, u)


def surface_patch(
    surface: Surface,
    times: np.ndarray,
    centre: np.ndarray,
    half_m: float,
    *,
    grid: int = 11,
    row: int = 0,
    name: str = "surface",
) -> SceneSurface:
    """Constraint ``row`` of a surface φ(x, t) = 0 near ``centre`` as a triangle mesh at each
    of ``times``: a square grid of side 2·half_m in the tangent plane at the point of the
    surface nearest ``centre`` at the first time, each vertex moved onto φ = 0 along the
    gradient (Newton steps, x ← x − φ ∇φ/|∇φ|², until |φ| < 1e-9 m or a step below 0.1 mm,
    after which the error is of the order of the curvature times the step squared); at each
    later time every vertex starts from where it was (one step, mostly). Any user surface
    works; a vertex that does not land (20 steps: the grid left the surface, e.g. beyond a
    sphere's rim) is put at the patch's centre, so its triangles collapse and are not drawn."""
    times = np.asarray(times, float).reshape(-1)
    s = np.linspace(-half_m, half_m, grid)
    verts = np.empty((len(times), grid * grid, 3))
    frames_p, frames_R = np.empty((len(times), 3)), np.empty((len(times), 3, 3))
    zero = np.zeros(3)
    fused = type(surface).evaluate is not Surface.evaluate  # one call for φ and ∇φ

    def terms(x: np.ndarray, t: float) -> tuple[float, np.ndarray]:
        if fused:
            phi, g = surface.evaluate(x, zero, t)[:2]
        else:
            phi, g = surface.phi(x, t), surface.grad_x(x, t)
        return float(np.atleast_1d(phi)[row]), np.atleast_2d(g)[row]

    def land(x: np.ndarray, t: float) -> tuple[np.ndarray, bool]:
        for _ in range(20):
            phi, g = terms(x, t)
            gg = float(g @ g)
            if not np.isfinite(phi) or gg < 1e-24:
                return x, False
            if abs(phi) < 1e-9:
                return x, True
            step = phi * g / gg
            x = x - step
            if float(step @ step) < 1e-8:
                return x, True
        return x, False

    start = None
    for k, t in enumerate(times):
        c, _ = land(np.asarray(centre, float) if k == 0 else frames_p[k - 1], t)
        g = terms(c, t)[1]
        n = g / np.linalg.norm(g)
        u, v = _tangents(n)
        frames_p[k], frames_R[k] = c, np.column_stack([u, v, n])
        if start is None:
            start = [c + a * u + b * v for a in s for b in s]
        landed = []
        for i, x0 in enumerate(start):
            x, ok = land(x0, t)
            verts[k, i] = x if ok else c
            landed.append(x if ok else x0)
        start = landed
    faces = []
    for i in range(grid - 1):
        for j in range(grid - 1):
            a, b, c_, d = i * grid + j, i * grid + j + 1, (i + 1) * grid + j, (i + 1) * grid + j + 1
            faces += [(a, c_, b), (b, c_, d)]
    return SceneSurface(
        name=name,
        t=times,
        vertices=verts,
        faces=np.asarray(faces, int),
        frame=Poses.from_matrices(frames_p, frames_R),
    )
