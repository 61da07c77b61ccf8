"""Planar load rigidly held by N point robots (the rigid-grasp paper, Secs. II and III.B,
eqs. B1–B8, B16), vectorised over N.

Robot i: m_i ẍ_i = F_i − f_i; load: M_c ẍ_c = Σ A_iᵀ f_i − B_c ẋ_c (B1 with the simulation's
viscous damping B_c = diag(b_c, b, b)); the grasp is rigid, x_i = φ_i(x_c) (B2), so the state
is the load's (x_c, ẋ_c) alone. Eliminating f with ẍ = A ẍ_c + Ȧ ẋ_c (B5):

    (M_c + Aᵀ M A) ẍ_c = Aᵀ (F − M Ȧ ẋ_c) − B_c ẋ_c          — a 3×3 solve
    f = F − M (A ẍ_c + Ȧ ẋ_c)

This is the Woodbury form of (B16), f = (M A M_c⁻¹ Aᵀ + I)⁻¹ (F − M Ȧ ẋ_c + M A M_c⁻¹ B_c ẋ_c):
no 2N×2N matrix is formed, so the cost grows linearly with N (tests compare both). With
ρ_i = R(θ) r_i: A_i ẍ_c = [ẍ, ÿ] + θ̈ ρ_i^⊥ and Ȧ_i ẋ_c = −θ̇² ρ_i (B6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coforce import kernels
from coforce.control.rigid_grasp_kernels import grasp_backend
from coforce.errors import NumericalError
from coforce.models.grasp import Grasp
from coforce.sim import grasp_kernels as _py_kernels

__all__ = ["LoadParams", "GraspPlant", "grasp_backend"]


@dataclass(frozen=True)
class LoadParams:
    """Load inertia and damping (the paper's Table I: b = 25 N·s/m, b_c = 0.5 N·m·s; the load's
    mass and inertia are not legible: chosen in the scenario)."""

    mass_kg: float
    inertia_kgm2: float
    damping_N_s_m: float = 25.0
    rot_damping_N_m_s: float = 0.5

    def __post_init__(self):
        if not (
            self.mass_kg > 0
            and self.inertia_kgm2 > 0
            and self.damping_N_s_m >= 0
            and self.rot_damping_N_m_s >= 0
        ):
            raise ValueError("load mass and inertia must be > 0, dampings >= 0")


class GraspPlant:
    """Integrates the rigid-grasp dynamics; ``accel`` gives (ẍ_c, f) for applied forces F (N, 2).

    The arithmetic is :mod:`coforce.sim.grasp_kernels`, compiled or not (``inner_loop``:
    "auto" compiled when numba is available, "compiled" or "python"; :mod:`coforce.kernels`);
    ``compiled`` says which path runs, ``why_python`` why not the compiled one."""

    def __init__(
        self,
        grasp: Grasp,
        robot_mass_kg,
        load: LoadParams,
        *,
        dt_s: float = 1e-3,
        integrator: str = "rk4",
        inner_loop: str = "auto",
    ):
        self.grasp = grasp
        self.m = np.broadcast_to(np.asarray(robot_mass_kg, float), (grasp.n,)).copy()  # (N,)
        if np.any(self.m <= 0):
            raise ValueError("robot masses must be > 0")
        self.load = load
        self.dt_s = dt_s
        if integrator not in ("rk4", "euler"):
            raise ValueError("integrator must be 'rk4' or 'euler'")
        self.integrator = integrator
        self._method = _py_kernels.RK4 if integrator == "rk4" else _py_kernels.EULER
        self._mcol = self.m[:, None]
        self._mr = self._mcol * grasp.r  # m_i r_i (load frame)
        self._mr_sum = self._mr.sum(axis=0)
        self._r = np.ascontiguousarray(grasp.r, float)
        a = load.inertia_kgm2 + float(np.sum(self.m * np.sum(grasp.r**2, axis=1)))
        # the kernels' constants: b_c, b, m_c + Σm_i, I_c + Σm_i|r_i|², Σ m_i r_i
        self._c = np.array(
            [
                load.rot_damping_N_m_s,
                load.damping_N_s_m,
                load.mass_kg + float(self.m.sum()),
                a,
                *self._mr_sum,
            ]
        )
        self._bc, self._bt, self._mtot, self._a = (float(x) for x in self._c[:4])  # (the batch's)
        self._Bc = np.array([load.rot_damping_N_m_s, load.damping_N_s_m, load.damping_N_s_m])
        self.compiled, self.why_python = grasp_backend(inner_loop)
        self._k = kernels.compiled("coforce.sim.grasp_kernels") if self.compiled else _py_kernels
        if self.compiled:
            self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load from numba's cache) the kernels now, at build time."""
        n, k = self.grasp.n, self._k
        z3, F, a = np.zeros(3), np.zeros((n, 2)), np.empty(3)
        k.accel(self._r, self.m, self._c, z3, z3, F, a, np.empty((n, 2)))
        k.step(self._r, self.m, self._c, z3, z3, F, 1e-3, self._method, a, np.empty(6))
        k.robot_states(self._r, z3, z3, np.empty((n, 2)), np.empty((n, 2)))
        k.contact_angles(self._r, 0.0, F, np.empty(n))
        k.kinetic_energy(self._r, self.m, 1.0, 1.0, z3, z3)
        # the compiled inner loop of GraspLoad.fast_samples (no sample run: k_end = k), with
        # arguments of the types of the real call
        B = kernels.compiled("coforce.sim.grasp_block")
        ints, K = np.zeros(1, np.int64), 2
        sig = [np.zeros((K, w)) for w in (3, 3, 2 * n, 2 * n, 2 * n, 2 * n, 2 * n, 2 * n, n, 3)]
        B.run_samples(
            self._r, self.m, self._r, self._c, 1e-3, 1, self._method, 0, 0, 1e-3,
            z3.copy(), z3.copy(), F.copy(), ints, np.zeros(2, np.int64),
            np.zeros((n, 8)), np.zeros((n, 4)), np.zeros((1, 1, 3)), np.zeros((1, 1, 3)),
            np.zeros((1, 3)), F, np.zeros(n), False, 1.0, 1.0, 1.0, 1.0, 1.0, *sig, np.zeros(K),
        )  # fmt: skip

    def accel(self, xc: np.ndarray, vc: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ẍ_c (3,), f (N, 2)) under applied forces F (N, 2): the closed-form 3×3 solve of the
        module docstring (the kernel :func:`coforce.sim.grasp_kernels.accel`, B16)."""
        a, f = np.empty(3), np.empty((self.grasp.n, 2))
        self._k.accel(self._r, self.m, self._c, xc, vc, F, a, f)
        return a, f

    def step(
        self, xc: np.ndarray, vc: np.ndarray, F: np.ndarray, h: float, *, start=None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance the load state by h with F held; returns (x_c, ẋ_c, f at the start).
        ``start``: ``accel(xc, vc, F)`` if already computed (the first stage). The integrators
        (the kernel :func:`coforce.sim.grasp_kernels.step`): semi-implicit Euler or RK4."""
        a1, f1 = self.accel(xc, vc, F) if start is None else start
        out = np.empty(6)
        if self._k.step(self._r, self.m, self._c, xc, vc, F, h, self._method, a1, out):
            raise NumericalError("the load state became NaN/Inf (forces or step too large?)")
        return out[:3], out[3:], f1

    def states(self, xc: np.ndarray, vc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The robots' positions (B2) and velocities (B3), each (N, 2)."""
        n = self.grasp.n
        x, v = np.empty((n, 2)), np.empty((n, 2))
        self._k.robot_states(self._r, xc, vc, x, v)
        return x, v

    def contact_angles_deg(self, theta: float, f: np.ndarray) -> np.ndarray:
        """The angle between each f_i and its inward contact normal [deg] (N,)."""
        out = np.empty(self.grasp.n)
        self._k.contact_angles(self._r, float(theta), f, out)
        return out

    def energy(self, xc: np.ndarray, vc: np.ndarray) -> float:
        """Kinetic energy of load and robots, ½ẋ_cᵀM_cẋ_c + ½ẋᵀMẋ (the first terms of B13)."""
        return float(
            self._k.kinetic_energy(
                self._r, self.m, self.load.inertia_kgm2, self.load.mass_kg, xc, vc
            )
        )
