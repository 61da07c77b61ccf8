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

from coforce import kernels
from coforce.errors import ConstraintError, NumericalError
from coforce.models.rbd import arm_backend
from coforce.models.robot import Robot
from coforce.models.surfaces import RANK_TOL, Surface, constraint_terms
from coforce.sim import arm_kernels as _py_kernels

__all__ = ["PlantOptions", "ConstrainedPlant", "StateTerms", "INTEGRATORS"]

INTEGRATORS = ("rk4", "rk2", "euler")
_METHOD = {"rk4": _py_kernels.RK4, "rk2": _py_kernels.RK2, "euler": _py_kernels.EULER}


@dataclass(frozen=True)
class PlantOptions:
    """Integrator settings (all chosen; the paper gives none).

    dt_s: integrator step [s]; must divide the controller period.
    integrator: "rk4" (default), "rk2" (Heun) or "euler" (semi-implicit Euler).
    baumgarte_alpha_per_s, baumgarte_beta_per_s: drift stabilisation φ̈ + 2αφ̇ + β²φ = 0.
    project: project (q, q̇) onto φ = 0, J_φ q̇ = p after every step (off by default: RK4 at
        1 ms with the default Baumgarte gains keeps |φ| ≈ 1e-12 on the paper's run).
    inner_loop: "auto" (the compiled kernels when the arm and the surface allow, else the
        Python path), "compiled" or "python" (:mod:`coforce.kernels`; the same source).
    """

    dt_s: float = 1e-3
    integrator: str = "rk4"
    baumgarte_alpha_per_s: float = 20.0
    baumgarte_beta_per_s: float = 20.0
    project: bool = False
    inner_loop: str = "auto"

    def __post_init__(self):
        if not self.dt_s > 0:
            raise ValueError(f"dt_s must be > 0, got {self.dt_s}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(
                f"integrator must be one of {', '.join(INTEGRATORS)}, got {self.integrator!r}"
            )
        if self.baumgarte_alpha_per_s < 0 or self.baumgarte_beta_per_s < 0:
            raise ValueError("Baumgarte gains must be >= 0")


class StateTerms:
    """Everything of the KKT solve that depends on (t, q, q̇) but not on τ.

    The constrained dynamics is affine in τ, so one factorisation serves every torque:
    ``ddq, f = plant.solve(terms, tau)`` costs a few matrix-vector products. ``raw`` is the
    kernels' flat buffer (:func:`coforce.sim.arm_kernels.terms_view`); the fields are views.
    """

    __slots__ = ("t", "raw", "_views")

    def __init__(self, t: float, raw: np.ndarray):
        self.t, self.raw, self._views = t, raw, None

    def _v(self, i: int) -> np.ndarray:
        if self._views is None:
            self._views = _py_kernels.terms_view(self.raw)
        return self._views[i]

    phi = property(lambda self: self._v(0), doc="(M,) φ")
    J = property(lambda self: self._v(1), doc="(M, N) J_φ")
    p = property(lambda self: self._v(2), doc="(M,) p = −∂φ/∂t")
    p_WE = property(lambda self: self._v(3), doc="(3,) the tool point")
    Minv = property(lambda self: self._v(4), doc="(N, N) H⁻¹")
    a0 = property(lambda self: self._v(5), doc="(N,) −H⁻¹((½Ḣ + C) q̇ + G)")
    HiJT = property(lambda self: self._v(6), doc="(N, M) H⁻¹ J_φᵀ")
    Dinv = property(lambda self: self._v(7), doc="(M, M) (J_φ H⁻¹ J_φᵀ)⁻¹")
    rhs = property(lambda self: self._v(8), doc="(M,) ṗ − J̇_φ q̇ − 2α(J_φ q̇ − p) − β²φ")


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
    """Arm + moving surface; :meth:`dynamics` solves the KKT system, :meth:`step` integrates.

    The arithmetic is :mod:`coforce.sim.arm_kernels`, compiled or not (``options.inner_loop``;
    ``compiled`` says which path runs, ``why_python`` why not the compiled one)."""

    def __init__(self, robot: Robot, surface: Surface, options: PlantOptions = PlantOptions()):
        self.robot = robot
        self.surface = surface
        self.options = options
        self._data = robot.new_data()  # the plant's own scratch
        self.compiled, self._A, self._S, self.why_python = arm_backend(
            robot, surface, options.inner_loop
        )
        self._k = kernels.compiled("coforce.sim.arm_kernels") if self.compiled else _py_kernels
        self._ab = (float(options.baumgarte_alpha_per_s), float(options.baumgarte_beta_per_s))
        self._method = _METHOD[options.integrator]
        self._m, self._n = int(surface.m), int(robot.n)
        self._size = _py_kernels.terms_size(self._m, self._n)
        if self.compiled:
            self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load from numba's cache) every kernel now, at build time, rather than
        in the first sample of a run (a real-time run would miss its first deadlines)."""
        k, n, m = self._k, self._n, self._m
        z, st, f = np.zeros(n), np.empty(self._size), np.empty(m)
        k.prepare(self._A, self._S, 0.0, z, z, *self._ab, st)
        k.prepare_force(self._A, self._S, 0.0, z, z, *self._ab, z, st, f)
        k.force(st, z, f)
        k.solve(st, z)
        k.step(
            self._A,
            self._S,
            st,
            0.0,
            z,
            z,
            z,
            1e-3,
            *self._ab,
            self._method,
            np.empty(4 * n + m + 1),
        )
        _warm_block(self)

    def _raise(self, status: int, t: float, q: np.ndarray, dq: np.ndarray) -> None:
        if status == _py_kernels.SINGULAR:
            st = np.empty(self._size)
            _py_kernels.prepare(self._python_arm(), self.surface, t, q, dq, *self._ab, st)
            _, J, _, _, _, _, HiJT, _, _ = _py_kernels.terms_view(st)
            J_v = self.robot.terms(self._data, q, dq, dynamics=False).J_v
            raise ConstraintError(_singular_diagnosis(t, q, J, J_v, J @ HiJT))
        if status == _py_kernels.DIVERGED:
            raise NumericalError(
                "the state became NaN/Inf during integration (torque or step too large?)", time_s=t
            )
        raise NumericalError("NaN/Inf in the dynamics (the state or the torque blew up)", time_s=t)

    def _python_arm(self):
        from coforce.models.rbd import PinocchioArm

        return self._A if not self.compiled else PinocchioArm(self.robot)

    def prepare(self, t: float, q: np.ndarray, dq: np.ndarray) -> StateTerms:
        """The τ-independent part of the KKT solve at (t, q, q̇) (A2)–(A4): the kernel
        :func:`coforce.sim.arm_kernels.prepare`, the formulas of the module docstring."""
        st = np.empty(self._size)
        status = self._k.prepare(self._A, self._S, t, q, dq, *self._ab, st)
        if status:
            self._raise(status, t, q, dq)
        return StateTerms(t, st)

    def prepare_force(
        self, t: float, q: np.ndarray, dq: np.ndarray, tau: np.ndarray
    ) -> tuple[StateTerms, np.ndarray]:
        """:meth:`prepare` and the contact force under τ, in one call of the kernels."""
        st, f = np.empty(self._size), np.empty(self._m)
        status = self._k.prepare_force(self._A, self._S, t, q, dq, *self._ab, tau, st, f)
        if status:
            self._raise(status, t, q, dq)
        return StateTerms(t, st), f

    def solve(self, st: StateTerms, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q̈, f) under torque τ (module docstring): f = D⁻¹(rhs − J_φ H⁻¹(τ − Cq̇ − G))."""
        return self._k.solve(st.raw, tau)

    def force(self, st: StateTerms, tau: np.ndarray) -> np.ndarray:
        """The contact force f under torque τ from prepared terms (one call, one array)."""
        f = np.empty(self._m)
        self._k.force(st.raw, tau, f)
        return f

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
        The integrators (the kernel :func:`coforce.sim.arm_kernels.step`): semi-implicit
        Euler, Heun (RK2) or the classical RK4, each stage a KKT solve.
        """
        st = start if start is not None else self.prepare(t, q, dq)
        n, m = self._n, self._m
        out = np.empty(4 * n + m + 1)
        status = self._k.step(
            self._A, self._S, st.raw, t, q, dq, tau, h, *self._ab, self._method, out
        )
        if status:
            o = 2 * n + m
            self._raise(
                status, float(out[o]), out[o + 1 : o + 1 + n], out[o + 1 + n : o + 1 + 2 * n]
            )
        q_n, dq_n, f1 = out[:n], out[n : 2 * n], out[2 * n : 2 * n + m]
        if self.options.project:
            q_n, dq_n = self.project(t + h, q_n, dq_n, iterations=1)
        return q_n, dq_n, f1


def _warm_block(plant: ConstrainedPlant) -> None:
    """Compile (or load from the cache) the inner loop of :meth:`coforce.sim.simulate.SurfaceArm.fast_samples` at
    build time: a call with the types of a real one that runs no sample."""
    from coforce import kernels

    run_samples = kernels.compiled("coforce.sim.arm_block").run_samples
    n, m = plant.robot.n, plant.surface.m
    v, mv, nn, mm = np.zeros(n), np.zeros(m), np.zeros((n, n)), np.zeros((m, m))
    rows_n, rows_m = np.zeros((1, n)), np.zeros((1, m))
    run_samples(
        plant._A,
        plant._S,
        plant._A,
        plant._S,
        True,
        0,
        0,
        1e-3,
        1e-3,
        *plant._ab,
        plant._method,
        v.copy(),
        v.copy(),
        v.copy(),
        1.0,
        0.0,
        mv.copy(),
        mm,
        nn,
        False,
        rows_n,
        rows_n,
        rows_n,
        rows_m,
        rows_n,
        rows_n,
        rows_m,
        np.inf,
        1.0,
        1.0,
        1.0,
        np.empty(plant._size),
        rows_n,
        rows_n,
        rows_n,
        rows_n,
        rows_n,
        rows_m,
        rows_m,
        rows_m,
        np.zeros((1, 3)),
        rows_m,
        np.zeros(1),
        rows_m,
    )
