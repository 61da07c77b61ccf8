"""Joint-space orthogonalisation (Liu & Arimoto 1996, Sec. 3, eqs. A5–A9) and its time
derivatives.

    J⁺ = J_φᵀ (J_φ J_φᵀ)⁻¹                                        (A7)
    P  = J⁺ J_φ                                                  (A5)
    Q  = I − P                                                   (A6)
    J̇⁺ = J̇_φᵀ A⁻¹ − J_φᵀ A⁻¹ (J̇_φ J_φᵀ + J_φ J̇_φᵀ) A⁻¹,  A = J_φ J_φᵀ
    Q̇  = −(J̇⁺ J_φ + J⁺ J̇_φ)

No ``np.linalg.pinv``: A is M×M (M = 1 in the paper), so it is inverted in closed form
(a division for M = 1), about 10× faster than an SVD-based pseudo-inverse.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coforce.errors import ConstraintError
from coforce.models.surfaces import RANK_TOL

__all__ = ["pinv_and_rate", "Projectors", "projectors"]


def _inv_small(A: np.ndarray) -> np.ndarray:
    if A.shape == (1, 1):
        a = A[0, 0]
        if not a > RANK_TOL:
            raise ConstraintError(f"constraint Jacobian J_phi is singular (J_phi J_phiᵀ = {a:.3g})")
        return np.array([[1.0 / a]])
    w = np.linalg.eigvalsh(A)
    if not w[0] > RANK_TOL:
        raise ConstraintError(
            f"constraint Jacobian J_phi has rank < {A.shape[0]} (smallest eigenvalue of J_phi J_phiᵀ = {w[0]:.3g})"
        )
    return np.linalg.inv(A)


def pinv_and_rate(J: np.ndarray, Jdot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(J⁺, J̇⁺)``, both (N, M), for a full-row-rank J (M, N) (A7 and its derivative)."""
    if J.shape[0] == 1:  # M = 1: A = |j|² is a scalar
        j, jd = J[0], Jdot[0]
        a = float(j @ j)
        if not a > RANK_TOL:
            raise ConstraintError(f"constraint Jacobian J_phi is singular (J_phi J_phiᵀ = {a:.3g})")
        Jp = J.T / a  # (A7)
        return Jp, Jdot.T / a - Jp * (2.0 * float(jd @ j) / a)
    Ainv = _inv_small(J @ J.T)  # (M, M)
    Jp = J.T @ Ainv  # (A7)
    Jp_dot = Jdot.T @ Ainv - Jp @ ((Jdot @ J.T + J @ Jdot.T) @ Ainv)
    return Jp, Jp_dot


@dataclass(frozen=True, slots=True)
class Projectors:
    Jp: np.ndarray  # (N, M) J⁺        (A7)
    P: np.ndarray  # (N, N)            (A5)
    Q: np.ndarray  # (N, N)            (A6)
    Jp_dot: np.ndarray  # (N, M)
    Q_dot: np.ndarray  # (N, N)


def projectors(J: np.ndarray, Jdot: np.ndarray) -> Projectors:
    """All matrices of (A5)–(A7) and their rates (for analysis and tests; controllers use
    the cheaper matrix-vector forms)."""
    Jp, Jp_dot = pinv_and_rate(J, Jdot)
    P = Jp @ J  # (A5)
    Q = np.eye(J.shape[1]) - P  # (A6)
    Q_dot = -(Jp_dot @ J + Jp @ Jdot)
    return Projectors(Jp=Jp, P=P, Q=Q, Jp_dot=Jp_dot, Q_dot=Q_dot)
