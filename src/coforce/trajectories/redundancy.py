"""The desired joint motion of an arm with more joints than its task has coordinates.

Task coordinates y (``orientation``):
    "full"    the tool pose: position p and orientation R (6)
    "normal"  the tool position and the tool axis z = R e_z (5: rotation about z is free);
              the surface tasks put z along the surface's inward normal
    "free"    the tool position only (3)

The start q_d(0) comes from pin-pink (differential inverse kinematics on Pinocchio, with a frame
task, a posture task towards the rest posture and the joint limits), polished by Newton steps to
1e-12. After it, the motion is resolved at the acceleration level and integrated (RK4 at the grid
step), so q̇_d and q̈_d are continuous and the task is followed exactly in acceleration:

    ÿ_ref = ÿ_d + K_d (ẏ_d − ẏ) + K_p (y_d − y)                    (task, with drift feedback)
    q̈_d  = J⁺ (ÿ_ref − J̇ q̇_d) + N [k_p (q_rest − q_d) − k_d q̇_d + a_lim(q_d)],  N = I − J⁺J

J⁺ is the pseudo-inverse, damped near singular configurations (σ_min below ``sigma_damp``);
a_lim pushes each joint out of a band near its limits (quadratic in the depth, so q̈_d stays
continuous). A path that cannot be followed (task error above ``follow_tol`` as the damping
gives way, or a joint leaving its limits) is a :class:`ModelError` naming the time.

Why not pink along the path too: pink solves a velocity QP per step; its velocity switches
where a limit becomes active and it gives no acceleration, while the joint-space laws need q̈_d
continuous and consistent with the task's own acceleration (q̈_d enters the reference
acceleration of (A10)/(A19)).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from coforce.errors import ModelError
from coforce.models.robot import Robot
from coforce.models.vec3 import cross3, skew
from coforce.trajectories.task_sample import TaskSample

__all__ = ["ORIENTATIONS", "JointLimits", "Resolution", "posture_ik", "resolved_rows", "task_terms"]

#: task coordinates of each orientation mode
ORIENTATIONS = {"full": 6, "normal": 5, "free": 3}

#: samples whose task stages are evaluated as one block, for a task with ``block`` (chosen: a
#: chunk of coforce.trajectories.joint)
_AHEAD = 256


@dataclass(frozen=True)
class Resolution:
    """Gains of the redundancy resolution (all chosen; none comes from the papers)."""

    task_kp: float = 400.0  # K_p [1/s²]: drift feedback, critically damped at 20 rad/s (chosen)
    task_kd: float = 40.0  # K_d [1/s] (chosen)
    posture_kp: float = 4.0  # k_p [1/s²]: pull to the rest posture, 2 rad/s (chosen)
    posture_kd: float = 4.0  # k_d [1/s]: damps the self-motion (chosen)
    limit_band: float = 0.1  # band near each limit, fraction of the joint's range (chosen)
    limit_k: float = 200.0  # a_lim = limit_k·depth²/band [1/s²] (chosen)
    sigma_damp: float = 1e-2  # σ_min below which the pseudo-inverse is damped (chosen)
    damp_max: float = 1e-2  # the largest damping μ (chosen)
    follow_tol: float = 1e-6  # task error [m, rad] beyond which the path is not followed (chosen)


def task_terms(robot: Robot, data: pin.Data, q, dq, s, mode: str):
    """(e, ė, ÿ_d, J, J̇q̇) of the task ``mode`` at (q, q̇) for the task sample ``s`` (p, v, a, R,
    w, dw): e = y_d − y, ė = ẏ_d − ẏ, ÿ = J q̈ + J̇q̇. For "normal": y = (p, z), ż = ω × z, so
    J_z = −[z]× J_ω and z̈ = J_z q̈ − [z]× J̇_ω q̇ + ω × ż."""
    J6, dJ6 = robot.ee_jacobian6_rate(data, q, dq)
    M = data.oMf[robot.ee_id]
    p, R = M.translation, M.rotation
    nu, bias6 = J6 @ dq, dJ6 @ dq  # [v; ω], J̇q̇
    e_p, de_p = s.p - p, s.v - nu[:3]
    if mode == "free":
        return e_p, de_p, s.a, J6[:3], bias6[:3]
    if mode == "full":
        e = np.concatenate([e_p, pin.log3(s.R @ R.T)])
        return e, np.concatenate([de_p, s.w - nu[3:]]), np.concatenate([s.a, s.dw]), J6, bias6
    z, zd, w = R[:, 2], s.R[:, 2], nu[3:]
    Sz = skew(z)
    zdot, zd_dot = cross3(w, z), cross3(s.w, zd)
    zd_dd = cross3(s.dw, zd) + cross3(s.w, zd_dot)
    J = np.vstack([J6[:3], -Sz @ J6[3:]])
    bias = np.concatenate([bias6[:3], -Sz @ bias6[3:] + cross3(w, zdot)])
    return (
        np.concatenate([e_p, zd - z]),
        np.concatenate([de_p, zd_dot - zdot]),
        np.concatenate([s.a, zd_dd]),
        J,
        bias,
    )


def _pinv(J: np.ndarray, res: Resolution) -> tuple[np.ndarray, float]:
    """Damped pseudo-inverse J⁺ = V diag(σ/(σ² + μ²)) Uᵀ over the task's rank, and σ_min. The
    "normal" task's rows have rank 5 of 6: singular values below 1e-9 σ_max are its structure,
    not a singularity, and are left out."""
    U, S, Vt = np.linalg.svd(J, full_matrices=False)
    r = int(np.sum(S > 1e-9 * S[0]))
    U, S, Vt = U[:, :r], S[:r], Vt[:r]
    smin = float(S[-1])
    mu2 = 0.0
    if smin < res.sigma_damp:  # variable damping (chosen form: zero above sigma_damp)
        mu2 = (1.0 - (smin / res.sigma_damp) ** 2) * res.damp_max**2
    return (Vt.T * (S / (S * S + mu2))) @ U.T, smin


class JointLimits:
    """The arm's position limits: ``lo``, ``hi`` and which joints have them (finite, ordered)."""

    def __init__(self, robot: Robot):
        self.lo = robot.model.lowerPositionLimit.copy()
        self.hi = robot.model.upperPositionLimit.copy()
        lo, hi = self.lo, self.hi
        self.limited = np.isfinite(lo) & np.isfinite(hi) & (hi > lo) & (hi - lo < 1e6)

    def outside(self, q: np.ndarray) -> int | None:
        """The first joint (0-based) of ``q`` beyond its limits by more than 1e-9, or None."""
        bad = self.limited & ((q < self.lo - 1e-9) | (q > self.hi + 1e-9))
        return int(np.argmax(bad)) if np.any(bad) else None

    def clip(self, q: np.ndarray) -> np.ndarray:
        return np.where(self.limited, np.clip(q, self.lo, self.hi), q).astype(float)

    def range_text(self, j: int) -> str:
        return f"[{self.lo[j]:.4g}, {self.hi[j]:.4g}] rad"


class _LimitPush:
    """a_lim(q): within the band b of a limit, limit_k·depth²/b away from it (C¹ in q)."""

    def __init__(self, limits: JointLimits, res: Resolution):
        lo, hi, limited = limits.lo, limits.hi, limits.limited
        b = np.where(limited, res.limit_band * (hi - lo), 1.0)
        self.inner_lo = np.where(limited, lo + b, -np.inf)  # the band's inner edges
        self.inner_hi = np.where(limited, hi - b, np.inf)
        self.k = res.limit_k / b

    def __call__(self, q: np.ndarray) -> np.ndarray:
        d_lo = np.maximum(self.inner_lo - q, 0.0)
        d_hi = np.maximum(q - self.inner_hi, 0.0)
        return self.k * (d_lo * d_lo - d_hi * d_hi)


def posture_ik(
    robot: Robot,
    sample,
    mode: str,
    *,
    q_guess: np.ndarray,
    q_rest: np.ndarray,
    tol: float = 1e-12,
    max_iter: int = 300,
) -> np.ndarray:
    """q with the tool at the task sample, near the rest posture, within the joint limits:
    pink's differential IK (frame task; posture task towards q_rest, weight 1e-3, chosen;
    configuration limits), then Newton steps Δq = J⁺e to ``tol``."""
    import pink
    from pink.limits import ConfigurationLimit
    from pink.tasks import FrameTask, PostureTask

    model = robot.model
    limits = JointLimits(robot)
    q = limits.clip(np.asarray(q_guess, float))
    conf = pink.Configuration(model, model.createData(), q)
    ori = {"full": 1.0, "normal": [1.0, 1.0, 0.0], "free": 0.0}[mode]  # local axes: z free
    # gain 0.5 (chosen): half a Newton step per iteration, a path that stays near the posture
    frame = FrameTask(robot.ee_frame, position_cost=1.0, orientation_cost=ori, gain=0.5)
    R = sample.R if sample.R is not None else np.eye(3)
    frame.set_target(pin.SE3(np.asarray(R, float), np.asarray(sample.p, float)))
    posture = PostureTask(cost=1e-3)
    posture.set_target(np.asarray(q_rest, float))
    qp_limits = [ConfigurationLimit(model)]
    data = robot.new_data()
    zero = np.zeros(robot.n)
    err = np.inf
    from pink.exceptions import NoSolutionFound

    for _ in range(max_iter):
        try:
            v = pink.solve_ik(conf, [frame, posture], 1.0, solver=_qp_solver(), limits=qp_limits)
        except NoSolutionFound:  # the limits leave no step: out of reach within them
            raise ModelError(
                f"inverse kinematics of {robot.name} found no step towards the task's start at "
                f"position {np.round(np.asarray(sample.p), 4).tolist()} m within the joint "
                "limits: unreachable"
            ) from None
        conf.integrate_inplace(v, 1.0)
        e = task_terms(robot, data, conf.q, zero, sample, mode)[0]
        err_new = float(np.max(np.abs(e)))
        if err_new < 1e-6 or abs(err - err_new) < 1e-14:
            err = err_new
            break
        err = err_new
    q = conf.q.copy()
    for _ in range(50):  # Newton polish (min-norm steps keep the posture pink found)
        e, _, _, J, _ = task_terms(robot, data, q, zero, sample, mode)
        err = float(np.max(np.abs(e)))
        if err < tol:
            break
        q = q + _pinv(J, Resolution(sigma_damp=0.0))[0] @ e
    if not err < max(tol, 1e-10):
        raise ModelError(
            f"inverse kinematics of {robot.name} did not reach the task's start (residual "
            f"{err:.3g}) at position {np.round(np.asarray(sample.p), 4).tolist()} m: unreachable "
            "within the joint limits, or singular"
        )
    j = limits.outside(q)
    if j is not None:
        raise ModelError(
            f"the task's start needs joint {j + 1} of {robot.name} outside its limits "
            f"{limits.range_text(j)} (q = {q[j]:.4g} rad)"
        )
    return q


def _qp_solver() -> str:
    import qpsolvers

    for name in ("daqp", "quadprog", "proxqp", "osqp"):  # chosen order: small dense QPs
        if name in qpsolvers.available_solvers:
            return name
    raise ModelError("pin-pink needs a QP solver: pip install daqp")


def resolved_rows(
    robot: Robot,
    task: Callable,
    mode: str,
    *,
    dt_s: float,
    count: int,
    q0: np.ndarray,
    q_rest: np.ndarray,
    res: Resolution = Resolution(),
) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The rows (q_d, q̇_d, q̈_d) at t = k·dt_s, k < count, from q_d(0) = q0 (on the task): the
    resolution of the module docstring integrated by RK4 with step dt_s; q̇_d(0) = J⁺ẏ_d(0)."""
    data = robot.new_data()
    limits = JointLimits(robot)
    push = _LimitPush(limits, res)
    q_rest = np.asarray(q_rest, float)
    n = robot.n
    eye = np.eye(n)

    memo: list = [None, None]  # the last (t, task(t)): RK4 asks each instant twice

    ahead: dict = {}  # task samples of the block ahead, by their time (a task with ``block``)
    block = getattr(task, "block", None)

    def task_at(t):
        s = ahead.pop(t, None)
        return task(t) if s is None else s

    def look_ahead(k0):
        """The task at the RK4 stages' times of samples k0 … k0 + BLOCK − 1, t + h/2 and t + h
        with t = k·h (the same floats as the loop's), evaluated as one block."""
        ahead.clear()
        ts = np.arange(k0, min(count, k0 + _AHEAD)) * dt_s
        times = np.concatenate([ts + 0.5 * dt_s, ts + dt_s])
        b = block(times)
        rows = zip(*(getattr(b, f) for f in ("p", "v", "a")))
        if b.R is None:
            ahead.update((t, TaskSample(*r)) for t, r in zip(times.tolist(), rows))
        else:
            more = zip(b.R, b.w, b.dw)
            ahead.update((t, TaskSample(*r, *m)) for t, r, m in zip(times.tolist(), rows, more))

    def accel(t, q, dq, check=False):
        if memo[0] != t:
            memo[0], memo[1] = t, task_at(t)
        s = memo[1]
        e, de, ydd, J, bias = task_terms(robot, data, q, dq, s, mode)
        Jp, smin = _pinv(J, res)
        if check:
            err = float(np.max(np.abs(e)))
            if not err <= res.follow_tol:
                raise ModelError(
                    f"the desired path of {robot.name} cannot be followed at t = {t:.4g} s: task "
                    f"error {err:.3g} (σ_min of the task Jacobian {smin:.2g}: near a singular "
                    "configuration, or out of reach within the joint limits)"
                )
        y_ref = ydd + res.task_kd * de + res.task_kp * e
        null = res.posture_kp * (q_rest - q) - res.posture_kd * dq
        null = null + push(q)
        return Jp @ (y_ref - bias) + (eye - Jp @ J) @ null

    q = np.asarray(q0, float).copy()
    s0 = task(0.0)
    _, de0, _, J0, _ = task_terms(robot, data, q, np.zeros(n), s0, mode)
    dq = _pinv(J0, res)[0] @ de0  # ẏ_d(0) (ẏ = 0 at q̇ = 0)
    h = dt_s
    a = accel(0.0, q, dq, check=True)
    for k in range(count):
        t = k * h
        if block is not None and k % _AHEAD == 0:
            look_ahead(k)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) and np.all(np.isfinite(a))):
            raise ModelError(
                f"the desired joint motion of {robot.name} is not finite at t = {t:.4g} s"
            )
        j = limits.outside(q)
        if j is not None:
            raise ModelError(
                f"the desired joint motion of {robot.name} leaves joint {j + 1}'s limits "
                f"{limits.range_text(j)} at t = {t:.4g} s (q_d = {q[j]:.4g} rad): the "
                "task needs it; move the task or choose another rest posture"
            )
        yield q.copy(), dq.copy(), a.copy()
        if k == count - 1:
            return
        # RK4 on (q, q̇) with q̈ = accel; the last stage's start is the next row's q̈ (FSAL-like)
        k1v, k1a = dq, a
        k2v = dq + 0.5 * h * k1a
        k2a = accel(t + 0.5 * h, q + 0.5 * h * k1v, k2v)
        k3v = dq + 0.5 * h * k2a
        k3a = accel(t + 0.5 * h, q + 0.5 * h * k2v, k3v)
        k4v = dq + h * k3a
        k4a = accel(t + h, q + h * k3v, k4v)
        q = q + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        dq = dq + h / 6 * (k1a + 2 * k2a + 2 * k3a + k4a)
        a = accel(t + h, q, dq, check=True)
