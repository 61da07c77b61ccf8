"""The compiled inner loop of one arm on a surface under a Liu-Arimoto law (a kernel module,
:mod:`coforce.kernels`; used compiled only).

:func:`coforce.sim.loop.run_loop` hands it runs of *ordinary* samples: the samples of
:func:`run_samples` are exactly the loop's (module docstring of :mod:`coforce.sim.loop`:
observe under the held torque, the law, the truth after the update, log, check, advance), made
of the same kernels as the Python-level sample (:func:`coforce.sim.arm_kernels.prepare_force`,
:func:`~coforce.sim.arm_kernels.step`, :func:`coforce.control.liu_arimoto_kernels.law`), with
no Python between them. It stops *before* any sample that needs more than that — an error
status, a bad force reading, a NaN torque, a limit crossed — and returns its index; the loop
then runs that sample itself (where the error is raised and the sample logged as always). So
every sample is computed by the same arithmetic whichever loop ran it, and
``tests/test_compiled.py`` holds the runs equal.

What it takes (the plant's conditions, :meth:`coforce.sim.simulate.SurfaceArm.fast_samples`):
an ideal force sensor, one integrator step per control period, no projection.
"""

from __future__ import annotations

import numpy as np

from coforce.kernels import kernel

COMPILED = globals().get("__coforce_compiled__", False)
if COMPILED:
    from coforce.kernels import compiled as _compiled

    _r = _compiled("coforce.models.rbd")
    _plant = _compiled("coforce.sim.arm_kernels")
    _law = _compiled("coforce.control.liu_arimoto_kernels")
else:  # the Python path runs its samples one by one in the loop itself
    from coforce.control import liu_arimoto_kernels as _law
    from coforce.models import rbd as _r
    from coforce.sim import arm_kernels as _plant

_max_abs, both_terms = _r.max_abs, _r.plant_and_law_terms
arm_of, prepare_arm, prepare_with = _plant.arm_of, _plant.prepare_arm, _plant.prepare_with
solve, step_arm, terms_view = _plant.solve, _plant.step_arm, _plant.terms_view
law_arm, law_with = _law.law_arm, _law.law_with


@kernel
def run_samples(
    A,
    S,
    A_law,
    S_law,
    shared,
    k,
    k_end,
    T,
    h,
    al,
    be,
    method,
    q,
    dq,
    tau,
    gamma,
    lam,
    dF,
    K_f,
    K_s,
    explicit,
    Q_d,
    DQ_d,
    DDQ_d,
    F_d,
    Q_log,
    DQ_log,
    F_log,
    range_N,
    max_residual,
    max_force,
    divergence,
    st,
    sig_q,
    sig_dq,
    sig_tau,
    sig_q_d,
    sig_dq_d,
    sig_f,
    sig_f_d,
    sig_f_meas,
    sig_p_WE,
    sig_phi,
    sig_V,
    sig_dF,
):
    """Samples k, k + 1, … (before k_end) into the logged arrays; (q, q̇, τ held, ΔF) are
    updated in place; returns the first sample not done. Row j of the desired arrays is sample
    k + j (Q_d… the law's, Q_log… the log's). ``shared``: the law's arm model is the plant's
    (its arrays equal), so the arm's terms at the observed state serve both (one pass,
    :func:`coforce.models.rbd.plant_and_law_terms`: the same numbers as two)."""
    N, M = q.shape[0], F_d.shape[1]
    Av, Av_law = arm_of(A), arm_of(A_law)
    f_read = np.empty(M)
    out = np.empty(4 * N + M * N + M + 2)
    out2 = np.empty(4 * N + M + 1)
    k0 = k
    while k < k_end:
        t = k * T
        j = k - k0
        # 1. observe: the force under the torque held so far (ideal sensor: the reading)
        if shared:
            p_WE, J_v, Jd_v, Minv, h_p, H, C, h_l = both_terms(Av, q, dq)
            status = prepare_with(S, t, dq, al, be, st, p_WE, J_v, Jd_v, Minv, h_p)
        else:
            status = prepare_arm(Av, S, t, q, dq, al, be, st)
        if status != 0:
            break
        f_read[:] = solve(st, tau)[1]
        # 2. the reading guard: a reading that is not finite or at the rail goes to the loop
        if not _max_abs(f_read) < range_N:  # NaN, Inf or saturated
            break
        # 3. the law
        args = (t, q, dq, f_read, Q_d[j], DQ_d[j], DDQ_d[j], F_d[j], gamma, lam, dF, K_f, K_s, out)
        if shared:
            status = law_with(S_law, *args, p_WE, J_v, Jd_v, H, C, h_l)
        else:
            status = law_arm(Av_law, S_law, *args)
        if status != 0:
            break
        tau_k = out[:N]
        if not np.isfinite(_max_abs(tau_k)):
            break
        # 4. the truth after the update: the first integrator step, whose first stage is f
        if step_arm(Av, S, st, t, q, dq, tau_k, h, al, be, method, out2) != 0:
            break
        f = out2[2 * N : 2 * N + M]
        phi, _, _, x_E, _, _, _, _, _ = terms_view(st)
        # 5. the limits (the plant's, then the log's): a sample that crosses one goes to the loop
        if _max_abs(phi) > max_residual or not _max_abs(f) <= max_force:
            break
        if _max_abs(q - Q_log[j]) > divergence:
            break
        # 6. log the sample
        o = 4 * N + M * N
        sig_q[k] = q
        sig_dq[k] = dq
        sig_tau[k] = tau_k
        sig_q_d[k] = Q_log[j]
        sig_dq_d[k] = DQ_log[j]
        sig_f[k] = f
        sig_f_d[k] = F_log[j]
        sig_f_meas[k] = f_read
        sig_p_WE[k] = x_E
        sig_phi[k] = phi
        sig_V[k] = out[o + M]
        if explicit:
            sig_dF[k] = dF
            dF += T * out[o : o + M]  # ΔF(t_{k+1}) = ΔF(t_k) + T·Δf(t_k)
        else:
            sig_dF[k] = np.nan
        # 7. advance (one integrator step per period: the step of 4.)
        tau[:] = tau_k
        q[:] = out2[:N]
        dq[:] = out2[N : 2 * N]
        k += 1
    return k
