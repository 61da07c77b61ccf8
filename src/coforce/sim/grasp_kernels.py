"""The rigid-grasp plant's numerical core (a kernel module, :mod:`coforce.kernels`): the
closed-form force solve (B16 in its Woodbury form), the integrators, the robots' states (B2,
B3), the contact angles and the kinetic energy, written once for both paths;
:mod:`coforce.sim.grasp_plant` documents the equations.

Every function is a loop over the robots (no temporaries: the compiled path's cost is the
arithmetic); the Python path runs the same loops.

Plant constants ``c`` (6,): b_c, b, m_c + Σm_i, I_c + Σm_i|r_i|², Σ m_i r_iˣ, Σ m_i r_iʸ.
Status codes: OK; DIVERGED (the integrated state is NaN/Inf).
"""

from __future__ import annotations

import numpy as np

from coforce.kernels import kernel

OK, DIVERGED = 0, 3
RK4, EULER = 0, 2

if globals().get("__coforce_compiled__", False):
    from coforce.kernels import compiled as _compiled

    _finite = _compiled("coforce.models.rbd").all_finite
else:

    def _finite(a):
        return np.all(np.isfinite(a))


@kernel
def accel(r, m, c, xc, vc, F, a_out, f_out):
    """ẍ_c into ``a_out`` (3,) and f into ``f_out`` (N, 2) under applied forces F (N, 2).

    M_c + AᵀMA = [[a, b, c], [b, m, 0], [c, 0, m]] with a = I_c + Σm_i|r_i|², (c, −b) = Σ m_i ρ_i,
    m = m_c + Σm_i, so the solve is closed-form: θ̈ = (r₀ − (b r₁ + c r₂)/m) / (a − (b² + c²)/m);
    then f = F − M(Aẍ_c + Ȧẋ_c) (B1, B5, B16). Two passes over the robots; the second (f) is
    skipped when ``f_out`` has no rows (an integrator stage needs ẍ_c only)."""
    th, w, vx, vy = xc[0], vc[0], vc[1], vc[2]
    cs, sn = np.cos(th), np.sin(th)
    ww = w * w
    r0, r1, r2 = 0.0, 0.0, 0.0
    for i in range(r.shape[0]):
        rhx = cs * r[i, 0] - sn * r[i, 1]  # ρ_i = R(θ) r_i
        rhy = sn * r[i, 0] + cs * r[i, 1]
        gx = F[i, 0] + ww * (m[i] * rhx)  # g = F − M Ȧ ẋ_c   (Ȧ_i ẋ_c = −θ̇² ρ_i, B6)
        gy = F[i, 1] + ww * (m[i] * rhy)
        # rows of Aᵀ g: A_i's first column is ρ_i^⊥ = (−ρʸ, ρˣ) (B4)
        r0 += rhx * gy - rhy * gx
        r1 += gx
        r2 += gy
    r0 -= c[0] * w  # − B_c ẋ_c
    r1 -= c[1] * vx
    r2 -= c[1] * vy
    cx = cs * c[4] - sn * c[5]  # Σ m_i ρ_i = R(θ) Σ m_i r_i
    cy = sn * c[4] + cs * c[5]
    b, cc = -cy, cx
    mt = c[2]
    tdd = (r0 - (b * r1 + cc * r2) / mt) / (c[3] - (b * b + cc * cc) / mt)
    xdd, ydd = (r1 - b * tdd) / mt, (r2 - cc * tdd) / mt
    a_out[0], a_out[1], a_out[2] = tdd, xdd, ydd
    for i in range(f_out.shape[0]):  # f = F − M(Aẍ_c + Ȧẋ_c) (B1, B5)
        rhx = cs * r[i, 0] - sn * r[i, 1]
        rhy = sn * r[i, 0] + cs * r[i, 1]
        f_out[i, 0] = F[i, 0] + ww * (m[i] * rhx) - m[i] * xdd + tdd * (m[i] * rhy)
        f_out[i, 1] = F[i, 1] + ww * (m[i] * rhy) - m[i] * ydd - tdd * (m[i] * rhx)


@kernel
def step(r, m, c, xc, vc, F, h, method, a1, out):
    """One integrator step of size h from (x_c, ẋ_c) under held F, from the first stage's
    ẍ_c ``a1``; (x_c, ẋ_c) after it into ``out`` (6,); returns the status."""
    if method == EULER:  # semi-implicit Euler
        for j in range(3):
            out[3 + j] = vc[j] + h * a1[j]
            out[j] = xc[j] + h * out[3 + j]
    else:  # classical RK4
        f = np.empty((0, 2))  # the stages need ẍ_c only
        a2, a3, a4 = np.empty(3), np.empty(3), np.empty(3)
        xs, vs = np.empty(3), np.empty(3)
        h2 = 0.5 * h
        for j in range(3):
            xs[j], vs[j] = xc[j] + h2 * vc[j], vc[j] + h2 * a1[j]
        accel(r, m, c, xs, vs, F, a2, f)
        for j in range(3):
            xs[j], vs[j] = xc[j] + h2 * (vc[j] + h2 * a1[j]), vc[j] + h2 * a2[j]
        accel(r, m, c, xs, vs, F, a3, f)
        for j in range(3):
            xs[j], vs[j] = xc[j] + h * (vc[j] + h2 * a2[j]), vc[j] + h * a3[j]
        accel(r, m, c, xs, vs, F, a4, f)
        for j in range(3):  # RK4 for q' = v (q-update collapsed)
            out[j] = xc[j] + h * vc[j] + (h * h / 6.0) * (a1[j] + a2[j] + a3[j])
            out[3 + j] = vc[j] + (h / 6.0) * (a1[j] + 2.0 * (a2[j] + a3[j]) + a4[j])
    if not _finite(out):
        return DIVERGED
    return OK


@kernel
def robot_states(r, xc, vc, x_out, v_out):
    """x_i = [x, y] + ρ_i (B2) and ẋ_i = A_i ẋ_c = [ẋ, ẏ] + θ̇ ρ_i^⊥ (B3) into (N, 2) buffers."""
    cs, sn = np.cos(xc[0]), np.sin(xc[0])
    for i in range(r.shape[0]):
        rhx = cs * r[i, 0] - sn * r[i, 1]  # ρ_i = R(θ) r_i
        rhy = sn * r[i, 0] + cs * r[i, 1]
        x_out[i, 0] = xc[1] + rhx
        x_out[i, 1] = xc[2] + rhy
        v_out[i, 0] = vc[1] - vc[0] * rhy
        v_out[i, 1] = vc[2] + vc[0] * rhx


@kernel
def contact_angles(r, th, f, out):
    """The angle [deg] between f_i and the inward normal n_i = −ρ_i/‖ρ_i‖ into ``out`` (N,):
    atan2(|f × n|, f·n), 0° a pure squeeze."""
    cs, sn = np.cos(th), np.sin(th)
    for i in range(r.shape[0]):
        rhx = cs * r[i, 0] - sn * r[i, 1]
        rhy = sn * r[i, 0] + cs * r[i, 1]
        nrm = np.sqrt(rhx * rhx + rhy * rhy)
        nx, ny = -rhx / nrm, -rhy / nrm
        fx, fy = f[i, 0], f[i, 1]
        out[i] = np.degrees(np.arctan2(abs(fx * ny - fy * nx), fx * nx + fy * ny))


@kernel
def kinetic_energy(r, m, I_c, m_c, xc, vc):
    """½ẋ_cᵀM_cẋ_c + ½ẋᵀMẋ, ẋ_i = A_i ẋ_c (B3): the first terms of (B13)."""
    cs, sn = np.cos(xc[0]), np.sin(xc[0])
    robots = 0.0
    for i in range(r.shape[0]):
        rhx = cs * r[i, 0] - sn * r[i, 1]
        rhy = sn * r[i, 0] + cs * r[i, 1]
        vx = vc[1] - vc[0] * rhy
        vy = vc[2] + vc[0] * rhx
        robots += m[i] * (vx * vx + vy * vy)
    load = I_c * vc[0] * vc[0] + m_c * (vc[1] * vc[1] + vc[2] * vc[2])
    return 0.5 * load + 0.5 * robots
