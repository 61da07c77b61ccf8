"""Task-space desired motions and their conversion to joint space.

A *task* is a callable ``task(t) -> TaskSample`` giving the desired end-effector position,
velocity and acceleration (world frame) and optionally orientation, angular velocity and
angular acceleration. :func:`joint_trajectory` turns it into q_d, q̇_d, q̈_d by inverse
kinematics at every grid point, with q̇_d = J⁻¹ V_d and q̈_d = J⁻¹ (A_d − J̇ q̇_d).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from coforce.errors import ModelError
from coforce.models.robot import Robot
from coforce.models.surfaces import TiltingPlane
from coforce.trajectories.ik import solve_ik
from coforce.trajectories.joint import DesiredTrajectory

__all__ = ["TaskSample", "circle_on_tilting_plane", "joint_trajectory"]


@dataclass(frozen=True, slots=True)
class TaskSample:
    p: np.ndarray  # (3,) position [m]
    v: np.ndarray  # (3,) velocity [m/s]
    a: np.ndarray  # (3,) acceleration [m/s²]
    R: np.ndarray | None = None  # (3, 3) orientation, world ← tool
    w: np.ndarray | None = None  # (3,) angular velocity, world axes [rad/s]
    dw: np.ndarray | None = None  # (3,) angular acceleration [rad/s²]


def circle_on_tilting_plane(
    plane: TiltingPlane,
    *,
    radius_m: float,
    omega_rad_s: float,
    phase_rad: float = 0.0,
    orient: bool = True,
) -> Callable[[float], TaskSample]:
    """The paper's task (Liu & Arimoto 1996, Sec. 7): a circle of radius r about the plane's
    centre, in the moving plane, traced at angular velocity ω.

        x_d(t) = c + r (cos θ · u(α) + sin θ · b),  θ = ω t + θ0,
        u(α) = dn/dα (in-plane, ⟂ b),  b = n0 × b0 (the tilt axis, in-plane).

    Tool orientation (chosen): the tool z axis points into the surface (−n) and rotates
    with the plane; at α = 0 the tool axes are (b0, −n0×b0, −n0), i.e. for the paper's
    plane the world frame turned by π about y.
    """
    c = np.asarray(plane.center, float)
    n0, b0 = np.asarray(plane.n0, float), np.asarray(plane.b0, float)
    axis = np.cross(n0, b0)  # the plane tilts about this in-plane axis
    R_tool0 = np.column_stack([b0, -axis, -n0])  # tool frame at α = 0: z = −n0, x = b0

    def task(t: float) -> TaskSample:
        n, dn, ddn = plane.normal(t)
        al, ald, aldd = plane.alpha(t)
        # u(α) = dn/dα = −sin α n0 + cos α b0; du/dα = −n
        ua = -np.sin(al) * n0 + np.cos(al) * b0
        du = ald * (-n)
        ddu = aldd * (-n) - ald * dn
        th = omega_rad_s * t + phase_rad
        w_ = omega_rad_s
        ct, st = np.cos(th), np.sin(th)
        p = c + radius_m * (ct * ua + st * axis)
        v = radius_m * (-w_ * st * ua + ct * du + w_ * ct * axis)
        a = radius_m * (-w_ * w_ * ct * ua - 2 * w_ * st * du + ct * ddu - w_ * w_ * st * axis)
        if not orient:
            return TaskSample(p, v, a)
        # n(α) = R_axis(α) n0, since axis × n0 = b0: the plane turns by α about `axis`
        ang = al
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        Rax = np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K
        return TaskSample(p, v, a, R=Rax @ R_tool0, w=ald * axis, dw=aldd * axis)

    return task


def joint_trajectory(
    robot: Robot,
    task: Callable[[float], TaskSample],
    *,
    duration_s: float,
    dt_s: float,
    q_guess: np.ndarray,
    f_d: np.ndarray,
) -> DesiredTrajectory:
    """Sample ``task`` on a grid of step ``dt_s`` and solve for q_d, q̇_d, q̈_d.

    The task dimension (6 with orientation, 3 without) must equal the number of joints.
    """
    data = robot.new_data()
    first = task(0.0)
    dim = 3 if first.R is None else 6
    if robot.n != dim:
        raise ModelError(
            f"robot {robot.name!r} has {robot.n} joints but the task has {dim} dimensions; they must be equal"
        )
    K = int(round(duration_s / dt_s)) + 1
    Q, DQ, DDQ = (np.empty((K, robot.n)) for _ in range(3))
    q = np.asarray(q_guess, float)
    for k in range(K):
        s = task(k * dt_s)
        q = solve_ik(robot, data, q, s.p, s.R)
        J6, dJ6 = robot.ee_jacobian6_rate(data, q, np.zeros(robot.n))
        if dim == 3:
            J = J6[:3]
            V, A = s.v, s.a
        else:
            J = J6
            V, A = np.concatenate([s.v, s.w]), np.concatenate([s.a, s.dw])
        sv = np.linalg.svd(J, compute_uv=False)
        if sv[-1] < 1e-4 * sv[0]:
            raise ModelError(
                f"desired trajectory passes a singular configuration at t = {k * dt_s:.4g} s (σ_min/σ_max = {sv[-1] / sv[0]:.2g})"
            )
        dq = np.linalg.solve(J, V)
        _, dJ6 = robot.ee_jacobian6_rate(data, q, dq)
        dJ = dJ6[:3] if dim == 3 else dJ6
        Q[k], DQ[k], DDQ[k] = q, dq, np.linalg.solve(J, A - dJ @ dq)
    F = np.broadcast_to(np.asarray(f_d, float), (K, len(np.atleast_1d(f_d)))).copy()
    return DesiredTrajectory(dt_s=dt_s, q=Q, dq=DQ, ddq=DDQ, f=F)
