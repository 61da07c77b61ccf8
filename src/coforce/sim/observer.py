"""The contact force from joint signals alone: a generalized-momentum observer (De Luca's
residual), for a robot that has no force sensor (or whose own estimate is empty).

With the model H(q) q̈ + C(q, q̇) q̇ + G(q) = τ + τ_ext and the momentum p = H q̇,
ṗ = τ + Cᵀq̇ − G + τ_ext (Ḣ = C + Cᵀ for Pinocchio's C). The residual

    r(t) = K_O (p(t) − p(0) − ∫₀ᵗ (τ + Cᵀq̇ − G + r) ds)

obeys ṙ = K_O (τ_ext − r): a first-order low-pass of the external joint torque with bandwidth
K_O [1/s], and it needs neither q̈ nor H⁻¹. Sampled at period T (forward Euler for the integral,
chosen): stable for K_O·T < 2, free of sign-alternating steps for K_O·T < 1.

On a constrained arm τ_ext = J_φᵀ f (A4), so the constraint force is the least-squares solution
(chosen: Euclidean in joint-torque space, the plain normal equations of an M×N system):

    f̂ = (J_φ J_φᵀ)⁻¹ J_φ r.

Everything the model does not know (joint friction, a wrong payload, other contacts) is in r
too, and what of it lies along J_φᵀ is read as contact force (docs/franka.md measures it). A
joint friction model, when one is known, is taken out: the integral then runs on
τ − τ_F(q̇), τ_F = D q̇ + F_c tanh(q̇ / ε) (viscous D, Coulomb F_c per joint; ε = 0.01 rad/s,
chosen: a smooth sign, since no model knows the stiction below it).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from coforce.models.robot import Robot

__all__ = ["MomentumObserver", "constraint_force"]


class MomentumObserver:
    """De Luca's residual r ≈ τ_ext (module docstring), one sample at a time.

    ``residual(q, dq)`` at each sample gives r_k; ``integrate(tau, dt)`` then adds the interval
    [t_k, t_k + dt) with the torque τ_k held (what the motors apply, gravity included)."""

    #: the velocity below which the Coulomb friction is smoothed [rad/s] (module docstring)
    EPS = 0.01

    def __init__(
        self,
        robot: Robot,
        gain_per_s: float,
        *,
        viscous: np.ndarray | None = None,
        coulomb: np.ndarray | None = None,
    ):
        if not (np.isfinite(gain_per_s) and gain_per_s > 0):
            raise ValueError(f"the observer gain must be > 0 [1/s], got {gain_per_s}")
        self.robot, self.K = robot, float(gain_per_s)
        n = robot.n
        self.viscous = np.zeros(n) if viscous is None else np.asarray(viscous, float)
        self.coulomb = np.zeros(n) if coulomb is None else np.asarray(coulomb, float)
        self._friction = bool(np.any(self.viscous) or np.any(self.coulomb))
        self._data = robot.new_data()
        self.r = np.zeros(n)
        self._I = np.zeros(n)  # p(0) + ∫(τ + Cᵀq̇ − G + r)
        self._b = np.zeros(n)  # Cᵀq̇ − G − τ_F(q̇) at the last sample
        self._started = False

    def reset(self, q: np.ndarray, dq: np.ndarray) -> None:
        self._I = _symmetric(pin.crba(self.robot.model, self._data, q)) @ dq
        self.r = np.zeros(self.robot.n)
        self._started = True

    def residual(self, q: np.ndarray, dq: np.ndarray, terms=None) -> np.ndarray:
        """r at this sample (and Cᵀq̇ − G for the next integrate). ``terms``: H, C and G at
        (q, q̇) already computed by the caller (coforce.models.robot.RobotTerms, e.g. a plant
        that needs them too); None: computed here."""
        if not self._started:
            self.reset(q, dq)
        if terms is None:
            model, data = self.robot.model, self._data
            H = pin.crba(model, data, q)  # upper triangle; armature included
            C = pin.computeCoriolisMatrix(model, data, q, dq)
            G = pin.computeGeneralizedGravity(model, data, q)
        else:
            H, C, G = terms.H, terms.C, terms.G
        p = _symmetric(H) @ dq
        self._b = C.T @ dq - G
        if self._friction:  # τ_F(q̇) (module docstring)
            self._b -= self.viscous * dq + self.coulomb * np.tanh(dq / self.EPS)
        self.r = self.K * (p - self._I)
        return self.r

    def integrate(self, tau: np.ndarray, dt: float) -> None:
        """∫ over [t_k, t_k + dt) with τ_k held (forward Euler, module docstring)."""
        self._I = self._I + dt * (np.asarray(tau, float) + self._b + self.r)


def _symmetric(H: np.ndarray) -> np.ndarray:
    """H from the upper triangle Pinocchio's crba fills."""
    return np.triu(H) + np.triu(H, 1).T


def constraint_force(J_phi: np.ndarray, r: np.ndarray) -> np.ndarray:
    """f̂ = (J_φ J_φᵀ)⁻¹ J_φ r (module docstring): the constraint force that explains r best."""
    if J_phi.shape[0] == 1:
        return J_phi @ r / float(J_phi[0] @ J_phi[0])
    return np.linalg.solve(J_phi @ J_phi.T, J_phi @ r)
