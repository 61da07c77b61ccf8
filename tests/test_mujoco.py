"""The independent MuJoCo plant (coforce.sim.mujoco_plant): the exported model against
Pinocchio, the force sensor against MuJoCo's contact solver, and the cross-check on short runs."""

from __future__ import annotations

import sys

import numpy as np
import pinocchio as pin
import pytest

from coforce.models.robot import Robot

mujoco = pytest.importorskip(
    "mujoco", reason="the MuJoCo plant needs mujoco (pip install '.[mujoco]')"
)


@pytest.fixture(scope="module")
def puma_fixed():
    from coforce.sim.mujoco_plant import mujoco_compatible

    return mujoco_compatible(Robot.from_builtin("puma560", tool_offset_m=(0.0, 0.0, 0.1)))


def test_inertia_fixes_are_valid_and_link1s_changes_nothing(puma_fixed):
    from coforce.sim.mujoco_plant import mujoco_compatible

    robot, notes = puma_fixed
    for j in range(1, robot.model.njoints):
        w = np.linalg.eigvalsh(robot.model.inertias[j].inertia)
        assert w[0] + w[1] >= w[2] and robot.model.inertias[j].mass > 0  # what MuJoCo demands
    assert any("link 3" in n for n in notes) and any("link 1" in n for n in notes)
    # with link 3 made valid beforehand, the only change is link 1's: the dynamics are untouched
    base = Robot.from_builtin("puma560", tool_offset_m=(0.0, 0.0, 0.1))
    m = pin.Model(base.model)
    m.inertias[3] = robot.model.inertias[3]
    ref = Robot(m, base.ee_frame)
    fixed, notes1 = mujoco_compatible(ref)
    assert all("link 1" in n for n in notes1)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q, v = rng.uniform(-2, 2, 6), rng.standard_normal(6)
        d0, d1 = ref.new_data(), fixed.new_data()
        assert np.allclose(pin.crba(ref.model, d0, q), pin.crba(fixed.model, d1, q), atol=1e-8)
        assert np.allclose(
            pin.rnea(ref.model, d0, q, v, 0 * v), pin.rnea(fixed.model, d1, q, v, 0 * v), atol=1e-8
        )


def test_exported_mjcf_has_pinocchios_dynamics(puma_fixed):
    """MuJoCo's forward dynamics of the exported model equal pin.aba at random states (no
    contact: the plate is far): placements, axes, inertias, armature and gravity all enter."""
    from coforce.models.surfaces import TiltingPlane
    from coforce.sim.mujoco_plant import ArmMujoco

    robot, _ = puma_fixed
    arm = ArmMujoco(robot, TiltingPlane(center=(0.0, 0.0, -5.0)))
    rng = np.random.default_rng(1)
    d = robot.new_data()
    for _ in range(5):
        q, v, tau = rng.uniform(-2, 2, 6), rng.standard_normal(6), 5 * rng.standard_normal(6)
        arm.reset(q, v)
        arm.data.ctrl[:] = tau
        mujoco.mj_forward(arm.model, arm.data)
        assert arm.data.ncon == 0
        assert np.allclose(
            arm.data.qacc[:6], pin.aba(robot.model, d, q, v, tau), rtol=1e-7, atol=1e-7
        )


def test_an_unstable_mujoco_state_stops_the_run_and_writes_no_log_file(
    puma_fixed, tmp_path, monkeypatch
):
    """MuJoCo answers an unstable state with a warning and a reset; coforce turns that warning
    into a stop with MuJoCo's message, and MuJoCo's default MUJOCO_LOG.TXT is never written."""
    from coforce.models.surfaces import TiltingPlane
    from coforce.sim.mujoco_plant import ArmMujoco

    monkeypatch.chdir(tmp_path)
    robot, _ = puma_fixed
    arm = ArmMujoco(robot, TiltingPlane(center=(0.0, 0.0, -5.0)))
    arm.reset(np.zeros(6), np.zeros(6))
    arm.step_to(arm.t + 1e-3, np.zeros(6))  # a sane step warns nothing
    arm.reset(np.zeros(6), np.full(6, 1e200))
    with pytest.raises(
        RuntimeError, match=r"MuJoCo warned at t = .*(QACC|QVEL|QPOS).*the run stops here"
    ):
        arm.step_to(arm.t + 1e-3, np.zeros(6))
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    arm.reset(np.zeros(6), np.zeros(6))
    arm.step_to(arm.t + 1e-3, np.zeros(6))  # the warning was reported once, not carried on


def test_force_sensor_reads_the_contact_force_on_the_normal(puma_fixed):
    from coforce.kinds import load_scenario
    from coforce.kinds.liu_arimoto.build import build
    from coforce.scenarios.library import library_path
    from coforce.sim.mujoco_plant import ArmMujoco

    robot, _ = puma_fixed
    sc, _ = load_scenario(library_path("liu-arimoto-explicit"), ["scenario.duration_s=0.1"])
    setup = build(sc, robot=robot)
    arm = ArmMujoco(robot, setup.surface)
    arm.reset(setup.q0, setup.dq0)
    arm.preload(setup.tau_init)  # pressing with f_d = 10 N at rest
    assert arm.data.ncon >= 1
    assert abs(arm.normal_force() - arm.contact_normal_force()) < 1e-3
    assert abs(arm.normal_force() - 10.0) < 0.5


@pytest.mark.parametrize(
    "name,bounds",
    [
        (
            "mujoco-liu-arimoto-explicit",
            {"crosscheck_max_joint_diff_rad": 1e-3, "crosscheck_force_rms_diff_N": 1.5},
        ),
        (
            "mujoco-rigid-grasp-trapezoid",
            {"crosscheck_max_load_diff_m": 1e-4, "crosscheck_force_rms_diff_N": 0.5},
        ),
    ],
)
def test_cross_check_short(tmp_path, name, bounds):
    from coforce.kinds.pipeline import run_scenario
    from coforce.results.run_folder import read_trajectory

    r = run_scenario(name, out_dir=tmp_path, duration_s=1.0)
    assert r.status == "complete"
    for k, bound in bounds.items():
        assert r.metrics[k] < bound, (k, r.metrics[k])
    tr = read_trajectory(r.folder / "trajectory.h5")
    assert (
        any(k.startswith("ref_") for k in tr.signals)
        and (r.folder / "figures" / "crosscheck.png").exists()
    )


def test_without_mujoco_it_is_skipped_with_a_reason(tmp_path, monkeypatch, capsys):
    from coforce.cli import main
    from coforce.reproduce import missing_extras

    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco now raises ImportError
    assert (
        "pip install '.[mujoco]'"
        in missing_extras(["mujoco-rigid-grasp-trapezoid"])["mujoco-rigid-grasp-trapezoid"]
    )
    rc = main(["run", "mujoco-rigid-grasp-trapezoid", "--out", str(tmp_path), "--duration", "0.1"])
    err = capsys.readouterr().err
    assert rc == 2 and "pip install '.[mujoco]'" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "name,cls",
    [("mujoco-rigid-grasp-trapezoid", "GraspMujoco"), ("mujoco-liu-arimoto-explicit", "ArmMujoco")],
)
def test_mujoco_run_interrupted_keeps_its_data(tmp_path, monkeypatch, name, cls):
    """Ctrl-C in the MuJoCo half of a cross-check: the folder says "interrupted" and holds both
    plants' samples up to the stop (it used to end with no trajectory)."""
    import json

    from coforce.kinds.pipeline import run_scenario
    from coforce.results.run_folder import read_trajectory
    from coforce.sim import mujoco_plant

    orig = getattr(mujoco_plant, cls).step_to

    def step_to(self, t, *a, **k):
        if t > 0.2:
            raise KeyboardInterrupt
        return orig(self, t, *a, **k)

    monkeypatch.setattr(getattr(mujoco_plant, cls), "step_to", step_to)
    r = run_scenario(name, out_dir=tmp_path, duration_s=0.5)
    meta = json.loads((r.folder / "meta.json").read_text())
    assert r.status == meta["status"] == "interrupted"
    tr = read_trajectory(r.folder / "trajectory.h5")
    assert 0.18 <= tr.t[-1] <= 0.2 + 1e-9 and np.all(
        np.isfinite(tr["ref_" + ("x_c" if "grasp" in name else "q")])
    )
