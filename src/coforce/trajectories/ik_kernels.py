"""The desired joint motion of a square arm (a kernel module, :mod:`coforce.kernels`): Newton's
inverse kinematics and q̇_d, q̈_d of a block of task samples, written once for both paths.

Python path: ``A`` has a method ``frame(q, q̇) -> (x_E, R_E, J, J̇)`` (Pinocchio's, e.g.
:class:`coforce.models.rbd.PinocchioFrameArm`). Compiled path: ``A`` is a packed arm
(:func:`coforce.models.rbd.pack_arm`) and the frame comes from
:func:`coforce.models.rbd.packed_frame` (tested equal to Pinocchio's). J is the tool's 6-D
Jacobian [J_v; J_ω] in world axes (LOCAL_WORLD_ALIGNED), [ẍ; ω̇] = J q̈ + J̇ q̇.

Per sample t_k of the block (an arm with as many joints as task coordinates, m = 6 for the tool
pose, 3 for its position):

    Newton:  q ← q + Δq,  J Δq = e,  e = [x_d − x_E; log(R_d R_Eᵀ)] (or x_d − x_E),
             until max|e| < tol; from the prediction q_d + q̇_d h + ½ q̈_d h² of the previous
             sample (from the guess at the first)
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
    rb_frame = _r.packed_frame
    mv = _r._mv  # small products by loops (BLAS calls cost more)
else:
    mv = np.dot

    def rb_frame(A, q, dq):
        return A.frame(q, dq)


@kernel
def _finite(a):
    return np.all(np.isfinite(a))


@kernel
def _max_abs(a):
    """max |a_i|; NaN when any a_i is NaN."""
    m = 0.0
    for x in a.ravel():
        ax = abs(x)
        if ax != ax:
            return ax
        if ax > m:
            m = ax
    return m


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


if COMPILED:
    inverse = _inverse_loops

    def _lstsq_impl(J, e):  # numba's lstsq: rcond = machine precision (the default)
        return np.linalg.lstsq(J, e)[0]

    lstsq = kernel(_lstsq_impl)
else:
    inverse = _inverse_numpy

    def lstsq(J, e):
        return np.linalg.lstsq(J, e, rcond=None)[0]


@kernel
def log3(R):
    """The rotation vector θ a of R = exp([θ a]×), 0 ≤ θ ≤ π (the inverse of Rodrigues' formula
    R = I + sin θ [a]× + (1 − cos θ) [a]×²):

        θ = arccos((tr R − 1)/2),  θ a = θ/(2 sin θ) vee(R − Rᵀ)

    with the series θ/(2 sin θ) = ½ (1 + θ²/6 + 7θ⁴/360) for small θ, and near θ = π (where
    sin θ → 0) a from the diagonal, a_i² = (R_ii − cos θ)/(1 − cos θ), signs from vee(R − Rᵀ)
    and the off-diagonal sums R_ij + R_ji = 2 (1 − cos θ) a_i a_j."""
    v0, v1, v2 = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]  # 2 sin θ a
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    c = min(1.0, max(-1.0, c))
    th = np.arccos(c)
    out = np.zeros(3)
    if th < 1e-3:  # chosen: the series' next term θ⁶ is below rounding there
        t2 = th * th
        f = 0.5 * (1.0 + t2 / 6.0 + 7.0 * t2 * t2 / 360.0)
        out[0], out[1], out[2] = f * v0, f * v1, f * v2
        return out
    if th < np.pi - 1e-3:  # chosen: 2 sin θ ≥ 2e-3 keeps θ/(2 sin θ) accurate
        f = th / (2.0 * np.sin(th))
        out[0], out[1], out[2] = f * v0, f * v1, f * v2
        return out
    omc = 1.0 - c
    d = np.array([R[0, 0], R[1, 1], R[2, 2]])
    i = int(np.argmax(d))  # the largest |a_i|: the best conditioned
    a = np.zeros(3)
    a[i] = np.sqrt(max(0.0, (d[i] - c) / omc))
    sv = (v0, v1, v2)[i]
    if sv < 0.0:  # sin θ a_i has the sign of vee_i (θ < π)
        a[i] = -a[i]
    for j in range(3):
        if j != i:
            a[j] = (R[i, j] + R[j, i]) / (2.0 * omc * a[i])
    nrm = np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    for j in range(3):
        out[j] = th * a[j] / nrm
    return out


@kernel
def _abt(A, B):
    """A Bᵀ of 3 × 3 matrices by loops."""
    out = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[j, 0] + A[i, 1] * B[j, 1] + A[i, 2] * B[j, 2]
    return out


@kernel
def pose_error(p, R, p_des, R_des, m):
    """e = [x_d − x_E; log(R_d R_Eᵀ)] (m = 6) or x_d − x_E (m = 3)."""
    e = np.zeros(m)
    for r in range(3):
        e[r] = p_des[r] - p[r]
    if m == 6:
        w = log3(_abt(R_des, R))
        for r in range(3):
            e[3 + r] = w[r]
    return e


@kernel
def newton(A, q0, p_des, R_des, m, tol, max_iter):
    """(q, J, residual, status) of Newton's method from q0 on the tool pose (m = 6) or position
    (m = 3): Δq = J⁻¹ e for a square J, the least-squares (minimum-norm) step otherwise; a step
    longer than MAX_STEP is shortened to it. J (m, n) is the Jacobian at the q returned."""
    n = q0.shape[0]
    q = q0.copy()
    zero = np.zeros(n)
    err = np.inf
    for _ in range(max_iter):
        p, R, J6, _ = rb_frame(A, q, zero)
        J = J6[:m].copy()
        e = pose_error(p, R, p_des, R_des, m)
        err = _max_abs(e)
        if err < tol:
            return q, J, err, OK
        if not err < np.inf:  # NaN or Inf: no step will help
            return q, J, err, NO_CONVERGENCE
        ok = False
        if m == n:
            Ji, ok = inverse(J)
            if ok:
                dq = mv(Ji, e)
        if not ok:
            dq = lstsq(J, e)
        step = _max_abs(dq)
        if step > MAX_STEP:
            dq = dq * (MAX_STEP / step)
        q = q + dq
    p, R, J6, _ = rb_frame(A, q, zero)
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
    A, P, V, Acc, Rd, W, dW, m, q_prev, dq_prev, ddq_prev, first, h, lo, hi, limited, tol,
    max_iter, Q, DQ, DDQ, info,
):  # fmt: skip
    """Rows (q_d, q̇_d, q̈_d) of the task samples k = 0 … K−1 of the block (module docstring)
    into Q, DQ, DDQ (K, n): positions P, velocities V, accelerations Acc (K, 3), and for m = 6
    orientations Rd (K, 3, 3), angular velocities W and accelerations dW (K, 3). The previous
    sample (q_prev, dq_prev, ddq_prev) is the start of the prediction, unless ``first`` (then
    q_prev is the guess). Returns (status, k): k the sample that failed (K when all are OK);
    ``info`` (3): the residual, σ_min/σ_max and the joint of that sample."""
    K, n = Q.shape[0], Q.shape[1]
    q, dq, ddq = q_prev.copy(), dq_prev.copy(), ddq_prev.copy()
    Vk = np.zeros(m)
    Ak = np.zeros(m)
    for k in range(K):
        if first and k == 0:
            q0 = q
        else:
            q0 = q + h * dq + (0.5 * h * h) * ddq
        q, J, err, status = newton(A, q0, P[k], Rd[k], m, tol, max_iter)
        info[0] = err
        for i in range(n):
            Q[k, i] = q[i]  # row k, also when a check below refuses it (the error shows q_d)
        if status != OK:
            return status, k
        Ji, ok = inverse(J)
        ratio = sigma_ratio(J, Ji, ok)
        info[1] = ratio
        if not ratio >= SIGMA_RATIO:
            return SINGULAR, k
        for r in range(3):
            Vk[r], Ak[r] = V[k, r], Acc[k, r]
            if m == 6:
                Vk[3 + r], Ak[3 + r] = W[k, r], dW[k, r]
        dq = mv(Ji, Vk)
        Jd = rb_frame(A, q, dq)[3]
        ddq = mv(Ji, Ak - mv(Jd[:m].copy(), dq))
        if not (_finite(dq) and _finite(ddq)):
            return NONFINITE, k
        j = _outside(q, lo, hi, limited)
        info[2] = j
        if j >= 0:
            return LIMITS, k
        for i in range(n):
            DQ[k, i], DDQ[k, i] = dq[i], ddq[i]
    return OK, K
