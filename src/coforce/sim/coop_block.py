"""The compiled inner loop of L arms in one closed chain under the cooperation laws (a kernel
module, :mod:`coforce.kernels`; used compiled only).

:func:`coforce.sim.loop.run_loop` hands it runs of *ordinary* samples: the samples of
:func:`run_samples` are exactly the loop's (module docstring of :mod:`coforce.sim.loop`, and
:mod:`coforce.sim.cooperation_simulate`: every arm reads the shared multiplier under the torques
held so far, every arm's law, the truth after the update, log, check, advance), made of the
same kernels as the Python-level sample (:func:`coforce.sim.multiarm_kernels.prepare`,
:func:`~coforce.sim.multiarm_kernels.force`, :func:`~coforce.sim.multiarm_kernels.step`,
:func:`coforce.control.cooperation_kernels.law`), with no Python between them. It stops
*before* any sample that needs more — an error status, a bad force reading, a NaN torque, a
limit crossed — and returns its index; the loop then runs that sample itself. So every sample
is computed by the same arithmetic whichever loop ran it, and ``tests/test_compiled.py`` holds
the runs equal.

What it takes (:meth:`coforce.sim.cooperation_simulate.CooperatingArms.fast_samples`): the
massless object, every arm's law a compiled cooperation law of this process, one integrator
step per control period.
"""

from __future__ import annotations

import numpy as np

from coforce.kernels import kernel

COMPILED = globals().get("__coforce_compiled__", False)
if COMPILED:
    from coforce.kernels import compiled as _compiled

    _max_abs = _compiled("coforce.models.rbd").max_abs
    _plant = _compiled("coforce.sim.multiarm_kernels")
    _law = _compiled("coforce.control.cooperation_kernels")
else:  # the Python path runs its samples one by one in the loop itself
    from coforce.control import cooperation_kernels as _law
    from coforce.models.rbd import max_abs as _max_abs
    from coforce.sim import multiarm_kernels as _plant

prepare, solve, step, terms_view = _plant.prepare, _plant.solve, _plant.step, _plant.terms_view
prepare_with, law, law_with = _plant.prepare_with, _law.law, _law.law_with
arm_both_terms = getattr(_plant, "arm_both_terms", None)


@kernel
def _plan_index(t, dt, K):
    """ArmPlan.index: the plan's sample nearest t, clipped to the plan."""
    k = int(round(t / dt))
    return min(max(k, 0), K - 1)


@kernel
def run_samples(
    arms,
    G,
    law_arms,
    G_law,
    shared,
    k,
    k_end,
    T,
    h,
    al,
    be,
    q,
    dq,
    tau,
    P,
    dF,
    gamma,
    beta,
    lam,
    K_s,
    K_f,
    explicit,
    plan_dt,
    Q_d,
    DQ_d,
    DDQ_d,
    p_d,
    pdot_d,
    P_d,
    f_d,
    range_N,
    max_force,
    st,
    f_last,
    sig_q,
    sig_dq,
    sig_q_d,
    sig_tau,
    sig_f,
    sig_f_d,
    sig_phi,
    sig_V,
    sig_s_norm,
    sig_sum_dP,
):
    """Samples k, k + 1, … (before k_end) into the logged arrays; (q, q̇, τ held) (stacked)
    and every arm's memory P (L, M), ΔF (L, M) are updated in place; returns the first sample
    not done. Arm i's law: its packed arm in ``law_arms``, its gains γ[i], β[i], λ[i], K_s[i]
    (N_i × N_i in the corner of nmax × nmax), K_f[i]; its plan's rows of Q_d… (stacked like q)
    and p_d[i]…; the shared setpoint f_d[0] is logged. ``shared``: every law's arm model is
    the plant's arm (their arrays equal), so each arm's terms at the observed state serve both
    (one pass, :func:`coforce.models.rbd.frame_plant_and_law_terms`: the same numbers as two)."""
    Nt, M = q.shape[0], P.shape[1]
    noff = G_law[2]
    L = noff.shape[0] - 1
    Fl, Il, flo, ilo = law_arms
    Kp = Q_d.shape[0]
    f_read = np.empty(M)
    tau_k = np.empty(Nt)
    P_n = np.empty_like(P)
    dF_n = np.empty_like(dF)
    out2 = np.empty(2 * Nt + M)
    while k < k_end:
        t = k * T
        # 1. observe: the multiplier under the torques held so far (every arm's reading)
        if shared:
            both = [
                arm_both_terms(arms, i, q[noff[i] : noff[i + 1]], dq[noff[i] : noff[i + 1]])
                for i in range(L)
            ]
            status = prepare_with(G, dq, al, be, st, [b[:6] for b in both])
        else:
            status = prepare(arms, G, q, dq, al, be, st)
        if status != 0:
            break
        f_read[:] = solve(st, tau)[1]
        # 2. the reading guard: a reading that is not finite or at the rail goes to the loop
        if not _max_abs(f_read) < range_N:
            break
        # 3. every arm's law, on its own joint state and reading
        j = _plan_index(t, plan_dt, Kp)
        V, s2 = 0.0, 0.0
        sdp = np.zeros(M)
        bad = False
        for i in range(L):
            n0, n1 = noff[i], noff[i + 1]
            n = n1 - n0
            out = np.empty(2 * n + 4 * M + 1)
            args = (
                q[n0:n1],
                dq[n0:n1],
                f_read,
                Q_d[j, n0:n1],
                DQ_d[j, n0:n1],
                DDQ_d[j, n0:n1],
                p_d[i, j],
                pdot_d[i, j],
                P_d[i, j],
                f_d[i],
                P[i],
                dF[i],
                gamma[i],
                beta[i],
                lam[i],
                K_s[i, :n, :n],
                K_f[i],
                explicit,
                T,
                out,
            )
            if shared:
                p, R, J6, Jd6, _, _, H, C, h_l = both[i]
                status = law_with(G_law, i, *args, p, R, J6, Jd6, H, C, h_l)
            else:
                A = (Fl[flo[i] : flo[i + 1]], Il[ilo[i] : ilo[i + 1]])
                status = law(A, G_law, i, *args)
            if status != 0 or not np.isfinite(_max_abs(out[:n])):
                bad = True
                break
            tau_k[n0:n1] = out[:n]
            s = out[n : 2 * n]
            s2 += np.sum(s * s)
            o = 2 * n
            sdp += out[o : o + M]
            V += out[o + 2 * M]
            P_n[i] = out[o + 2 * M + 1 : o + 3 * M + 1]
            dF_n[i] = out[o + 3 * M + 1 : o + 4 * M + 1]
        if bad:
            break
        # 4. the truth after the update: the integrator step, whose first stage is f
        if step(arms, G, st, q, dq, tau_k, h, al, be, out2) != 0:
            break
        f = out2[2 * Nt :]
        # 5. the plant's limit: a sample that crosses it goes to the loop
        if not _max_abs(f) <= max_force:
            break
        # 6. log the sample
        phi = terms_view(st)[1]
        sig_q[k] = q
        sig_dq[k] = dq
        sig_q_d[k] = Q_d[j]
        sig_tau[k] = tau_k
        sig_f[k] = f
        sig_f_d[k] = f_d[0]
        sig_phi[k] = phi
        sig_V[k] = V
        sig_s_norm[k] = np.sqrt(s2)
        sig_sum_dP[k] = sdp
        f_last[:] = f_read
        # 7. advance (one integrator step per period: the step of 4.) and the memories
        tau[:] = tau_k
        q[:] = out2[:Nt]
        dq[:] = out2[Nt : 2 * Nt]
        P[:, :] = P_n
        dF[:, :] = dF_n
        k += 1
    return k
