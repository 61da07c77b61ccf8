"""Inverse kinematics by Newton's method on the end-effector pose (or position only)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from coforce.errors import ModelError
from coforce.models.robot import Robot

__all__ = ["solve_ik"]


def solve_ik(
    robot: Robot,
    data: pin.Data,
    q0: np.ndarray,
    p_des: np.ndarray,
    R_des: np.ndarray | None = None,
    *,
    tol: float = 1e-12,
    max_iter: int = 50,
) -> np.ndarray:
    """Joint angles placing the end-effector at ``p_des`` (and orientation ``R_des``).

    Newton steps ``Δq = J⁺ e`` with the world-aligned Jacobian; ``e = [p_des − p;
    log(R_des Rᵀ)]`` (6-D) or the position error only (3-D). Raises :class:`ModelError`
    if it does not converge (unreachable target or singular arm).
    """
    q = np.array(q0, float)
    for _ in range(max_iter):
        J6 = robot.ee_jacobian6(data, q)
        M = pin.updateFramePlacement(robot.model, data, robot.ee_id)
        e_p = p_des - M.translation
        if R_des is None:
            e, J = e_p, J6[:3]
        else:
            e, J = np.concatenate([e_p, pin.log3(R_des @ M.rotation.T)]), J6
        err = float(np.max(np.abs(e)))
        if err < tol:
            return q
        dq = np.linalg.lstsq(J, e, rcond=None)[0]
        step = float(np.max(np.abs(dq)))
        if step > 0.5:  # damp long steps far from the solution
            dq *= 0.5 / step
        q = q + dq
    raise ModelError(
        f"inverse kinematics did not converge (residual {err:.3g} after {max_iter} steps) for target "
        f"position {np.round(p_des, 4).tolist()} m: unreachable or singular"
    )
