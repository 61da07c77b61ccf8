"""Shared desired motion of cooperating arms (Liu & Arimoto 1996, Sec. 6): an object path →
every arm's q_di by inverse kinematics, with p_di = J_φi(q_d) q̇_di, ṗ_di and P_di = ∫ p_di
(A33), and Σ p_di = 0 checked (A34).

The object frame is arm 0's end-effector frame at the reference configuration; the path moves
it by a translation p(t) (world) at constant orientation (chosen: the scenarios so far carry
the object without turning it). Arm j's end-effector target is then p_0(t) + R_0 d_j, R_0 R_0j.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin

from coforce.control.cooperation import ArmPlan
from coforce.errors import ConstraintError, ModelError
from coforce.sim.multiarm import ClosedChain

__all__ = ["cooperative_plans", "ik_arm"]


def ik_arm(
    chain: ClosedChain,
    i: int,
    q0: np.ndarray,
    p: np.ndarray,
    R: np.ndarray,
    *,
    tol: float = 1e-12,
    max_iter: int = 50,
) -> np.ndarray:
    """Newton IK of arm i's end-effector to (p, R) in the world, on the chain's constrained rows."""
    rows = chain.rows
    q = np.array(q0, float)
    for _ in range(max_iter):
        ee = chain.ee(i, q, np.zeros_like(q))
        e = np.concatenate([p - ee.p, pin.log3(R @ ee.R.T)])[rows]
        if np.max(np.abs(e)) < tol:
            return q
        q = q + np.linalg.lstsq(ee.J[rows], e, rcond=None)[0]
    raise ModelError(
        f"inverse kinematics of arm {i} did not converge (residual {np.max(np.abs(e)):.3g})"
    )


def cooperative_plans(
    chain: ClosedChain,
    q_ref: list[np.ndarray],
    path: Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]],
    *,
    duration_s: float,
    dt_s: float,
    f_d: np.ndarray,
) -> list[ArmPlan]:
    """Per-arm plans for an object translation ``path(t) -> (offset, velocity, acceleration)`` (3,)."""
    L = len(chain.mounts)
    ref = [chain.ee(i, q, np.zeros_like(q)) for i, q in enumerate(q_ref)]
    K = int(round(duration_s / dt_s)) + 1
    out = {
        k: [np.zeros((K, chain.mounts[i].robot.n)) for i in range(L)] for k in ("q", "dq", "ddq")
    }
    p, pdot = [np.zeros((K, chain.m)) for _ in range(L)], [np.zeros((K, chain.m)) for _ in range(L)]
    q_prev = [np.array(q, float) for q in q_ref]
    rows = chain.rows
    for k in range(K):
        off, v, a = path(k * dt_s)
        for i in range(L):
            qi = ik_arm(chain, i, q_prev[i], ref[i].p + off, ref[i].R)
            ee = chain.ee(i, qi, np.zeros_like(qi))
            Js = ee.J[rows]
            if abs(np.linalg.det(Js @ Js.T)) < 1e-12:
                raise ModelError(f"arm {i} passes a singular configuration at t = {k * dt_s:.4g} s")
            V6, A6 = np.concatenate([v, np.zeros(3)]), np.concatenate([a, np.zeros(3)])
            dq = np.linalg.lstsq(Js, V6[rows], rcond=None)[0]
            eed = chain.ee(i, qi, dq)
            ddq = np.linalg.lstsq(Js, A6[rows] - eed.Jdot_dq[rows], rcond=None)[0]
            B, Bd = chain.own_block(i, qi, dq)
            out["q"][i][k], out["dq"][i][k], out["ddq"][i][k] = qi, dq, ddq
            p[i][k] = B @ dq  # p_di = J_φi(q_d) q̇_di (A33)
            pdot[i][k] = B @ ddq + Bd @ dq
            q_prev[i] = qi
    total = sum(p)
    if np.max(np.abs(total)) > 1e-8 * max(1.0, max(np.max(np.abs(x)) for x in p)):
        raise ConstraintError(
            f"the desired trajectories are not consistent: max |Σ p_di| = {np.max(np.abs(total)):.3g} (A34)"
        )
    plans = []
    for i in range(L):
        P = np.zeros_like(p[i])
        P[1:] = np.cumsum(
            0.5 * dt_s * (p[i][1:] + p[i][:-1]), axis=0
        )  # P_di = ∫ p_di (trapezoid rule)
        plans.append(
            ArmPlan(
                dt_s=dt_s,
                q=out["q"][i],
                dq=out["dq"][i],
                ddq=out["ddq"][i],
                p=p[i],
                pdot=pdot[i],
                P=P,
                f_d=np.asarray(f_d, float),
            )
        )
    return plans
