"""The constrained plant's numerical core (a kernel module, :mod:`coforce.kernels`): the KKT
solve of (A4) with (A2) differentiated, and its integrators, written once for both paths.

Python path: ``A`` is a :class:`coforce.models.rbd.PinocchioArm` (Pinocchio's algorithms) and
``S`` a :class:`~coforce.models.surfaces.Surface` (its ``evaluate``). Compiled path: ``A`` is
a packed arm (:func:`coforce.models.rbd.pack_arm`), unpacked once per call from Python
(``arm_of``) into the :class:`~coforce.models.rbd.ArmArrays` the ``*_arm`` kernels take, and
``S`` a packed built-in surface (:mod:`coforce.models.surface_kernels`). :class:`coforce.sim.plant.ConstrainedPlant` holds
the documentation of the equations and turns the status codes into errors.

Status codes: OK; NONFINITE (NaN/Inf in the dynamics); SINGULAR (J_φ H⁻¹ J_φᵀ has an
eigenvalue at or below RANK_TOL); DIVERGED (the integrated state is NaN/Inf).
"""

from __future__ import annotations

import numpy as np

from coforce.kernels import kernel
from coforce.models.surfaces import RANK_TOL

OK, NONFINITE, SINGULAR, DIVERGED = 0, 1, 2, 3
RK4, RK2, EULER = 0, 1, 2

COMPILED = globals().get("__coforce_compiled__", False)
if COMPILED:
    from coforce.kernels import compiled as _compiled

    _r = _compiled("coforce.models.rbd")
    rb_plant_terms, arm_of, _finite = _r.plant_terms, _r.unpack, _r.all_finite
    surface_terms = _compiled("coforce.models.surface_kernels").surface_terms
    mm, mv, vv = _r._mm, _r._mv, _r._vv  # small products by loops (BLAS calls cost more)
else:
    mm = mv = vv = np.dot

    def rb_plant_terms(A, q, dq):
        return A.plant_terms(q, dq)

    def arm_of(A):
        return A

    def _finite(a):
        return np.all(np.isfinite(a))

    def surface_terms(S, x, v, t):
        return S.evaluate(x, v, t)


def terms_size(M: int, N: int) -> int:
    """The length of the flat terms buffer of :func:`prepare` for M constraints, N joints."""
    return 2 + 3 * M + 2 * M * N + 3 + N * N + N + M * M


@kernel
def terms_view(st):
    """(φ, J_φ, p, x_E, H⁻¹, a0, H⁻¹J_φᵀ, D⁻¹, rhs): views of the flat terms buffer ``st``
    (st[0] = M, st[1] = N, then the entries in this order)."""
    M, N = int(st[0]), int(st[1])
    o = 2
    phi = st[o : o + M]
    o += M
    J = st[o : o + M * N].reshape((M, N))
    o += M * N
    p = st[o : o + M]
    o += M
    p_WE = st[o : o + 3]
    o += 3
    Minv = st[o : o + N * N].reshape((N, N))
    o += N * N
    a0 = st[o : o + N]
    o += N
    HiJT = st[o : o + N * M].reshape((N, M))
    o += N * M
    Dinv = st[o : o + M * M].reshape((M, M))
    o += M * M
    rhs = st[o : o + M]
    return phi, J, p, p_WE, Minv, a0, HiJT, Dinv, rhs


@kernel
def prepare(A, S, t, q, dq, al, be, st):
    """The τ-independent part of the KKT solve at (t, q, q̇) into the flat buffer ``st``
    (:func:`terms_view`); returns the status (ConstrainedPlant has the equations)."""
    return prepare_arm(arm_of(A), S, t, q, dq, al, be, st)


@kernel
def prepare_arm(A, S, t, q, dq, al, be, st):
    """:func:`prepare` of an unpacked arm."""
    p_WE, J_v, Jdot_v, Minv, h = rb_plant_terms(A, q, dq)
    return prepare_with(S, t, dq, al, be, st, p_WE, J_v, Jdot_v, Minv, h)


@kernel
def prepare_with(S, t, dq, al, be, st, p_WE, J_v, Jdot_v, Minv, h):
    """:func:`prepare` from the arm's terms at (q, q̇) (:func:`coforce.models.rbd.plant_terms`)."""
    status, phi, J, pt, a0, HiJT, Dinv, rhs = kkt(S, t, dq, al, be, p_WE, J_v, Jdot_v, Minv, h)
    st[0], st[1] = J.shape[0], J.shape[1]
    v_phi, v_J, v_p, v_x, v_Minv, v_a0, v_HiJT, v_Dinv, v_rhs = terms_view(st)
    v_phi[:] = phi
    v_J[:, :] = J
    v_p[:] = -pt
    v_x[:] = p_WE
    v_Minv[:, :] = Minv
    v_a0[:] = a0
    v_HiJT[:, :] = HiJT
    v_rhs[:] = rhs
    if status == OK:
        v_Dinv[:, :] = Dinv
    return status


@kernel
def kkt(S, t, dq, al, be, p_WE, J_v, Jdot_v, Minv, h):
    """The τ-independent terms of the KKT solve from the arm's terms at (q, q̇):
    (status, φ, J_φ, ∂φ/∂t, a0 = −H⁻¹h, H⁻¹J_φᵀ, D⁻¹, rhs); D⁻¹ is zero unless status is OK."""
    v = mv(J_v, dq)  # ẋ_E
    phi, g, pt, g_rate, pt_rate = surface_terms(S, p_WE, v, t)
    J = mm(g, J_v)  # (A2) J_φ = ∂φ/∂x J_v                      (M, N)
    # J̇_φ = (d/dt ∂φ/∂x) J_v + ∂φ/∂x J̇_v, so J̇_φq̇ = (d/dt ∂φ/∂x) ẋ_E + ∂φ/∂x (J̇_v q̇) and
    # J_φq̇ = ∂φ/∂x ẋ_E: no (M, N) products. p = −∂φ/∂t (A3), ṗ = −d/dt ∂φ/∂t, so
    # J_φq̇ − p = J_φq̇ + ∂φ/∂t
    Jdq_rate = mv(g_rate, v) + mv(g, mv(Jdot_v, dq))  # J̇_φ q̇
    rhs = -pt_rate - Jdq_rate - (2 * al) * (mv(g, v) + pt) - (be * be) * phi
    HiJT = mm(Minv, J.T)
    D = mm(J, HiJT)  # (M, M) J_φ H⁻¹ J_φᵀ
    a0 = -mv(Minv, h)
    M = D.shape[0]
    Dinv = np.zeros((M, M))
    status = OK
    if not (_finite(D) and _finite(rhs) and _finite(h)):
        status = NONFINITE
    elif M == 1:
        if D[0, 0] > RANK_TOL:
            Dinv[0, 0] = 1.0 / D[0, 0]
        else:
            status = SINGULAR
    elif np.linalg.eigvalsh(D)[0] > RANK_TOL:
        Dinv[:, :] = np.linalg.inv(D)
    else:
        status = SINGULAR
    return status, phi, J, pt, a0, HiJT, Dinv, rhs


@kernel
def accel(J, Minv, a0, HiJT, Dinv, rhs, tau):
    """(q̈, f) under torque τ from the KKT terms: f = D⁻¹(rhs − J_φ H⁻¹(τ − Cq̇ − G))."""
    a_free = mv(Minv, tau) + a0  # H⁻¹(τ − (½Ḣ + C)q̇ − G)
    f = mv(Dinv, rhs - mv(J, a_free))
    return a_free + mv(HiJT, f), f  # (A4): H q̈ = τ − Cq̇ − G + J_φᵀ f


@kernel
def solve(st, tau):
    """(q̈, f) under torque τ from the prepared terms ``st`` (:func:`accel`)."""
    _, J, _, _, Minv, a0, HiJT, Dinv, rhs = terms_view(st)
    return accel(J, Minv, a0, HiJT, Dinv, rhs, tau)


@kernel
def stage_accel(A, S, t, q, dq, al, be, tau):
    """(status, q̈) at (t, q, q̇) under τ: :func:`prepare_arm` and :func:`solve` without the
    flat buffer (an integrator's inner stage)."""
    p_WE, J_v, Jdot_v, Minv, h = rb_plant_terms(A, q, dq)
    status, _, J, _, a0, HiJT, Dinv, rhs = kkt(S, t, dq, al, be, p_WE, J_v, Jdot_v, Minv, h)
    if status != OK:
        return status, dq
    return status, accel(J, Minv, a0, HiJT, Dinv, rhs, tau)[0]


@kernel
def force(st, tau, out):
    """The multiplier f under torque τ into ``out`` (M,)."""
    out[:] = solve(st, tau)[1]


@kernel
def prepare_force(A, S, t, q, dq, al, be, tau, st, f):
    """:func:`prepare` into ``st``, then the force under τ into ``f``: one call."""
    status = prepare_arm(arm_of(A), S, t, q, dq, al, be, st)
    if status == OK:
        f[:] = solve(st, tau)[1]
    return status


@kernel
def step(A, S, st, t, q, dq, tau, h, al, be, method, out):
    """One integrator step of size h from (q, q̇) under constant τ, from the prepared terms
    ``st`` of (t, q, q̇). ``out`` (4N + M + 1): q, q̇, f(t), then the stage that failed when
    the status returned is not OK: t_s, q_s, q̇_s."""
    return step_arm(arm_of(A), S, st, t, q, dq, tau, h, al, be, method, out)


@kernel
def step_arm(A, S, st, t, q, dq, tau, h, al, be, method, out):
    """:func:`step` of an unpacked arm."""
    N, M = q.shape[0], int(st[0])
    a1, f1 = solve(st, tau)
    out[2 * N : 2 * N + M] = f1
    status = OK
    ts, qs, vs = t, q, dq  # the stage being prepared
    a2, a3, a4, v3, v4 = a1, a1, a1, dq, dq
    if method == EULER:  # semi-implicit (symplectic) Euler
        dq_n = dq + h * a1
        q_n = q + h * dq_n
    elif method == RK2:  # Heun
        ts, qs, vs = t + h, q + h * dq, dq + h * a1
        status, a2 = stage_accel(A, S, ts, qs, vs, al, be, tau)
        q_n = q + 0.5 * h * (dq + dq + h * a1)
        dq_n = dq + 0.5 * h * (a1 + a2)
    else:  # classical RK4
        h2 = 0.5 * h
        ts, qs, vs = t + h2, q + h2 * dq, dq + h2 * a1
        status, a2 = stage_accel(A, S, ts, qs, vs, al, be, tau)
        if status == OK:
            v3 = dq + h2 * a2
            ts, qs, vs = t + h2, q + h2 * vs, v3
            status, a3 = stage_accel(A, S, ts, qs, vs, al, be, tau)
        if status == OK:
            v4 = dq + h * a3
            ts, qs, vs = t + h, q + h * v3, v4
            status, a4 = stage_accel(A, S, ts, qs, vs, al, be, tau)
        if status == OK:
            v2 = dq + h2 * a1
            q_n = q + (h / 6) * (dq + 2 * v2 + 2 * v3 + v4)
            dq_n = dq + (h / 6) * (a1 + 2 * a2 + 2 * a3 + a4)
        else:
            q_n, dq_n = q, dq
    if status == OK and not (_finite(q_n) and _finite(dq_n)):
        status, ts, qs, vs = DIVERGED, t, q, dq
    out[:N] = q_n
    out[N : 2 * N] = dq_n
    if status != OK:
        o = 2 * N + M
        out[o] = ts
        out[o + 1 : o + 1 + N] = qs
        out[o + 1 + N : o + 1 + 2 * N] = vs
    return status
