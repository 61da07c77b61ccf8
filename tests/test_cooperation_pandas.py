"""Two Franka Pandas holding one object (the cooperation-two-pandas scenario; Liu & Arimoto
1996, Sec. 6, Theorem 4, on redundant arms).

What the mathematics guarantees, checked on the shipped file at a short duration:
  - the plan of a 7-joint arm in a 6-row grasp is one trajectory: q̇_d is the derivative of q_d
    and q̈_d that of q̇_d (central differences, error O(h²): it shrinks 4-fold as h halves); the
    sample-wise min-norm acceleration J⁺(A − J̇q̇) is not (the d/dt J⁺ part it drops is shown);
  - the planned arms close the chain, φ(q_d) = 0 (A29), and their p_di sum to zero (A34);
  - a short run converges (Theorem 4): s, the joint error and the force error fall, Σ ΔP_i = 0
    (A35), V (A36) does not increase.
Skipped when example-robot-data (the ``[robots]`` extra) is not installed; the schema's choice
between ``builtin`` and ``model`` is tested without it.
"""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from pydantic import ValidationError

from coforce.kinds.cooperation.schema import CoopScenario
from coforce.reproduce import extra_installed
from coforce.scenarios.library import library_path

NAME = "cooperation-two-pandas"
DURATION_S = 0.6  # chosen: the force error settles in ~0.2 s, s in ~0.1 s


needs_data = pytest.mark.skipif(
    not extra_installed("robots"),
    reason="example-robot-data is not installed (pip install '.[robots]')",
)
# the module fixtures below build and run the scenario once: keep their tests in one worker
pytestmark = pytest.mark.xdist_group("cooperation_pandas")


@pytest.fixture(scope="module")
def setup():
    from coforce.kinds.pipeline import load_and_build

    built, _ = load_and_build(str(library_path(NAME)), [f"scenario.duration_s={DURATION_S}"])
    return built


@pytest.fixture(scope="module")
def run(setup):
    from coforce.sim.cooperation_simulate import simulate_cooperation

    return simulate_cooperation(
        setup.plant, setup.controllers, q0=setup.q0, dq0=setup.dq0, duration_s=DURATION_S
    )


def _raw() -> dict:
    return tomllib.loads(library_path(NAME).read_text())


# ----------------------------------------------------------------------------- the schema
def test_arms_take_exactly_one_of_builtin_and_model():
    d = _raw()
    CoopScenario.model_validate(d)  # the shipped file: model = "panda"
    d["arms"]["builtin"] = "puma560"
    with pytest.raises(ValidationError, match="exactly one of builtin"):
        CoopScenario.model_validate(d)
    del d["arms"]["builtin"], d["arms"]["model"]
    with pytest.raises(ValidationError, match="exactly one of builtin"):
        CoopScenario.model_validate(d)
    d["arms"]["model"] = "pand"
    with pytest.raises(ValidationError, match="panda"):
        CoopScenario.model_validate(d)


# ----------------------------------------------------------------------------- the plan
@needs_data
def test_the_pandas_are_redundant_in_the_grasp(setup):
    chain = setup.plant.chain
    assert [m.robot.n for m in chain.mounts] == [7, 7] and chain.m == 6
    for i, ctl in enumerate(setup.controllers):
        J, _ = chain.own_block(i, ctl.plan.q[0], ctl.plan.dq[0])
        assert np.linalg.matrix_rank(J) == 6  # full row rank: J_φi J_φi⁺ = I (Theorem 4)


@needs_data
def test_redundant_plan_is_consistent(setup):
    """q̇_d = d/dt q_d and q̈_d = d/dt q̇_d along the plan (RK4 of the acceleration-level
    resolution): the central differences' error is their O(h²) truncation (~3e-7 at 1 ms, 4×
    that at 2 ms), while the min-norm acceleration of the old per-sample solve misses ~3e-2."""
    chain = setup.plant.chain
    for i, ctl in enumerate(setup.controllers):
        p = ctl.plan
        h = p.dt_s

        def fd_err(x, dx, step):
            return np.max(
                np.abs((x[2 * step :] - x[: -2 * step]) / (2 * step * h) - dx[step:-step])
            )

        e_v, e_a = fd_err(p.q, p.dq, 1), fd_err(p.dq, p.ddq, 1)
        assert e_v < 1e-6 and e_a < 2e-6, (e_v, e_a)
        # the error is truncation: it scales as h² (ratio 4 at twice the step)
        assert 3.5 < fd_err(p.q, p.dq, 2) / e_v < 4.5
        assert 3.5 < fd_err(p.dq, p.ddq, 2) / e_a < 4.5
        # p_di = J_φi q̇_di and ṗ_di = d/dt p_di, P_di = ∫ p_di (A33)
        assert fd_err(p.p, p.pdot, 1) < 1e-6
        assert fd_err(p.P, p.p, 1) < 1e-6
        # the sample-wise min-norm solve q̈ = J⁺(A − J̇q̇), A the end-effector's planned
        # acceleration, leaves out (d/dt J⁺)V's null-space part: not the derivative of q̇_d
        miss = 0.0
        for k in range(1, len(p.q) - 1, 25):
            ee = chain.ee(i, p.q[k], p.dq[k])
            A = ee.J @ p.ddq[k] + ee.Jdot_dq
            ddq_min_norm = np.linalg.pinv(ee.J) @ (A - ee.Jdot_dq)
            miss = max(miss, np.max(np.abs(ddq_min_norm - (p.dq[k + 1] - p.dq[k - 1]) / (2 * h))))
        assert miss > 1e3 * e_a


@needs_data
def test_plan_closes_the_chain_and_balances(setup):
    """φ(q_d1, q_d2) = 0 along the plan (A29) to 1e-8, and Σ p_di = 0 (A34), Σ P_di = 0."""
    chain = setup.plant.chain
    plans = [c.plan for c in setup.controllers]
    K = len(plans[0].q)
    phi = max(
        np.max(np.abs(chain.terms([p.q[k] for p in plans], [p.dq[k] for p in plans]).phi))
        for k in range(K)
    )
    assert phi < 1e-8
    scale = max(np.max(np.abs(p.p)) for p in plans)
    assert scale > 1e-2  # the object moves
    assert np.max(np.abs(sum(p.p for p in plans))) < 1e-8 * scale  # (A34)
    assert np.max(np.abs(sum(p.P for p in plans))) < 1e-8 * scale


@needs_data
def test_grasp_is_the_one_the_file_describes(setup):
    """The hands 0.2 m apart at 0.7 m height, tool axes pointing at each other (the file's
    comment on q_ref_rad)."""
    chain = setup.plant.chain
    ee = [chain.ee(i, q, np.zeros(7)) for i, q in enumerate(setup.q0)]
    np.testing.assert_allclose(ee[0].p, [0.0, -0.1, 0.7], atol=1e-8)
    np.testing.assert_allclose(ee[1].p, [0.0, 0.1, 0.7], atol=1e-8)
    np.testing.assert_allclose(ee[0].R[:, 2], [0.0, 1.0, 0.0], atol=1e-8)
    np.testing.assert_allclose(ee[1].R[:, 2], [0.0, -1.0, 0.0], atol=1e-8)


# ----------------------------------------------------------------------------- a short run
@needs_data
def test_short_run_converges(run):
    """Theorem 4 on the Pandas over 0.6 s: |s| and |Δf| fall more than 100-fold, the joint error
    falls from its peak (exponentially), Σ ΔP_i stays at numerical zero (A35), V never increases above its
    floor (A36)–(A37), the chain stays closed."""
    assert run.status == "complete", run.diagnosis
    tr = run.trajectory
    s = tr["s_norm"]
    eq = np.max(np.abs(tr["q"] - tr["q_d"]), axis=1)
    ef = np.max(np.abs(tr["f"] - tr["f_d"]), axis=1)
    assert s[0] > 0.1 and s[-1] < 1e-2 * s[0]
    assert ef[0] > 1.0 and ef[-1] < 1e-2 * ef[0]
    # the joint error peaks (~6e-3 rad at 0.05 s) and then falls; its tail is the self-motion,
    # steered by Q_i(q̇_di − γΔq_i): it decays at about γ = 2 /s
    k_peak = int(np.argmax(eq))
    assert tr.t[k_peak] < 0.2 and eq[-1] < 0.25 * eq[k_peak]
    k_mid = len(eq) // 2
    rate = np.log(eq[k_mid] / eq[-1]) / (tr.t[-1] - tr.t[k_mid])
    assert rate > 1.5, rate
    assert np.max(np.linalg.norm(tr["sum_dP"], axis=1)) < 1e-9  # (A35)
    V = tr["V"]
    live = V[:-1] > 1e-3 * V[0]
    assert np.mean(np.diff(V)[live] > 0) == 0.0
    assert np.max(np.abs(tr["phi"])) < 1e-8
    # the force converges to the squeeze of the file: the box pushes the second hand along +y
    np.testing.assert_allclose(tr["f"][-1], [0.0, 10.0, 0.0, 0.0, 0.0, 0.0], atol=0.05)
