"""The rigid-grasp laws' numerical core (a kernel module, :mod:`coforce.kernels`): each
per-robot law of :mod:`coforce.control.rigid_grasp` as a row-wise function on stacked arrays
(a leading robot axis; no operation mixes rows), and the robots' desired states, written once
for both paths; that module documents the laws.

Arguments: the gains as (n,) vectors, the signals as (n, 2) arrays (x, ẋ, f, x_des, ẋ_des),
the memory as (n, 2) arrays; T the period; the outputs are written into (n, 2) buffers. The
per-robot laws are loops over the robots (no temporaries), run as they are by the Python path. The centralized law (B18) is
:func:`centralized`.
"""

from __future__ import annotations

import numpy as np

from coforce.kernels import kernel


@kernel
def desired(r, p, v, x_des, v_des, th_des):
    """x_des,i = φ_i(x_c,des(t_i)) (B2) and ẋ_des,i = A_i ẋ_c,des (B3) into (n, 2) buffers, and
    θ_des(t_i) into ``th_des`` (n,): ``p``, ``v`` (n, 3) are the planned load pose and velocity
    at each robot's own clock, or (1, 3) for all robots at one clock."""
    one = p.shape[0] == 1
    th = p[0, 0]
    cs, sn = np.cos(th), np.sin(th)  # one clock: one rotation for every robot
    for i in range(r.shape[0]):
        k = 0 if one else i
        if not one:
            th = p[k, 0]
            cs, sn = np.cos(th), np.sin(th)
        rhx = cs * r[i, 0] - sn * r[i, 1]  # ρ_i = R(θ_des) r_i
        rhy = sn * r[i, 0] + cs * r[i, 1]
        x_des[i, 0] = p[k, 1] + rhx
        x_des[i, 1] = p[k, 2] + rhy
        v_des[i, 0] = v[k, 1] - v[k, 0] * rhy  # ρ_i^⊥ = (−ρʸ, ρˣ)
        v_des[i, 1] = v[k, 2] + v[k, 0] * rhx
        th_des[i] = th


@kernel
def pd(Kp, Kd, x, v, x_des, v_des, F_out):
    """F_m = −K_p (x − x_des) − K_d (ẋ − ẋ_des) (B14) into ``F_out``."""
    for i in range(x.shape[0]):
        for j in range(2):
            F_out[i, j] = -Kp[i] * (x[i, j] - x_des[i, j]) - Kd[i] * (v[i, j] - v_des[i, j])


@kernel
def pd_ff(Kp, Kd, f_ff, x, v, x_des, v_des, F_out):
    """(B14) plus a constant feedforward f_ff, into ``F_out``."""
    pd(Kp, Kd, x, v, x_des, v_des, F_out)
    for i in range(x.shape[0]):
        for j in range(2):
            F_out[i, j] += f_ff[i, j]


@kernel
def squeeze(Kp, Kd, kI, fd, x, v, f, x_des, v_des, z, T, F_out, z_out):
    """(B14) + (B20): F = F_m − k_I z + f_s,des (B11) into ``F_out``, z + T (f − f_s,des)
    into ``z_out``."""
    pd(Kp, Kd, x, v, x_des, v_des, F_out)
    for i in range(x.shape[0]):
        for j in range(2):
            F_out[i, j] += -kI[i] * z[i, j] + fd[i, j]  # (B11), (B20)
            z_out[i, j] = z[i, j] + T * (f[i, j] - fd[i, j])


@kernel
def squeeze_plan(Kp, Kd, kI, fd, x, v, f, x_des, v_des, th_des, z, T, F_out, z_out):
    """(B14) + (B20) with the setpoint turned by the robot's own planned load angle:
    f_set,i = R(θ_des(t_i)) f_s,des,i, F = F_m − k_I z + f_set, z ← z + T (f − f_set)."""
    pd(Kp, Kd, x, v, x_des, v_des, F_out)
    for i in range(x.shape[0]):
        cs, sn = np.cos(th_des[i]), np.sin(th_des[i])
        fsx = cs * fd[i, 0] - sn * fd[i, 1]  # R(θ_des) f
        fsy = sn * fd[i, 0] + cs * fd[i, 1]
        F_out[i, 0] += -kI[i] * z[i, 0] + fsx  # (B11), (B20)
        F_out[i, 1] += -kI[i] * z[i, 1] + fsy
        z_out[i, 0] = z[i, 0] + T * (f[i, 0] - fsx)
        z_out[i, 1] = z[i, 1] + T * (f[i, 1] - fsy)


@kernel
def admittance(Kp, Kd, fd, Ma, Da, Ka, x, v, f, x_des, v_des, xr, vr, T, F_out, xr_out, vr_out):
    """Follower admittance: F = f_s,des − K_p (x − x_r) − K_d (ẋ − ẋ_r),
    M_a ẍ_r = −(f − f_s,des) − D_a (ẋ_r − ẋ_des) − K_a (x_r − x_des); (x_r, ẋ_r) of the next
    sample (rectangle rule) into ``xr_out``, ``vr_out``."""
    for i in range(x.shape[0]):
        for j in range(2):
            F_out[i, j] = fd[i, j] - Kp[i] * (x[i, j] - xr[i, j]) - Kd[i] * (v[i, j] - vr[i, j])
            ar = (
                -(f[i, j] - fd[i, j])
                - Da[i] * (vr[i, j] - v_des[i, j])
                - Ka[i] * (xr[i, j] - x_des[i, j])
            ) / Ma[i]
            vr_out[i, j] = vr[i, j] + T * ar
            xr_out[i, j] = xr[i, j] + T * vr_out[i, j]


@kernel
def project_squeeze(rhx, rhy, fx, fy, out):
    """The orthogonal projection of the stacked forces (f_x, f_y) onto N(Aᵀ(θ)),
    f − A(AᵀA)⁻¹Aᵀf, into ``out`` (n, 2), with ρ_i = R(θ) r_i and A_i = [ρ_i^⊥ I] (B4, B8):
    a 3×3 solve only (O(n))."""
    n = rhx.shape[0]
    AtA = np.empty((3, 3))
    AtA[0, 0] = np.sum(rhx * rhx + rhy * rhy)
    AtA[0, 1] = AtA[1, 0] = -np.sum(rhy)  # ρ_i^⊥ = (−ρʸ, ρˣ)
    AtA[0, 2] = AtA[2, 0] = np.sum(rhx)
    AtA[1, 1] = AtA[2, 2] = float(n)
    AtA[1, 2] = AtA[2, 1] = 0.0
    Atf = np.empty(3)
    Atf[0] = np.sum(rhx * fy - rhy * fx)
    Atf[1] = np.sum(fx)
    Atf[2] = np.sum(fy)
    y = np.linalg.solve(AtA, Atf)
    out[:, 0] = fx - (y[1] - rhy * y[0])
    out[:, 1] = fy - (y[2] + rhx * y[0])


@kernel
def centralized(r, Kp, Kd, kI0, fd, alpha, beta, x, v, f, x_des, v_des, z, kI, T, fs):
    """(B14) for every robot + the centralized squeeze control (B18) with the gain adaptation;
    returns (F, z, k_I) of the next sample and f_s into ``fs`` (n, 2).

    θ̂ from the robot positions (2-D Procrustes on the known grasp points); f_s = P_N f (B18);
    the setpoint turned with the load, R(θ̂) f_s,des; F_s = P_N(−k_I z) + R(θ̂) f_s,des (kept in
    N(Aᵀ), B12); F = F_m + F_s (B11); z ← z + T (f_s − R(θ̂) f_s,des);
    k_I ← k_I + T (−α (k_I − k_I,0) + β ‖f_s,i − R(θ̂) f_s,des,i‖²)."""
    rcx, rcy = r[:, 0] - np.mean(r[:, 0]), r[:, 1] - np.mean(r[:, 1])
    xcx, xcy = x[:, 0] - np.mean(x[:, 0]), x[:, 1] - np.mean(x[:, 1])
    th = np.arctan2(np.sum(rcx * xcy - rcy * xcx), np.sum(rcx * xcx + rcy * xcy))
    cs, sn = np.cos(th), np.sin(th)
    rhx = cs * r[:, 0] - sn * r[:, 1]  # ρ_i = R(θ̂) r_i
    rhy = sn * r[:, 0] + cs * r[:, 1]
    project_squeeze(rhx, rhy, f[:, 0], f[:, 1], fs)  # f_s = P_N f (B18), O(n)
    f_set = np.empty_like(fd)
    f_set[:, 0] = cs * fd[:, 0] - sn * fd[:, 1]  # R(θ̂) f_s,des,i: the squeeze turns with the load
    f_set[:, 1] = sn * fd[:, 0] + cs * fd[:, 1]
    err = fs - f_set
    Fs = np.empty_like(fd)
    project_squeeze(rhx, rhy, -kI * z[:, 0], -kI * z[:, 1], Fs)
    F = np.empty_like(fd)
    pd(Kp, Kd, x, v, x_des, v_des, F)
    F += Fs + f_set  # (B11): F = F_m + F_s
    e2 = err[:, 0] * err[:, 0] + err[:, 1] * err[:, 1]
    kI_n = kI + T * (-alpha * (kI - kI0) + beta * e2)  # adaptation
    return F, z + T * err, kI_n


def grasp_backend(inner_loop: str) -> tuple[bool, str | None]:
    """(compiled, why not) of the rigid-grasp plant and laws: their kernels need numba only (no
    model restriction).
    ``inner_loop``: "compiled" (an error, naming why, when the machine can not), "python", or
    "auto" (compiled when it can)."""
    from coforce.errors import ModelError
    from coforce.kernels import BACKENDS, why_unavailable

    if inner_loop not in BACKENDS:
        raise ModelError(f"inner_loop must be one of {', '.join(BACKENDS)}, got {inner_loop!r}")
    if inner_loop == "python":
        return False, "inner_loop = 'python'"
    why = why_unavailable()
    if why is None:
        return True, None
    if inner_loop == "compiled":
        raise ModelError(f"inner_loop = 'compiled' is not possible: {why}")
    return False, why
