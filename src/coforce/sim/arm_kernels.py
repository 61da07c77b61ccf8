"""The constrained plant's numerical core (a kernel module, :mod:`coforce.kernels`): the KKT
solve of (A4) with (A2) differentiated, and its integrators, written once for both paths.

Python path: ``A`` is a :class:`coforce.models.rbd.PinocchioArm` (Pinocchio's algorithms) and
``S`` a :class:`~coforce.models.surfaces.Surface` (its ``evaluate``). Compiled path: ``A`` is
an :class:`~coforce.models.rbd.ArmArrays`, ``S`` a packed built-in surface
(:mod:`coforce.models.surface_kernels`). :class:`coforce.sim.plant.ConstrainedPlant` holds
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

    rb_plant_terms = _compiled("coforce.models.rbd").packed_plant_terms
    surface_terms = _compiled("coforce.models.surface_kernels").surface_terms
    _r = _compiled("coforce.models.rbd")
    mm, mv, vv = _r._mm, _r._mv, _r._vv  # small products by loops (BLAS calls cost more)
else:
    mm = mv = vv = np.dot

    def rb_plant_terms(A, q, dq):
        return A.plant_terms(q, dq)

    def surface_terms(S, x, v, t):
        return S.evaluate(x, v, t)


@kernel
def _finite(a):
    return np.all(np.isfinite(a))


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
    p_WE, J_v, Jdot_v, Minv, h = rb_plant_terms(A, q, dq)
    phi, g, pt, g_rate, pt_rate = surface_terms(S, p_WE, mv(J_v, dq), t)
    J = mm(g, J_v)  # (A2) J_φ = ∂φ/∂x J_v                      (M, N)
    Jdot = mm(g_rate, J_v) + mm(g, Jdot_v)  # J̇_φ                   (M, N)
    # p = −∂φ/∂t (A3), ṗ = −d/dt ∂φ/∂t, so J_φq̇ − p = J_φq̇ + ∂φ/∂t
    rhs = -pt_rate - mv(Jdot, dq) - (2 * al) * (mv(J, dq) + pt) - (be * be) * phi
    HiJT = mm(Minv, J.T)
    D = mm(J, HiJT)  # (M, M) J_φ H⁻¹ J_φᵀ
    st[0], st[1] = J.shape[0], J.shape[1]
    v_phi, v_J, v_p, v_x, v_Minv, v_a0, v_HiJT, v_Dinv, v_rhs = terms_view(st)
    v_phi[:] = phi
    v_J[:, :] = J
    v_p[:] = -pt
    v_x[:] = p_WE
    v_Minv[:, :] = Minv
    v_a0[:] = -mv(Minv, h)
    v_HiJT[:, :] = HiJT
    v_rhs[:] = rhs
    if not (_finite(D) and _finite(rhs) and _finite(h)):
        return NONFINITE
    if D.shape[0] == 1:
        if not D[0, 0] > RANK_TOL:
            return SINGULAR
        v_Dinv[0, 0] = 1.0 / D[0, 0]
        return OK
    if not np.linalg.eigvalsh(D)[0] > RANK_TOL:
        return SINGULAR
    v_Dinv[:, :] = np.linalg.inv(D)
    return OK


@kernel
def solve(st, tau):
    """(q̈, f) under torque τ: f = D⁻¹(rhs − J_φ H⁻¹(τ − Cq̇ − G)) (ConstrainedPlant)."""
    _, J, _, _, Minv, a0, HiJT, Dinv, rhs = terms_view(st)
    a_free = mv(Minv, tau) + a0  # H⁻¹(τ − (½Ḣ + C)q̇ − G)
    f = mv(Dinv, rhs - mv(J, a_free))
    return a_free + mv(HiJT, f), f  # (A4): H q̈ = τ − Cq̇ − G + J_φᵀ f


@kernel
def force(st, tau, out):
    """The multiplier f under torque τ into ``out`` (M,)."""
    out[:] = solve(st, tau)[1]


@kernel
def prepare_force(A, S, t, q, dq, al, be, tau, st, f):
    """:func:`prepare` into ``st``, then the force under τ into ``f``: one call."""
    status = prepare(A, S, t, q, dq, al, be, st)
    if status == OK:
        f[:] = solve(st, tau)[1]
    return status


@kernel
def step(A, S, st, t, q, dq, tau, h, al, be, method, out):
    """One integrator step of size h from (q, q̇) under constant τ, from the prepared terms
    ``st`` of (t, q, q̇). ``out`` (4N + M + 1): q, q̇, f(t), then the stage that failed when
    the status returned is not OK: t_s, q_s, q̇_s."""
    N, M = q.shape[0], int(st[0])
    s2 = np.empty_like(st)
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
        status = prepare(A, S, ts, qs, vs, al, be, s2)
        a2 = solve(s2, tau)[0]
        q_n = q + 0.5 * h * (dq + dq + h * a1)
        dq_n = dq + 0.5 * h * (a1 + a2)
    else:  # classical RK4
        h2 = 0.5 * h
        ts, qs, vs = t + h2, q + h2 * dq, dq + h2 * a1
        status = prepare(A, S, ts, qs, vs, al, be, s2)
        if status == OK:
            a2 = solve(s2, tau)[0]
            v3 = dq + h2 * a2
            ts, qs, vs = t + h2, q + h2 * vs, v3
            status = prepare(A, S, ts, qs, vs, al, be, s2)
        if status == OK:
            a3 = solve(s2, tau)[0]
            v4 = dq + h * a3
            ts, qs, vs = t + h, q + h * v3, v4
            status = prepare(A, S, ts, qs, vs, al, be, s2)
        if status == OK:
            a4 = solve(s2, tau)[0]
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
