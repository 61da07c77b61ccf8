"""Rigid-body algorithms for the compiled inner loop (a kernel module, :mod:`coforce.kernels`).

The compiled plant and laws cannot call Pinocchio, so this module computes, from a
Pinocchio model's own parameters (:func:`arm_arrays`), what they need of the arm in one pass:

    x_E, J_v, J̇_v              the tool point, its translational Jacobian and its rate
                                (LOCAL_WORLD_ALIGNED, as Pinocchio's frame Jacobians)
    H(q)                        the joint-space inertia, armature included           (A4)
    C(q, q̇)                     the Coriolis matrix with Ḣ − 2C skew (Pinocchio's)   (A4)
    G(q)                        gravity;  h = C q̇ + G = Pinocchio's nonLinearEffects

All in world axes, body by body. With z_k the world axis of joint k, o_k its origin, ω_k the
angular velocity of body k and ȯ_k the velocity of o_k, a revolute joint k moves a point p
of a body below it by J_v[:, k] = z_k × (p − o_k), with rate (ω_k × z_k) × (p − o_k) +
z_k × (ṗ − ȯ_k); a prismatic one by z_k, with rate ω_k × z_k. Body b (mass m, centre c,
inertia I in world axes, COM Jacobian J_c, angular Jacobian J_ω) contributes

    H += m J_cᵀJ_c + J_ωᵀ I J_ω,      G −= m J_cᵀ g,
    C += m J_cᵀJ̇_c + J_ωᵀ (I J̇_ω + B J_ω),   B = ½(ω×I − Iω× − (Iω)×),

the factorisation of each body's Coriolis terms for which C + Cᵀ = Ḣ and C is the
Christoffel one (equal to Pinocchio's ``computeCoriolisMatrix``; ``tests/test_rbd.py``
checks every term against Pinocchio on every shipped arm, and C + Cᵀ against a finite
difference of H). H⁻¹ is by Cholesky.

Joints: revolute and prismatic about any fixed axis (Pinocchio's RX/RY/RZ, PX/PY/PZ and
their unaligned forms), in any tree. Anything else (:func:`arm_arrays` says which) runs the
Python path.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from coforce.kernels import kernel

__all__ = [
    "ArmArrays",
    "PinocchioArm",
    "arm_backend",
    "arm_arrays",
    "pack_arm",
    "arm_view",
    "unsupported",
    "plant_terms",
    "law_terms",
    "spd_inverse",
    "max_abs",
]


class ArmArrays(NamedTuple):
    """A Pinocchio model as arrays (joint k = Pinocchio's joint k + 1)."""

    parent: np.ndarray  # (n,) int64: the parent joint, −1 for the world
    prismatic: np.ndarray  # (n,) int64: 1 prismatic, 0 revolute
    axis: np.ndarray  # (n, 3) the joint axis in its own frame
    X_R: np.ndarray  # (n, 3, 3) the joint's placement in its parent's frame: rotation
    X_p: np.ndarray  # (n, 3) and translation
    mass: np.ndarray  # (n,)
    com: np.ndarray  # (n, 3) the body's centre of mass in the joint frame
    I_com: np.ndarray  # (n, 3, 3) its rotational inertia about the centre, joint frame
    armature: np.ndarray  # (n,)
    gravity: np.ndarray  # (3,) [m/s²]
    above: np.ndarray  # (n, n) int64: above[b, k] = 1 when joint k moves body b (k = b included)
    ee_joint: int  # the joint that carries the tool frame
    ee_R: np.ndarray  # (3, 3) the tool frame in that joint's frame
    ee_p: np.ndarray  # (3,)


_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def _joint(j) -> tuple[int, np.ndarray] | None:
    """(prismatic, axis) of a one-degree-of-freedom joint of fixed axis, None otherwise."""
    name = j.shortname()
    if name in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
        return int(name.startswith("JointModelP")), np.asarray(j.axis, float).copy()
    for kind, pris in (("R", 0), ("P", 1)):
        for ax, v in _AXES.items():
            if name == f"JointModel{kind}{ax}":
                return pris, np.array(v)
    return None


def unsupported(robot) -> str | None:
    """Why this robot's model can not run the compiled path, or None."""
    model = robot.model
    if model.nq != model.nv or model.nv != model.njoints - 1:
        return "its joints are not all of one degree of freedom"
    for k in range(1, model.njoints):
        if _joint(model.joints[k]) is None:
            return f"joint {model.names[k]!r} is a {model.joints[k].shortname()} (revolute and prismatic joints only)"
    return None


def arm_arrays(robot) -> ArmArrays:
    """The arrays of ``robot`` (a :class:`coforce.models.robot.Robot`) for the kernels."""
    why = unsupported(robot)
    if why is not None:
        raise ValueError(f"robot {robot.name!r}: {why}")
    model = robot.model
    n = model.nv
    parent = np.array([model.parents[k] - 1 for k in range(1, n + 1)], np.int64)
    pris, axis = np.zeros(n, np.int64), np.zeros((n, 3))
    X_R, X_p = np.zeros((n, 3, 3)), np.zeros((n, 3))
    mass, com, I_com = np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3, 3))
    for i in range(n):
        pris[i], axis[i] = _joint(model.joints[i + 1])
        X = model.jointPlacements[i + 1]
        X_R[i], X_p[i] = X.rotation, X.translation
        Y = model.inertias[i + 1]
        mass[i], com[i], I_com[i] = Y.mass, Y.lever, Y.inertia
    above = np.zeros((n, n), np.int64)
    for b in range(n):
        k = b
        while k >= 0:
            above[b, k] = 1
            k = parent[k]
    frame = model.frames[robot.ee_id]
    return ArmArrays(
        parent=parent,
        prismatic=pris,
        axis=axis,
        X_R=X_R,
        X_p=X_p,
        mass=mass,
        com=com,
        I_com=I_com,
        armature=np.asarray(model.armature, float).copy(),
        gravity=np.asarray(model.gravity.linear, float).copy(),
        above=above,
        ee_joint=int(frame.parentJoint) - 1,
        ee_R=np.asarray(frame.placement.rotation, float).copy(),
        ee_p=np.asarray(frame.placement.translation, float).copy(),
    )


def pack_arm(A: ArmArrays) -> tuple[np.ndarray, np.ndarray]:
    """``A`` as two flat buffers (floats, integers): what a kernel called from Python takes,
    since unboxing two arrays costs less than a named tuple of fourteen (:func:`arm_view`)."""
    n = len(A.mass)
    ints = np.concatenate([[n, A.ee_joint], A.parent, A.prismatic, A.above.ravel()]).astype(
        np.int64
    )
    floats = np.concatenate(
        [
            A.axis.ravel(),
            A.X_R.ravel(),
            A.X_p.ravel(),
            A.mass,
            A.com.ravel(),
            A.I_com.ravel(),
            A.armature,
            A.gravity,
            A.ee_R.ravel(),
            A.ee_p,
        ]
    )
    return floats, ints


@kernel
def arm_view(Af, Ai):
    """The :class:`ArmArrays` of :func:`pack_arm`'s buffers (views, no copies)."""
    n = Ai[0]
    o = 0
    axis = Af[o : o + 3 * n].reshape((n, 3))
    o += 3 * n
    X_R = Af[o : o + 9 * n].reshape((n, 3, 3))
    o += 9 * n
    X_p = Af[o : o + 3 * n].reshape((n, 3))
    o += 3 * n
    mass = Af[o : o + n]
    o += n
    com = Af[o : o + 3 * n].reshape((n, 3))
    o += 3 * n
    I_com = Af[o : o + 9 * n].reshape((n, 3, 3))
    o += 9 * n
    armature = Af[o : o + n]
    o += n
    gravity = Af[o : o + 3]
    ee_R = Af[o + 3 : o + 12].reshape((3, 3))
    ee_p = Af[o + 12 : o + 15]
    parent = Ai[2 : 2 + n]
    prismatic = Ai[2 + n : 2 + 2 * n]
    above = Ai[2 + 2 * n : 2 + 2 * n + n * n].reshape((n, n))
    return ArmArrays(
        parent,
        prismatic,
        axis,
        X_R,
        X_p,
        mass,
        com,
        I_com,
        armature,
        gravity,
        above,
        Ai[1],
        ee_R,
        ee_p,
    )


@kernel(inline=True)
def _cross(a, b):
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


@kernel(inline=True)
def _mm(A, B):
    """A B by loops: for the small matrices here, several times faster than BLAS."""
    n, m, p = A.shape[0], A.shape[1], B.shape[1]
    out = np.zeros((n, p))
    for i in range(n):
        for k in range(m):
            a = A[i, k]
            if a != 0.0:
                for j in range(p):
                    out[i, j] += a * B[k, j]
    return out


@kernel(inline=True)
def _mtm(A, B):
    """Aᵀ B by loops."""
    n, m, p = A.shape[1], A.shape[0], B.shape[1]
    out = np.zeros((n, p))
    for k in range(m):
        for i in range(n):
            a = A[k, i]
            if a != 0.0:
                for j in range(p):
                    out[i, j] += a * B[k, j]
    return out


@kernel(inline=True)
def _mv(A, x):
    """A x by loops."""
    n, m = A.shape
    out = np.zeros(n)
    for i in range(n):
        s = 0.0
        for k in range(m):
            s += A[i, k] * x[k]
        out[i] = s
    return out


@kernel(inline=True)
def _vv(a, b):
    """aᵀ b by a loop."""
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


@kernel(inline=True)
def max_abs(a):
    """max |a_i| by a loop; NaN when any a_i is NaN (the fast paths' limit tests)."""
    m = 0.0
    for x in a.ravel():
        ax = abs(x)
        if ax != ax:  # NaN
            return ax
        if ax > m:
            m = ax
    return m


@kernel(inline=True)
def all_finite(a):
    """Whether every a_i is finite, by a loop (no temporary; the Python path uses NumPy's)."""
    for x in a.ravel():
        if not x - x == 0.0:  # NaN or ±Inf
            return False
    return True


@kernel(inline=True)
def _mtv(A, x):
    """Aᵀ x by loops."""
    m, n = A.shape
    out = np.zeros(n)
    for k in range(m):
        a = x[k]
        for i in range(n):
            out[i] += A[k, i] * a
    return out


@kernel
def _forward(A, q, dq):
    """World rotation R, origin o, axis z, angular velocity w and origin velocity v of every
    joint frame (body k moves with joint k). Scalar loops: no temporaries."""
    n = q.shape[0]
    R = np.zeros((n, 3, 3))
    o = np.zeros((n, 3))
    z = np.zeros((n, 3))
    w = np.zeros((n, 3))
    v = np.zeros((n, 3))
    RX = np.zeros((3, 3))
    for k in range(n):
        p = A.parent[k]
        XR, Xp, ax = A.X_R[k], A.X_p[k], A.axis[k]
        if p < 0:
            RX[:, :] = XR
            for r in range(3):
                o[k, r] = Xp[r]
        else:
            for r in range(3):
                acc = o[p, r]
                for s in range(3):
                    acc += R[p, r, s] * Xp[s]
                    RX[r, s] = R[p, r, 0] * XR[0, s] + R[p, r, 1] * XR[1, s] + R[p, r, 2] * XR[2, s]
                o[k, r] = acc
        for r in range(3):
            z[k, r] = RX[r, 0] * ax[0] + RX[r, 1] * ax[1] + RX[r, 2] * ax[2]
        if p >= 0:  # ω_p × (o_k − o_p), the velocity of o_k carried by the parent
            wx, wy, wz = w[p, 0], w[p, 1], w[p, 2]
            dx, dy, dz = o[k, 0] - o[p, 0], o[k, 1] - o[p, 1], o[k, 2] - o[p, 2]
            v[k, 0] = v[p, 0] + wy * dz - wz * dy
            v[k, 1] = v[p, 1] + wz * dx - wx * dz
            v[k, 2] = v[p, 2] + wx * dy - wy * dx
            w[k, 0], w[k, 1], w[k, 2] = wx, wy, wz
        if A.prismatic[k] == 1:
            R[k] = RX
            for r in range(3):
                o[k, r] += z[k, r] * q[k]
                v[k, r] += z[k, r] * dq[k]
        else:  # R_k = R_X Rot(axis, q_k) (Rodrigues), written out
            c, sn = np.cos(q[k]), np.sin(q[k])
            x, y, zz = ax[0], ax[1], ax[2]
            C1 = 1.0 - c
            q00, q01, q02 = c + x * x * C1, x * y * C1 - zz * sn, x * zz * C1 + y * sn
            q10, q11, q12 = y * x * C1 + zz * sn, c + y * y * C1, y * zz * C1 - x * sn
            q20, q21, q22 = zz * x * C1 - y * sn, zz * y * C1 + x * sn, c + zz * zz * C1
            for r in range(3):
                a0, a1, a2 = RX[r, 0], RX[r, 1], RX[r, 2]
                R[k, r, 0] = a0 * q00 + a1 * q10 + a2 * q20
                R[k, r, 1] = a0 * q01 + a1 * q11 + a2 * q21
                R[k, r, 2] = a0 * q02 + a1 * q12 + a2 * q22
                w[k, r] += z[k, r] * dq[k]
    return R, o, z, w, v


@kernel
def _point_jacobian(A, b, o, z, w, v, px, py, pz, ux, uy, uz, J, Jd):
    """J_v and J̇_v of the point p = (px, py, pz) of body b, moving at ṗ = (ux, uy, uz),
    into J, Jd (3, n); the columns of joints that do not move b are left as they are."""
    n = J.shape[1]
    for k in range(n):
        if A.above[b, k] == 0:
            continue
        zx, zy, zz = z[k, 0], z[k, 1], z[k, 2]
        wx, wy, wz = w[k, 0], w[k, 1], w[k, 2]
        dzx, dzy, dzz = wy * zz - wz * zy, wz * zx - wx * zz, wx * zy - wy * zx  # ż_k = ω_k × z_k
        if A.prismatic[k] == 1:
            J[0, k], J[1, k], J[2, k] = zx, zy, zz
            Jd[0, k], Jd[1, k], Jd[2, k] = dzx, dzy, dzz
        else:
            rx, ry, rz = px - o[k, 0], py - o[k, 1], pz - o[k, 2]
            sx, sy, sz = ux - v[k, 0], uy - v[k, 1], uz - v[k, 2]
            J[0, k] = zy * rz - zz * ry  # z_k × (p − o_k)
            J[1, k] = zz * rx - zx * rz
            J[2, k] = zx * ry - zy * rx
            Jd[0, k] = dzy * rz - dzz * ry + zy * sz - zz * sy  # ż_k × r + z_k × (ṗ − ȯ_k)
            Jd[1, k] = dzz * rx - dzx * rz + zz * sx - zx * sz
            Jd[2, k] = dzx * ry - dzy * rx + zx * sy - zy * sx


@kernel
def _tool(A, q, dq, R, o, z, w, v):
    """x_E, J_v, J̇_v of the tool frame's origin."""
    n = q.shape[0]
    e = A.ee_joint
    J = np.zeros((3, n))
    Jd = np.zeros((3, n))
    p = np.zeros(3)
    if e < 0:  # a tool on the world: it does not move
        p[:] = A.ee_p
        return p, J, Jd
    for r in range(3):
        p[r] = o[e, r] + R[e, r, 0] * A.ee_p[0] + R[e, r, 1] * A.ee_p[1] + R[e, r, 2] * A.ee_p[2]
    dx, dy, dz = p[0] - o[e, 0], p[1] - o[e, 1], p[2] - o[e, 2]
    wx, wy, wz = w[e, 0], w[e, 1], w[e, 2]
    ux, uy, uz = (
        v[e, 0] + wy * dz - wz * dy,
        v[e, 1] + wz * dx - wx * dz,
        v[e, 2] + wx * dy - wy * dx,
    )
    _point_jacobian(A, e, o, z, w, v, p[0], p[1], p[2], ux, uy, uz, J, Jd)
    return p, J, Jd


@kernel
def _bodies(A, q, dq, R, o, z, w, v, want_C):
    """(H (armature included), C (when want_C, else zeros), G, the vector C q̇): C q̇ is
    computed by its own recursion, so it is the same numbers whether or not C is wanted.
    Without C only H's lower triangle is filled (all that :func:`spd_inverse` reads).

    Written as scalar loops into buffers allocated once: for arms of 6-7 joints the
    temporaries of matrix expressions cost more than the arithmetic."""
    n = q.shape[0]
    H = np.zeros((n, n))
    C = np.zeros((n, n))
    G = np.zeros(n)
    Cv = np.zeros(n)  # C q̇
    Jc = np.zeros((3, n))
    Jcd = np.zeros((3, n))
    IJw = np.zeros((3, n))  # I J_ω
    T = np.zeros((3, n))  # I J̇_ω + B J_ω
    Iw = np.zeros((3, 3))
    IRt = np.zeros((3, 3))
    B = np.zeros((3, 3))
    gx, gy, gz = A.gravity[0], A.gravity[1], A.gravity[2]
    for b in range(n):
        m = A.mass[b]
        Rb, cl, Il = R[b], A.com[b], A.I_com[b]
        cx = o[b, 0] + Rb[0, 0] * cl[0] + Rb[0, 1] * cl[1] + Rb[0, 2] * cl[2]
        cy = o[b, 1] + Rb[1, 0] * cl[0] + Rb[1, 1] * cl[1] + Rb[1, 2] * cl[2]
        cz = o[b, 2] + Rb[2, 0] * cl[0] + Rb[2, 1] * cl[1] + Rb[2, 2] * cl[2]
        wx, wy, wz = w[b, 0], w[b, 1], w[b, 2]
        dx, dy, dz = cx - o[b, 0], cy - o[b, 1], cz - o[b, 2]
        ux, uy, uz = (
            v[b, 0] + wy * dz - wz * dy,
            v[b, 1] + wz * dx - wx * dz,
            v[b, 2] + wx * dy - wy * dx,
        )
        _point_jacobian(A, b, o, z, w, v, cx, cy, cz, ux, uy, uz, Jc, Jcd)
        for a in range(3):  # I_com Rᵀ
            for s in range(3):
                IRt[a, s] = Il[a, 0] * Rb[s, 0] + Il[a, 1] * Rb[s, 1] + Il[a, 2] * Rb[s, 2]
        for r in range(3):  # I = R (I_com Rᵀ)
            for s in range(3):
                Iw[r, s] = Rb[r, 0] * IRt[0, s] + Rb[r, 1] * IRt[1, s] + Rb[r, 2] * IRt[2, s]
        Lx = Iw[0, 0] * wx + Iw[0, 1] * wy + Iw[0, 2] * wz  # I ω
        Ly = Iw[1, 0] * wx + Iw[1, 1] * wy + Iw[1, 2] * wz
        Lz = Iw[2, 0] * wx + Iw[2, 1] * wy + Iw[2, 2] * wz
        if want_C:  # B = ½(ω×I − I ω× − (Iω)×), column by column: B e_s
            for s in range(3):
                ix, iy, iz = Iw[0, s], Iw[1, s], Iw[2, s]
                # ω × e_s
                ex = 0.0 if s == 0 else (-wz if s == 1 else wy)
                ey = wz if s == 0 else (0.0 if s == 1 else -wx)
                ez = -wy if s == 0 else (wx if s == 1 else 0.0)
                # (Iω) × e_s
                lx = 0.0 if s == 0 else (-Lz if s == 1 else Ly)
                ly = Lz if s == 0 else (0.0 if s == 1 else -Lx)
                lz = -Ly if s == 0 else (Lx if s == 1 else 0.0)
                B[0, s] = 0.5 * (
                    (wy * iz - wz * iy) - (Iw[0, 0] * ex + Iw[0, 1] * ey + Iw[0, 2] * ez) - lx
                )
                B[1, s] = 0.5 * (
                    (wz * ix - wx * iz) - (Iw[1, 0] * ex + Iw[1, 1] * ey + Iw[1, 2] * ez) - ly
                )
                B[2, s] = 0.5 * (
                    (wx * iy - wy * ix) - (Iw[2, 0] * ex + Iw[2, 1] * ey + Iw[2, 2] * ez) - lz
                )
        # for C q̇ alone: t0 = I J̇_ω q̇ + ω × Iω (B ω = ω × Iω), a0 = J̇_c q̇
        qx = qy = qz = 0.0  # J̇_ω q̇
        for k in range(n):
            if A.above[b, k] == 1 and A.prismatic[k] == 0:
                zx, zy, zz = z[k, 0], z[k, 1], z[k, 2]
                kx, ky, kz = w[k, 0], w[k, 1], w[k, 2]
                dzx, dzy, dzz = ky * zz - kz * zy, kz * zx - kx * zz, kx * zy - ky * zx
                for r in range(3):
                    IJw[r, k] = Iw[r, 0] * zx + Iw[r, 1] * zy + Iw[r, 2] * zz
                    if want_C:
                        T[r, k] = (
                            Iw[r, 0] * dzx
                            + Iw[r, 1] * dzy
                            + Iw[r, 2] * dzz
                            + B[r, 0] * zx
                            + B[r, 1] * zy
                            + B[r, 2] * zz
                        )
                qx += dzx * dq[k]
                qy += dzy * dq[k]
                qz += dzz * dq[k]
            else:
                for r in range(3):
                    IJw[r, k] = 0.0
                    T[r, k] = 0.0
        t0x = Iw[0, 0] * qx + Iw[0, 1] * qy + Iw[0, 2] * qz + wy * Lz - wz * Ly
        t0y = Iw[1, 0] * qx + Iw[1, 1] * qy + Iw[1, 2] * qz + wz * Lx - wx * Lz
        t0z = Iw[2, 0] * qx + Iw[2, 1] * qy + Iw[2, 2] * qz + wx * Ly - wy * Lx
        a0x = a0y = a0z = 0.0
        for k in range(n):
            if A.above[b, k] == 1:
                a0x += Jcd[0, k] * dq[k]
                a0y += Jcd[1, k] * dq[k]
                a0z += Jcd[2, k] * dq[k]
        for i in range(n):
            if A.above[b, i] == 0:
                continue
            cix, ciy, ciz = Jc[0, i], Jc[1, i], Jc[2, i]
            G[i] -= m * (cix * gx + ciy * gy + ciz * gz)
            rev_i = A.prismatic[i] == 0
            zx, zy, zz = z[i, 0], z[i, 1], z[i, 2]
            acc = m * (cix * a0x + ciy * a0y + ciz * a0z)
            if rev_i:
                acc += zx * t0x + zy * t0y + zz * t0z
            Cv[i] += acc
            for j in range(n if want_C else i + 1):  # H's lower triangle is what H⁻¹ reads
                if A.above[b, j] == 0:
                    continue
                hij = m * (cix * Jc[0, j] + ciy * Jc[1, j] + ciz * Jc[2, j])
                if rev_i:
                    hij += zx * IJw[0, j] + zy * IJw[1, j] + zz * IJw[2, j]
                H[i, j] += hij
                if want_C:
                    cij = m * (cix * Jcd[0, j] + ciy * Jcd[1, j] + ciz * Jcd[2, j])
                    if rev_i:
                        cij += zx * T[0, j] + zy * T[1, j] + zz * T[2, j]
                    C[i, j] += cij
    for k in range(n):
        H[k, k] += A.armature[k]
    return H, C, G, Cv


@kernel
def spd_inverse(H):
    """H⁻¹ of a symmetric positive definite H by Cholesky (H = L Lᵀ); NaN if H is not."""
    n = H.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        s = H[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return np.full((n, n), np.nan)
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            s = H[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    Li = np.zeros((n, n))  # L⁻¹, lower triangular
    for j in range(n):
        Li[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, n):
            s = 0.0
            for k in range(j, i):
                s -= L[i, k] * Li[k, j]
            Li[i, j] = s / L[i, i]
    return _mtm(Li, Li)


@kernel
def plant_terms(A, q, dq):
    """(x_E, J_v, J̇_v, H⁻¹, h = C q̇ + G): what the constrained plant needs (A4)."""
    R, o, z, w, v = _forward(A, q, dq)
    p, J, Jd = _tool(A, q, dq, R, o, z, w, v)
    H, _, G, Cv = _bodies(A, q, dq, R, o, z, w, v, False)
    return p, J, Jd, spd_inverse(H), Cv + G


@kernel
def law_terms(A, q, dq):
    """(x_E, J_v, J̇_v, H, C, h = C q̇ + G): what the Liu-Arimoto laws need (A13, A22)."""
    R, o, z, w, v = _forward(A, q, dq)
    p, J, Jd = _tool(A, q, dq, R, o, z, w, v)
    H, C, G, _ = _bodies(A, q, dq, R, o, z, w, v, True)
    return p, J, Jd, H, C, _mv(C, dq) + G


@kernel
def plant_and_law_terms(A, q, dq):
    """(x_E, J_v, J̇_v, H⁻¹, h_plant, H, C, h_law): :func:`plant_terms` and :func:`law_terms`
    at one state from one pass, each the same numbers as its own function gives (for a law
    whose model is the plant's, observed at the plant's state)."""
    R, o, z, w, v = _forward(A, q, dq)
    p, J, Jd = _tool(A, q, dq, R, o, z, w, v)
    H, C, G, Cv = _bodies(A, q, dq, R, o, z, w, v, True)
    return p, J, Jd, spd_inverse(H), Cv + G, H, C, _mv(C, dq) + G


@kernel
def unpack(A):
    """The :class:`ArmArrays` of the packed arm ``A`` = (floats, integers): a kernel called
    from Python unpacks once and hands the views on (each unpacking costs ~0.4 µs)."""
    return arm_view(A[0], A[1])


@kernel
def packed_plant_terms(A, q, dq):
    """:func:`plant_terms` of the packed arm ``A`` = (floats, integers) (:func:`pack_arm`)."""
    return plant_terms(arm_view(A[0], A[1]), q, dq)


@kernel
def packed_law_terms(A, q, dq):
    """:func:`law_terms` of the packed arm ``A`` = (floats, integers)."""
    return law_terms(arm_view(A[0], A[1]), q, dq)


class PinocchioArm:
    """The Python path's rigid-body terms: the same tuples as :func:`plant_terms` and
    :func:`law_terms`, from Pinocchio (its own Data). Not a kernel: the Python path only."""

    def __init__(self, robot):
        import pinocchio as pin

        self._pin, self._model, self._data, self._fid = (
            pin,
            robot.model,
            robot.new_data(),
            robot.ee_id,
        )
        self._lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def _kinematics(self, q, dq):
        pin, model, data, fid = self._pin, self._model, self._data, self._fid
        pin.computeJointJacobiansTimeVariation(model, data, q, dq)  # forward kinematics, J, J̇
        p_WE = pin.updateFramePlacement(model, data, fid).translation.copy()
        J_v = pin.getFrameJacobian(model, data, fid, self._lwa)[:3]
        Jdot_v = pin.getFrameJacobianTimeVariation(model, data, fid, self._lwa)[:3]
        return p_WE, J_v, Jdot_v

    def plant_terms(self, q, dq):
        p_WE, J_v, Jdot_v = self._kinematics(q, dq)
        pin, model, data = self._pin, self._model, self._data
        Minv = pin.computeMinverse(model, data, q)  # H⁻¹, armature included
        return p_WE, J_v, Jdot_v, Minv, pin.nonLinearEffects(model, data, q, dq)

    def law_terms(self, q, dq):
        p_WE, J_v, Jdot_v = self._kinematics(q, dq)
        pin, model, data = self._pin, self._model, self._data
        C = pin.computeCoriolisMatrix(model, data, q, dq).copy()  # ½Ḣ + C (A4)
        H = pin.crba(model, data, q)
        H = np.triu(H) + np.triu(H, 1).T  # crba fills the upper triangle
        return p_WE, J_v, Jdot_v, H, C, pin.nonLinearEffects(model, data, q, dq).copy()


def arm_backend(robot, surface, inner_loop: str = "auto"):
    """Which path an arm on a surface runs, and its two arguments of the kernels:
    ``(compiled, A, S, why)``. ``inner_loop``: "compiled" (an error, naming why, when the arm,
    the surface or the machine can not), "python", or "auto" (compiled when it can; ``why``
    says why not otherwise)."""
    from coforce.errors import ModelError
    from coforce.kernels import BACKENDS, why_unavailable
    from coforce.models.surface_kernels import pack

    if inner_loop not in BACKENDS:
        raise ModelError(f"inner_loop must be one of {', '.join(BACKENDS)}, got {inner_loop!r}")
    why = None
    if inner_loop != "python":
        parts = surface.kernel_parts() if hasattr(surface, "kernel_parts") else None
        why = why_unavailable() or unsupported(robot)
        if why is None and parts is None:
            why = f"the surface {type(surface).__name__} is not a built-in one (its own evaluate runs as Python)"
        if why is None:
            return True, pack_arm(arm_arrays(robot)), pack(parts), None
        if inner_loop == "compiled":
            raise ModelError(f"inner_loop = 'compiled' is not possible: {why}")
    return False, PinocchioArm(robot), surface, why or "inner_loop = 'python'"


# -- the full tool frame: pose, 6-D Jacobian and its rate (the closed chain of cooperating arms) --


@kernel
def _tool_frame(A, q, dq, R, o, z, w, v):
    """x_E, R_E and the 6-D frame Jacobian J = [J_v; J_ω] (6, n) with its rate J̇, world axes
    (LOCAL_WORLD_ALIGNED, as Pinocchio's): a revolute joint k that moves the tool contributes
    J_ω[:, k] = z_k with rate ż_k = ω_k × z_k, a prismatic one nothing."""
    n = q.shape[0]
    p, Jv, Jdv = _tool(A, q, dq, R, o, z, w, v)
    J = np.zeros((6, n))
    Jd = np.zeros((6, n))
    Rt = np.zeros((3, 3))
    for r in range(3):
        for k in range(n):
            J[r, k] = Jv[r, k]
            Jd[r, k] = Jdv[r, k]
    e = A.ee_joint
    if e < 0:
        Rt[:, :] = A.ee_R
        return p, Rt, J, Jd
    for r in range(3):
        for s in range(3):
            Rt[r, s] = (
                R[e, r, 0] * A.ee_R[0, s] + R[e, r, 1] * A.ee_R[1, s] + R[e, r, 2] * A.ee_R[2, s]
            )
    for k in range(n):
        if A.above[e, k] == 1 and A.prismatic[k] == 0:
            zx, zy, zz = z[k, 0], z[k, 1], z[k, 2]
            wx, wy, wz = w[k, 0], w[k, 1], w[k, 2]
            J[3, k], J[4, k], J[5, k] = zx, zy, zz
            Jd[3, k] = wy * zz - wz * zy
            Jd[4, k] = wz * zx - wx * zz
            Jd[5, k] = wx * zy - wy * zx
    return p, Rt, J, Jd


@kernel
def frame_plant_terms(A, q, dq):
    """(x_E, R_E, J, J̇, H⁻¹, h = C q̇ + G) with the 6-D frame Jacobian J (:func:`_tool_frame`):
    what the closed-chain plant needs of one arm (A4, A29)."""
    R, o, z, w, v = _forward(A, q, dq)
    p, Rt, J, Jd = _tool_frame(A, q, dq, R, o, z, w, v)
    H, _, G, Cv = _bodies(A, q, dq, R, o, z, w, v, False)
    return p, Rt, J, Jd, spd_inverse(H), Cv + G


@kernel
def frame_law_terms(A, q, dq):
    """(x_E, R_E, J, J̇, H, C, h = C q̇ + G) with the 6-D frame Jacobian: what the cooperation
    laws need of one arm (A13, A22 per arm)."""
    R, o, z, w, v = _forward(A, q, dq)
    p, Rt, J, Jd = _tool_frame(A, q, dq, R, o, z, w, v)
    H, C, G, _ = _bodies(A, q, dq, R, o, z, w, v, True)
    return p, Rt, J, Jd, H, C, _mv(C, dq) + G


@kernel
def frame_plant_and_law_terms(A, q, dq):
    """(x_E, R_E, J, J̇, H⁻¹, h_plant, H, C, h_law): :func:`frame_plant_terms` and
    :func:`frame_law_terms` at one state from one pass, each the same numbers as its own
    function gives."""
    R, o, z, w, v = _forward(A, q, dq)
    p, Rt, J, Jd = _tool_frame(A, q, dq, R, o, z, w, v)
    H, C, G, Cv = _bodies(A, q, dq, R, o, z, w, v, True)
    return p, Rt, J, Jd, spd_inverse(H), Cv + G, H, C, _mv(C, dq) + G


@kernel
def packed_frame_plant_and_law_terms(A, q, dq):
    """:func:`frame_plant_and_law_terms` of the packed arm ``A`` = (floats, integers)."""
    return frame_plant_and_law_terms(arm_view(A[0], A[1]), q, dq)


@kernel
def packed_frame_plant_terms(A, q, dq):
    """:func:`frame_plant_terms` of the packed arm ``A`` = (floats, integers)."""
    return frame_plant_terms(arm_view(A[0], A[1]), q, dq)


@kernel
def packed_frame_law_terms(A, q, dq):
    """:func:`frame_law_terms` of the packed arm ``A`` = (floats, integers)."""
    return frame_law_terms(arm_view(A[0], A[1]), q, dq)


class PinocchioFrameArm(PinocchioArm):
    """The Python path's :func:`frame_plant_terms` and :func:`frame_law_terms`, from Pinocchio
    (its own Data). Not a kernel: the Python path only."""

    def frame(self, q, dq):
        """(x_E, R_E, J, J̇): the tool frame's kinematics alone (:func:`packed_frame`)."""
        pin, model, data, fid = self._pin, self._model, self._data, self._fid
        pin.computeJointJacobiansTimeVariation(model, data, q, dq)  # forward kinematics, J, J̇
        M = pin.updateFramePlacement(model, data, fid)
        J = pin.getFrameJacobian(model, data, fid, self._lwa)
        Jd = pin.getFrameJacobianTimeVariation(model, data, fid, self._lwa)
        return M.translation.copy(), M.rotation.copy(), J, Jd

    def frame_plant_terms(self, q, dq):
        p, Rt, J, Jd = self.frame(q, dq)
        pin, model, data = self._pin, self._model, self._data
        Minv = pin.computeMinverse(model, data, q)  # H⁻¹, armature included
        return p, Rt, J, Jd, Minv, pin.nonLinearEffects(model, data, q, dq).copy()

    def frame_law_terms(self, q, dq):
        p, Rt, J, Jd = self.frame(q, dq)
        pin, model, data = self._pin, self._model, self._data
        C = pin.computeCoriolisMatrix(model, data, q, dq).copy()  # ½Ḣ + C (A4)
        H = pin.crba(model, data, q)
        H = np.triu(H) + np.triu(H, 1).T  # crba fills the upper triangle
        return p, Rt, J, Jd, H, C, pin.nonLinearEffects(model, data, q, dq).copy()


@kernel
def packed_frame(A, q, dq):
    """(x_E, R_E, J, J̇) of the packed arm ``A``: the tool frame's kinematics alone."""
    Av = arm_view(A[0], A[1])
    R, o, z, w, v = _forward(Av, q, dq)
    return _tool_frame(Av, q, dq, R, o, z, w, v)
