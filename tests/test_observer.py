"""The momentum observer (coforce.sim.observer) against what it must satisfy: on a free arm under
a known constant external torque its residual is the sampled first-order response to it; a
friction model it is given is taken out; on coforce's constrained plant, where the true
multiplier is known, its contact force is the multiplier through the same first-order filter."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from coforce.models.surfaces import constraint_terms
from coforce.sim.observer import MomentumObserver, constraint_force

T = 1e-3


def _free_run(robot, tau_ext, *, K, seconds, friction=None, observer_friction=None, h=1e-4):
    """A free arm (pin.aba, RK4 at h) under a PD torque held per 1 ms sample plus a constant
    external torque; the observer sees q, q̇ and the motor torque at each sample."""
    model, data = robot.model, robot.new_data()
    n = robot.n
    rng = np.random.default_rng(3)
    q, dq = rng.uniform(-0.5, 0.5, n), np.zeros(n)
    q_ref = q + 0.2
    visc, coul = friction if friction is not None else (np.zeros(n), np.zeros(n))
    ov, oc = observer_friction if observer_friction is not None else (None, None)
    ob = MomentumObserver(robot, K, viscous=ov, coulomb=oc)

    def acc(q, dq, tau):
        tau_f = visc * dq + coul * np.tanh(dq / MomentumObserver.EPS)
        return pin.aba(model, data, q, dq, tau + tau_ext - tau_f)

    rs = []
    for k in range(int(round(seconds / T))):
        r = ob.residual(q, dq).copy()
        rs.append(r)
        G = pin.computeGeneralizedGravity(model, data, q)
        tau = G + 20.0 * (q_ref - q) - 5.0 * dq + 2.0 * np.sin(7.0 * k * T)  # moves the arm
        for _ in range(int(round(T / h))):
            a1 = acc(q, dq, tau)
            a2 = acc(q + h / 2 * dq, dq + h / 2 * a1, tau)
            a3 = acc(q + h / 2 * (dq + h / 2 * a1), dq + h / 2 * a2, tau)
            a4 = acc(q + h * (dq + h / 2 * a2), dq + h * a3, tau)
            q = q + h * dq + h * h / 6 * (a1 + a2 + a3)
            dq = dq + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        ob.integrate(tau, T)
    return np.array(rs)


def test_residual_is_the_first_order_response_to_a_constant_external_torque(puma):
    """ṙ = K(τ_ext − r): after k samples r = (1 − (1 − KT)^k) τ_ext up to the sampling of the
    integral; after 10 time constants r equals τ_ext to 1 % of its size."""
    tau_ext = np.array([3.0, -2.0, 1.5, 0.5, -0.3, 0.2])
    K = 100.0
    r = _free_run(puma, tau_ext, K=K, seconds=0.15)
    k = np.arange(len(r))
    ideal = (1 - (1 - K * T) ** k)[:, None] * tau_ext
    assert np.max(np.abs(r - ideal)) < 0.05 * np.max(np.abs(tau_ext))
    assert np.max(np.abs(r[-1] - tau_ext)) < 0.01 * np.max(np.abs(tau_ext))
    assert np.max(np.abs(r[0])) == 0.0  # it starts from zero, not from the torque


def test_a_known_friction_model_is_taken_out(puma):
    """With joint friction in the plant, the residual carries −τ_F; given the same friction
    model the observer returns the external torque alone."""
    tau_ext = np.array([2.0, -1.0, 1.0, 0.3, -0.2, 0.1])
    fr = (np.full(6, 0.5), np.full(6, 0.8))
    blind = _free_run(puma, tau_ext, K=200.0, seconds=0.2, friction=fr)
    known = _free_run(puma, tau_ext, K=200.0, seconds=0.2, friction=fr, observer_friction=fr)
    late = slice(100, None)
    err_blind = np.max(np.abs(blind[late] - tau_ext))
    err_known = np.max(np.abs(known[late] - tau_ext))
    assert err_blind > 0.3  # friction of 0.8 N·m is seen as external torque
    assert err_known < 0.05 * err_blind


@pytest.mark.parametrize("gain", [200.0, 500.0])
def test_contact_force_on_coforces_plant_is_the_filtered_multiplier(explicit_setup, gain):
    """On the PUMA's explicit run (coforce's rigid plant: the multiplier f is exact), the
    observer's f̂ from (q, q̇, τ) alone is f through the first-order filter of bandwidth K to
    within 0.06 N over the whole run (0.6 % of f_d; what remains: J_φ turns while the filter
    averages, and the sampling), while f itself moves by more than 1 N sample to sample."""
    from coforce.kinds.liu_arimoto.run import _simulate

    setup = explicit_setup
    res = _simulate(setup, setup.controller)
    tr = res.trajectory.truncated(1001)
    robot, data = setup.robot, setup.robot.new_data()
    ob = MomentumObserver(robot, gain)
    fh = []
    for k in range(len(tr.t)):
        q, dq, tau = tr["q"][k], tr["dq"][k], tr["tau"][k]
        r = ob.residual(q, dq)
        rt = robot.terms(data, q, dq, dynamics=False)
        st = constraint_terms(setup.surface, rt.p_WE, rt.J_v, rt.Jdot_v, dq, float(tr.t[k]))
        fh.append(constraint_force(st.J_phi, r)[0])
        ob.integrate(tau, T)
    fh, f = np.array(fh), tr["f"][:, 0]
    y = np.zeros_like(f)
    for k in range(len(f) - 1):
        y[k + 1] = y[k] + T * gain * (f[k] - y[k])
    assert np.max(np.abs(fh - y)) < 0.06
    assert np.max(np.abs(np.diff(f))) > 1.0  # the comparison is not of two constants
    late = tr.t > 10 / gain
    assert abs(np.mean(fh[late] - f[late])) < 0.05  # no bias once settled


def test_constraint_force_solves_the_normal_equations():
    rng = np.random.default_rng(0)
    J = rng.standard_normal((2, 7))
    f = np.array([3.0, -1.0])
    np.testing.assert_allclose(constraint_force(J, J.T @ f), f, atol=1e-12)
    J1 = J[:1]
    np.testing.assert_allclose(constraint_force(J1, J1.T @ f[:1]), f[:1], atol=1e-12)


def test_terms_computed_by_the_caller_give_the_same_residual(puma):
    """A plant that computes H, C and G for itself (coforce.sim.franka) passes them in: the
    residual is the one the observer computes on its own, bit for bit."""
    a, b, d = MomentumObserver(puma, 200.0), MomentumObserver(puma, 200.0), puma.new_data()
    rng = np.random.default_rng(0)
    q, dq = rng.uniform(-1, 1, puma.n), rng.standard_normal(puma.n)
    for _ in range(20):
        q, dq = q + 1e-3 * dq, dq + 1e-3 * rng.standard_normal(puma.n)
        assert np.array_equal(a.residual(q, dq), b.residual(q, dq, puma.terms(d, q, dq)))
        tau = rng.standard_normal(puma.n)
        a.integrate(tau, T)
        b.integrate(tau, T)
