"""Tests of coforce.control.projection (SPEC A.2, eqs. A5–A9).

References are independent of the code under test: np.linalg.pinv (SVD), the defining
algebraic identities of orthogonal projectors, and central finite differences (FD) along
J(τ) = J + τ J̇.

FD accuracy. Central step h = 1e-6 on maps of O(1) conditioning: truncation O(h²) ≈ 1e-12,
round-off ≈ eps·|f|/h ≈ 2e-10·|f|, so FD derivatives are good to ~1e-9; the tolerance
RTOL_FD = 1e-7 (relative to max(1, |value|)) leaves a margin of 100.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coforce.control.projection import pinv_and_rate, projectors
from coforce.errors import ConstraintError
from coforce.models.robot import Robot
from coforce.models.surfaces import TiltingPlane, constraint_terms

H_FD = 1e-6
RTOL_FD = 1e-7
TOL_ALG = 1e-12  # algebraic identities in double precision on well-conditioned 6×6 matrices
N = 6


def close(actual, expected, tol):
    np.testing.assert_allclose(
        actual, expected, rtol=0, atol=tol * max(1.0, float(np.abs(expected).max()))
    )


def random_case(seed: int, m: int):
    rng = np.random.default_rng(seed)
    return rng.standard_normal((m, N)), rng.standard_normal((m, N))


def puma_case(seed: int):
    """J_φ, J̇_φ of the PUMA (tool 0.1 m) on the paper's plane (A38–A39) at a random (q, q̇, t)."""
    robot = Robot.from_builtin("puma560", tool_offset_m=(0.0, 0.0, 0.1))
    rng = np.random.default_rng(seed)
    q, dq, t = rng.uniform(-2, 2, N), rng.standard_normal(N), float(rng.uniform(0, 2))
    k = robot.terms(robot.new_data(), q, dq, dynamics=False)
    ct = constraint_terms(TiltingPlane(), k.p_WE, k.J_v, k.Jdot_v, dq, t)
    return ct.J_phi, ct.Jdot_phi


CASES = (
    [("M1", s) for s in range(5)] + [("M2", s) for s in range(5)] + [("puma", s) for s in range(3)]
)


def make(kind: str, seed: int):
    if kind == "M1":
        return random_case(100 + seed, 1)
    if kind == "M2":
        return random_case(200 + seed, 2)
    return puma_case(300 + seed)


@pytest.fixture(params=CASES, ids=[f"{k}-{s}" for k, s in CASES])
def case(request):
    return make(*request.param)


# --------------------------------------------------------------------------- 1. pseudo-inverse
def test_pinv_matches_numpy_and_is_right_inverse(case):
    J, Jd = case
    m = J.shape[0]
    Jp, Jp_dot = pinv_and_rate(J, Jd)
    assert Jp.shape == Jp_dot.shape == (N, m)
    close(Jp, np.linalg.pinv(J), TOL_ALG)  # SVD-based, independent of (A7)
    close(J @ Jp, np.eye(m), TOL_ALG)
    pr = projectors(J, Jd)
    np.testing.assert_array_equal(pr.Jp, Jp)
    np.testing.assert_array_equal(pr.Jp_dot, Jp_dot)


# --------------------------------------------------------------------------- 2. projector algebra
def test_projector_identities(case):
    J, Jd = case
    m = J.shape[0]
    pr = projectors(J, Jd)
    P, Q = pr.P, pr.Q
    assert P.shape == Q.shape == (N, N)
    close(P @ P, P, TOL_ALG)
    close(Q @ Q, Q, TOL_ALG)
    close(P, P.T, TOL_ALG)
    close(Q, Q.T, TOL_ALG)
    close(P + Q, np.eye(N), TOL_ALG)
    close(Q @ J.T, np.zeros((N, m)), TOL_ALG)
    close(J @ Q, np.zeros((m, N)), TOL_ALG)
    assert np.linalg.matrix_rank(P) == m
    assert np.linalg.matrix_rank(Q) == N - m
    # independent construction of P: orthogonal projector onto row space of J from an SVD
    _, _, Vt = np.linalg.svd(J)
    close(P, Vt[:m].T @ Vt[:m], TOL_ALG)


def test_velocity_decomposition_a8_a9(case):
    # (A8)–(A9): for any q̇ with J q̇ = p, q̇ = Q q̇ + J⁺ p.
    J, Jd = case
    dq = np.random.default_rng(7).standard_normal(N)
    pr = projectors(J, Jd)
    close(pr.Q @ dq + pr.Jp @ (J @ dq), dq, TOL_ALG)


# --------------------------------------------------------------------------- 3. rates vs FD
def test_rates_match_finite_differences(case):
    J, Jd = case
    pr = projectors(J, Jd)
    plus, minus = projectors(J + H_FD * Jd, Jd), projectors(J - H_FD * Jd, Jd)
    close(pr.Jp_dot, (plus.Jp - minus.Jp) / (2 * H_FD), RTOL_FD)
    close(pr.Q_dot, (plus.Q - minus.Q) / (2 * H_FD), RTOL_FD)
    # the FD reference uses numpy's pinv too, so it does not depend on (A7) being right
    fd_np = (np.linalg.pinv(J + H_FD * Jd) - np.linalg.pinv(J - H_FD * Jd)) / (2 * H_FD)
    close(pr.Jp_dot, fd_np, RTOL_FD)


def test_rates_along_puma_motion():
    # End to end: d/dt J⁺(q(t), t) along q(t) = q0 + q̇ t equals J̇⁺(J_φ, J̇_φ).
    robot = Robot.from_builtin("puma560", tool_offset_m=(0.0, 0.0, 0.1))
    plane = TiltingPlane()
    data = robot.new_data()
    rng = np.random.default_rng(400)

    def jp_at(q, dq, t):
        k = robot.terms(data, q, dq, dynamics=False)
        ct = constraint_terms(plane, k.p_WE, k.J_v, k.Jdot_v, dq, t)
        return projectors(ct.J_phi, ct.Jdot_phi)

    for _ in range(5):
        q0, dq, t0 = rng.uniform(-2, 2, N), rng.standard_normal(N), float(rng.uniform(0, 2))
        pr = jp_at(q0, dq, t0)
        plus, minus = jp_at(q0 + H_FD * dq, dq, t0 + H_FD), jp_at(q0 - H_FD * dq, dq, t0 - H_FD)
        close(pr.Jp_dot, (plus.Jp - minus.Jp) / (2 * H_FD), RTOL_FD)
        close(pr.Q_dot, (plus.Q - minus.Q) / (2 * H_FD), RTOL_FD)


# --------------------------------------------------------------------------- 4. singular J
@pytest.mark.parametrize(
    "J",
    [
        np.zeros((1, N)),
        1e-6 * np.eye(1, N),  # J Jᵀ = 1e-12 < RANK_TOL = 1e-10
        np.vstack([np.arange(1.0, 7.0), 2.0 * np.arange(1.0, 7.0)]),  # parallel rows
        np.vstack([np.arange(1.0, 7.0), np.zeros(N)]),  # zero row
        np.vstack([np.arange(1.0, 7.0), np.arange(1.0, 7.0)]),  # equal rows
    ],
    ids=["M1-zero", "M1-tiny", "M2-parallel", "M2-zero-row", "M2-equal"],
)
def test_singular_jacobian_raises(J):
    Jd = np.ones_like(J)
    with pytest.raises(ConstraintError, match="J_phi"):
        pinv_and_rate(J, Jd)
    with pytest.raises(ConstraintError):
        projectors(J, Jd)


def test_nan_jacobian_raises():
    with pytest.raises(ConstraintError):
        pinv_and_rate(np.full((1, N), np.nan), np.zeros((1, N)))
    with pytest.raises(ConstraintError):
        pinv_and_rate(np.full((2, N), np.nan), np.zeros((2, N)))


# --------------------------------------------------------------------------- 5. M = 1 fast path
def test_m1_fast_path_equals_general_formula():
    # General matrix formulas of SPEC A.2, written here with np.linalg.inv of the 1×1 A.
    for seed in range(10):
        J, Jd = random_case(500 + seed, 1)
        A_inv = np.linalg.inv(J @ J.T)
        Jp_ref = J.T @ A_inv
        Jp_dot_ref = Jd.T @ A_inv - J.T @ A_inv @ (Jd @ J.T + J @ Jd.T) @ A_inv
        Jp, Jp_dot = pinv_and_rate(J, Jd)
        close(Jp, Jp_ref, TOL_ALG)
        close(Jp_dot, Jp_dot_ref, TOL_ALG)


def test_m1_fast_path_equals_library_general_path():
    # The library's general (M ≥ 2) path on J = [j; k], J̇ = [j̇; 0] with k ⟂ j, j̇: then
    # A = diag(|j|², |k|²) and J̇Jᵀ + JJ̇ᵀ = diag(2 j̇·j, 0), so column 0 of J⁺ and J̇⁺ is the
    # M = 1 result for (j, j̇).
    rng = np.random.default_rng(600)
    j, jd = rng.standard_normal(N), rng.standard_normal(N)
    k = rng.standard_normal(N)
    basis = np.linalg.qr(np.column_stack([j, jd]))[0]
    k -= basis @ (basis.T @ k)  # k ⟂ j, j̇  ⇒ A = diag(|j|², |k|²) and (J̇Jᵀ + JJ̇ᵀ) is diagonal
    Jp1, Jp1_dot = pinv_and_rate(j[None, :], jd[None, :])
    Jp2, Jp2_dot = pinv_and_rate(np.vstack([j, k]), np.vstack([jd, np.zeros(N)]))
    close(Jp2[:, :1], Jp1, TOL_ALG)
    close(Jp2_dot[:, :1], Jp1_dot, TOL_ALG)


def test_projectors_of_unit_row_are_textbook():
    # For a unit row n: J⁺ = nᵀ, P = n nᵀ (direct formula).
    n = np.array([1.0, 2.0, 0.0, -1.0, 0.5, 3.0])
    n /= np.linalg.norm(n)
    pr = projectors(n[None, :], np.zeros((1, N)))
    close(pr.Jp[:, 0], n, TOL_ALG)
    close(pr.P, np.outer(n, n), TOL_ALG)
    close(pr.Q_dot, np.zeros((N, N)), TOL_ALG)
    assert math.isclose(np.trace(pr.P), 1.0, abs_tol=1e-14)
