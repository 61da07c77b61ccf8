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

import math
from dataclasses import dataclass

import numpy as np

from coforce.errors import NumericalError
from coforce.models.grasp import Grasp

__all__ = ["LoadParams", "GraspPlant"]

_ROT90 = np.array([[0.0, 1.0], [-1.0, 0.0]])  # row vector (x, y) ↦ (−y, x)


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
    """Integrates the rigid-grasp dynamics; ``accel`` gives (ẍ_c, f) for applied forces F (N, 2)."""

    def __init__(
        self,
        grasp: Grasp,
        robot_mass_kg,
        load: LoadParams,
        *,
        dt_s: float = 1e-3,
        integrator: str = "rk4",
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
        self._mcol = self.m[:, None]
        self._mr = self._mcol * grasp.r  # m_i r_i (load frame)
        self._mr_sum = self._mr.sum(axis=0)
        self._ones = np.ones(grasp.n)
        self._bc, self._bt = float(load.rot_damping_N_m_s), float(load.damping_N_s_m)
        self._mtot = load.mass_kg + float(self.m.sum())
        self._a = load.inertia_kgm2 + float(
            np.sum(self.m * np.sum(grasp.r**2, axis=1))
        )  # I_c + Σ m_i |r_i|²
        self._Bc = np.array([load.rot_damping_N_m_s, load.damping_N_s_m, load.damping_N_s_m])

    def accel(self, xc: np.ndarray, vc: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ẍ_c (3,), f (N, 2)) under applied forces F (N, 2): the 3×3 solve of the module docstring.

        M_c + AᵀMA = [[a, b, c], [b, m, 0], [c, 0, m]] with a = I_c + Σm_i|r_i|², (c, −b) = Σ m_i ρ_i,
        m = m_c + Σm_i, so the solve is closed-form: θ̈ = (r₀ − (b r₁ + c r₂)/m) / (a − (b² + c²)/m).
        """
        th, w, vx, vy = xc[0], vc[0], vc[1], vc[2]
        th, w, vx, vy = float(th), float(w), float(vx), float(vy)
        cs, sn = math.cos(th), math.sin(th)
        Rt = np.array([[cs, sn], [-sn, cs]])  # row vectors: r ↦ R(θ) r
        rho = self.grasp.r.dot(Rt)  # ρ_i = R(θ) r_i, (N, 2)
        mrho = self._mr.dot(Rt)  # m_i ρ_i
        perp, mperp = rho.dot(_ROT90), mrho.dot(_ROT90)  # ρ_i^⊥ = (−ρʸ, ρˣ): A_i's first column
        cx, cy = self._mr_sum.dot(Rt).tolist()  # Σ m_i ρ_i
        b, c = -cy, cx
        g = F + (w * w) * mrho  # F − M Ȧ ẋ_c   (Ȧ_i ẋ_c = −θ̇² ρ_i, B6)
        bc, bt = self._bc, self._bt
        r0 = float(np.vdot(perp, g)) - bc * w  # rows of Aᵀ(F − MȦẋ_c) − B_c ẋ_c
        r1, r2 = self._ones.dot(g).tolist()
        r1, r2 = r1 - bt * vx, r2 - bt * vy
        mt = self._mtot
        tdd = (r0 - (b * r1 + c * r2) / mt) / (self._a - (b * b + c * c) / mt)
        xdd, ydd = (r1 - b * tdd) / mt, (r2 - c * tdd) / mt
        f = g - self._mcol * np.array([xdd, ydd]) - tdd * mperp  # f = F − M(Aẍ_c + Ȧẋ_c) (B1, B5)
        return np.array([tdd, xdd, ydd]), f

    def step(
        self, xc: np.ndarray, vc: np.ndarray, F: np.ndarray, h: float, *, start=None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance the load state by h with F held; returns (x_c, ẋ_c, f at the start).
        ``start``: ``accel(xc, vc, F)`` if already computed (the first stage)."""
        a1, f1 = self.accel(xc, vc, F) if start is None else start
        if self.integrator == "euler":  # semi-implicit Euler
            vn = vc + h * a1
            xn = xc + h * vn
        else:
            h2 = 0.5 * h
            a2, _ = self.accel(xc + h2 * vc, vc + h2 * a1, F)
            a3, _ = self.accel(xc + h2 * (vc + h2 * a1), vc + h2 * a2, F)
            a4, _ = self.accel(xc + h * (vc + h2 * a2), vc + h * a3, F)
            xn = xc + h * vc + (h * h / 6.0) * (a1 + a2 + a3)  # RK4 for q' = v (q-update collapsed)
            vn = vc + (h / 6.0) * (a1 + 2.0 * (a2 + a3) + a4)
        if not (np.all(np.isfinite(xn)) and np.all(np.isfinite(vn))):
            raise NumericalError("the load state became NaN/Inf (forces or step too large?)")
        return xn, vn, f1

    def energy(self, xc: np.ndarray, vc: np.ndarray) -> float:
        """Kinetic energy of load and robots, ½ẋ_cᵀM_cẋ_c + ½ẋᵀMẋ (the first terms of B13)."""
        v = self.grasp.velocities(xc, vc)
        return 0.5 * (
            self.load.inertia_kgm2 * vc[0] ** 2 + self.load.mass_kg * (vc[1] ** 2 + vc[2] ** 2)
        ) + 0.5 * float(np.sum(self.m[:, None] * v * v))
