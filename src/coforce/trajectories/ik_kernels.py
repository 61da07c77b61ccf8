"""The desired joint motion of a square arm (a kernel module, :mod:`coforce.kernels`): Newton's
inverse kinematics and q̇_d, q̈_d of a block of task samples, written once for both paths.

Python path: ``A`` is a :class:`coforce.trajectories.ik.PinocchioIKArm` (Pinocchio's
kinematics: ``pose(q) -> (x_E, R_E, J)``, ``frame(q, q̇) -> (x_E, R_E, J, J̇)``), the linear
algebra NumPy's and log3 Pinocchio's. Compiled path: ``A`` is a packed arm
(:func:`coforce.models.rbd.pack_arm`), the kinematics :func:`coforce.models.rbd.packed_frame`
(tested equal to Pinocchio's), the small inverses by loops and log3 :func:`log3` (tested equal to
Pinocchio's). J is the tool's 6-D Jacobian [J_v; J_ω] in world axes (LOCAL_WORLD_ALIGNED),
[ẍ; ω̇] = J q̈ + J̇ q̇.

Per sample t_k of the block (an arm with as many joints as task coordinates, m = 6 for the tool
pose, 3 for its position):

    Newton:  q ← q + Δq,  J Δq = e,  e = [x_d − x_E; log(R_d R_Eᵀ)] (or x_d − x_E),
             until max|e| < tol; from the previous sample's q_d (from the guess at the first)
    rates:   q̇_d = J⁻¹ V_d,  q̈_d = J⁻¹ (A_d − J̇(q_d, q̇_d) q̇_d),  V_d = [v_d; ω_d], A_d = [a_d; ω̇_d]

then the checks, in this order: Newton converged, J not near singular (σ_min/σ_max ≥
SIGMA_RATIO), q̇_d and q̈_d finite, q_d within the joint limits. The status and the sample that
failed go back to :mod:`coforce.trajectories.tasks`, which turns them into the errors.
"""

from __future__ import annotations

import numpy as np

from coforce.kernels import kernel

OK, NO_CONVERGENCE, SINGULAR, NONFINITE, LIMITS = 0, 1, 2, 3, 4

#: σ_min/σ_max of J below which the desired motion is refused as singular (chosen)
SIGMA_RATIO = 1e-4
#: a Newton step longer than this (max-norm, rad or m) is shortened to it (chosen: far from the
#: solution the linearisation is poor)
MAX_STEP = 0.5
#: a joint beyond its limit by more than this [rad or m] is outside (chosen: rounding)
LIMIT_TOL = 1e-9

COMPILED = globals().get("__coforce_compiled__", False)
if COMPILED:
    from coforce.kernels import compiled as _compiled

    _r = _compiled("coforce.models.rbd")
    mv, max_abs, all_finite = _r._mv, _r.max_abs, _r.all_finite  # loops: no BLAS, no temporaries
    arm_of, _forward, _tool_frame = _r.unpack, _r._forward, _r._tool_frame

    @kernel
    def rb_frame(A, q, dq):  # rbd's packed_frame, of the arm unpacked once (arm_of)
        R, o, z, w, v = _forward(A, q, dq)
        return _tool_frame(A, q, dq, R, o, z, w, v)

    @kernel
    def rb_pose(A, q):
        p, R, J, _ = rb_frame(A, q, np.zeros(q.shape[0]))
        return p, R, J

    @kernel
    def rate_jacobian(A, q, J, m):
        return J  # rb_pose's J is the frame's at any q̇: the same numbers
else:
    import pinocchio as _pin

    mv = np.dot

    def max_abs(a):
        return float(np.max(np.abs(a)))

    def all_finite(a):
        return bool(np.all(np.isfinite(a)))

    def arm_of(A):
        return A

    def rb_frame(A, q, dq):
        return A.frame(q, dq)

    def rb_pose(A, q):
        return A.pose(q)

    def rate_jacobian(A, q, J, m):
        """J of Pinocchio's pass that also gives J̇ (it may differ from pose's in the last bit)."""
        return A.frame(q, np.zeros(q.shape[0]))[2][:m].copy()


@kernel
def _inverse_loops(M):
    """(M⁻¹, True) by Gauss-Jordan elimination with partial pivoting, or (·, False) when a
    pivot is exactly zero. For the small square matrices here, loops cost less than LAPACK."""
    n = M.shape[0]
    a = M.copy()
    inv = np.eye(n)
    for c in range(n):
        p, best = c, abs(a[c, c])
        for r in range(c + 1, n):
            if abs(a[r, c]) > best:
                p, best = r, abs(a[r, c])
        if not best > 0.0:
            return inv, False
        if p != c:
            for j in range(n):
                a[c, j], a[p, j] = a[p, j], a[c, j]
                inv[c, j], inv[p, j] = inv[p, j], inv[c, j]
        d = 1.0 / a[c, c]
        for j in range(n):
            a[c, j] *= d
            inv[c, j] *= d
        for r in range(n):
            if r != c:
                f = a[r, c]
                if f != 0.0:
                    for j in range(n):
                        a[r, j] -= f * a[c, j]
                        inv[r, j] -= f * inv[c, j]
    return inv, True


def _inverse_numpy(M):
    """(M⁻¹, True), or (M, False) when M is singular (the Python path: NumPy's LAPACK)."""
    try:
        return np.linalg.inv(M), True
    except np.linalg.LinAlgError:
        return M, False


@kernel
def _step_loops(J, e):
    """The Newton step Δq of J Δq = e: J⁻¹ e for a square, invertible J, else the least-squares
    (minimum-norm) step (numba's lstsq, rcond = machine precision)."""
    if J.shape[0] == J.shape[1]:
        Ji, ok = _inverse_loops(J)
        if ok:
            return mv(Ji, e)
    return np.linalg.lstsq(J, e)[0]


def _step_numpy(J, e):
    """The Newton step Δq of J Δq = e by NumPy's least squares (the minimum-norm step)."""
    return np.linalg.lstsq(J, e, rcond=None)[0]


def _solve_numpy(J, Ji, b):
    """J⁻¹ b by NumPy's solve (the Python path; Ji unused)."""
    return np.linalg.solve(J, b)


@kernel
def _solve_loops(J, Ji, b):
    """J⁻¹ b as the product with the inverse Ji already formed (the compiled path)."""
    return mv(Ji, b)


@kernel
def log3(R):
    """The rotation vector θ a of R = exp([θ a]×), 0 ≤ θ ≤ π (the inverse of Rodrigues' formula
    R = I + sin θ [a]× + (1 − cos θ) [a]×²): with vee(R − Rᵀ) = 2 sin θ a and tr R = 1 + 2 cos θ,

        θ = atan2(|vee(R − Rᵀ)|/2, (tr R − 1)/2),  θ a = θ/(2 sin θ) vee(R − Rᵀ),

    with the series θ/(2 sin θ) = ½ (1 + θ²/6 + 7θ⁴/360) for small θ; near θ = π (sin θ → 0)
    a from the diagonal, a_i² = (R_ii − cos θ)/(1 − cos θ), its sign from vee(R − Rᵀ), and the
    other components from R_ij + R_ji = 2 (1 − cos θ) a_i a_j."""
    v0, v1, v2 = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]  # 2 sin θ a
    s = 0.5 * np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    th = np.arctan2(s, c)
    out = np.zeros(3)
    if th < 1e-3:  # chosen: the series' next term θ⁶ is below rounding there
        t2 = th * th
        f = 0.5 * (1.0 + t2 / 6.0 + 7.0 * t2 * t2 / 360.0)
        out[0], out[1], out[2] = f * v0, f * v1, f * v2
        return out
    if th < np.pi - 1e-2:  # chosen (Pinocchio's bound): sin θ ≥ 1e-2 keeps θ/(2 sin θ) accurate
        f = th / (2.0 * s)
        out[0], out[1], out[2] = f * v0, f * v1, f * v2
        return out
    omc = 1.0 - c
    d = np.array([R[0, 0], R[1, 1], R[2, 2]])
    i = int(np.argmax(d))  # the largest |a_i|: the best conditioned
    a = np.zeros(3)
    a[i] = np.sqrt(max(0.0, (d[i] - c) / omc))
    if (v0, v1, v2)[i] < 0.0:  # sin θ a_i has the sign of vee_i (θ < π)
        a[i] = -a[i]
    for j in range(3):
        if j != i:
            a[j] = (R[i, j] + R[j, i]) / (2.0 * omc * a[i])
    nrm = np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    for j in range(3):
        out[j] = th * a[j] / nrm
    return out


# the per-path primitives: the same numbers to rounding (tests/test_ik_kernels.py)
@kernel
def _abt_loops(A, B):
    """A Bᵀ of 3 × 3 matrices by loops."""
    out = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[j, 0] + A[i, 1] * B[j, 1] + A[i, 2] * B[j, 2]
    return out


def _abt_numpy(A, B):
    return A @ B.T


# the per-path primitives: the same numbers to rounding (tests/test_ik_kernels.py)
if COMPILED:
    inverse, newton_step, solve_with = _inverse_loops, _step_loops, _solve_loops
    rot_log, abt = log3, _abt_loops
else:
    inverse, newton_step, solve_with = _inverse_numpy, _step_numpy, _solve_numpy
    rot_log, abt = _pin.log3, _abt_numpy


@kernel
def pose_error(p, R, p_des, R_des, m):
    """e = [x_d − x_E; log(R_d R_Eᵀ)] (m = 6) or x_d − x_E (m = 3)."""
    e = np.zeros(m)
    for r in range(3):
        e[r] = p_des[r] - p[r]
    if m == 6:
        w = rot_log(abt(R_des, R))
        for r in range(3):
            e[3 + r] = w[r]
    return e


@kernel
def newton(A, q0, p_des, R_des, m, tol, max_iter):
    """:func:`unpacked_newton` of the arm ``A`` (packed, on the compiled path)."""
    return unpacked_newton(arm_of(A), q0, p_des, R_des, m, tol, max_iter)


@kernel
def unpacked_newton(A, q0, p_des, R_des, m, tol, max_iter):
    """(q, J, residual, status) of Newton's method from q0 on the tool pose (m = 6) or position
    (m = 3): J Δq = e (:func:`_step_loops`, :func:`_step_numpy`); a step longer than MAX_STEP is
    shortened to it. J (m, n) is the Jacobian at the q returned."""
    q = q0.copy()
    err = np.inf
    for _ in range(max_iter):
        p, R, J6 = rb_pose(A, q)
        J = J6[:m].copy()
        e = pose_error(p, R, p_des, R_des, m)
        err = max_abs(e)
        if err < tol:
            return q, J, err, OK
        if not err < np.inf:  # NaN or Inf: no step will help
            return q, J, err, NO_CONVERGENCE
        dq = newton_step(J, e)
        step = max_abs(dq)
        if step > MAX_STEP:
            dq = dq * (MAX_STEP / step)
        q = q + dq
    p, R, J6 = rb_pose(A, q)
    return q, J6[:m].copy(), err, NO_CONVERGENCE


@kernel
def _singular_values(J):
    return np.linalg.svd(J)[1]


@kernel
def sigma_ratio(J, Ji, ok):
    """σ_min/σ_max of the square J, exactly when it is below SIGMA_RATIO (by the SVD), else a
    lower bound of it at least SIGMA_RATIO: σ_max ≤ ‖J‖_F and σ_min ≥ 1/‖J⁻¹‖_F give
    σ_min/σ_max ≥ 1/(‖J‖_F ‖J⁻¹‖_F), which saves the SVD away from singular configurations.
    ``Ji``: J⁻¹ when ``ok``."""
    if ok:
        fj, fi = 0.0, 0.0
        for x in J.ravel():
            fj += x * x
        for x in Ji.ravel():
            fi += x * x
        bound = 1.0 / np.sqrt(fj * fi)
        if bound >= SIGMA_RATIO:
            return bound
    s = _singular_values(J)
    return s[-1] / s[0]


@kernel
def _outside(q, lo, hi, limited):
    """The first joint beyond its limits by more than LIMIT_TOL, or −1."""
    for j in range(q.shape[0]):
        if limited[j] and (q[j] < lo[j] - LIMIT_TOL or q[j] > hi[j] + LIMIT_TOL):
            return j
    return -1


@kernel
def square_block(
    A, P, V, Acc, Rd, W, dW, m, q_prev, lo, hi, limited, tol, max_iter, Q, DQ, DDQ, info,
):  # fmt: skip
    """Rows (q_d, q̇_d, q̈_d) of the task samples k = 0 … K−1 of the block (module docstring)
    into Q, DQ, DDQ (K, n): positions P, velocities V, accelerations Acc (K, 3), and for m = 6
    orientations Rd (K, 3, 3), angular velocities W and accelerations dW (K, 3). Newton starts
    from q_prev, the previous sample's q_d (or the guess). Returns (status, k): k the sample that failed (K when all are OK);
    ``info`` (3): the residual, σ_min/σ_max and the joint of that sample."""
    K, n = Q.shape[0], Q.shape[1]
    A = arm_of(A)  # unpacked once for the block (compiled path)
    q = q_prev.copy()
    Vk = np.zeros(m)
    Ak = np.zeros(m)
    for k in range(K):
        q, J, err, status = unpacked_newton(A, q, P[k], Rd[k], m, tol, max_iter)
        info[0] = err
        for i in range(n):
            Q[k, i] = q[i]  # row k, also when a check below refuses it (the error shows q_d)
        if status != OK:
            return status, k
        J = rate_jacobian(A, q, J, m)
        Ji, ok = inverse(J)
        ratio = sigma_ratio(J, Ji, ok)
        info[1] = ratio
        if not ratio >= SIGMA_RATIO:
            return SINGULAR, k
        for r in range(3):
            Vk[r], Ak[r] = V[k, r], Acc[k, r]
            if m == 6:
                Vk[3 + r], Ak[3 + r] = W[k, r], dW[k, r]
        dq = solve_with(J, Ji, Vk)
        Jd = rb_frame(A, q, dq)[3]
        ddq = solve_with(J, Ji, Ak - mv(Jd[:m].copy(), dq))
        if not (all_finite(dq) and all_finite(ddq)):
            return NONFINITE, k
        j = _outside(q, lo, hi, limited)
        info[2] = j
        if j >= 0:
            return LIMITS, k
        for i in range(n):
            DQ[k, i], DDQ[k, i] = dq[i], ddq[i]
    return OK, K
