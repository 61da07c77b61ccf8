"""The compiled inner loop (coforce.kernels) against the Python path and against Pinocchio.

- The compiled rigid-body algorithms (coforce.models.rbd) equal Pinocchio's on every shipped
  arm at random states, and their C satisfies C + Cᵀ = Ḣ (a central difference of H along q̇).
- Every shipped scenario that has a compiled path runs both ways; every logged signal agrees
  to 1e-9 of its own scale, and meta.json says which path ran.
- Where the compiled path can not run, ``inner_loop = "compiled"`` is refused in one line.
"""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest

from coforce import kernels
from coforce.errors import ModelError
from coforce.kinds.pipeline import run_scenario
from coforce.models import rbd
from coforce.models.robot import Robot
from coforce.models.surfaces import Surface, TiltingPlane
from coforce.results.run_folder import read_trajectory
from golden import DURATIONS

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
TOL = 1e-9


def _arms():
    arms = [Robot.from_builtin("puma560"), Robot.from_builtin("planar3r")]
    try:
        from coforce.models import zoo

        arms += [zoo.load_model(n) for n in ("panda", "ur5", "z1", "xarm7")]
    except Exception:  # example-robot-data is an extra
        pass
    return arms


@pytest.mark.parametrize("robot", _arms(), ids=lambda r: r.name)
def test_rigid_body_terms_equal_pinocchio(robot):
    R = kernels.compiled("coforce.models.rbd")
    A = rbd.arm_arrays(robot)
    m, d = robot.model, robot.new_data()
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = rng.uniform(-2, 2, m.nq)
        dq = rng.uniform(-2, 2, m.nv)
        p, J, Jd, H, C, h = R.law_terms(A, q, dq)
        p2, J2, Jd2, Minv, h2 = R.plant_terms(A, q, dq)
        pin.computeJointJacobiansTimeVariation(m, d, q, dq)
        want = {
            "x_E": pin.updateFramePlacement(m, d, robot.ee_id).translation,
            "J_v": pin.getFrameJacobian(m, d, robot.ee_id, LWA)[:3],
            "Jdot_v": pin.getFrameJacobianTimeVariation(m, d, robot.ee_id, LWA)[:3],
            "C": pin.computeCoriolisMatrix(m, d, q, dq),
            "h": pin.nonLinearEffects(m, d, q, dq),
        }
        Hp = pin.crba(m, d, q)
        want["H"] = np.triu(Hp) + np.triu(Hp, 1).T
        got = {"x_E": p, "J_v": J, "Jdot_v": Jd, "C": C, "h": h, "H": H}
        for k, v in want.items():
            scale = max(1.0, float(np.abs(v).max()))
            assert np.abs(got[k] - v).max() < 1e-12 * scale, k
        assert np.allclose(p2, p, atol=0, rtol=0) and np.array_equal(J2, J)
        assert np.abs(h2 - want["h"]).max() < 1e-12 * max(1.0, np.abs(want["h"]).max())
        assert np.abs(Minv @ want["H"] - np.eye(m.nv)).max() < 1e-10


@pytest.mark.parametrize("robot", _arms()[:2], ids=lambda r: r.name)
def test_one_pass_terms_are_the_two_passes_numbers(robot):
    """The fast paths hand a law whose model is the plant's the terms of the plant's own pass
    (plant_and_law_terms, frame_plant_and_law_terms): they must be the very numbers of
    plant_terms and law_terms (frame_*) called apart, to the last bit."""
    R = kernels.compiled("coforce.models.rbd")
    A = rbd.arm_arrays(robot)
    rng = np.random.default_rng(11)
    for _ in range(3):
        q, dq = rng.uniform(-2, 2, robot.n), rng.uniform(-2, 2, robot.n)
        both = R.plant_and_law_terms(A, q, dq)
        for got, want in zip(both, (*R.plant_terms(A, q, dq), *R.law_terms(A, q, dq)[3:])):
            assert np.array_equal(got, want)
        both = R.frame_plant_and_law_terms(A, q, dq)
        want = (*R.frame_plant_terms(A, q, dq), *R.frame_law_terms(A, q, dq)[4:])
        for got, w in zip(both, want):
            assert np.array_equal(got, w)


@pytest.mark.parametrize("robot", _arms()[:1], ids=lambda r: r.name)
def test_coriolis_matrix_is_the_rate_of_the_inertia(robot):
    """Ḣ = C + Cᵀ (the property the laws' Lyapunov functions rest on, A15/A24), Ḣ by a
    central difference of the compiled H along q̇ (independent of C)."""
    R = kernels.compiled("coforce.models.rbd")
    A = rbd.arm_arrays(robot)
    rng = np.random.default_rng(3)
    q, dq = rng.uniform(-1, 1, robot.n), rng.uniform(-1, 1, robot.n)
    eps = 1e-6
    Hp = R.law_terms(A, q + eps * dq, dq)[3]
    Hm = R.law_terms(A, q - eps * dq, dq)[3]
    Hdot = (Hp - Hm) / (2 * eps)
    C = R.law_terms(A, q, dq)[4]
    assert np.abs(Hdot - (C + C.T)).max() < 1e-7 * max(1.0, np.abs(Hdot).max())
    # and it is not trivially so: C itself is not symmetric
    assert np.abs(C - C.T).max() > 1e-3


def test_spd_inverse_refuses_an_indefinite_matrix():
    R = kernels.compiled("coforce.models.rbd")
    good = np.array([[4.0, 1.0], [1.0, 3.0]])
    assert np.allclose(R.spd_inverse(good) @ good, np.eye(2), atol=1e-14)
    assert np.all(np.isnan(R.spd_inverse(np.array([[1.0, 2.0], [2.0, 1.0]]))))


class _Own(Surface):
    m = 1

    def phi(self, x, t):
        return np.array([x[2] - 0.2])


def test_compiled_refused_in_one_line_where_it_can_not_run():
    puma = Robot.from_builtin("puma560")
    assert rbd.arm_backend(puma, TiltingPlane(), "auto")[0]
    compiled, _, _, why = rbd.arm_backend(puma, _Own(), "auto")
    assert not compiled and "_Own" in why
    with pytest.raises(ModelError, match="not a built-in one"):
        rbd.arm_backend(puma, _Own(), "compiled")
    with pytest.raises(ModelError, match="inner_loop must be one of"):
        rbd.arm_backend(puma, TiltingPlane(), "fast")


def test_a_file_asking_for_the_compiled_path_where_it_can_not_run_is_refused(monkeypatch):
    from coforce.errors import ScenarioError
    from coforce.kinds.pipeline import load_and_build
    from coforce.scenarios.library import library_path

    monkeypatch.setenv("COFORCE_INNER_LOOP", "python")  # the machine can not
    with pytest.raises(ScenarioError, match="sim.inner_loop.*COFORCE_INNER_LOOP=python"):
        load_and_build(str(library_path("liu-arimoto-explicit")), ["sim.inner_loop='compiled'"])
    setup, _ = load_and_build(str(library_path("liu-arimoto-explicit")), [])  # auto: Python
    assert not setup.plant.compiled and not setup.controller.compiled


def test_a_grasp_file_asking_for_the_compiled_path_where_it_can_not_run_is_refused(monkeypatch):
    from coforce.errors import ScenarioError
    from coforce.kinds.pipeline import load_and_build
    from coforce.scenarios.library import library_path

    monkeypatch.setenv("COFORCE_INNER_LOOP", "python")  # the machine can not
    with pytest.raises(ScenarioError, match="sim.inner_loop.*COFORCE_INNER_LOOP=python"):
        load_and_build(str(library_path("rigid-grasp-trapezoid")), ["sim.inner_loop='compiled'"])
    setup, _ = load_and_build(str(library_path("rigid-grasp-trapezoid")), [])  # auto: Python
    assert not setup.plant.compiled and not setup.controller.compiled


#: the shipped scenarios with a compiled path (the liu-arimoto kind on coforce's plant, and its
#: MuJoCo cross-check, whose coforce run and law are compiled)
COMPILED_SCENARIOS = [
    n for n in DURATIONS if n.startswith(("liu-arimoto", "panda-", "ur5-", "mujoco-liu"))
]
#: and the rigid-grasp kind (its motion scenarios and its MuJoCo cross-check's coforce run)
COMPILED_SCENARIOS += [
    n
    for n in DURATIONS
    if n.startswith(("rigid-grasp", "mujoco-rigid-grasp")) and n != "rigid-grasp-squeeze-id"
]


@pytest.mark.parametrize("name", sorted(COMPILED_SCENARIOS))
def test_both_paths_give_the_same_run(name, tmp_path):
    if name.startswith("mujoco"):
        pytest.importorskip("mujoco")
    if name.startswith(("panda", "ur5")):
        from coforce.models import zoo

        try:
            zoo.robots_folder()
        except Exception:
            pytest.skip("example-robot-data (the robots extra) is not installed")
    runs = {}
    for mode in ("python", "compiled"):
        r = run_scenario(
            name,
            out_dir=tmp_path / mode,
            duration_s=DURATIONS[name],
            figures=False,
            overrides=[f"sim.inner_loop={mode!r}"],
        )
        meta = json.loads((r.folder / "meta.json").read_text())
        assert meta["inner_loop"]["controller"] == mode, meta["inner_loop"]
        if "plant" in meta["inner_loop"]:
            assert meta["inner_loop"]["plant"] == mode
        runs[mode] = (r.status, read_trajectory(r.folder / "trajectory.h5"))
    (s_py, a), (s_c, b) = runs["python"], runs["compiled"]
    assert s_py == s_c
    assert len(a.t) == len(b.t) > 10 and sorted(a.signals) == sorted(b.signals)
    for k, x in a.signals.items():
        y = b.signals[k]
        assert x.shape == y.shape, k
        scale = max(1.0, float(np.nanmax(np.abs(x), initial=0.0)))
        same_nan = np.array_equal(np.isnan(x), np.isnan(y))
        assert same_nan and float(np.nanmax(np.abs(x - y), initial=0.0)) <= TOL * scale, k


# -- the cooperation kind (several arms in one closed chain) ---------------------------------


@pytest.mark.parametrize("robot", _arms(), ids=lambda r: r.name)
def test_tool_frame_terms_equal_pinocchio(robot):
    """The full tool frame of the closed chain's arms (rbd.frame_*): R_E and the 6-D frame
    Jacobian with its rate, against Pinocchio's LOCAL_WORLD_ALIGNED ones."""
    R = kernels.compiled("coforce.models.rbd")
    A = rbd.pack_arm(rbd.arm_arrays(robot))
    P = rbd.PinocchioFrameArm(robot)
    rng = np.random.default_rng(11)
    for _ in range(5):
        q = rng.uniform(-2, 2, robot.n)
        dq = rng.uniform(-2, 2, robot.n)
        for got, want in (
            (R.packed_frame_law_terms(A, q, dq), P.frame_law_terms(q, dq)),
            (R.packed_frame_plant_terms(A, q, dq), P.frame_plant_terms(q, dq)),
            (R.packed_frame(A, q, dq), P.frame(q, dq)),
        ):
            assert len(got) == len(want)
            for i, (x, y) in enumerate(zip(got, want)):
                scale = max(1.0, float(np.abs(y).max()))
                assert np.abs(x - y).max() < 1e-10 * scale, i


#: the shipped cooperation scenarios (all of them have a compiled path)
COOPERATION_SCENARIOS = [n for n in DURATIONS if n.startswith("cooperation")]


@pytest.mark.parametrize("name", sorted(COOPERATION_SCENARIOS))
def test_both_paths_give_the_same_cooperation_run(name, tmp_path):
    if "pandas" in name:
        from coforce.models import zoo

        try:
            zoo.robots_folder()
        except Exception:
            pytest.skip("example-robot-data (the robots extra) is not installed")
    test_both_paths_give_the_same_run(name, tmp_path)


@pytest.mark.parametrize("name", ["cooperation-puma-explicit", "cooperation-three-arms"])
def test_the_cooperation_runs_take_the_compiled_inner_loop(name):
    """The shipped chains run their ordinary samples in compiled code (coforce.sim.coop_block),
    not sample by sample in Python."""
    from coforce.control.base import as_group
    from coforce.kinds.pipeline import load_and_build
    from coforce.scenarios.library import library_path
    from coforce.sim.cooperation_simulate import CooperatingArms, CoopLog
    from coforce.sim.guards import ReadingGuard

    setup, _ = load_and_build(str(library_path(name)), ["sim.inner_loop='compiled'"])
    arms = CooperatingArms(setup.plant, q0=setup.q0, dq0=setup.dq0)
    laws = setup.controllers
    group = as_group(laws)
    log = CoopLog([c.plan for c in laws])
    assert arms.fast_samples(group, log, ReadingGuard(len(laws)), True, group.period_s)
    assert arms.fast_samples(group, log, ReadingGuard(len(laws)), False, group.period_s) is None


def test_a_cooperation_file_asking_for_the_compiled_path_where_it_can_not_run_is_refused(
    monkeypatch,
):
    from coforce.errors import ScenarioError
    from coforce.kinds.pipeline import load_and_build
    from coforce.scenarios.library import library_path

    monkeypatch.setenv("COFORCE_INNER_LOOP", "python")  # the machine can not
    path = str(library_path("cooperation-planar-implicit"))
    with pytest.raises(ScenarioError, match="sim.inner_loop.*COFORCE_INNER_LOOP=python"):
        load_and_build(path, ["sim.inner_loop='compiled'"])
    setup, _ = load_and_build(path, [])  # auto: Python
    assert not setup.plant.compiled and not any(c.compiled for c in setup.controllers)


def test_the_grasp_inner_loop_applies_where_it_should():
    """The shipped decentralized grasp runs its ordinary samples in the compiled inner loop; a
    noisy sensor or the Python path leaves every sample to the loop (the kernels still used)."""
    from coforce.kinds.pipeline import load_and_build
    from coforce.scenarios.library import library_path
    from coforce.sim.grasp_simulate import GraspLoad, GraspLog
    from coforce.sim.guards import ReadingGuard
    from coforce.sim.sensors import ForceSensor

    def fast(overrides, sensor=None):
        setup, _ = load_and_build(str(library_path("rigid-grasp-trapezoid")), overrides)
        n, T = setup.grasp.n, setup.controller.period_s
        load = GraspLoad(
            setup.plant,
            sensor or setup.sensor,
            xc0=setup.plan.at(0.0)[0],
            vc0=np.zeros(3),
            F_init=setup.f_des,
        )
        log = GraspLog(setup.plan, f_des=setup.f_des, period_s=T, duration_s=0.1)
        return load.fast_samples(setup.controller, log, ReadingGuard(n), True, T)

    assert fast([]) is not None
    assert fast(["sim.inner_loop='python'"]) is None
    assert fast([], ForceSensor(period_s=1e-3, noise_std_N=0.1)) is None
