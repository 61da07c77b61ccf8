"""The closed chain's numerical core (a kernel module, :mod:`coforce.kernels`): the constraint
(A29) among the arms' end-effectors, its Jacobian blocks and drift, the one KKT solve of all
arms and its RK4 integrator, written once for both paths. :mod:`coforce.sim.multiarm` holds
the documentation of the equations and turns the status codes into errors.

``arms`` gives every arm's rigid-body terms: on the Python path a list of
:class:`coforce.models.rbd.PinocchioFrameArm` (Pinocchio's algorithms), on the compiled path
the packed arms of :func:`coforce.models.rbd.pack_arm` concatenated, ``(floats, integers,
float offsets, integer offsets)`` (:func:`pack_arms`). ``G`` is the chain's geometry,
``(base rotations (L, 3, 3), base translations (L, 3), joint offsets (L + 1,), rows (k,),
d_j (L, 3), R_0j (L, 3, 3))``: the arms' joint states are stacked, arm i's joints at
``noff[i]:noff[i + 1]``.

Status codes: OK; NONFINITE (NaN/Inf in the dynamics); SINGULAR (Σ_i J_φi H_i⁻¹ J_φiᵀ has an
eigenvalue at or below RANK_TOL times its largest); DIVERGED (the integrated state is NaN/Inf).
"""

from __future__ import annotations

import numpy as np

from coforce.kernels import kernel
from coforce.models.surfaces import RANK_TOL

OK, NONFINITE, SINGULAR, DIVERGED = 0, 1, 2, 3

COMPILED = globals().get("__coforce_compiled__", False)
if COMPILED:
    from coforce.kernels import compiled as _compiled

    _r = _compiled("coforce.models.rbd")
    mm, mv, vv = _r._mm, _r._mv, _r._vv  # small products by loops (BLAS calls cost more)
    _finite = _r.all_finite
    _packed_plant_terms, _packed_frame = _r.packed_frame_plant_terms, _r.packed_frame
    _packed_both = _r.packed_frame_plant_and_law_terms
    _own = _compiled("coforce.control.cooperation_kernels")

    @kernel
    def arm_plant_terms(arms, i, q, dq):
        F, I, fo, io = arms
        return _packed_plant_terms((F[fo[i] : fo[i + 1]], I[io[i] : io[i + 1]]), q, dq)

    @kernel
    def arm_both_terms(arms, i, q, dq):
        """Arm i's frame_plant_terms and frame_law_terms from one pass (compiled only)."""
        F, I, fo, io = arms
        return _packed_both((F[fo[i] : fo[i + 1]], I[io[i] : io[i + 1]]), q, dq)

    @kernel
    def arm_frame(arms, i, q, dq):
        F, I, fo, io = arms
        return _packed_frame((F[fo[i] : fo[i + 1]], I[io[i] : io[i + 1]]), q, dq)

else:
    from coforce.control import cooperation_kernels as _own

    mm = mv = vv = np.dot

    def _finite(a):
        return np.all(np.isfinite(a))

    def arm_plant_terms(arms, i, q, dq):
        return arms[i].frame_plant_terms(q, dq)

    def arm_frame(arms, i, q, dq):
        return arms[i].frame(q, dq)


to_world, own_block = _own.to_world, _own.own_block  # the arms' own blocks, as the laws see them
checked_inverse = _own.checked_inverse


def pack_arms(packed: list) -> tuple:
    """The packed arms ``[(floats, integers), …]`` as one tuple of four arrays (module
    docstring): what a compiled kernel takes for any number of arms."""
    fo = np.cumsum([0] + [len(f) for f, _ in packed]).astype(np.int64)
    io = np.cumsum([0] + [len(i) for _, i in packed]).astype(np.int64)
    F = np.concatenate([f for f, _ in packed])
    Ii = np.concatenate([i for _, i in packed]).astype(np.int64)
    return F, Ii, fo, io


@kernel
def log3(R):
    """The rotation vector θu of a rotation matrix R (exp([θu]×) = R), θ in [0, π)."""
    vx, vy, vz = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]  # 2 sin θ u
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    s = 0.5 * np.sqrt(vx * vx + vy * vy + vz * vz)
    th = np.arctan2(s, c)
    if th < 1e-4:  # θ / (2 sin θ) by its series: no division by a vanishing sine
        g = 0.5 * (1.0 + th * th / 6.0 + 7.0 * th**4 / 360.0)
    else:
        g = 0.5 * th / s
    return np.array([g * vx, g * vy, g * vz])


@kernel
def pair_residual(p0, R0, pj, Rj, dj, R0j, rows):
    """φ_j = [p_j − p_0 − R_0 d_j; log(R_j (R_0 R_0j)ᵀ)][rows]: pair j's rows of (A29)."""
    full = np.zeros(6)
    full[:3] = pj - p0 - mv(R0, dj)
    full[3:] = log3(mm(Rj, mm(R0, R0j).T))
    return full[rows]


@kernel
def _arm_rows(G, i, p, R, J, Jd, dq_i, p0, R0, phi, B, drift, Jdq):
    """Arm i's share of the chain: pair i's φ (i ≥ 1), its columns of J_φ into B (M, ΣN),
    J̇_φi q̇_i into drift and J_φi q̇_i into Jdq; returns J_φi."""
    _, _, noff, rows, d, R0j = G
    L, k = noff.shape[0] - 1, rows.shape[0]
    if i == 0:
        p0[:] = p
        R0[:, :] = R
    else:
        phi[(i - 1) * k : i * k] = pair_residual(p0, R0, p, R, d[i], R0j[i], rows)
    Bi, Bdi = own_block(i, L, rows, d, R, J, Jd, dq_i)
    B[:, noff[i] : noff[i + 1]] = Bi
    drift += mv(Bdi, dq_i)  # the q̈-free part of φ̈: Σ_i J̇_φi q̇_i
    Jdq += mv(Bi, dq_i)
    return Bi


@kernel
def chain_terms(arms, G, q, dq):
    """(φ (M,), J_φ (M, ΣN), the drift Σ_i J̇_φi q̇_i (M,)) of the chain (A29)."""
    bR, bt, noff, rows, _, _ = G
    L = noff.shape[0] - 1
    M = rows.shape[0] * (L - 1)
    phi, drift, Jdq = np.zeros(M), np.zeros(M), np.zeros(M)
    B = np.zeros((M, noff[L]))
    p0, R0 = np.zeros(3), np.zeros((3, 3))
    for i in range(L):
        qi, vi = q[noff[i] : noff[i + 1]], dq[noff[i] : noff[i + 1]]
        p, R, J, Jd = arm_frame(arms, i, qi, vi)
        p, R, J, Jd = to_world(bR[i], bt[i], p, R, J, Jd)
        _arm_rows(G, i, p, R, J, Jd, vi, p0, R0, phi, B, drift, Jdq)
    return phi, B, drift


def terms_size(L: int, M: int, Nt: int, nmax: int) -> int:
    """The length of the flat terms buffer of :func:`prepare`: L arms, M constraint rows, Nt
    joints in all, nmax the most joints of one arm."""
    return 4 + L + 1 + 2 * M + M * M + 2 * M * Nt + Nt + Nt * nmax


@kernel
def terms_view(st):
    """(noff, φ, rhs, D⁻¹, J_φ, H⁻¹J_φᵀ, a0, H_i⁻¹ blocks): views of the flat buffer ``st``
    (st[0] = M, st[1] = ΣN, st[2] = the most joints of one arm, st[3] = L, then the joint
    offsets and the entries in this order; a0 = −H⁻¹(C q̇ + G); arm i's H_i⁻¹ at rows
    noff[i]:noff[i + 1], columns :N_i)."""
    M, Nt, nmax, L = int(st[0]), int(st[1]), int(st[2]), int(st[3])
    o = 4
    noff = st[o : o + L + 1]
    o += L + 1
    phi = st[o : o + M]
    o += M
    rhs = st[o : o + M]
    o += M
    Dinv = st[o : o + M * M].reshape((M, M))
    o += M * M
    B = st[o : o + M * Nt].reshape((M, Nt))
    o += M * Nt
    HiJT = st[o : o + Nt * M].reshape((Nt, M))
    o += Nt * M
    a0 = st[o : o + Nt]
    o += Nt
    Minv = st[o : o + Nt * nmax].reshape((Nt, nmax))
    return noff, phi, rhs, Dinv, B, HiJT, a0, Minv


@kernel
def prepare(arms, G, q, dq, al, be, st):
    """The τ-independent part of the one KKT system of all arms at (q, q̇) into ``st``
    (:func:`terms_view`); returns the status (:class:`coforce.sim.multiarm.MultiArmPlant`)."""
    noff = G[2]
    terms = [
        arm_plant_terms(arms, i, q[noff[i] : noff[i + 1]], dq[noff[i] : noff[i + 1]])
        for i in range(noff.shape[0] - 1)
    ]
    return prepare_with(G, dq, al, be, st, terms)


@kernel
def prepare_with(G, dq, al, be, st, terms):
    """:func:`prepare` from every arm's terms at its (q_i, q̇_i) (``terms[i]``, the tuple of
    :func:`coforce.models.rbd.frame_plant_terms`)."""
    bR, bt, noff, rows, _, _ = G
    L = noff.shape[0] - 1
    M, Nt = rows.shape[0] * (L - 1), noff[L]
    nmax = 0
    for i in range(L):
        nmax = max(nmax, noff[i + 1] - noff[i])
    st[0], st[1], st[2], st[3] = M, Nt, nmax, L
    v_noff, phi, rhs, Dinv, B, HiJT, a0, Minv = terms_view(st)
    for i in range(L + 1):
        v_noff[i] = noff[i]
    D = np.zeros((M, M))
    drift, Jdq = np.zeros(M), np.zeros(M)
    p0, R0 = np.zeros(3), np.zeros((3, 3))
    finite = True
    for i in range(L):
        n0, n1 = noff[i], noff[i + 1]
        vi = dq[n0:n1]
        p, R, J, Jd, Hi, h = terms[i]
        p, R, J, Jd = to_world(bR[i], bt[i], p, R, J, Jd)
        Bi = _arm_rows(G, i, p, R, J, Jd, vi, p0, R0, phi, B, drift, Jdq)
        HB = mm(Hi, Bi.T)  # H_i⁻¹ J_φiᵀ
        HiJT[n0:n1, :] = HB
        a0[n0:n1] = -mv(Hi, h)
        Minv[n0:n1, : n1 - n0] = Hi
        D += mm(Bi, HB)  # Σ_i J_φi H_i⁻¹ J_φiᵀ, the Schur complement
        finite = finite and _finite(h) and _finite(Hi)
    # Baumgarte: φ̈ + 2αφ̇ + β²φ = 0 with φ̇ = Σ_i J_φi q̇_i
    rhs[:] = -drift - (2 * al) * Jdq - (be * be) * phi
    if not (finite and _finite(D) and _finite(rhs)):
        return NONFINITE
    ok, Di = checked_inverse(D, RANK_TOL, True)
    if not ok:
        return SINGULAR
    Dinv[:, :] = Di
    return OK


@kernel
def solve(st, tau):
    """(q̈ (ΣN,), f (M,)) under the stacked torques τ: H_i q̈_i − J_φiᵀ f = τ_i − C_i q̇_i − G_i,
    f = D⁻¹(rhs − Σ_i J_φi H_i⁻¹(τ_i − C_i q̇_i − G_i)) (A4 per arm, A29)."""
    noff, _, rhs, Dinv, B, HiJT, a0, Minv = terms_view(st)
    L = noff.shape[0] - 1
    a_free = np.empty(a0.shape[0])
    for i in range(L):
        n0, n1 = int(noff[i]), int(noff[i + 1])
        a_free[n0:n1] = mv(Minv[n0:n1, : n1 - n0], tau[n0:n1]) + a0[n0:n1]
    f = mv(Dinv, rhs - mv(B, a_free))
    return a_free + mv(HiJT, f), f


@kernel
def force(st, tau, out):
    """The multiplier f under τ into ``out`` (M,)."""
    out[:] = solve(st, tau)[1]


@kernel
def step(arms, G, st, q, dq, tau, h, al, be, out):
    """One classical RK4 step of size h of all arms from (q, q̇) under constant τ, from the
    prepared terms ``st`` of (q, q̇). ``out`` (2ΣN + M): q, q̇, f at the step's start."""
    Nt, M = q.shape[0], int(st[0])
    s2 = np.empty_like(st)
    a1, f1 = solve(st, tau)
    out[2 * Nt : 2 * Nt + M] = f1
    h2 = 0.5 * h
    v2 = dq + h2 * a1
    status = prepare(arms, G, q + h2 * dq, v2, al, be, s2)
    a2, a3, a4, v3, v4 = a1, a1, a1, dq, dq
    if status == OK:
        a2 = solve(s2, tau)[0]
        v3 = dq + h2 * a2
        status = prepare(arms, G, q + h2 * v2, v3, al, be, s2)
    if status == OK:
        a3 = solve(s2, tau)[0]
        v4 = dq + h * a3
        status = prepare(arms, G, q + h * v3, v4, al, be, s2)
    if status == OK:
        a4 = solve(s2, tau)[0]
        q_n = q + (h / 6) * (dq + 2 * v2 + 2 * v3 + v4)
        dq_n = dq + (h / 6) * (a1 + 2 * a2 + 2 * a3 + a4)
        if not (_finite(q_n) and _finite(dq_n)):
            status = DIVERGED
        out[:Nt] = q_n
        out[Nt : 2 * Nt] = dq_n
    return status
