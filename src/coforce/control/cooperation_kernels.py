"""The cooperation laws' numerical core (a kernel module, :mod:`coforce.kernels`): one sample of
arm i's implicit or explicit law, written once for both paths; the equations are documented in
:mod:`coforce.control.cooperation`.

Python path: ``A`` is a :class:`coforce.models.rbd.PinocchioFrameArm`; compiled path: a
packed arm ``(floats, integers)`` (:func:`coforce.models.rbd.pack_arm`). ``G`` is the chain's
geometry (:mod:`coforce.sim.multiarm_kernels`). The arms' own blocks J_φi, J̇_φi of the closed
chain (:func:`own_block`) are here, below the plant, which uses them too.
"""

from __future__ import annotations

import numpy as np

from coforce.kernels import kernel
from coforce.models.surfaces import RANK_TOL

OK, SINGULAR = 0, 2


@kernel
def jacobi_extremes(D):
    """(λ_min, λ_max) of a small symmetric D by cyclic Jacobi rotations (to round-off): the
    compiled twin's eigenvalue test, where LAPACK's call costs ten times the arithmetic of a
    6 × 6 matrix."""
    A = D.copy()
    n = A.shape[0]
    fro = 0.0
    for i in range(n):
        for j in range(n):
            fro += A[i, j] * A[i, j]
    for _ in range(30):
        off = 0.0
        for i in range(n):
            for j in range(i + 1, n):
                off += A[i, j] * A[i, j]
        if not off > 1e-30 * fro:  # |off-diagonal| below 1e-15 |D| (also stops on NaN)
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = A[p, q]
                if apq == 0.0:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                for k in range(n):
                    akp, akq = A[k, p], A[k, q]
                    A[k, p] = c * akp - s * akq
                    A[k, q] = s * akp + c * akq
                for k in range(n):
                    apk, aqk = A[p, k], A[q, k]
                    A[p, k] = c * apk - s * aqk
                    A[q, k] = s * apk + c * aqk
    lo, hi = A[0, 0], A[0, 0]
    for i in range(1, n):
        lo, hi = min(lo, A[i, i]), max(hi, A[i, i])
    if not np.isfinite(fro):
        return np.nan, np.nan
    return lo, hi


COMPILED = globals().get("__coforce_compiled__", False)
if COMPILED:
    from coforce.kernels import compiled as _compiled

    rb_law_terms = _compiled("coforce.models.rbd").packed_frame_law_terms
    _r = _compiled("coforce.models.rbd")
    mm, mv, vv = _r._mm, _r._mv, _r._vv  # small products by loops (BLAS calls cost more)
    _spd_inverse = _r.spd_inverse

    @kernel
    def checked_inverse(D, tol, relative):
        """(λ_min(D) > tol · (max(1, λ_max(D)) if relative else 1), D⁻¹) for a small symmetric
        D, without LAPACK (its calls cost ten times the arithmetic of a 6 × 6 matrix): D⁻¹ by
        Cholesky, and the test decided by the bounds λ_min ≥ 1/‖D⁻¹‖_∞, λ_max ≤ ‖D‖_∞ where
        they suffice, by Jacobi's eigenvalues where they do not."""
        Di = _spd_inverse(D)
        n = D.shape[0]
        a, b = 0.0, 0.0
        for i in range(n):
            ra, rb = 0.0, 0.0
            for j in range(n):
                ra += abs(Di[i, j])
                rb += abs(D[i, j])
            a, b = max(a, ra), max(b, rb)
        if a == a and a > 0.0 and 1.0 / a > tol * (max(1.0, b) if relative else 1.0):
            return True, Di
        lo, hi = jacobi_extremes(D)
        return lo > tol * (max(1.0, hi) if relative else 1.0), Di

else:
    mm = mv = vv = np.dot

    def rb_law_terms(A, q, dq):
        return A.frame_law_terms(q, dq)

    def checked_inverse(D, tol, relative):
        w = np.linalg.eigvalsh(D)
        ok = w[0] > tol * (max(1.0, w[-1]) if relative else 1.0)
        return ok, (np.linalg.inv(D) if ok else D)


@kernel
def to_world(Rb, tb, p, R, J, Jd):
    """An arm's tool frame (x_E, R_E, J, J̇ in its base's axes) in the world (world ← base)."""
    n = J.shape[1]
    Jw = np.empty((6, n))
    Jdw = np.empty((6, n))
    Jw[:3] = mm(Rb, J[:3])
    Jw[3:] = mm(Rb, J[3:])
    Jdw[:3] = mm(Rb, Jd[:3])
    Jdw[3:] = mm(Rb, Jd[3:])
    return mv(Rb, p) + tb, mm(Rb, R), Jw, Jdw


@kernel
def own_block(i, L, rows, d, R, J, Jd, dq):
    """(J_φi, J̇_φi), each (M, N_i), of arm i from its *own* world tool frame (R, J, J̇) and
    joint velocity (:meth:`coforce.sim.multiarm.ClosedChain.own_block`): the rows of pair j
    are J_φj,j = J_j[rows] for arm i = j, and for arm 0

        J_φj,0 = [−J_0,v + [r_j]× J_0,ω; −J_0,ω],  r_j = R_0 d_j                      (A29)
        J̇_φj,0 = [−J̇_0,v + [ω_0 × r_j]× J_0,ω + [r_j]× J̇_0,ω; −J̇_0,ω],  ω_0 = J_0,ω q̇_0."""
    k, n = rows.shape[0], J.shape[1]
    M = k * (L - 1)
    B = np.zeros((M, n))
    Bd = np.zeros((M, n))
    if i >= 1:
        B[(i - 1) * k : i * k] = J[rows]
        Bd[(i - 1) * k : i * k] = Jd[rows]
        return B, Bd
    Jw, Jdw = J[3:], Jd[3:]
    w = mv(Jw, dq)  # ω_0
    full = np.zeros((6, n))
    fulld = np.zeros((6, n))
    for j in range(1, L):
        rj = mv(R, d[j])
        rx, ry, rz = rj[0], rj[1], rj[2]
        ux, uy, uz = (
            w[1] * rz - w[2] * ry,
            w[2] * rx - w[0] * rz,
            w[0] * ry - w[1] * rx,
        )  # ω_0 × r_j
        for c in range(n):  # column by column: [r]× a = r × a
            ax, ay, az = Jw[0, c], Jw[1, c], Jw[2, c]
            bx, by, bz = Jdw[0, c], Jdw[1, c], Jdw[2, c]
            full[0, c] = (ry * az - rz * ay) - J[0, c]
            full[1, c] = (rz * ax - rx * az) - J[1, c]
            full[2, c] = (rx * ay - ry * ax) - J[2, c]
            fulld[0, c] = (uy * az - uz * ay) + (ry * bz - rz * by) - Jd[0, c]
            fulld[1, c] = (uz * ax - ux * az) + (rz * bx - rx * bz) - Jd[1, c]
            fulld[2, c] = (ux * ay - uy * ax) + (rx * by - ry * bx) - Jd[2, c]
            for r in range(3):
                full[3 + r, c] = -Jw[r, c]
                fulld[3 + r, c] = -Jdw[r, c]
        for a in range(k):
            B[(j - 1) * k + a] = full[rows[a]]
            Bd[(j - 1) * k + a] = fulld[rows[a]]
    return B, Bd


@kernel
def pinv_rate(J, Jd):
    """(status, J⁺, J̇⁺) (N, M): the right inverse J⁺ = Jᵀ(JJᵀ)⁻¹ (A7) for M ≤ N, the left
    inverse (JᵀJ)⁻¹Jᵀ for M > N (module docstring of coforce.control.cooperation), and their
    rates; SINGULAR when JJᵀ (JᵀJ) has an eigenvalue at or below RANK_TOL."""
    M, N = J.shape
    if M <= N:
        A = mm(J, J.T)
        ok, Ai = checked_inverse(A, RANK_TOL, False)
        if not ok:
            return SINGULAR, J.T.copy(), Jd.T.copy()
        Jp = mm(J.T, Ai)  # (A7)
        return OK, Jp, mm(Jd.T, Ai) - mm(Jp, mm(mm(Jd, J.T) + mm(J, Jd.T), Ai))
    A = mm(J.T, J)
    ok, Ai = checked_inverse(A, RANK_TOL, False)
    if not ok:
        return SINGULAR, J.T.copy(), Jd.T.copy()
    Jp = mm(Ai, J.T)
    return OK, Jp, mm(Ai, Jd.T) - mm(Ai, mm(mm(Jd.T, J) + mm(J.T, Jd), Jp))


@kernel
def law(
    A,
    G,
    i,
    q,
    dq,
    f,
    q_d,
    dq_d,
    ddq_d,
    p_d,
    pdot_d,
    P_d,
    f_d,
    P,
    dF,
    gamma,
    beta,
    lam,
    K_s,
    K_f,
    explicit,
    T,
    out,
):
    """Arm i's sample into ``out`` (2N + 4M + 1): τ_i, s_i, ΔP_i, Δp_i, V_i, then the next
    memory P_i + T J_φi q̇_i (A32) and ΔF + TΔf (explicit; ΔF itself otherwise); returns the
    status. J_φi and J̇_φi from arm i's own joint state (:func:`own_block`).

    With a = q̇_d − γΔq, b = q̈_d − γΔq̇, w = p_d − βΔP [+ λΔF], ẇ = ṗ_d − βΔp [+ λΔf], Q = I − J⁺J
    and Q̇ = −(J̇⁺J + J⁺J̇), the references are evaluated in the algebraically identical compact
    form (no N×N projector)

        q̇_r = a + J⁺(w − J a)                          = Q a + J⁺w             (A32)/(A33)
        q̈_r = b + J⁺(ẇ − J b − J̇ a) + J̇⁺(w − J a)    = Q b + Q̇ a + J̇⁺w + J⁺ẇ

    and τ = H q̈_r + h − (C + K_s) s − J_φᵀ f_ff, h = C q̇ + G, f_ff = f_d [− K_f ΔF], which is
    H q̈_r + C q̇_r + G − K_s s − J_φᵀ f_ff: (A13)/(A22) per arm. V_i = ½ sᵀH s [+ (λ/2)ΔFᵀΔF],
    arm i's share of (A36).
    """
    p, R, J6, Jd6, H, C, h = rb_law_terms(A, q, dq)
    return law_with(
        G, i, q, dq, f, q_d, dq_d, ddq_d, p_d, pdot_d, P_d, f_d, P, dF, gamma, beta, lam, K_s,
        K_f, explicit, T, out, p, R, J6, Jd6, H, C, h,
    )  # fmt: skip


@kernel
def law_with(
    G, i, q, dq, f, q_d, dq_d, ddq_d, p_d, pdot_d, P_d, f_d, P, dF, gamma, beta, lam, K_s,
    K_f, explicit, T, out, p, R, J6, Jd6, H, C, h,
):  # fmt: skip
    """:func:`law` from arm i's terms at (q, q̇) in its base's axes (the tuple of
    :func:`coforce.models.rbd.frame_law_terms`)."""
    bR, bt, noff, rows, d, _ = G
    L = noff.shape[0] - 1
    p, R, J6, Jd6 = to_world(bR[i], bt[i], p, R, J6, Jd6)
    J, Jd = own_block(i, L, rows, d, R, J6, Jd6, dq)  # own joint state only
    status, Jp, Jpd = pinv_rate(J, Jd)
    a = dq_d - gamma * (q - q_d)
    b = ddq_d - gamma * (dq - dq_d)
    dP = P - P_d  # ΔP_i (A32)
    Jdq = mv(J, dq)
    dp = Jdq - p_d  # Δp_i
    df = f - f_d  # Δf, from this arm's own force sensor
    if explicit:
        w = p_d - beta * dP + lam * dF
        wdot = pdot_d - beta * dp + lam * df
        f_ff = f_d - mv(K_f, dF)
    else:
        w = p_d - beta * dP
        wdot = pdot_d - beta * dp
        f_ff = f_d.copy()
    w_Ja = w - mv(J, a)
    dq_r = a + mv(Jp, w_Ja)  # (A32)/(A33)
    ddq_r = b + mv(Jp, wdot - mv(J, b) - mv(Jd, a)) + mv(Jpd, w_Ja)
    s = dq - dq_r
    tau = mv(H, ddq_r) + h - mv(C + K_s, s) - mv(J.T, f_ff)  # (A13)/(A22) per arm
    V = 0.5 * vv(s, mv(H, s))  # (A36)
    if explicit:
        V += 0.5 * lam * vv(dF, dF)
    N, M = q.shape[0], J.shape[0]
    out[:N] = tau
    out[N : 2 * N] = s
    o = 2 * N
    out[o : o + M] = dP
    out[o + M : o + 2 * M] = dp
    out[o + 2 * M] = V
    out[o + 2 * M + 1 : o + 3 * M + 1] = P + T * Jdq  # P_i(t_{k+1}) (A32)
    out[o + 3 * M + 1 : o + 4 * M + 1] = dF + T * df if explicit else dF
    return status
