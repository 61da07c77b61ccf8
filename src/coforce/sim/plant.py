"""The constrained plant: an arm whose end-effector is held on a moving surface.

Dynamics (A4) with the constraint (A1) enforced as an index-1 DAE:

    H q̈ − J_φᵀ f = τ − (½Ḣ + C) q̇ − G                                 (A4)
    J_φ q̈        = ṗ − J̇_φ q̇ − 2α (J_φ q̇ − p) − β² φ                  (A2, differentiated)

The second row is φ̈ + 2αφ̇ + β²φ = 0 (Baumgarte drift stabilisation; φ̇ = J_φ q̇ − p).
The KKT system is solved by its Schur complement: with D = J_φ H⁻¹ J_φᵀ,

    f  = D⁻¹ (rhs − J_φ H⁻¹ (τ − C q̇ − G)),     q̈ = H⁻¹ (τ − C q̇ − G + J_φᵀ f).

The integrator step ``dt_s`` is independent of the controller period (ZOH torque); after
each step the state is optionally projected back onto φ = 0 and J_φ q̇ = p (one or two
Gauss–Newton steps with J⁺), which keeps |φ| at round-off.

The plant has its own Pinocchio Data and may use a different Robot/Surface than the
controller (model error).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from coforce.errors import ConstraintError, NumericalError
from coforce.models.robot import Robot
from coforce.models.surfaces import RANK_TOL, Surface, constraint_terms

__all__ = ["PlantOptions", "ConstrainedPlant", "StateTerms", "INTEGRATORS"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

INTEGRATORS = ("rk4", "rk2", "euler")


@dataclass(frozen=True)
class PlantOptions:
    """Integrator settings (all chosen; the paper gives none).

    dt_s: integrator step [s]; must divide the controller period.
    integrator: "rk4" (default), "rk2" (Heun) or "euler" (semi-implicit Euler).
    baumgarte_alpha_per_s, baumgarte_beta_per_s: drift stabilisation φ̈ + 2αφ̇ + β²φ = 0.
    project: project (q, q̇) onto φ = 0, J_φ q̇ = p after every step (off by default: RK4 at
        1 ms with the default Baumgarte gains keeps |φ| ≈ 1e-12 on the paper's run).
    """

    dt_s: float = 1e-3
    integrator: str = "rk4"
    baumgarte_alpha_per_s: float = 20.0
    baumgarte_beta_per_s: float = 20.0
    project: bool = False

    def __post_init__(self):
        if not self.dt_s > 0:
            raise ValueError(f"dt_s must be > 0, got {self.dt_s}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(
                f"integrator must be one of {', '.join(INTEGRATORS)}, got {self.integrator!r}"
            )
        if self.baumgarte_alpha_per_s < 0 or self.baumgarte_beta_per_s < 0:
            raise ValueError("Baumgarte gains must be >= 0")


@dataclass(slots=True)
class StateTerms:
    """Everything of the KKT solve that depends on (t, q, q̇) but not on τ.

    The constrained dynamics is affine in τ, so one factorisation serves every torque:
    ``ddq, f = plant.solve(terms, tau)`` costs a few matrix-vector products.
    """

    t: float
    phi: np.ndarray  # (M,)
    J: np.ndarray  # (M, N) J_φ
    p: np.ndarray  # (M,)
    p_WE: np.ndarray  # (3,)
    Minv: np.ndarray  # (N, N) H⁻¹
    a0: np.ndarray  # (N,) −H⁻¹((½Ḣ + C) q̇ + G)
    HiJT: np.ndarray  # (N, M) H⁻¹ J_φᵀ
    Dinv: np.ndarray  # (M, M) (J_φ H⁻¹ J_φᵀ)⁻¹
    rhs: np.ndarray  # (M,) ṗ − J̇_φ q̇ − 2α(J_φ q̇ − p) − β²φ


def _singular_diagnosis(
    t: float, q: np.ndarray, J: np.ndarray, J_v: np.ndarray, D: np.ndarray
) -> str:
    """One line for a rank-deficient constraint: when, where, and how singular (the smallest
    eigenvalue of J_φ H⁻¹ J_φᵀ against RANK_TOL, the condition numbers of J_φ J_φᵀ and of the arm's
    translational Jacobian J_v, the latter telling a kinematic singularity of the arm apart from a
    surface whose gradient vanishes)."""
    lam = float(np.linalg.eigvalsh(D)[0]) if np.all(np.isfinite(D)) else float("nan")
    with np.errstate(all="ignore"):
        cond_j = float(np.linalg.cond(J @ J.T)) if np.all(np.isfinite(J)) else float("nan")
        sv = (
            np.linalg.svd(J_v, compute_uv=False) if np.all(np.isfinite(J_v)) else np.full(1, np.nan)
        )
    cond_v = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    return (
        f"t = {t:.6g} s: the constraint Jacobian is rank-deficient: smallest eigenvalue of J_phi H^-1 J_phi^T = {lam:.3g} "
        f"(limit {RANK_TOL:g}), cond(J_phi J_phi^T) = {cond_j:.3g}, cond(J_v) = {cond_v:.3g}"
        f"{' (the arm is at a kinematic singularity)' if cond_v > 1e6 else ''}; q = {np.array2string(np.asarray(q), precision=4)} rad"
    )


class ConstrainedPlant:
    """Arm + moving surface; :meth:`dynamics` solves the KKT system, :meth:`step` integrates."""

    def __init__(self, robot: Robot, surface: Surface, options: PlantOptions = PlantOptions()):
        self.robot = robot
        self.surface = surface
        self.options = options
        self._data = robot.new_data()  # the plant's own scratch

    def prepare(self, t: float, q: np.ndarray, dq: np.ndarray) -> StateTerms:
        """The τ-independent part of the KKT solve at (t, q, q̇).

        Written flat (no intermediate RobotTerms/SurfaceTerms objects): it runs five times
        per control sample. The same formulas as ``constraint_terms`` (A2)–(A3).
        """
        model, data, fid = self.robot.model, self._data, self.robot.ee_id
        pin.computeJointJacobiansTimeVariation(model, data, q, dq)  # forward kinematics, J, J̇
        p_WE = pin.updateFramePlacement(model, data, fid).translation.copy()
        J_v = pin.getFrameJacobian(model, data, fid, _LWA)[:3]
        Jdot_v = pin.getFrameJacobianTimeVariation(model, data, fid, _LWA)[:3]
        phi, g, pt, g_rate, pt_rate = self.surface.evaluate(p_WE, J_v.dot(dq), t)
        J = g.dot(J_v)  # (A2) J_φ = ∂φ/∂x J_v                      (M, N)
        Jdot = g_rate.dot(J_v) + g.dot(Jdot_v)  # J̇_φ                   (M, N)
        Minv = pin.computeMinverse(model, data, q)  # H⁻¹, armature included
        h = pin.nonLinearEffects(model, data, q, dq)  # (½Ḣ + C) q̇ + G
        al, be = self.options.baumgarte_alpha_per_s, self.options.baumgarte_beta_per_s
        # p = −∂φ/∂t (A3), ṗ = −d/dt ∂φ/∂t, so J_φq̇ − p = J_φq̇ + ∂φ/∂t
        rhs = -pt_rate - Jdot.dot(dq) - (2 * al) * (J.dot(dq) + pt) - (be * be) * phi
        HiJT = Minv.dot(J.T)
        D = J.dot(HiJT)  # (M, M) J_φ H⁻¹ J_φᵀ
        if not (np.all(np.isfinite(D)) and np.all(np.isfinite(rhs)) and np.all(np.isfinite(h))):
            raise NumericalError(
                "NaN/Inf in the dynamics (the state or the torque blew up)", time_s=t
            )
        if D.shape == (1, 1):
            if not D[0, 0] > RANK_TOL:
                raise ConstraintError(_singular_diagnosis(t, q, J, J_v, D))
            Dinv = 1.0 / D
        else:
            if not np.linalg.eigvalsh(D)[0] > RANK_TOL:
                raise ConstraintError(_singular_diagnosis(t, q, J, J_v, D))
            Dinv = np.linalg.inv(D)
        return StateTerms(
            t=t,
            phi=phi,
            J=J,
            p=-pt,
            p_WE=p_WE,
            Minv=Minv,
            a0=-Minv.dot(h),
            HiJT=HiJT,
            Dinv=Dinv,
            rhs=rhs,
        )

    @staticmethod
    def solve(st: StateTerms, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q̈, f) under torque τ (module docstring): f = D⁻¹(rhs − J_φ H⁻¹(τ − Cq̇ − G))."""
        a_free = st.Minv.dot(tau) + st.a0  # H⁻¹(τ − (½Ḣ + C)q̇ − G)
        f = st.Dinv.dot(st.rhs - st.J.dot(a_free))
        return a_free + st.HiJT.dot(f), f  # (A4): H q̈ = τ − Cq̇ − G + J_φᵀ f

    def dynamics(
        self, t: float, q: np.ndarray, dq: np.ndarray, tau: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(q̈, f) at (t, q, q̇) under torque τ: the KKT solve of the module docstring."""
        return self.solve(self.prepare(t, q, dq), tau)

    def contact_force(self, t: float, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The multiplier f (A4) at this state under torque τ [N for a normalised φ]."""
        return self.dynamics(t, q, dq, tau)[1]

    def residual(
        self, t: float, q: np.ndarray, dq: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(φ, J_φ q̇ − p) at this state."""
        dq = np.zeros(self.robot.n) if dq is None else dq
        rt = self.robot.terms(self._data, q, dq, dynamics=False)
        st = constraint_terms(self.surface, rt.p_WE, rt.J_v, rt.Jdot_v, dq, t)
        return st.phi, st.J_phi @ dq - st.p

    def project(
        self, t: float, q: np.ndarray, dq: np.ndarray, *, tol: float = 1e-13, iterations: int = 4
    ) -> tuple[np.ndarray, np.ndarray]:
        """Move (q, q̇) onto φ(q, t) = 0 and J_φ q̇ = p with minimum-norm corrections
        (Gauss–Newton q ← q − J⁺φ, then q̇ ← q̇ − J⁺(J_φ q̇ − p))."""
        for _ in range(iterations):
            rt = self.robot.terms(self._data, q, dq, dynamics=False)
            st = constraint_terms(self.surface, rt.p_WE, rt.J_v, rt.Jdot_v, dq, t)
            J = st.J_phi
            Jp = (
                J.T / float(J[0] @ J[0]) if J.shape[0] == 1 else J.T @ np.linalg.inv(J @ J.T)
            )  # J⁺ (A7)
            if np.max(np.abs(st.phi)) < tol:
                break
            q = q - Jp @ st.phi
        dq = dq - Jp @ (J @ dq - st.p)
        return q, dq

    def step(
        self,
        t: float,
        q: np.ndarray,
        dq: np.ndarray,
        tau: np.ndarray,
        h: float,
        *,
        start: StateTerms | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance (q, q̇) by h under constant τ. Returns (q, q̇, f(t)) — f at the step's start.

        ``start`` may pass the already prepared terms at (t, q, q̇) to save one evaluation.
        """
        method = self.options.integrator
        a1, f1 = self.solve(start if start is not None else self.prepare(t, q, dq), tau)
        if method == "euler":  # semi-implicit (symplectic) Euler
            dq_n = dq + h * a1
            q_n = q + h * dq_n
        elif method == "rk2":  # Heun
            a2, _ = self.dynamics(t + h, q + h * dq, dq + h * a1, tau)
            q_n = q + 0.5 * h * (dq + dq + h * a1)
            dq_n = dq + 0.5 * h * (a1 + a2)
        else:  # classical RK4
            h2 = 0.5 * h
            v2 = dq + h2 * a1
            a2, _ = self.dynamics(t + h2, q + h2 * dq, v2, tau)
            v3 = dq + h2 * a2
            a3, _ = self.dynamics(t + h2, q + h2 * v2, v3, tau)
            v4 = dq + h * a3
            a4, _ = self.dynamics(t + h, q + h * v3, v4, tau)
            q_n = q + (h / 6) * (dq + 2 * v2 + 2 * v3 + v4)
            dq_n = dq + (h / 6) * (a1 + 2 * a2 + 2 * a3 + a4)
        if not (np.all(np.isfinite(q_n)) and np.all(np.isfinite(dq_n))):
            raise NumericalError(
                "the state became NaN/Inf during integration (torque or step too large?)", time_s=t
            )
        if self.options.project:
            q_n, dq_n = self.project(t + h, q_n, dq_n, iterations=1)
        return q_n, dq_n, f1
