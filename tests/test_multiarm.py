"""Closed-chain plant for cooperating arms (SPEC A.5, eq. A29): Jacobians and drift by finite
differences, the KKT solve against a full system, energy conservation, constraint kept."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from coforce.models.robot import Robot
from coforce.sim.multiarm import ClosedChain, Mount, MultiArmPlant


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
    bases = [pin.SE3(pin.utils.rpyToMatrix(0, 0, a), np.array([1.0 * np.cos(a + np.pi), 1.0 * np.sin(a + np.pi), 0.0]))
             for a in (0.0, 2 * np.pi / 3, -2 * np.pi / 3)]
    q = [np.array([0.1, 0.8, -2.6, 0.2, -0.6, 0.3]) + 0.05 * k for k in range(3)]
    return [Mount(arm, b) for b in bases], q, (0, 1, 2, 3, 4, 5)


@pytest.mark.parametrize("make", [_planar_pair, _puma_trio])
def test_jacobian_blocks_and_drift_by_finite_differences(make):
    mounts, q0, rows = make()
    chain = ClosedChain(mounts, q0, rows=rows)
    rng = np.random.default_rng(0)
    q = [qi + 0.05 * rng.standard_normal(qi.size) for qi in q0]  # off the reference: φ ≠ 0 is fine here
    dq = [rng.standard_normal(qi.size) for qi in q0]
    ct = chain.terms(q, dq)
    h = 1e-6
    for i in range(len(q)):  # J_φi = ∂φ/∂q_i column by column (position rows exact; log rows at φ ≈ 0)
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
    fd = (Jdq([x + h * v for x, v in zip(q, dq)]) - Jdq([x - h * v for x, v in zip(q, dq)])) / (2 * h)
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
    dq = [v[sizes[i]:sizes[i + 1]] for i in range(len(mounts))]
    tau = [rng.standard_normal(m.robot.n) for m in mounts]
    ddq, f = plant.dynamics(q0, dq, tau)
    ct = chain.terms(q0, dq)
    H = [pin.crba(m.robot.model, m.robot.new_data(), qi) for m, qi in zip(mounts, q0)]
    hvec = [pin.rnea(m.robot.model, m.robot.new_data(), qi, vi, np.zeros_like(qi)) for m, qi, vi in zip(mounts, q0, dq)]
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
            e += 0.5 * vi @ pin.crba(m.robot.model, d, qi) @ vi + pin.computePotentialEnergy(m.robot.model, d, qi)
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
    chain = ClosedChain(mounts, q0, rows=(0, 1, 2, 3, 4, 5))  # planar arms cannot satisfy z, rx, ry rows: rank-deficient
    with pytest.raises(ConstraintError, match="rank"):
        MultiArmPlant(chain).dynamics(q0, [np.zeros(3)] * 2, [np.zeros(3)] * 2)
