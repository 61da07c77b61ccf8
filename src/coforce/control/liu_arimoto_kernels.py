"""The Liu-Arimoto laws' numerical core (a kernel module, :mod:`coforce.kernels`): one sample
of (A10)–(A13) or (A19)–(A22), written once for both paths; the equations and their discrete
form are documented in :mod:`coforce.control.liu_arimoto`.

Python path: ``A`` is a :class:`coforce.models.rbd.PinocchioArm`, ``S`` a
:class:`~coforce.models.surfaces.Surface`. Compiled path: ``A`` a packed arm
(:func:`coforce.models.rbd.pack_arm`; :func:`law_arm` takes it unpacked), ``S`` a packed
built-in surface.
"""

from __future__ import annotations

import numpy as np

from coforce.kernels import kernel
from coforce.models.surfaces import RANK_TOL

OK, SINGULAR = 0, 2

COMPILED = globals().get("__coforce_compiled__", False)
if COMPILED:
    from coforce.kernels import compiled as _compiled

    _r = _compiled("coforce.models.rbd")
    rb_law_terms, arm_of = _r.law_terms, _r.unpack
    surface_terms = _compiled("coforce.models.surface_kernels").surface_terms
    mm, mv, vv = _r._mm, _r._mv, _r._vv  # small products by loops (BLAS calls cost more)
else:
    mm = mv = vv = np.dot

    def rb_law_terms(A, q, dq):
        return A.law_terms(q, dq)

    def arm_of(A):
        return A

    def surface_terms(S, x, v, t):
        return S.evaluate(x, v, t)


@kernel
def pinv_and_rate(J, Jdot):
    """(status, a, J⁺, J̇⁺) for J (M, N) of full row rank (A7 and its derivative):

        J⁺ = J_φᵀ A⁻¹,  J̇⁺ = J̇_φᵀ A⁻¹ − J_φᵀ A⁻¹ (J̇_φ J_φᵀ + J_φ J̇_φᵀ) A⁻¹,  A = J_φ J_φᵀ

    (M = 1: A = |j|², a division). ``a``: the smallest eigenvalue of A; status SINGULAR when
    it is at or below RANK_TOL (J⁺ and J̇⁺ then are not to be used)."""
    if J.shape[0] == 1:  # M = 1: A = |j|² is a scalar
        j, jd = J[0], Jdot[0]
        a = vv(j, j)
        status = OK if a > RANK_TOL else SINGULAR
        Jp = J.T / a  # (A7)
        return status, a, Jp, Jdot.T / a - Jp * (2.0 * vv(jd, j) / a)
    A = mm(J, J.T)  # (M, M)
    a = np.linalg.eigvalsh(A)[0]
    if not a > RANK_TOL:
        return SINGULAR, a, J.T.copy(), Jdot.T.copy()
    Ainv = np.linalg.inv(A)
    Jp = mm(J.T, Ainv)  # (A7)
    Jp_dot = mm(Jdot.T, Ainv) - mm(Jp, mm(mm(Jdot, J.T) + mm(J, Jdot.T), Ainv))
    return OK, a, Jp, Jp_dot


@kernel
def law(A, S, t, q, dq, f, q_d, dq_d, ddq_d, f_d, gamma, lam, dF, K_f, K_s, out):
    """One sample into ``out`` (4N + MN + M + 2): τ, s, q̇_r, q̈_r, J_φ (row-major), Δf, V
    and ``a``; returns the status.

    Implicit law: λ = 0, K_f = 0 (then ΔF = 0). With a = q̇_d − γΔq and b = q̈_d − γΔq̇,
    Q = I − J⁺J and Q̇ = −(J̇⁺J + J⁺J̇), the references are evaluated in the algebraically
    identical compact form

        q̇_r = a + J⁺(w − J a),                         w = p + λΔF        (A10)/(A19)
        q̈_r = b + J⁺(ṗ + λΔf − J b − J̇ a) + J̇⁺(w − J a)                 (A11)/(A20)

    (expand Q b + Q̇ a + J̇⁺w + J⁺(ṗ + λΔf) to see it), which needs no N×N projector, and

        τ = H q̈_r + h − (C + K_s) s − J_φᵀ f_ff,   h = C q̇ + G,  f_ff = f_d − K_f ΔF

    because H q̈_r + C q̇_r + G = H q̈_r + h − C s: (A13)/(A22). V = ½ sᵀH s + (λ/2) ΔFᵀΔF
    (A15)/(A24). ``a``: J_φJ_φᵀ's smallest eigenvalue when status is SINGULAR.
    """
    return law_arm(arm_of(A), S, t, q, dq, f, q_d, dq_d, ddq_d, f_d, gamma, lam, dF, K_f, K_s, out)


@kernel
def law_arm(A, S, t, q, dq, f, q_d, dq_d, ddq_d, f_d, gamma, lam, dF, K_f, K_s, out):
    """:func:`law` of an unpacked arm."""
    p_WE, J_v, Jdot_v, H, C, h = rb_law_terms(A, q, dq)
    return law_with(
        S,
        t,
        q,
        dq,
        f,
        q_d,
        dq_d,
        ddq_d,
        f_d,
        gamma,
        lam,
        dF,
        K_f,
        K_s,
        out,
        p_WE,
        J_v,
        Jdot_v,
        H,
        C,
        h,
    )


@kernel
def law_with(
    S, t, q, dq, f, q_d, dq_d, ddq_d, f_d, gamma, lam, dF, K_f, K_s, out, p_WE, J_v, Jdot_v, H, C, h
):
    """:func:`law` from the arm's terms at (q, q̇) (:func:`coforce.models.rbd.law_terms`)."""
    _, gx, pt, gx_rate, pt_rate = surface_terms(S, p_WE, mv(J_v, dq), t)
    J = mm(gx, J_v)  # (A2) J_φ = ∂φ/∂x J_v                                   (M, N)
    Jd = mm(gx_rate, J_v) + mm(gx, Jdot_v)  # J̇_φ = (d/dt ∂φ/∂x) J_v + ∂φ/∂x J̇_v   (M, N)
    a = dq_d - gamma * (q - q_d)  # q̇_d − γΔq
    b = ddq_d - gamma * (dq - dq_d)  # q̈_d − γΔq̇
    df = f - f_d  # Δf (measured force)
    if J.shape[0] == 1:
        # M = 1 (the paper's case): J⁺ = jᵀ/|j|² (A7) and J̇⁺ = (j̇ − 2(j̇·j) J⁺)/|j|², so
        # every J⁺x and J̇⁺x collapses to scalar multiples of the rows j and j̇:
        #   q̇_r = a + k j,                            k = (p + λΔF − j·a)/|j|²   (A10)/(A19)
        #   q̈_r = b + ((c − 2k (j̇·j))/|j|²) j + k j̇,  c = ṗ + λΔf − j·b − j̇·a    (A11)/(A20)
        j, jd = J[0], Jd[0]
        jj = vv(j, j)
        status = OK if jj > RANK_TOL else SINGULAR
        k = (lam * dF[0] - pt[0] - vv(j, a)) / jj  # p = −∂φ/∂t (A3)
        c = lam * df[0] - pt_rate[0] - vv(j, b) - vv(jd, a)  # ṗ = −d/dt ∂φ/∂t
        dq_r = a + k * j  # (A10)/(A19)
        ddq_r = b + ((c - 2.0 * k * vv(jd, j)) / jj) * j + k * jd  # (A11)/(A20)
        s = dq - dq_r  # (A12)/(A21)
        f_1 = f_d[0] - K_f[0, 0] * dF[0]  # f_d (− K_f ΔF)
        tau = mv(H, ddq_r) + h - mv(C + K_s, s) - f_1 * j  # (A13)/(A22)
        a_min = jj
    else:
        status, a_min, Jp, Jpd = pinv_and_rate(J, Jd)  # (N, M) J⁺ (A7) and J̇⁺
        w_Ja = lam * dF - pt - mv(J, a)  # p + λΔF − J a
        dq_r = a + mv(Jp, w_Ja)  # (A10)/(A19): Q a + J⁺(p + λΔF)
        ddq_r = b + mv(Jp, lam * df - pt_rate - mv(J, b) - mv(Jd, a)) + mv(Jpd, w_Ja)  # (A11)/(A20)
        s = dq - dq_r  # (A12)/(A21)
        f_ff = f_d - mv(K_f, dF)  # f_d − K_f ΔF
        tau = mv(H, ddq_r) + h - mv(C + K_s, s) - mv(J.T, f_ff)  # (A13)/(A22)
    V = 0.5 * vv(s, mv(H, s)) + 0.5 * lam * vv(dF, dF)  # (A15)/(A24)
    N, M = q.shape[0], J.shape[0]
    out[:N] = tau
    out[N : 2 * N] = s
    out[2 * N : 3 * N] = dq_r
    out[3 * N : 4 * N] = ddq_r
    o = 4 * N
    for i in range(M):
        out[o + i * N : o + (i + 1) * N] = J[i]
    o += M * N
    out[o : o + M] = df
    out[o + M] = V
    out[o + M + 1] = a_min
    return status
