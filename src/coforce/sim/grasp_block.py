"""The compiled inner loop of the rigid grasp under a bank of per-robot laws (a kernel module,
:mod:`coforce.kernels`; used compiled only).

:func:`coforce.sim.loop.run_loop` hands it runs of *ordinary* samples: the samples of
:func:`run_samples` are exactly the loop's (module docstring of :mod:`coforce.sim.loop`:
observe under the held forces, the laws, the truth after the update, log, check, advance),
made of the same kernels as the Python-level sample (:mod:`coforce.sim.grasp_kernels` for the
plant, :mod:`coforce.control.rigid_grasp_kernels` for the laws and the desired states), with no
Python between them. It stops *before* any sample that needs more — a bad force reading, a
NaN command, a limit crossed, an integrator error — and returns its index; the loop then runs
that sample itself. So every sample is computed by the same arithmetic whichever loop ran it,
and ``tests/test_compiled.py`` holds the runs equal.

What it takes (:meth:`coforce.sim.grasp_simulate.GraspLoad.fast_samples`): ideal force sensors
with no range, a :class:`~coforce.control.rigid_grasp.RobotBank` of the kind's own laws, the
:class:`~coforce.sim.grasp_simulate.GraspLog`.

The bank's groups: ``codes`` (G,) (PD, SQUEEZE, SQUEEZE_PLAN, ADMITTANCE), group g is the robots
``starts[g]:starts[g + 1]`` (contiguous ranges of robots); their parameters are the rows of ``Pm`` (n, 8): K_p, K_d,
k_I, f_s,des (or f_ff) x and y, M_a, D_a, K_a; their memory the rows of ``mem`` (n, 4): z (2)
or x_r, ẋ_r (4).
"""

from __future__ import annotations

import numpy as np

from coforce.kernels import kernel

PD, SQUEEZE, SQUEEZE_PLAN, ADMITTANCE = 0, 1, 2, 3

COMPILED = globals().get("__coforce_compiled__", False)
if COMPILED:
    from coforce.kernels import compiled as _compiled

    _max_abs = _compiled("coforce.models.rbd").max_abs
    _plant = _compiled("coforce.sim.grasp_kernels")
    _law = _compiled("coforce.control.rigid_grasp_kernels")
else:  # the Python path runs its samples one by one in the loop itself
    from coforce.control import rigid_grasp_kernels as _law
    from coforce.models.rbd import max_abs as _max_abs
    from coforce.sim import grasp_kernels as _plant

accel, step, robot_states = _plant.accel, _plant.step, _plant.robot_states
contact_angles, kinetic_energy = _plant.contact_angles, _plant.kinetic_energy
desired, pd_ff, squeeze, squeeze_plan, admittance = (
    _law.desired,
    _law.pd_ff,
    _law.squeeze,
    _law.squeeze_plan,
    _law.admittance,
)


@kernel
def laws(codes, starts, Pm, mem, x, v, f, x_des, v_des, th_des, T, F_out, mem_out):
    """Every group's law on its own rows (the kernels of the Python path's bank)."""
    for g in range(codes.shape[0]):
        s0, s1 = starts[g], starts[g + 1]
        P = Pm[s0:s1]
        Kp, Kd, kI, fd = P[:, 0], P[:, 1], P[:, 2], P[:, 3:5]
        xg, vg, fg, xd, vd = x[s0:s1], v[s0:s1], f[s0:s1], x_des[s0:s1], v_des[s0:s1]
        Fg, mg = F_out[s0:s1], mem_out[s0:s1]
        code = codes[g]
        if code == PD:
            pd_ff(Kp, Kd, fd, xg, vg, xd, vd, Fg)
        elif code == SQUEEZE:
            squeeze(Kp, Kd, kI, fd, xg, vg, fg, xd, vd, mem[s0:s1, 0:2], T, Fg, mg[:, 0:2])
        elif code == SQUEEZE_PLAN:
            squeeze_plan(
                Kp,
                Kd,
                kI,
                fd,
                xg,
                vg,
                fg,
                xd,
                vd,
                th_des[s0:s1],
                mem[s0:s1, 0:2],
                T,
                Fg,
                mg[:, 0:2],
            )
        else:
            admittance(
                Kp,
                Kd,
                fd,
                P[:, 5],
                P[:, 6],
                P[:, 7],
                xg,
                vg,
                fg,
                xd,
                vd,
                mem[s0:s1, 0:2],
                mem[s0:s1, 2:4],
                T,
                Fg,
                mg[:, 0:2],
                mg[:, 2:4],
            )


@kernel
def run_samples(
    r,
    m,
    r_law,
    c,
    h,
    n_sub,
    method,
    k,
    k_end,
    T,
    xc,
    vc,
    F,
    codes,
    starts,
    Pm,
    mem,
    Pp,
    Pv,
    X_des,
    f_des,
    Kp_log,
    energy,
    I_c,
    m_c,
    max_force,
    divergence,
    max_rotation,
    sig_x_c,
    sig_x_c_des,
    sig_x,
    sig_x_des,
    sig_F,
    sig_f,
    sig_f_meas,
    sig_f_des,
    sig_angle,
    sig_v_c,
    sig_V,
):
    """Samples k, k + 1, … (before k_end) into the logged arrays; (x_c, ẋ_c, F held, memory)
    are updated in place; returns the first sample not done. ``r``: the plant's grasp points,
    ``r_law`` the laws'. Row j of ``Pp``/``Pv`` (the plan at
    the robots' clocks) and of ``X_des`` (the log's plan) is sample k + j."""
    n = r.shape[0]
    f_read, f_after, f_sub = np.empty((n, 2)), np.empty((n, 2)), np.empty((0, 2))
    x, v = np.empty((n, 2)), np.empty((n, 2))
    x_des, v_des, th_des = np.empty((n, 2)), np.empty((n, 2)), np.empty(n)
    F_new, mem_new = np.empty((n, 2)), mem.copy()
    a, a1, angle, out = np.empty(3), np.empty(3), np.empty(n), np.empty(6)
    k0 = k
    while k < k_end:
        j = k - k0
        # 1. observe: the forces under the forces held so far (ideal sensors: the readings)
        accel(r, m, c, xc, vc, F, a, f_read)
        if not np.isfinite(_max_abs(f_read)):  # the reading guard: a bad reading goes to the loop
            break
        robot_states(r, xc, vc, x, v)  # (B2), (B3)
        # 2. the laws, each robot at its own clock
        desired(r_law, Pp[j], Pv[j], x_des, v_des, th_des)
        laws(codes, starts, Pm, mem, x, v, f_read, x_des, v_des, th_des, T, F_new, mem_new)
        if not np.isfinite(_max_abs(F_new)):
            break
        # 3. the truth after the update: the first integrator stage
        accel(r, m, c, xc, vc, F_new, a1, f_after)
        # 4. the limits (the plant's, then the log's): a sample that crosses one goes to the loop
        if not _max_abs(f_after) <= max_force:
            break
        dx, dy = xc[1] - X_des[j, 1], xc[2] - X_des[j, 2]
        if not np.sqrt(dx * dx + dy * dy) <= divergence:
            break
        if not abs(xc[0] - X_des[j, 0]) <= max_rotation:
            break
        # 5. advance (checked before the sample is logged: an error goes to the loop)
        status = step(r, m, c, xc, vc, F_new, h, method, a1, out)
        for _ in range(1, n_sub):
            if status != 0:
                break
            xs, vs = out[:3].copy(), out[3:].copy()
            accel(r, m, c, xs, vs, F_new, a, f_sub)
            status = step(r, m, c, xs, vs, F_new, h, method, a, out)
        if status != 0:
            break
        # 6. log the sample
        contact_angles(r, xc[0], f_after, angle)
        V = np.nan
        if energy:
            ex, ey = x[:, 0] - x_des[:, 0], x[:, 1] - x_des[:, 1]
            V = kinetic_energy(r, m, I_c, m_c, xc, vc) + 0.5 * np.sum(
                Kp_log * (ex * ex + ey * ey)
            )  # (B13)
        sig_x_c[k] = xc
        sig_x_c_des[k] = X_des[j]
        sig_x[k] = x.ravel()
        sig_x_des[k] = x_des.ravel()
        sig_F[k] = F_new.ravel()
        sig_f[k] = f_after.ravel()
        sig_f_meas[k] = f_read.ravel()
        sig_f_des[k] = f_des.ravel()
        sig_angle[k] = angle
        sig_v_c[k] = vc
        sig_V[k] = V
        # 7. the state of the next sample
        xc[:] = out[:3]
        vc[:] = out[3:]
        F[:, :] = F_new
        mem[:, :] = mem_new
        k += 1
    return k
