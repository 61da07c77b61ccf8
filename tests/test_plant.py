"""The constrained plant against independent computations (SPEC A.1, eq. A4)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from coforce.errors import ConstraintError
from coforce.kinds.liu_arimoto.build import initial_state
from coforce.models import MovingSphere, TiltingPlane, constraint_terms
from coforce.sim import ConstrainedPlant, PlantOptions
from conftest import Q_NOMINAL


def _on_plane(puma, plane, q, t=0.0):
    """Project a configuration onto φ = 0 with a velocity satisfying J_φ q̇ = p."""
    plant = ConstrainedPlant(puma, plane)
    rng = np.random.default_rng(3)
    return plant.project(t, q, 0.3 * rng.standard_normal(puma.n), iterations=10)


def test_kkt_solve_matches_full_kkt_system(puma, plane):
    """(q̈, f) from the Schur complement equal a direct solve of the full KKT matrix built
    from crba and rnea (an independent path: no Minv, no nonLinearEffects)."""
    plant = ConstrainedPlant(
        puma, plane, PlantOptions(baumgarte_alpha_per_s=0.0, baumgarte_beta_per_s=0.0)
    )
    q, dq = _on_plane(puma, plane, Q_NOMINAL)
    tau = np.random.default_rng(0).standard_normal(puma.n) * 5
    ddq, f = plant.dynamics(0.1, q, dq, tau)
    d = puma.new_data()
    H = pin.crba(puma.model, d, q)
    h = pin.rnea(puma.model, d, q, dq, np.zeros(puma.n))
    rt = puma.terms(d, q, dq, dynamics=False)
    st = constraint_terms(plane, rt.p_WE, rt.J_v, rt.Jdot_v, dq, 0.1)
    K = np.block([[H, -st.J_phi.T], [st.J_phi, np.zeros((1, 1))]])
    rhs = np.concatenate([tau - h, st.pdot - st.Jdot_phi @ dq])
    sol = np.linalg.solve(K, rhs)
    np.testing.assert_allclose(ddq, sol[:-1], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(f, sol[-1:], rtol=1e-9, atol=1e-9)


def test_contact_force_matches_inverse_dynamics_of_simulated_motion(puma, plane):
    """Integrate the plant, then recover f from the motion alone: finite-difference q̈ of the
    simulated q̇, then J_φᵀ f = rnea(q, q̇, q̈) − τ (least squares). It must equal the plant's f."""
    plant = ConstrainedPlant(puma, plane, PlantOptions(dt_s=1e-4))
    q, dq = _on_plane(puma, plane, Q_NOMINAL)
    d = puma.new_data()
    tau = pin.computeGeneralizedGravity(puma.model, d, q) + np.array(
        [2.0, -1.0, 1.5, 0.2, -0.1, 0.05]
    )
    h, K = 1e-4, 60
    qs, dqs, fs = [q], [dq], []
    t = 0.0
    for k in range(K):
        q, dq, f0 = plant.step(t, q, dq, tau, h)
        fs.append(f0)
        t += h
        qs.append(q)
        dqs.append(dq)
    for k in (10, 30, 50):
        ddq_fd = (dqs[k + 1] - dqs[k - 1]) / (2 * h)  # O(h²) ≈ 1e-8 relative here
        resid = pin.rnea(puma.model, d, qs[k], dqs[k], ddq_fd) - tau
        rt = puma.terms(d, qs[k], dqs[k], dynamics=False)
        st = constraint_terms(plane, rt.p_WE, rt.J_v, rt.Jdot_v, dqs[k], k * h)
        f_ls = np.linalg.lstsq(st.J_phi.T, resid, rcond=None)[0]
        assert abs(f_ls[0] - fs[k][0]) < 1e-3 * max(1.0, abs(fs[k][0])), (k, f_ls, fs[k])
        # and the residual is along J_φᵀ only: no unexplained generalized force
        assert np.linalg.norm(resid - st.J_phi.T @ f_ls) < 1e-3 * np.linalg.norm(resid)


def _energy(puma, d, q, dq):
    H = pin.crba(puma.model, d, q)  # armature included: its kinetic energy is ½ J_m G² q̇²
    return 0.5 * dq @ H @ dq + pin.computePotentialEnergy(puma.model, d, q)


def test_energy_conserved_on_a_fixed_surface(puma):
    """τ = 0 on a frictionless surface at rest: the constraint force does no work, so the
    total energy is conserved (up to the integrator; RK4 at 0.2 ms gives < 1e-7 relative)."""
    still = TiltingPlane(amplitude_rad=0.0)
    plant = ConstrainedPlant(puma, still, PlantOptions(dt_s=2e-4))
    q, dq = _on_plane(puma, still, Q_NOMINAL)
    d = puma.new_data()
    E0 = _energy(puma, d, q, dq)
    tau = np.zeros(puma.n)
    t = 0.0
    for _ in range(1500):  # 0.3 s of free motion under gravity, on the plane
        q, dq, _ = plant.step(t, q, dq, tau, 2e-4)
        t += 2e-4
    assert np.max(np.abs(still.phi(puma.ee_position(d, q), t))) < 1e-9
    assert abs(_energy(puma, d, q, dq) - E0) < 1e-7 * max(1.0, abs(E0))


def test_power_balance_on_a_moving_surface(puma, plane):
    """On a moving surface the constraint does work: dE/dt = τᵀq̇ + fᵀ J_φ q̇ = τᵀq̇ + fᵀp
    (A4 with J_φ q̇ = p). The integrated power must match the energy change."""
    plant = ConstrainedPlant(puma, plane, PlantOptions(dt_s=2e-4))
    q, dq = _on_plane(puma, plane, Q_NOMINAL)
    d = puma.new_data()
    E0 = _energy(puma, d, q, dq)
    tau = np.array([1.0, -2.0, 0.5, 0.1, 0.0, -0.05])
    h, t, work = 2e-4, 0.0, 0.0

    def power(t, q, dq):
        _, f = plant.dynamics(t, q, dq, tau)
        _, p_minus = plant.residual(t, q, dq)  # J_φ q̇ − p ≈ 0
        rt = puma.terms(d, q, dq, dynamics=False)
        st = constraint_terms(plane, rt.p_WE, rt.J_v, rt.Jdot_v, dq, t)
        return tau @ dq + f @ (st.J_phi @ dq)

    P_prev = power(t, q, dq)
    for _ in range(1000):
        q, dq, _ = plant.step(t, q, dq, tau, h)
        t += h
        P = power(t, q, dq)
        work += 0.5 * h * (P_prev + P)  # trapezoid, O(h²)
        P_prev = P
    dE = _energy(puma, d, q, dq) - E0
    assert abs(dE) > 1e-2  # the test is not vacuous: energy does change
    assert abs(dE - work) < 1e-4 * max(1.0, abs(dE)), (dE, work)


@pytest.mark.parametrize("integrator,order", [("rk4", 4), ("rk2", 2)])
def test_integrator_convergence_order(puma, plane, integrator, order):
    """Halving the step divides the error by ≈ 2^order (measured against h/16)."""

    def run(h, T=0.04):
        plant = ConstrainedPlant(
            puma,
            plane,
            PlantOptions(
                dt_s=h, integrator=integrator, baumgarte_alpha_per_s=0, baumgarte_beta_per_s=0
            ),
        )
        q, dq = _on_plane(puma, plane, Q_NOMINAL)
        tau = np.array([30.0, -40.0, 10.0, 1.0, 0.5, 0.1])
        t = 0.0
        for _ in range(int(round(T / h))):
            q, dq, _ = plant.step(t, q, dq, tau, h)
            t += h
        return q

    ref = run(2.5e-4 / 16)
    e1 = np.linalg.norm(run(2e-3) - ref)
    e2 = np.linalg.norm(run(1e-3) - ref)
    ratio = e1 / e2
    assert 2**order * 0.6 < ratio < 2**order * 1.6, ratio


def test_baumgarte_pulls_drift_back(puma, plane):
    """Start off the surface by 1e-4 m: the stabilised constraint φ̈ + 2αφ̇ + β²φ = 0 brings
    |φ| down (critically damped, α = β = 20/s: ~e^{-20 t})."""
    plant = ConstrainedPlant(puma, plane, PlantOptions(dt_s=1e-3))
    q, dq = _on_plane(puma, plane, Q_NOMINAL)
    d = puma.new_data()
    rt = puma.terms(d, q, dq, dynamics=False)
    n = plane.grad_x(rt.p_WE, 0.0)[0]
    q_off = q + np.linalg.lstsq(rt.J_v, 1e-4 * n, rcond=None)[0]
    phi0 = abs(plant.residual(0.0, q_off)[0][0])
    assert phi0 > 5e-5
    tau = pin.computeGeneralizedGravity(puma.model, d, q)
    t, qq, vv = 0.0, q_off, dq
    for _ in range(500):
        qq, vv, _ = plant.step(t, qq, vv, tau, 1e-3)
        t += 1e-3
    assert abs(plant.residual(t, qq)[0][0]) < 1e-3 * phi0


def test_projection_restores_constraint(puma, plane):
    plant = ConstrainedPlant(puma, plane)
    q = Q_NOMINAL + 0.01
    qp, dqp = plant.project(0.2, q, np.ones(puma.n), iterations=10)
    phi, dphi = plant.residual(0.2, qp, dqp)
    assert abs(phi[0]) < 1e-12 and abs(dphi[0]) < 1e-12


def test_singular_constraint_jacobian_raises():
    """A surface whose normal the arm cannot move along gives J_φ = 0: a ConstraintError,
    not a silent NaN. Pose: the wrist centre (no tool) with the elbow stretched, where J_v
    loses rank; the normal is J_v's left null vector."""
    from scipy.optimize import minimize_scalar

    from coforce.models import Robot

    arm = Robot.from_builtin("puma560")  # end-effector = wrist centre: the wrist cannot move it
    d = arm.new_data()

    def sigma_min(q3):
        q = np.array([0.0, 0.3, q3, 0.0, 0.0, 0.0])
        return np.linalg.svd(arm.terms(d, q, np.zeros(6), dynamics=False).J_v, compute_uv=False)[-1]

    q3 = minimize_scalar(
        sigma_min, bounds=(-2.5, -0.5), method="bounded", options={"xatol": 1e-12}
    ).x
    q = np.array([0.0, 0.3, q3, 0.0, 0.0, 0.0])
    rt = arm.terms(d, q, np.zeros(6), dynamics=False)
    U, S, _ = np.linalg.svd(rt.J_v)
    assert S[-1] < 1e-6 * S[0]  # the pose is singular
    n = U[:, -1]
    b = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
    b /= np.linalg.norm(b)
    surf = TiltingPlane(
        center=tuple(rt.p_WE), amplitude_rad=0.0, alpha0_rad=0.0, n0=tuple(n), b0=tuple(b)
    )
    with pytest.raises(ConstraintError, match="rank-deficient") as err:
        ConstrainedPlant(arm, surf).prepare(0.25, q, np.zeros(6))
    msg = str(err.value)  # the diagnosis: when, how singular, why, and the state
    assert msg.startswith("t = 0.25 s:") and "cond(J_v)" in msg and "kinematic singularity" in msg
    assert f"{q[2]:.4f}"[:6] in msg.split("q = ")[1]


def test_initial_state_consistent_for_sphere(puma):
    """initial_state() works for any surface: φ = 0 and J_φ q̇ = p at t = 0."""
    from coforce.trajectories.joint import DesiredTrajectory

    d = puma.new_data()
    p = puma.ee_position(d, Q_NOMINAL)
    sphere = MovingSphere(
        center=tuple(p - np.array([0.0, 0.0, 0.15])),
        radius_m=0.15,
        amplitude_m=(0.0, 0.02, 0.0),
        omega_rad_s=3.0,
    )
    plant = ConstrainedPlant(puma, sphere)
    des = DesiredTrajectory(
        dt_s=1e-3,
        q=np.tile(Q_NOMINAL, (3, 1)),
        dq=np.zeros((3, 6)),
        ddq=np.zeros((3, 6)),
        f=np.ones((3, 1)),
    )
    q0, dq0 = initial_state(puma, plant, des, np.full(6, 0.01))
    phi, dphi = plant.residual(0.0, q0, dq0)
    assert abs(phi[0]) < 1e-10 and abs(dphi[0]) < 1e-10
