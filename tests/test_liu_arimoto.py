"""Liu & Arimoto controllers: identities of SPEC A.3–A.4 checked numerically."""

from __future__ import annotations

import numpy as np
import pytest

from coforce.control import (
    ExplicitForceController,
    ExplicitGains,
    ExplicitMemory,
    ImplicitForceController,
    ImplicitGains,
    projectors,
)
from coforce.control.liu_arimoto import InvalidGain
from coforce.models import TiltingPlane, constraint_terms
from coforce.signals import Measurement
from coforce.sim import ConstrainedPlant, PlantOptions
from coforce.trajectories.joint import DesiredSample
from conftest import Q_NOMINAL

KS = (50.0, 30.0, 50.0, 10.0, 10.0, 0.5)  # the paper's K_s


class AnalyticDesired:
    """A smooth desired trajectory with exact derivatives (for finite-difference checks)."""

    def __init__(self, q0):
        self.q0 = np.asarray(q0, float)
        self.A = np.array([0.02, -0.01, 0.015, 0.03, -0.02, 0.01])
        self.w = 2.0

    def at(self, t):
        s, c = np.sin(self.w * t), np.cos(self.w * t)
        return DesiredSample(
            self.q0 + self.A * s, self.A * self.w * c, -self.A * self.w**2 * s, np.array([10.0])
        )


def _controllers(puma, plane, desired):
    imp = ImplicitForceController(
        puma, plane, desired, ImplicitGains(gamma=2.0, K_s=KS), period_s=1e-3
    )
    exp = ExplicitForceController(
        puma,
        plane,
        desired,
        ExplicitGains(gamma=2.0, K_s=KS, lam=0.01, K_f=(100.0,)),
        period_s=1e-3,
    )
    return imp, exp


@pytest.fixture(scope="module")
def state(puma, plane):
    plant = ConstrainedPlant(puma, plane)
    rng = np.random.default_rng(7)
    q, dq = plant.project(
        0.3, Q_NOMINAL + 0.02 * rng.standard_normal(6), 0.4 * rng.standard_normal(6), iterations=10
    )
    return 0.3, q, dq


def _proj(puma, plane, t, q, dq):
    rt = puma.terms(puma.new_data(), q, dq)
    st = constraint_terms(plane, rt.p_WE, rt.J_v, rt.Jdot_v, dq, t)
    return rt, st, projectors(st.J_phi, st.Jdot_phi)


@pytest.mark.parametrize("kind", ["implicit", "explicit"])
def test_reference_equals_paper_form(puma, plane, state, kind):
    """The controller's compact q̇_r, q̈_r equal the paper's (A10)–(A11) / (A19)–(A20)
    written with the N×N matrices Q and Q̇."""
    t, q, dq = state
    des = AnalyticDesired(Q_NOMINAL)
    imp, exp = _controllers(puma, plane, des)
    ctl, lam = (imp, 0.0) if kind == "implicit" else (exp, 0.01)
    dF = np.array([0.0]) if kind == "implicit" else np.array([0.37])
    f_meas = np.array([8.2])
    m = None if kind == "implicit" else ExplicitMemory(dF=dF)
    ref = ctl.reference(t, Measurement(t, q, dq, f_meas), m)
    rt, st, P = _proj(puma, plane, t, q, dq)
    d = des.at(t)
    g = 2.0
    dq_r = P.Q @ (d.dq - g * (q - d.q)) + P.Jp @ (st.p + lam * dF)  # (A10)/(A19)
    ddq_r = (
        P.Q @ (d.ddq - g * (dq - d.dq))
        + P.Q_dot @ (d.dq - g * (q - d.q))
        + P.Jp_dot @ (st.p + lam * dF)
        + P.Jp @ (st.pdot + lam * (f_meas - d.f))
    )  # (A11)/(A20)
    np.testing.assert_allclose(ref.dq_r, dq_r, atol=1e-12)
    np.testing.assert_allclose(ref.ddq_r, ddq_r, atol=1e-10)
    # torque (A13)/(A22)
    f_ff = d.f if kind == "implicit" else d.f - 100.0 * dF
    tau = rt.H @ ddq_r + rt.C @ dq_r + rt.G - np.diag(KS) @ (dq - dq_r) - st.J_phi.T @ f_ff
    np.testing.assert_allclose(ref.tau, tau, atol=1e-9)


def test_sliding_variable_identities(puma, plane, state):
    """(A12) s = Q(Δq̇ + γΔq); (A21) s = Q(Δq̇ + γΔq) − λJ⁺ΔF and (A26) J_φ s = −λΔF."""
    t, q, dq = state
    des = AnalyticDesired(Q_NOMINAL)
    imp, exp = _controllers(puma, plane, des)
    _, _, P = _proj(puma, plane, t, q, dq)
    d = des.at(t)
    tangent = P.Q @ ((dq - d.dq) + 2.0 * (q - d.q))
    y = Measurement(t, q, dq, np.array([9.0]))
    np.testing.assert_allclose(imp.reference(t, y).s, tangent, atol=1e-12)  # (A12)
    dF = np.array([-0.8])
    s = exp.reference(t, y, ExplicitMemory(dF=dF)).s
    np.testing.assert_allclose(s, tangent - 0.01 * P.Jp @ dF, atol=1e-12)  # (A21)
    np.testing.assert_allclose(
        P.Jp.T @ s * 0 + (_proj(puma, plane, t, q, dq)[1].J_phi @ s), -0.01 * dF, atol=1e-12
    )  # (A26)


@pytest.mark.parametrize("kind", ["implicit", "explicit"])
def test_ddq_r_is_the_time_derivative_of_dq_r(puma, plane, state, kind):
    """q̈_r (A11/A20) must be d/dt q̇_r along the motion: central finite difference of q̇_r at
    (t ± h, q ± h q̇, ΔF ± h Δf). Catches any error in J̇_φ, ṗ, J̇⁺, Q̇ or a sign."""
    t, q, dq = state
    des = AnalyticDesired(Q_NOMINAL)
    imp, exp = _controllers(puma, plane, des)
    ctl = imp if kind == "implicit" else exp
    f_meas = np.array([11.5])
    dF = np.array([0.25])
    mem = (lambda x: None) if kind == "implicit" else (lambda x: ExplicitMemory(dF=x))
    df = f_meas - 10.0
    h = 1e-6  # central differences: truncation ~h² ≈ 1e-12, round-off ~1e-16/h ≈ 1e-10
    plus = ctl.reference(t + h, Measurement(t + h, q + h * dq, dq, f_meas), mem(dF + h * df)).dq_r
    minus = ctl.reference(t - h, Measurement(t - h, q - h * dq, dq, f_meas), mem(dF - h * df)).dq_r
    ref = ctl.reference(t, Measurement(t, q, dq, f_meas), mem(dF))
    np.testing.assert_allclose((plus - minus) / (2 * h), ref.ddq_r, rtol=1e-6, atol=1e-6)


def _consistent_force(plant, ctl, t, q, dq, mem):
    """Measured force = true force under the torque it produces (fixed point; λ is small)."""
    f = np.array([10.0])
    for _ in range(50):
        y = Measurement(t, q, dq, f)
        tau = ctl.reference(t, y, mem).tau
        f_new = plant.dynamics(t, q, dq, tau)[1]
        if abs(f_new[0] - f[0]) < 1e-13:
            break
        f = f_new
    return f, tau


@pytest.mark.parametrize("kind", ["implicit", "explicit"])
def test_lyapunov_derivative_matches_theorem(puma, plane, state, kind):
    """Continuous-time V̇ along the closed loop equals −sᵀK_s s (A16), or
    −sᵀK_s s − λΔFᵀK_fΔF (A25): finite differences of V (A15 / A24) along the plant's
    own motion under the controller's torque."""
    t, q, dq = state
    des = AnalyticDesired(Q_NOMINAL)
    imp, exp = _controllers(puma, plane, des)
    ctl = imp if kind == "implicit" else exp
    plant = ConstrainedPlant(
        puma, plane, PlantOptions(baumgarte_alpha_per_s=0.0, baumgarte_beta_per_s=0.0)
    )
    dF = np.array([0.0]) if kind == "implicit" else np.array([0.3])
    mem = (lambda x: None) if kind == "implicit" else (lambda x: ExplicitMemory(dF=x))
    f, tau = _consistent_force(plant, ctl, t, q, dq, mem(dF))
    ddq, f_true = plant.dynamics(t, q, dq, tau)
    df = f_true - 10.0

    def V(sign, h):
        tt = t + sign * h
        qq = q + sign * h * dq + 0.5 * h * h * ddq
        vv = dq + sign * h * ddq
        _, _, info = ctl.step(
            tt, Measurement(tt, qq, vv, f_true), mem(dF + sign * h * df), want_info=True
        )
        return info["V"]

    h = 1e-5
    Vdot = (V(+1, h) - V(-1, h)) / (2 * h)
    s = ctl.reference(t, Measurement(t, q, dq, f_true), mem(dF)).s
    expected = -s @ np.diag(KS) @ s - (0.0 if kind == "implicit" else 0.01 * 100.0 * float(dF @ dF))
    assert expected < 0
    assert abs(Vdot - expected) < 1e-5 * abs(expected) + 1e-9, (Vdot, expected)


@pytest.mark.parametrize("kind", ["implicit", "explicit"])
def test_closed_loop_error_dynamics(puma, plane, state, kind):
    """(A14) H ṡ + (½Ḣ + C)s − J_φᵀΔf = −K_s s  /  (A23) … = −K_s s + J_φᵀK_fΔF, with ṡ = q̈ − q̈_r
    and (q̈, f) from the plant (its own Data, its own nonLinearEffects path)."""
    t, q, dq = state
    des = AnalyticDesired(Q_NOMINAL)
    imp, exp = _controllers(puma, plane, des)
    ctl = imp if kind == "implicit" else exp
    plant = ConstrainedPlant(
        puma, plane, PlantOptions(baumgarte_alpha_per_s=0.0, baumgarte_beta_per_s=0.0)
    )
    dF = np.array([0.0]) if kind == "implicit" else np.array([-0.2])
    mem = None if kind == "implicit" else ExplicitMemory(dF=dF)
    ref = ctl.reference(t, Measurement(t, q, dq, np.array([9.0])), mem)
    ddq, f = plant.dynamics(t, q, dq, ref.tau)
    rt, st, _ = _proj(puma, plane, t, q, dq)
    lhs = rt.H @ (ddq - ref.ddq_r) + rt.C @ ref.s - st.J_phi.T @ (f - 10.0)
    rhs = -np.diag(KS) @ ref.s + (0.0 if kind == "implicit" else st.J_phi.T @ (100.0 * dF))
    np.testing.assert_allclose(lhs, rhs, atol=1e-8)


def test_controller_is_pure_given_memory(puma, plane, state):
    """No hidden state: the same (t, y, memory) gives the same command, and the controller's
    Pinocchio Data is its own."""
    t, q, dq = state
    _, exp = _controllers(puma, plane, AnalyticDesired(Q_NOMINAL))
    y = Measurement(t, q, dq, np.array([9.0]))
    m = ExplicitMemory(dF=np.array([0.1]))
    c1, m1, _ = exp.step(t, y, m)
    exp.step(
        t + 0.5, Measurement(t + 0.5, q + 0.01, dq, np.array([3.0])), m1
    )  # something else in between
    c2, m2, _ = exp.step(t, y, m)
    np.testing.assert_array_equal(c1.tau, c2.tau)
    np.testing.assert_array_equal(m1.dF, m2.dF)
    np.testing.assert_allclose(m1.dF, m.dF + 1e-3 * (9.0 - 10.0))  # ΔF(t+T) = ΔF + T·Δf
    plant = ConstrainedPlant(puma, plane)
    assert plant._data is not exp._data


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(gamma=0.0, K_s=KS), "gamma"),
        (dict(gamma=2.0, K_s=(1.0, -1.0, 1, 1, 1, 1)), "K_s"),
        (dict(gamma=2.0, K_s=KS, lam=-0.01, K_f=(100.0,)), "lam"),
        (dict(gamma=2.0, K_s=KS, lam=0.01, K_f=(0.0,)), "K_f"),
    ],
)
def test_invalid_gains_are_rejected(kwargs, match):
    cls = ExplicitGains if "lam" in kwargs else ImplicitGains
    with pytest.raises(InvalidGain, match=match):
        cls(**kwargs)


def test_wrong_gain_sizes_are_rejected(puma, plane):
    des = AnalyticDesired(Q_NOMINAL)
    with pytest.raises(InvalidGain, match="K_s needs 6"):
        ImplicitForceController(
            puma, plane, des, ImplicitGains(gamma=2.0, K_s=(1.0, 2.0)), period_s=1e-3
        )
    with pytest.raises(InvalidGain, match="ExplicitGains"):
        ExplicitForceController(puma, plane, des, ImplicitGains(gamma=2.0, K_s=KS), period_s=1e-3)


def _run(setup, period_s, duration_s):
    from coforce.kinds.liu_arimoto.build import build
    from coforce.results.metrics import compute_metrics
    from coforce.sim import simulate

    sc = setup.scenario.model_copy(
        update={
            "control": setup.scenario.control.model_copy(update={"period_s": period_s}),
            "sim": setup.scenario.sim.model_copy(update={"dt_s": period_s}),
            "scenario": setup.scenario.scenario.model_copy(update={"duration_s": duration_s}),
        }
    )
    s = build(sc)
    res = simulate(
        s.plant,
        s.controller,
        q0=s.q0,
        dq0=s.dq0,
        duration_s=duration_s,
        desired=s.desired,
        tau_init=s.tau_init,
    )
    assert res.ok
    return compute_metrics(res.trajectory, wall_time_s=res.wall_time_s), res.trajectory


@pytest.mark.parametrize("which", ["implicit_setup", "explicit_setup"])
def test_lyapunov_never_increases_in_the_short_period_limit(request, which):
    """Theorems 1–2: in continuous time V̇ ≤ 0. At 0.2 ms and at 0.5 ms, V decreases at every sample
    while V > 1e-3·V(0) (the 0.5 ms run goes below that); at 1 ms it rises at times (13 % of
    those samples): the increases are a sampling effect."""
    setup = request.getfixturevalue(which)
    fine, tr = _run(setup, 2e-4, 0.6)
    assert fine["lyapunov_increase_fraction"] == 0.0
    assert tr["V"][-1] < 0.05 * tr["V"][0]  # the window is not vacuous: V fell twenty-fold
    coarse, _ = _run(setup, 1e-3, 1.0)
    medium, trm = _run(setup, 5e-4, 1.5)
    assert coarse["lyapunov_increase_fraction"] > 0.05  # at 1 ms V rises at times above 1e-3·V(0)
    assert medium["lyapunov_increase_fraction"] == 0.0  # at 0.5 ms never, down to below 1e-3·V(0)
    assert trm["V"][-1] < 1e-3 * trm["V"][0]


# ----------------------------------------------------------------------------- M = 2
def _two_planes():
    """The paper's tilting plane and a fixed vertical plane y = 0.01: the end-effector must
    follow their (moving) intersection line. M = 2 exercises the general (matrix) path."""
    from coforce.models import StackedSurface

    return StackedSurface(
        TiltingPlane(),
        TiltingPlane(
            center=(0.55, 0.01, 0.2),
            alpha0_rad=0.0,
            amplitude_rad=0.0,
            n0=(0.0, 1.0, 0.0),
            b0=(1.0, 0.0, 0.0),
        ),
    )


def test_general_path_for_two_constraints(puma):
    surf = _two_planes()
    plant = ConstrainedPlant(puma, surf)
    rng = np.random.default_rng(11)
    t = 0.2
    q, dq = plant.project(
        t, Q_NOMINAL + 0.01 * rng.standard_normal(6), 0.3 * rng.standard_normal(6), iterations=20
    )
    phi, dphi = plant.residual(t, q, dq)
    assert np.max(np.abs(phi)) < 1e-12 and np.max(np.abs(dphi)) < 1e-12
    des = AnalyticDesired(Q_NOMINAL)

    def des_f(tt):
        d1 = des.at(tt)
        return DesiredSample(d1.q, d1.dq, d1.ddq, np.array([10.0, 3.0]))

    class Des2:
        at = staticmethod(des_f)

    exp = ExplicitForceController(
        puma,
        surf,
        Des2(),
        ExplicitGains(gamma=2.0, K_s=KS, lam=0.01, K_f=(100.0, 50.0)),
        period_s=1e-3,
    )
    dF = np.array([0.2, -0.1])
    f_meas = np.array([9.0, 2.0])
    ref = exp.reference(t, Measurement(t, q, dq, f_meas), ExplicitMemory(dF=dF))
    rt, st, P = _proj(puma, surf, t, q, dq)
    assert st.J_phi.shape == (2, 6)
    d = Des2.at(t)
    dq_r = P.Q @ (d.dq - 2.0 * (q - d.q)) + P.Jp @ (st.p + 0.01 * dF)  # (A19)
    ddq_r = (
        P.Q @ (d.ddq - 2.0 * (dq - d.dq))
        + P.Q_dot @ (d.dq - 2.0 * (q - d.q))
        + P.Jp_dot @ (st.p + 0.01 * dF)
        + P.Jp @ (st.pdot + 0.01 * (f_meas - d.f))
    )  # (A20)
    np.testing.assert_allclose(ref.dq_r, dq_r, atol=1e-12)
    np.testing.assert_allclose(ref.ddq_r, ddq_r, atol=1e-9)
    np.testing.assert_allclose(st.J_phi @ ref.s, -0.01 * dF, atol=1e-12)  # (A26) with M = 2
    # q̈_r is the derivative of q̇_r (general path)
    h = 1e-6
    df = f_meas - d.f
    plus = exp.reference(
        t + h, Measurement(t + h, q + h * dq, dq, f_meas), ExplicitMemory(dF + h * df)
    ).dq_r
    minus = exp.reference(
        t - h, Measurement(t - h, q - h * dq, dq, f_meas), ExplicitMemory(dF - h * df)
    ).dq_r
    np.testing.assert_allclose((plus - minus) / (2 * h), ref.ddq_r, rtol=1e-6, atol=1e-6)
    # the plant's two multipliers against the full KKT solve
    import pinocchio as pin

    plant0 = ConstrainedPlant(
        puma, surf, PlantOptions(baumgarte_alpha_per_s=0.0, baumgarte_beta_per_s=0.0)
    )
    ddq, f = plant0.dynamics(t, q, dq, ref.tau)
    dd = puma.new_data()
    H = pin.crba(puma.model, dd, q)
    hh = pin.rnea(puma.model, dd, q, dq, np.zeros(6))
    K = np.block([[H, -st.J_phi.T], [st.J_phi, np.zeros((2, 2))]])
    sol = np.linalg.solve(K, np.concatenate([ref.tau - hh, st.pdot - st.Jdot_phi @ dq]))
    np.testing.assert_allclose(ddq, sol[:6], atol=1e-8)
    np.testing.assert_allclose(f, sol[6:], atol=1e-8)
