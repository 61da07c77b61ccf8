"""Inverse kinematics by Newton's method on the end-effector pose (or position only).

The iteration is :func:`coforce.trajectories.ik_kernels.newton` (one source for the Python and
the compiled path); :func:`ik_backend` chooses the path as the plant and the laws do
(``inner_loop``: "auto", "compiled", "python").
"""

from __future__ import annotations

from types import ModuleType

import numpy as np
import pinocchio as pin

from coforce.errors import ModelError
from coforce.models.rbd import PinocchioFrameArm
from coforce.models.robot import Robot
from coforce.trajectories import ik_kernels

__all__ = ["solve_ik", "ik_backend", "PinocchioIKArm", "IK_TOL", "IK_MAX_ITER"]

#: Newton stops when max|e| is below this [m, rad] (chosen: rounding of the pose)
IK_TOL = 1e-12
#: the most Newton steps before giving up (chosen)
IK_MAX_ITER = 50


class PinocchioIKArm(PinocchioFrameArm):
    """The Python path's arm of :mod:`~coforce.trajectories.ik_kernels`: the tool frame's
    ``frame(q, q̇)`` (x_E, R_E, J, J̇) and ``pose(q)`` (x_E, R_E, J), from Pinocchio (its own
    Data). Not a kernel: the Python path only."""

    def pose(self, q):
        model, data, fid = self._model, self._data, self._fid
        J = pin.computeFrameJacobian(model, data, q, fid, self._lwa)  # forward kinematics, J
        M = pin.updateFramePlacement(model, data, fid)
        return M.translation.copy(), M.rotation.copy(), J


def ik_backend(robot: Robot, inner_loop: str = "auto") -> tuple[ModuleType, object, str | None]:
    """``(kernels, A, why)``: the module of :mod:`~coforce.trajectories.ik_kernels` to run (itself
    or its compiled twin) and the arm argument of its kernels. ``inner_loop``: "compiled" (an
    error naming why when the arm or the machine can not), "python", or "auto" (compiled when it
    can; ``why`` says why not otherwise)."""
    from coforce.kernels import BACKENDS, compiled, why_unavailable
    from coforce.models.rbd import arm_arrays, pack_arm, unsupported

    if inner_loop not in BACKENDS:
        raise ModelError(f"inner_loop must be one of {', '.join(BACKENDS)}, got {inner_loop!r}")
    why = "inner_loop = 'python'"
    if inner_loop != "python":
        why = why_unavailable() or unsupported(robot)
        if why is None:
            return compiled("coforce.trajectories.ik_kernels"), pack_arm(arm_arrays(robot)), None
        if inner_loop == "compiled":
            raise ModelError(f"inner_loop = 'compiled' is not possible: {why}")
    return ik_kernels, PinocchioIKArm(robot), why


def not_converged(residual: float, p_des: np.ndarray, max_iter: int = IK_MAX_ITER) -> ModelError:
    return ModelError(
        f"inverse kinematics did not converge (residual {residual:.3g} after {max_iter} steps) for "
        f"target position {np.round(p_des, 4).tolist()} m: unreachable or singular"
    )


def solve_ik(
    robot: Robot,
    data: pin.Data | None,
    q0: np.ndarray,
    p_des: np.ndarray,
    R_des: np.ndarray | None = None,
    *,
    tol: float = IK_TOL,
    max_iter: int = IK_MAX_ITER,
) -> np.ndarray:
    """Joint angles placing the end-effector at ``p_des`` (and orientation ``R_des``).

    Newton steps ``J Δq = e`` with the world-aligned Jacobian (the least-squares step when J is
    not square); ``e = [p_des − p; log(R_des Rᵀ)]`` (6-D) or the position error only (3-D).
    Raises :class:`ModelError` if it does not converge (unreachable target or singular arm).
    The Python path (Pinocchio); ``data`` is not used (kept for the callers)."""
    m = 3 if R_des is None else 6
    R = np.eye(3) if R_des is None else np.asarray(R_des, float)
    p_des = np.asarray(p_des, float)
    q, _, err, status = ik_kernels.newton(
        PinocchioIKArm(robot), np.asarray(q0, float), p_des, R, m, tol, max_iter
    )
    if status != ik_kernels.OK:
        raise not_converged(err, p_des, max_iter)
    return q
