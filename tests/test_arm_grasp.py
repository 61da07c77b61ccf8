"""The dual-PUMA box experiment (SPEC B.5): wrist F/T sensor model against hand computations,
the point-grasp plant, the per-arm law, squeeze identification and the experiment's claims on
short runs."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from coforce.models.robot import Robot
from coforce.sim.wrist_sensor import (
    Tool,
    WristFTSensor,
    WristSensorSpec,
    contact_force_estimate,
    expected_tool_wrench,
    sensor_wrench,
)
from conftest import edited_scenario

G = np.array([0.0, 0.0, -9.81])


@pytest.fixture(scope="module")
def arm_with_tool():
    base = Robot.from_builtin("puma560", tool_offset_m=(0.0, 0.0, 0.1))
    return base, base.with_payload(0.5, (0.0, 0.0, 0.05))


def _Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# ----------------------------------------------------------------------------- sensor model
def test_sensor_wrench_by_hand():
    # sensor at the origin, world axes; grasp 0.1 m and tool COM 0.05 m along z
    w = sensor_wrench(
        np.eye(3),
        np.zeros(3),
        np.array([0, 0, 0.1]),
        np.array([0, 0, 0.05]),
        np.array([1.0, 2.0, 3.0]),
        0.5,
        G,
    )
    # F = F_c + m g = (1, 2, 3 − 4.905); N = (0,0,0.1) × (1,2,3) + (0,0,0.05) × (0,0,−4.905) = (−0.2, 0.1, 0)
    assert np.allclose(w, [1.0, 2.0, 3.0 - 4.905, -0.2, 0.1, 0.0], atol=1e-12)
    # the same physics seen by a sensor turned 90° about z: axes rotate, numbers follow Rᵀ
    R = _Rz(np.pi / 2)
    w2 = sensor_wrench(
        R,
        np.zeros(3),
        np.array([0, 0, 0.1]),
        np.array([0, 0, 0.05]),
        np.array([1.0, 2.0, 3.0]),
        0.5,
        G,
    )
    assert np.allclose(w2, [2.0, -1.0, 3.0 - 4.905, 0.1, 0.2, 0.0], atol=1e-12)
    # an accelerating tool: the reading loses m a (a = g: weightless, as in free fall)
    w3 = sensor_wrench(
        np.eye(3), np.zeros(3), np.zeros(3), np.array([0, 0, 0.05]), np.zeros(3), 0.5, G, a_c=G
    )
    assert np.allclose(w3, 0.0, atol=1e-12)


def test_payload_adds_its_weight_to_the_gravity_torque(arm_with_tool):
    base, tooled = arm_with_tool
    q = np.array([0.3, 1.2, -3.4, 0.4, 0.8, -0.3])
    d0, d1 = base.new_data(), tooled.new_data()
    dG = pin.computeGeneralizedGravity(tooled.model, d1, q) - pin.computeGeneralizedGravity(
        base.model, d0, q
    )
    fid = tooled.model.getFrameId("payload_com")
    Jc = pin.computeFrameJacobian(tooled.model, d1, q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[
        :3
    ]
    assert np.allclose(dG, -Jc.T @ (0.5 * G), atol=1e-10)  # G(q) = −J_cᵀ m g for a point mass
    assert abs(tooled.model.inertias[6].mass - base.model.inertias[6].mass - 0.5) < 1e-12
    assert (
        base.model.inertias[6].mass == Robot.from_builtin("puma560").model.inertias[6].mass
    )  # the original is untouched
    assert not base.model.existFrame("payload_com")


def test_gravity_compensation_exact_and_wrong_tool_mass(arm_with_tool):
    """At rest, nothing touching: the reading is the tool weight in sensor axes; with the right
    tool estimate the contact-force estimate is 0 in every pose, with m̂ off by Δm it is −Δm g."""
    _, tooled = arm_with_tool
    sen = WristFTSensor(tooled, "flange", Tool(0.5, (0.0, 0.0, 0.05)))
    rng = np.random.default_rng(1)
    z = np.zeros(6)
    for _ in range(5):
        q = np.array([0.3, 1.2, -3.4, 0.4, 0.8, -0.3]) + 0.5 * rng.standard_normal(6)
        w = sen.true_wrench(q, z, z, np.zeros(3))
        R_WS = tooled.ee_pose(tooled.new_data(), q).rotation  # the tool frame has the flange's axes
        assert np.allclose(
            w, expected_tool_wrench(R_WS, Tool(0.5, (0.0, 0.0, 0.05)), G), atol=1e-12
        )
        assert np.allclose(contact_force_estimate(w, R_WS, 0.5, G), 0.0, atol=1e-12)
        assert np.allclose(contact_force_estimate(w, R_WS, 0.45, G), -0.05 * G, atol=1e-12)
        # a contact force F_c on the tool: the arm's estimate of its own force on the load is −F_c
        Fc = rng.standard_normal(3)
        assert np.allclose(
            contact_force_estimate(sen.true_wrench(q, z, z, Fc), R_WS, 0.5, G), -Fc, atol=1e-12
        )


def test_bias_rotates_with_the_wrist(arm_with_tool):
    _, tooled = arm_with_tool
    b = np.array([0.8, -0.4, 0.5, 0.02, 0.0, -0.01])
    sen = WristFTSensor(
        tooled, "flange", Tool(0.5, (0.0, 0.0, 0.05)), WristSensorSpec(bias=tuple(b))
    )
    z = np.zeros(6)
    for q5 in (0.3, 1.2):
        q = np.array([0.3, 1.2, -3.4, 0.4, q5, -0.3])
        sen.reset()
        y = sen.sample(0.0, sen.true_wrench(q, z, z, np.zeros(3)))
        R_WS = tooled.ee_pose(tooled.new_data(), q).rotation
        assert np.allclose(
            contact_force_estimate(y, R_WS, 0.5, G), -R_WS @ b[:3], atol=1e-12
        )  # f̂ − f = −R_WS b_F


def test_tool_acceleration_matches_finite_differences(arm_with_tool):
    _, tooled = arm_with_tool
    sen = WristFTSensor(tooled, "flange", Tool(0.5, (0.0, 0.0, 0.05)))
    q, dq, ddq = (
        np.array([0.3, 1.2, -3.4, 0.4, 0.8, -0.3]),
        np.array([0.2, -0.1, 0.3, 0.5, -0.4, 0.2]),
        np.array([1.0, -2.0, 0.5, 3.0, 1.0, -1.0]),
    )
    d = tooled.new_data()
    fid = tooled.model.getFrameId("payload_com")

    def vel(t):
        qt, vt = q + dq * t + 0.5 * ddq * t * t, dq + ddq * t
        return (
            pin.computeFrameJacobian(
                tooled.model, d, qt, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            )[:3]
            @ vt
        )

    h = 1e-6
    a_fd = (vel(h) - vel(-h)) / (2 * h)
    w = sen.true_wrench(q, dq, ddq, np.zeros(3))
    R_WS = tooled.ee_pose(tooled.new_data(), q).rotation
    assert np.allclose(R_WS @ w[:3], 0.5 * (G - a_fd), atol=1e-6)


def test_filter_rate_noise_and_saturation(arm_with_tool):
    _, tooled = arm_with_tool
    # first-order filter: after a unit step the k-th sample is 1 − (1 − α)^k, α = 1 − exp(−2π f_c T_s)
    sen = WristFTSensor(
        tooled, "flange", Tool(0.0), WristSensorSpec(sample_rate_hz=1000.0, cutoff_hz=50.0)
    )
    a = 1 - np.exp(-2 * np.pi * 50.0 * 1e-3)
    assert np.allclose(sen.sample(0.0, np.zeros(6)), 0.0)
    ys = [sen.sample(k * 1e-3, np.ones(6))[0] for k in range(1, 6)]
    assert np.allclose(ys, [1 - (1 - a) ** k for k in range(1, 6)], atol=1e-14)
    # a 250 Hz sensor read every 1 ms: the reading changes only every 4 ms (held between samples)
    slow = WristFTSensor(tooled, "flange", Tool(0.0), WristSensorSpec(sample_rate_hz=250.0))
    out = [slow.sample(k * 1e-3, np.full(6, float(k)))[0] for k in range(9)]
    assert out == [0.0, 0.0, 0.0, 0.0, 4.0, 4.0, 4.0, 4.0, 8.0]
    # noise: its standard deviation without a filter, and reduced by √(α / (2 − α)) with one
    for fc, factor in ((None, 1.0), (50.0, np.sqrt(a / (2 - a)))):
        noisy = WristFTSensor(
            tooled,
            "flange",
            Tool(0.0),
            WristSensorSpec(cutoff_hz=fc, noise_std_N=0.3, noise_std_Nm=0.02, seed=3),
        )
        y = np.array([noisy.sample(k * 1e-3, np.zeros(6)) for k in range(20000)])[2000:]
        assert (
            abs(np.std(y[:, 0]) / (0.3 * factor) - 1) < 0.1
            and abs(np.std(y[:, 4]) / (0.02 * factor) - 1) < 0.1
        )
    # range: readings are clipped and counted
    sat = WristFTSensor(tooled, "flange", Tool(0.0), WristSensorSpec(range_N=100.0))
    assert sat.sample(0.0, np.array([150.0, 0, 0, 0, 0, 0]))[0] == 100.0 and sat.saturated == 1


def test_tare_removes_bias_and_tool_mass_error_at_the_tare_pose(arm_with_tool):
    _, tooled = arm_with_tool
    b = (0.8, -0.4, 0.5, 0.02, 0.0, -0.01)
    sen = WristFTSensor(
        tooled, "flange", Tool(0.5, (0.0, 0.0, 0.05)), WristSensorSpec(bias=b)
    )  # noise-free: exact
    q0 = np.array([0.3, 1.2, -3.4, 0.4, 0.8, -0.3])
    b_hat = sen.tare(q0, Tool(0.45, (0.0, 0.0, 0.05)), 10)  # the controller believes 0.45 kg
    z = np.zeros(6)
    for dq5, exact_zero in ((0.0, True), (0.4, False)):
        q = q0 + np.array([0, 0, 0, 0, dq5, 0])
        sen.reset()
        y = sen.sample(0.0, sen.true_wrench(q, z, z, np.zeros(3)))
        R_WS, R0 = (tooled.ee_pose(tooled.new_data(), x).rotation for x in (q, q0))
        f_hat = contact_force_estimate(y, R_WS, 0.45, G, b_hat)
        assert np.allclose(
            f_hat, (R_WS @ R0.T - np.eye(3)) @ (0.05 * G), atol=1e-12
        )  # (R R0ᵀ − I) Δm g
        assert (np.linalg.norm(f_hat) < 1e-12) == exact_zero


# ----------------------------------------------------------------------------- plant and loop
@pytest.fixture(scope="module")
def box_setup():
    from coforce.kinds import load_scenario
    from coforce.kinds.arm_grasp.run import build_arm_grasp
    from coforce.scenarios.library import library_path

    sc, _ = load_scenario(library_path("dual-puma-box-move"))
    return build_arm_grasp(sc)


def test_point_grasp_geometry_and_free_motion_energy(box_setup):
    """The IK puts each tool on its grasp point; with τ = 0 and no damping the arms and the box
    fall together: energy is conserved and the welds stay closed."""
    from coforce.sim.multiarm import MassiveObjectPlant, ObjectParams

    s = box_setup
    for i in range(2):
        r = s.mounts[i].robot
        p = s.mounts[i].base.act(r.ee_position(r.new_data(), s.q0[i]))
        assert np.allclose(p, s.x0_world[i], atol=1e-9)
    assert np.degrees(np.arccos(s.true_line[0])) > 3.0  # the misalignment is real
    b = s.sc.box
    plant = MassiveObjectPlant(
        s.mounts, s.q0, ObjectParams(b.mass_kg, tuple(b.inertia_kgm2)), rows=(0, 1, 2)
    )
    q, dq = [x.copy() for x in s.q0], [np.zeros(6), np.zeros(6)]
    plant.reset(
        w=2.0 * s.true_line
    )  # a spin about the contact line: the one rotation the point grasp leaves free
    e0 = plant.energy(q, dq)
    for _ in range(150):
        q, dq, _ = plant.step(q, dq, [np.zeros(6), np.zeros(6)], 1e-3)
    assert abs(plant.energy(q, dq) - e0) < 1e-5 * max(1.0, abs(e0))
    assert plant.grasp_residual(q) < 1e-6
    assert max(np.abs(x).max() for x in dq) > 0.1  # it did move


def test_each_controller_sees_only_its_own_arm(box_setup):
    from coforce.kinds.arm_grasp.run import move_controllers
    from coforce.sim.arm_grasp_simulate import simulate_arm_grasp

    s = box_setup
    sensors = s.sensors()
    ctls, _, _ = move_controllers(s, [s.true_line, -s.true_line], sensors)
    seen = {0: [], 1: []}
    for c in ctls:
        orig = c.step

        def spy(t, meas, z, /, *, want_info=False, orig=orig, i=c.robot_index):
            seen[i].append((meas.robot, meas.q.copy(), meas.f.copy()))
            return orig(t, meas, z, want_info=want_info)

        c.step = spy
    res = simulate_arm_grasp(
        s.plant(), sensors, ctls, q0=s.q0, dq0=[np.zeros(6)] * 2, duration_s=0.02
    )
    tr = res.trajectory
    for i in range(2):
        robots, qs, fs = zip(*seen[i])
        assert (
            set(robots) == {i}
            and all(q.shape == (6,) for q in qs)
            and all(f.shape == (6,) for f in fs)
        )
        assert np.allclose(
            np.array(qs), tr["q"][:, 6 * i : 6 * i + 6], atol=0.0
        )  # its own arm's joints, nothing else
        assert np.allclose(np.array(fs), tr["wrench_meas"][:, 6 * i : 6 * i + 6])  # its own sensor


def test_identification_on_the_arms_short(tmp_path):
    """Four experiments (a baseline and three infeasible setpoints) under sensor and encoder
    noise already give one squeeze direction within 2.5° of the true line."""
    from coforce.kinds.pipeline import run_scenario

    r = run_scenario("dual-puma-squeeze-id", out_dir=tmp_path, duration_s=4.0, figures=False)
    m = r.metrics
    assert r.status == "complete"
    assert m["squeeze_dim_estimated"] == 1 and m["singular_value_ratio"] < 0.1
    assert m["squeeze_line_angle_deg"] < 2.5 and m["force_squeeze_line_angle_deg"] < 2.5
    assert m["tool_axis_angle_deg"] > 2 * m["squeeze_line_angle_deg"]
    assert (r.folder / "identification.json").exists()


def _move(tmp_path, name, **edits):
    from coforce.kinds.pipeline import run_scenario

    ov = [
        f"{k}={v}"
        for k, v in {"force.direction": '"true"', "scenario.duration_s": 4.0, **edits}.items()
    ]
    return run_scenario(name, out_dir=tmp_path / name, overrides=ov, figures=False)


@pytest.fixture(scope="module")
def box_move(tmp_path_factory):
    """The box move with the true squeeze line, 4 s: run once for the three tests that read it."""
    return _move(tmp_path_factory.mktemp("box-move"), "dual-puma-box-move")


def test_move_offset_and_drift_are_the_predicted_ones(box_move):
    r = box_move
    m = r.metrics
    assert r.status == "complete"
    assert m["final_box_position_error_m"] < 0.005 and m["max_weld_gap_m"] < 1e-6
    assert abs(m["squeeze_offset_N"]) > 0.05  # the untared readings do show up …
    assert (
        m["offset_prediction_error_N"] < 0.02
    )  # … exactly as predicted from the biases and the tool-mass error
    assert m["drift_prediction_rel_error"] < 0.25


def test_tare_and_the_full_integral(tmp_path, box_move):
    """Taring removes the offset and the drift; B20's full-force integral (P = I) drifts faster
    in the direction of the net reading error (the reason for the squeeze projection)."""
    base = box_move
    tared = _move(tmp_path / "t", "dual-puma-box-move", **{"sensor.tare": "true"})
    full = _move(tmp_path / "f", "dual-puma-box-move", **{"force.integral": '"full"'})
    assert tared.metrics["final_squeeze_error_N"] < 0.1 < base.metrics["final_squeeze_error_N"]
    assert (
        tared.metrics["abs_drift_along_line_m_s"] < 0.2 * base.metrics["abs_drift_along_line_m_s"]
    )
    assert full.metrics["box_drift_velocity_m_s"] > 1.5 * base.metrics["box_drift_velocity_m_s"]


def test_asynchronous_start_grows_the_transient_but_stays_stable(tmp_path, box_move):
    sync = box_move
    late = _move(tmp_path / "a", "dual-puma-async")
    assert (
        late.status == "complete"
        and late.metrics["clock_lags_s"][1] - late.metrics["clock_lags_s"][0] > 0.2
    )
    assert late.metrics["max_squeeze_deviation_N"] > 1.5 * sync.metrics["max_squeeze_deviation_N"]
    assert late.metrics["rms_box_tracking_error_m"] > sync.metrics["rms_box_tracking_error_m"]
    assert (
        late.metrics["final_box_position_error_m"] < 0.005
        and late.metrics["final_squeeze_error_N"] < 0.5
    )
    from coforce.results.run_folder import read_trajectory

    tr = read_trajectory(
        late.folder / "trajectory.h5"
    )  # the run folder reads back, array attributes included
    assert tr.attrs["clock_lags_s"] == late.metrics["clock_lags_s"] and tr["squeeze_N"].shape == (
        len(tr),
    )


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "edit,field,words",
    [
        (lambda d: d["box"].update(mass_kg=-1.0), "box.mass_kg", "greater than 0"),
        (lambda d: d["sensor"].update(cutoff_hz=600.0), "sensor.cutoff_hz", "Nyquist"),
        (lambda d: d["box"].update(centre_m=[0.0, 0.0, 3.0]), "box.centre_m", "cannot reach"),
        (
            lambda d: d["arms"].update(q_seed_rad=[[0.3, 1.2], [0.3, 1.2, -3.4, 0.4, 0.8, -0.3]]),
            "arms.q_seed_rad[0]",
            "6 joint angles",
        ),
        (lambda d: d["sensor"].update(bias=[[0.0] * 6]), "sensor.bias", "at least 2"),
        (
            lambda d: d["identification"].update(average_s=0.9),
            "identification.average_s",
            "must fit",
        ),
    ],
)
def test_bad_input_is_one_line_with_the_field(tmp_path, capsys, edit, field, words):
    from coforce.cli import main

    p = edited_scenario(tmp_path, "dual-puma-box-move", edit)
    rc = main(["run", str(p), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert field in err and words in err, err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
