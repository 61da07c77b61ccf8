"""Task-space desired motions and their conversion to joint space.

A *task* is a callable ``task(t) -> TaskSample`` giving the desired end-effector position,
velocity and acceleration (world frame) and optionally orientation, angular velocity and
angular acceleration. :func:`joint_trajectory` turns it into q_d, q̇_d, q̈_d, solved in chunks
ahead of the controller: by inverse kinematics at every grid point for an arm with as many
joints as task coordinates, by a redundancy resolution for an arm with more.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from coforce.errors import ModelError
from coforce.models.robot import Robot
from coforce.models.surfaces import TiltingPlane
from coforce.trajectories import ik_kernels
from coforce.trajectories.ik import IK_MAX_ITER, IK_TOL, ik_backend, not_converged
from coforce.trajectories.joint import CHUNK_SAMPLES, ChunkedTrajectory
from coforce.trajectories.redundancy import ORIENTATIONS, JointLimits, posture_ik, resolved_rows
from coforce.trajectories.task_sample import TaskSample

__all__ = ["TaskSample", "circle_on_tilting_plane", "common_period", "joint_trajectory"]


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

    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    own_normal = type(plane).normal is TiltingPlane.normal

    def at(t, al, ald, aldd, n, dn) -> TaskSample:
        """The task at t, from α, α̇, α̈ and n, ṅ of the plane: floats and (3,) arrays, or a
        block of K times, (K, 1) and (K, 3) (each field then with a leading axis of K)."""
        # u(α) = dn/dα = −sin α n0 + cos α b0; du/dα = −n
        sa, ca = np.sin(al), np.cos(al)
        ua = -sa * n0 + ca * b0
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
        s3, c3 = np.asarray(sa)[..., None], np.asarray(1 - ca)[..., None]
        Rax = np.eye(3) + s3 * K + (c3 * K) @ K
        return TaskSample(p, v, a, R=Rax @ R_tool0, w=ald * axis, dw=aldd * axis)

    def task(t: float) -> TaskSample:
        n, dn, _ = plane.normal(t)
        return at(t, *plane.alpha(t), n, dn)

    def block(ts) -> TaskSample:
        """The task at the times ``ts`` (K,): each field with a leading axis of K samples."""
        ts = np.asarray(ts, float).reshape(-1, 1)
        al, ald, aldd = np.array([plane.alpha(t) for t in ts[:, 0]]).reshape(-1, 3).T[:, :, None]
        if own_normal:  # (A38) n(α) = cos α n0 + sin α b0, ṅ = α̇ dn/dα (TiltingPlane.normal)
            ca, sa = np.cos(al), np.sin(al)
            n, dn = ca * n0 + sa * b0, ald * (ca * b0 - sa * n0)
        else:  # a plane of one's own: its normal
            n, dn = (np.array(x) for x in zip(*(plane.normal(t)[:2] for t in ts[:, 0])))
        return at(ts, al, ald, aldd, n, dn)

    task.block = block
    return task


def common_period(*omegas_rad_s: float, max_multiple: int = 12) -> float | None:
    """The least common period [s] of sinusoids of these angular frequencies (zeros ignored),
    when their periods have a common multiple within ``max_multiple`` of each (chosen: 12);
    None otherwise (or when all are zero: constant)."""
    periods = [2 * math.pi / abs(w) for w in omegas_rad_s if w != 0 and math.isfinite(w)]
    if not periods:
        return None
    P = periods[0]
    for p in periods[1:]:
        for m in range(1, max_multiple + 1):
            n = round(m * P / p)
            if 1 <= n <= max_multiple and abs(m * P - n * p) <= 1e-12 * m * P:
                P = m * P
                break
        else:
            return None
    return P


def joint_trajectory(
    robot: Robot,
    task: Callable[[float], TaskSample],
    *,
    duration_s: float,
    dt_s: float,
    q_guess: np.ndarray,
    f_d: np.ndarray | Callable[[float], np.ndarray],
    orientation: str | None = None,
    q_rest: np.ndarray | None = None,
    period_s: float | None = None,
    chunk: int = CHUNK_SAMPLES,
    q_start: np.ndarray | None = None,
    inner_loop: str = "auto",
) -> ChunkedTrajectory:
    """The desired joint trajectory of ``task`` on a grid of step ``dt_s``, solved in chunks as
    the run reaches them (the first one now, so the start's errors show at build time).

    ``orientation`` ("full", "normal", "free"; default "full" when the task gives R, else
    "free") sets the task's coordinates. An arm with as many joints as those coordinates ("full"
    on 6, "free" on 3): inverse kinematics at every sample (Newton from the previous one), with
    q̇_d = J⁻¹ V_d and q̈_d = J⁻¹ (A_d − J̇ q̇_d). An arm with more: the redundancy resolution of
    coforce.trajectories.redundancy (start by pin-pink near ``q_rest``, default ``q_guess``).
    ``period_s``: the task repeats with this period (a square arm's joint motion then repeats
    too; checked on the first period before it is reused). ``q_start``: a redundant arm's q_d(0)
    already solved for this task and rest posture (e.g. by another grid's trajectory).
    ``inner_loop``: the square arm's path, as the plant's ("auto": compiled when it can)."""
    mode = orientation or ("free" if task(0.0).R is None else "full")
    if mode not in ORIENTATIONS:
        raise ModelError(f"orientation must be one of {', '.join(ORIENTATIONS)}, got {mode!r}")
    dim = ORIENTATIONS[mode]
    if robot.n < dim:
        raise ModelError(
            f"{robot.name} has {robot.n} joints, fewer than the {dim} coordinates of a task with "
            f"orientation {mode!r}"
        )
    K = int(round(duration_s / dt_s)) + 1
    q_guess = np.asarray(q_guess, float)
    f = f_d if callable(f_d) else np.atleast_1d(np.asarray(f_d, float))
    period = None
    if robot.n == dim and mode != "normal":

        def source():
            return _square_rows(robot, task, dim, dt_s, K, q_guess, inner_loop)

        if period_s is not None and period_s > 0:
            P = period_s / dt_s
            if abs(P - round(P)) < 1e-9 * max(1.0, P):
                period = int(round(P))
    else:
        rest = q_guess if q_rest is None else np.asarray(q_rest, float)
        q0 = (
            posture_ik(robot, task(0.0), mode, q_guess=q_guess, q_rest=rest)
            if q_start is None
            else np.asarray(q_start, float)
        )

        def source():
            return resolved_rows(robot, task, mode, dt_s=dt_s, count=K, q0=q0, q_rest=rest)

    traj = ChunkedTrajectory(dt_s, K, source, f=f, chunk=chunk, period=period)
    traj.at(0.0)  # the first chunk: the start's errors at build time
    return traj


#: task samples solved at once by the square arm's kernel (chosen: a chunk of the trajectory,
#: so each chunk is one call)
BLOCK_SAMPLES = CHUNK_SAMPLES


def task_block(task, ts: np.ndarray, m: int):
    """(P, V, A, R, W, dW, exc): the task at the times ``ts`` (K,) as arrays with a leading
    axis of samples (R, W, dW zeros when m = 3). A task with a ``block(ts)`` method (the
    built-in ones) is evaluated once for all; any other time by time, and what it raises at
    the j-th time is returned as ``exc`` with the samples before it."""
    blk = getattr(task, "block", None)
    K = len(ts)
    if blk is not None:
        s = blk(ts)
        parts = [s.p, s.v, s.a]
        parts += (
            [s.R, s.w, s.dw]
            if m == 6
            else [np.zeros((K, 3, 3)), np.zeros((K, 3)), np.zeros((K, 3))]
        )
        return (*(np.ascontiguousarray(x, float) for x in parts), None)
    P, V, A, W, dW = (np.zeros((K, 3)) for _ in range(5))
    R = np.zeros((K, 3, 3))
    for j, t in enumerate(ts):
        try:
            s = task(float(t))
        except Exception as exc:  # noqa: BLE001 - raised again after the samples before it
            return P[:j], V[:j], A[:j], R[:j], W[:j], dW[:j], exc
        P[j], V[j], A[j] = s.p, s.v, s.a
        if m == 6:
            R[j], W[j], dW[j] = s.R, s.w, s.dw
    return P, V, A, R, W, dW, None


def _square_rows(
    robot: Robot,
    task,
    dim: int,
    dt_s: float,
    K: int,
    q_guess: np.ndarray,
    inner_loop: str = "auto",
    block: int = BLOCK_SAMPLES,
):
    """Rows of an arm with as many joints as task coordinates, solved ``block`` samples at a
    time by :func:`coforce.trajectories.ik_kernels.square_block` (Newton IK from the previous
    sample, q̇_d = J⁻¹ V_d, q̈_d = J⁻¹ (A_d − J̇ q̇_d); singular configurations,
    finiteness and joint limits checked); its failures become :class:`ModelError` at the
    sample that failed, after the rows before it."""
    kern, arm, _ = ik_backend(robot, inner_loop)
    limits = JointLimits(robot)
    lo, hi, limited = limits.lo, limits.hi, limits.limited.astype(np.int64)
    n = robot.n
    q = np.asarray(q_guess, float).copy()
    info = np.zeros(3)
    for k0 in range(0, K, block):
        ts = np.arange(k0, min(K, k0 + block)) * dt_s
        P, V, A, R, W, dW, exc = task_block(task, ts, dim)
        rows = len(P)
        Q, DQ, DDQ = np.empty((rows, n)), np.empty((rows, n)), np.empty((rows, n))
        status, kf = kern.square_block(
            arm, P, V, A, R, W, dW, dim, q, lo, hi, limited, IK_TOL, IK_MAX_ITER, Q, DQ, DDQ, info
        )
        for i in range(kf):
            yield Q[i], DQ[i], DDQ[i]
        if status != ik_kernels.OK:
            raise _failure(status, float(ts[kf]), P[kf], Q[kf], info, limits)
        if exc is not None:
            raise exc
        q = Q[-1].copy()


def _failure(status: int, t: float, p_des, q, info, limits: JointLimits) -> ModelError:
    """The error of a sample the square arm's kernel refused (status, info: see square_block)."""
    if status == ik_kernels.NO_CONVERGENCE:
        return not_converged(float(info[0]), p_des)
    if status == ik_kernels.SINGULAR:
        return ModelError(
            f"desired trajectory passes a singular configuration at t = {t:.4g} s (σ_min/σ_max = {info[1]:.2g})"
        )
    if status == ik_kernels.NONFINITE:
        return ModelError(
            f"the desired trajectory is not finite at t = {t:.4g} s (IK or its derivatives blew up)"
        )
    j = int(info[2])
    return ModelError(
        f"the desired trajectory leaves joint {j + 1}'s limits {limits.range_text(j)} "
        f"(q_d = {q[j]:.4g} rad at t = {t:.4g} s); choose another ik_guess_rad branch"
    )
