"""Closed-chain plant for cooperating arms (SPEC A.5, eq. A29): Jacobians and drift by finite
differences, the KKT solve against a full system, energy conservation, constraint kept."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from coforce.models.robot import Robot
from coforce.sim.multiarm import ClosedChain, Mount, MultiArmPlant
from conftest import edited_scenario


def _planar_pair():
    arm = Robot.from_builtin("planar3r")
    # two planar arms facing each other, bases 1.2 m apart; they hold a rod between their tips
    left = Mount(arm, pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.0])))
    right = Mount(arm, pin.SE3(pin.utils.rpyToMatrix(0, 0, np.pi), np.array([1.2, 0.0, 0.0])))
    qL = np.array([0.6, -0.9, -0.5])
    qR = np.array([-0.6, 0.9, 0.5])
    return [left, right], [qL, qR], (0, 1, 5)


def _puma_trio():
    arm = Robot.from_builtin("puma560", tool_offset_m=(0.0, 0.0, 0.1))
    bases = [
        pin.SE3(
            pin.utils.rpyToMatrix(0, 0, a),
            np.array([1.0 * np.cos(a + np.pi), 1.0 * np.sin(a + np.pi), 0.0]),
        )
        for a in (0.0, 2 * np.pi / 3, -2 * np.pi / 3)
    ]
    q = [np.array([0.1, 0.8, -2.6, 0.2, -0.6, 0.3]) + 0.05 * k for k in range(3)]
    return [Mount(arm, b) for b in bases], q, (0, 1, 2, 3, 4, 5)


@pytest.mark.parametrize("make", [_planar_pair, _puma_trio])
def test_jacobian_blocks_and_drift_by_finite_differences(make):
    mounts, q0, rows = make()
    chain = ClosedChain(mounts, q0, rows=rows)
    rng = np.random.default_rng(0)
    q = [
        qi + 0.05 * rng.standard_normal(qi.size) for qi in q0
    ]  # off the reference: φ ≠ 0 is fine here
    dq = [rng.standard_normal(qi.size) for qi in q0]
    ct = chain.terms(q, dq)
    h = 1e-6
    for i in range(
        len(q)
    ):  # J_φi = ∂φ/∂q_i column by column (position rows exact; log rows at φ ≈ 0)
        for c in range(q[i].size):
            qp = [x.copy() for x in q]
            qm = [x.copy() for x in q]
            qp[i][c] += h
            qm[i][c] -= h
            col = (chain.terms(qp, dq).phi - chain.terms(qm, dq).phi) / (2 * h)
            pos = np.array([r < 3 for r in rows] * (len(q) - 1))
            np.testing.assert_allclose(col[pos], ct.blocks[i][pos, c], atol=1e-7)
    # drift = d/dt (Σ J_φi q̇_i) at fixed q̇ along q(t) = q + t q̇ (the q̈-free part of φ̈)
    Jdq = lambda qq: sum(b @ v for b, v in zip(chain.terms(qq, dq).blocks, dq))  # noqa: E731
    fd = (Jdq([x + h * v for x, v in zip(q, dq)]) - Jdq([x - h * v for x, v in zip(q, dq)])) / (
        2 * h
    )
    np.testing.assert_allclose(fd, ct.drift, atol=1e-6)


@pytest.mark.parametrize("make", [_planar_pair, _puma_trio])
def test_kkt_against_full_system_and_constraint_kept(make):
    mounts, q0, rows = make()
    chain = ClosedChain(mounts, q0, rows=rows)
    plant = MultiArmPlant(chain, baumgarte_alpha_per_s=0.0, baumgarte_beta_per_s=0.0)
    rng = np.random.default_rng(1)
    # a consistent velocity: project a random one onto Σ J_φi q̇_i = 0
    J = np.hstack(chain.terms(q0, [np.zeros_like(x) for x in q0]).blocks)
    v = rng.standard_normal(J.shape[1])
    v -= J.T @ np.linalg.solve(J @ J.T, J @ v)
    sizes = np.cumsum([0] + [m.robot.n for m in mounts])
    dq = [v[sizes[i] : sizes[i + 1]] for i in range(len(mounts))]
    tau = [rng.standard_normal(m.robot.n) for m in mounts]
    ddq, f = plant.dynamics(q0, dq, tau)
    ct = chain.terms(q0, dq)
    H = [pin.crba(m.robot.model, m.robot.new_data(), qi) for m, qi in zip(mounts, q0)]
    hvec = [
        pin.rnea(m.robot.model, m.robot.new_data(), qi, vi, np.zeros_like(qi))
        for m, qi, vi in zip(mounts, q0, dq)
    ]
    n = sizes[-1]
    K = np.zeros((n + chain.m, n + chain.m))
    for i in range(len(mounts)):
        s = slice(sizes[i], sizes[i + 1])
        K[s, s] = H[i]
        K[s, n:] = -ct.blocks[i].T
        K[n:, s] = ct.blocks[i]
    sol = np.linalg.solve(K, np.concatenate([*(t - hh for t, hh in zip(tau, hvec)), -ct.drift]))
    np.testing.assert_allclose(np.concatenate(ddq), sol[:n], atol=1e-8)
    np.testing.assert_allclose(f, sol[n:], atol=1e-8)


def test_energy_conserved_and_chain_closed_in_free_motion():
    """τ = 0 under gravity: the massless rigid object does no work, so the arms' total energy is
    conserved, and the chain stays closed (Baumgarte + RK4 at 1 ms)."""
    mounts, q0, rows = _planar_pair()
    arm = Robot.from_builtin("planar3r", gravity=(0.0, -9.81, 0.0))  # gravity in the arms' plane
    mounts = [Mount(arm, m.base) for m in mounts]
    chain = ClosedChain(mounts, q0, rows=rows)
    plant = MultiArmPlant(chain)
    q, dq = [x.copy() for x in q0], [np.zeros(3), np.zeros(3)]

    def energy(q, dq):
        e = 0.0
        for m, qi, vi in zip(mounts, q, dq):
            d = m.robot.new_data()
            e += 0.5 * vi @ pin.crba(m.robot.model, d, qi) @ vi + pin.computePotentialEnergy(
                m.robot.model, d, qi
            )
        return e

    E0 = energy(q, dq)
    tau = [np.zeros(3), np.zeros(3)]
    for _ in range(1000):
        q, dq, _ = plant.step(q, dq, tau, 1e-3)
    assert max(abs(x) for x in chain.terms(q, dq).phi) < 1e-8
    assert max(np.max(np.abs(v)) for v in dq) > 0.1  # it did move
    assert abs(energy(q, dq) - E0) < 1e-5 * max(1.0, abs(E0))


def test_degenerate_chain_is_rejected():
    from coforce.errors import ConstraintError

    mounts, q0, _ = _planar_pair()
    with pytest.raises(ConstraintError):
        ClosedChain(mounts[:1], q0[:1])
    chain = ClosedChain(
        mounts, q0, rows=(0, 1, 2, 3, 4, 5)
    )  # planar arms cannot satisfy z, rx, ry rows: rank-deficient
    with pytest.raises(ConstraintError, match="rank"):
        MultiArmPlant(chain).dynamics(q0, [np.zeros(3)] * 2, [np.zeros(3)] * 2)


@pytest.mark.parametrize("make", [_planar_pair, _puma_trio])
def test_own_block_matches_the_chain_and_its_rate(make):
    """Each arm's own (J_φi, J̇_φi) equals the chain's block, and J̇_φi is its time derivative
    (finite differences along q_i + t q̇_i): the decentralized controllers need nothing else."""
    mounts, q0, rows = make()
    chain = ClosedChain(mounts, q0, rows=rows)
    rng = np.random.default_rng(4)
    dq = [rng.standard_normal(x.size) for x in q0]
    ct = chain.terms(q0, dq)
    h = 1e-6
    for i in range(len(q0)):
        B, Bd = chain.own_block(i, q0[i], dq[i])
        np.testing.assert_allclose(B, ct.blocks[i], atol=1e-12)
        Bp, _ = chain.own_block(i, q0[i] + h * dq[i], dq[i])
        Bm, _ = chain.own_block(i, q0[i] - h * dq[i], dq[i])
        np.testing.assert_allclose((Bp - Bm) / (2 * h), Bd, atol=1e-6)


# ----------------------------------------------------------------------------- cooperation laws
def _coop_setup(explicit: bool, *, beta=(5.0, 5.0)):
    from coforce.control.cooperation import (
        CooperationGains,
        CooperativeArmController,
        check_equal_gains,
    )
    from coforce.kinds.cooperation.plans import cooperative_plans

    mounts, q0, rows = _planar_pair()
    chain = ClosedChain(mounts, q0, rows=rows)
    w = np.pi

    def path(t):  # the rod's centre on a 5 cm circle, no rotation (chosen)
        return (
            0.05 * np.array([np.sin(w * t), 1 - np.cos(w * t), 0.0]),
            0.05 * w * np.array([np.cos(w * t), np.sin(w * t), 0.0]),
            0.05 * w * w * np.array([-np.sin(w * t), np.cos(w * t), 0.0]),
        )

    T = 1e-3
    f_d = np.array([-5.0, 0.0, 0.0])  # 5 N of squeeze along the rod (internal force)
    plans = cooperative_plans(chain, q0, path, duration_s=2.0, dt_s=T, f_d=f_d)
    gains = [
        CooperationGains(
            gamma=2.0,
            K_s=(20.0, 10.0, 5.0),
            beta=b,
            lam=0.01 if explicit else None,
            K_f=(50.0,) * 3 if explicit else None,
        )
        for b in beta
    ]
    check_equal_gains(gains)
    ctls = [CooperativeArmController(i, chain, plans[i], gains[i], period_s=T) for i in range(2)]
    return mounts, q0, rows, chain, ctls, plans


@pytest.mark.parametrize("explicit", [False, True])
def test_theorem4_two_planar_arms(explicit):
    """Theorem 4 in simulation (arms started on the desired trajectory with a velocity error): s_i
    and Δf converge exponentially, Σ ΔP_i stays at numerical zero (A35), V (A36) never increases
    above its floor, the chain stays closed."""
    from coforce.sim.cooperation_simulate import simulate_cooperation

    mounts, q0, rows, chain, ctls, plans = _coop_setup(explicit)
    plant = MultiArmPlant(ClosedChain(mounts, q0, rows=rows))
    # initial velocity error along the chain's tangent space (consistent: Σ J_φi q̇_i = 0)
    J = np.hstack(chain.terms([p.q[0] for p in plans], [np.zeros(3)] * 2).blocks)
    v = np.concatenate([p.dq[0] for p in plans]) + 0.3 * np.array([1.0, -0.5, 0.2, 0.4, -0.3, 0.1])
    v -= J.T @ np.linalg.solve(J @ J.T, J @ v)
    res = simulate_cooperation(
        plant, ctls, q0=[p.q[0] for p in plans], dq0=[v[:3], v[3:]], duration_s=1.5
    )
    tr = res.trajectory
    assert res.status == "complete", res.diagnosis
    s, df = tr["s_norm"], np.max(np.abs(tr["f"] - tr["f_d"]), axis=1)
    assert s[0] > 0.1 and s[-1] < 1e-3 * s[0]
    assert df[0] > 1.0 and df[-1] < 0.05
    assert np.max(np.abs(tr["sum_dP"])) < 1e-9  # (A35)
    V = tr["V"]
    live = V[:-1] > 1e-4 * V[0]
    assert (
        np.mean(np.diff(V)[live] > 0) == 0.0
    )  # (A36)–(A37): V decreases while above the sampling floor
    assert np.max(np.abs(tr["phi"])) < 1e-8
    assert np.max(np.abs(tr["q"] - tr["q_d"])) < 0.05
    # Σ_i J_φi q̇_i = 0 along the run (A30), from the logged states and each arm's own block
    for k in range(0, len(tr), 150):
        total = sum(
            chain.own_block(i, tr["q"][k, 3 * i : 3 * i + 3], tr["dq"][k, 3 * i : 3 * i + 3])[0]
            @ tr["dq"][k, 3 * i : 3 * i + 3]
            for i in range(2)
        )
        assert np.max(np.abs(total)) < 1e-8


def test_unequal_beta_is_rejected():
    from coforce.control.cooperation import InvalidGain

    with pytest.raises(InvalidGain, match="beta must be equal"):
        _coop_setup(False, beta=(5.0, 4.0))


def test_initial_position_error_is_not_corrected_with_q_equal_zero():
    """Non-redundant arms in a rigid grasp have Q_i = 0 (J_φi square): the law's only position
    feedback is ΔP_i = ∫(J_φi q̇_i − p_di), which starts at 0, so an initial *position* offset of
    the chain is kept (s and Δf still converge, as Theorem 4 says). A documented limitation."""
    from coforce.kinds.cooperation.plans import ik_arm
    from coforce.sim.cooperation_simulate import simulate_cooperation

    mounts, q0, rows, chain, ctls, plans = _coop_setup(False)
    plant = MultiArmPlant(ClosedChain(mounts, q0, rows=rows))
    ref = [chain.ee(i, p.q[0], np.zeros(3)) for i, p in enumerate(plans)]
    shift = np.array([0.01, -0.01, 0.0])  # move the rod 1.4 cm: a consistent but wrong start
    qs = [ik_arm(chain, i, plans[i].q[0], ref[i].p + shift, ref[i].R) for i in range(2)]
    res = simulate_cooperation(plant, ctls, q0=qs, dq0=[np.zeros(3)] * 2, duration_s=1.5)
    tr = res.trajectory
    e0 = np.max(np.abs(tr["q"][0] - tr["q_d"][0]))
    assert e0 > 0.02
    assert np.max(np.abs(tr["q"][-1] - tr["q_d"][-1])) > 0.5 * e0  # not corrected
    assert tr["s_norm"][-1] < 1e-3 * tr["s_norm"][0]  # while s converges


def test_each_controller_sees_only_its_own_arm():
    """A controller's command depends only on its own Measurement: replacing the other arm's
    signals by anything leaves it unchanged (it never receives them)."""
    from coforce.signals import Measurement

    *_, ctls, plans = _coop_setup(True)
    m = [c.initial_memory() for c in ctls]
    y0 = Measurement(
        0.3, plans[0].q[300] + 0.01, plans[0].dq[300], np.array([-4.0, 0.5, 0.1]), robot=0
    )
    c1, _, _ = ctls[0].step(0.3, y0, m[0])
    ctls[1].step(
        0.3, Measurement(0.3, np.full(3, 9.0), np.full(3, -9.0), np.full(3, 1e3), robot=1), m[1]
    )  # garbage for the other
    c2, _, _ = ctls[0].step(0.3, y0, m[0])
    np.testing.assert_array_equal(c1.tau, c2.tau)


# ----------------------------------------------------------------------------- scenario input
def _coop_toml(tmp_path, name, edit):
    return edited_scenario(tmp_path, name, edit, "c.toml")


@pytest.mark.parametrize(
    "name,edit,field,words",
    [
        (
            "cooperation-planar-implicit",
            lambda d: d["gains"].update(beta=[5.0, 4.0]),
            "gains.beta",
            "equal on every arm",
        ),
        (
            "cooperation-planar-explicit",
            lambda d: d["gains"].update(K_f=[[50.0, 50.0, 50.0], [50.0, 40.0, 50.0]]),
            "gains.K_f",
            "equal on every arm",
        ),
        (
            "cooperation-planar-implicit",
            lambda d: d["force"].update(f_d=[1.0, 2.0]),
            "force.f_d",
            "needs 3",
        ),
        (
            "cooperation-three-arms",
            lambda d: [
                d["scenario"].update(controller="explicit"),
                d["gains"].update(lam=0.01, K_f=[50.0] * 12),
            ],
            "scenario.controller",
            "two arms",
        ),
        (
            "cooperation-planar-implicit",
            lambda d: d["arms"].update(q_ref_rad=[[0.6, -0.9, -0.5]]),
            "arms.q_ref_rad",
            "one configuration per arm",
        ),
        (
            "cooperation-planar-implicit",
            lambda d: d["path"].update(radius_m=2.0),
            "path",
            "cannot be followed",
        ),
        (
            "cooperation-planar-implicit",
            lambda d: d["gains"].update(lam=0.01),
            "gains.lam",
            "belong to the explicit law",
        ),  # it would be ignored
    ],
)
def test_cooperation_bad_input(tmp_path, capsys, name, edit, field, words):
    from coforce.cli import main

    p = _coop_toml(tmp_path, name, edit)
    rc = main(["run", str(p), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert field in err and words in err, err


def test_unequal_beta_allowed_only_behind_the_experimental_flag(tmp_path):
    from coforce.kinds.pipeline import run_scenario

    p = _coop_toml(
        tmp_path,
        "cooperation-planar-implicit",
        lambda d: [
            d["gains"].update(beta=[5.0, 4.0], experimental_unequal_gains=True),
            d["scenario"].update(duration_s=0.3),
        ],
    )
    r = run_scenario(str(p), out_dir=tmp_path / "out", figures=False)
    assert r.status == "complete"
    assert r.metrics["sum_dP_max"] < 1e-9  # ΣΔP_i = 0 still holds (A35 does not use β) …
    # … but the cancellation in (A37) needs β equal: the run is allowed, the proof is not claimed


def test_massive_object_energy_and_closure_and_wrenches():
    """An object with mass, held by two PUMAs with zero torque, falls with them: total energy
    (arms + object) is conserved, every weld stays closed, and the arms' wrist wrenches λ_i
    balance the object's weight and inertia (Newton–Euler of the object, computed independently)."""
    from coforce.sim.multiarm import MassiveObjectPlant, ObjectParams

    mounts, q0, rows = _puma_trio()
    mounts, q0 = mounts[:2], q0[:2]
    obj = ObjectParams(mass_kg=2.0, inertia_kgm2=(0.02, 0.03, 0.04))
    plant = MassiveObjectPlant(mounts, q0, obj, rows=rows)
    q, dq = [x.copy() for x in q0], [np.zeros(6), np.zeros(6)]
    E0 = plant.energy(q, dq)
    tau = [np.zeros(6), np.zeros(6)]
    h = 5e-4
    for _ in range(400):
        q, dq, _ = plant.step(q, dq, tau, h)
    assert np.linalg.norm(plant.v) > 0.05  # it fell
    assert abs(plant.energy(q, dq) - E0) < 1e-4 * max(1.0, abs(E0))
    for i in range(2):
        ee = plant.chain.ee(i, q[i], dq[i])
        assert np.linalg.norm(ee.p - plant.p - plant.R @ plant.c[i]) < 1e-8
    # Newton–Euler of the object: m a = m g − Σ F_i ; I ω̇ + ω×Iω = −Σ (N_i + r_i × F_i)
    ddq, lam = plant.dynamics(q, dq, tau)
    _, nu_dot, _ = plant._solve(q, dq, tau, plant.p, plant.R, plant.v, plant.w)
    W = plant.wrist_wrenches(lam)
    F = sum(w[:3] for w in W)
    np.testing.assert_allclose(
        obj.mass_kg * nu_dot[:3], obj.mass_kg * np.array(obj.gravity) - F, atol=1e-8
    )
    I_w = plant.R @ np.diag(obj.inertia_kgm2) @ plant.R.T
    Nt = sum(w[3:] + np.cross(plant.R @ plant.c[i], w[:3]) for i, w in enumerate(W))
    np.testing.assert_allclose(I_w @ nu_dot[3:] + np.cross(plant.w, I_w @ plant.w), -Nt, atol=1e-8)


def test_object_mass_option_is_continuous_at_zero_mass(tmp_path):
    """The scenario option `[object] mass_kg`: a very light object behaves like the paper's
    massless one (the laws converge alike); the wrist readings then agree with the multiplier."""
    from coforce.kinds.pipeline import run_scenario

    light = run_scenario(
        "cooperation-planar-explicit",
        out_dir=tmp_path / "a",
        duration_s=1.0,
        figures=False,
        overrides=["object.mass_kg=1e-4", "object.inertia_kgm2=[1e-6, 1e-6, 1e-6]"],
    )
    none = run_scenario(
        "cooperation-planar-explicit", out_dir=tmp_path / "b", duration_s=1.0, figures=False
    )
    assert light.status == none.status == "complete"
    assert (
        light.metrics["final_force_error_N"] < 0.05
        and light.metrics["final_joint_error_rad"]
        < 5 * none.metrics["final_joint_error_rad"] + 1e-3
    )
    assert light.metrics["max_constraint_residual"] < 1e-5
