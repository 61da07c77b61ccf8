"""Two Franka FR3 holding a box (kind "arm-grasp", ``sim.engine = "franka"``), without the robot
processes: the identification's dither is a translation shared by the arms that averages out
over whole periods, and the two robots' logs go on one time axis by the robot times their
states carried (each robot's clock counts from its own connection; a missed cycle holds)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("franky_sim", reason="the FR3 model comes with franky-sim (the franka extra)")

from coforce.kinds import load_scenario  # noqa: E402
from coforce.kinds.arm_grasp.run import build_arm_grasp, identification_targets  # noqa: E402
from coforce.results.trajectory import Trajectory  # noqa: E402

SCENARIO = "franka-dual-box"


@pytest.fixture(scope="module")
def setup():
    from coforce.scenarios.library import library_path

    sc, _ = load_scenario(library_path(SCENARIO))
    return build_arm_grasp(sc)


def test_the_dither_is_one_feasible_translation_that_averages_out(setup):
    """Both arms' dithers are the same world vector at every instant (a translation of the
    load: feasible, it adds no squeeze), its rate is the derivative of its position, and its
    mean over the averaging window (whole periods) is zero."""
    idn = setup.sc.identification
    assert idn.dither_m > 0
    targets, offs = identification_targets(setup, idn.experiments)
    plain, _ = identification_targets(setup, idn.experiments)
    plain = [type(p)(p.x0, p.offsets, p.experiment_s, p.ramp_s) for p in plain]
    ts = np.arange(0.0, idn.experiments * idn.experiment_s, 1e-3)
    d = [
        np.array([setup.base_R(i) @ (targets[i].at(t)[0] - plain[i].at(t)[0]) for t in ts])
        for i in range(2)
    ]
    np.testing.assert_allclose(d[0], d[1], atol=1e-12)
    assert np.max(np.linalg.norm(d[0], axis=1)) > 0.9 * idn.dither_m
    h = 1e-6
    for t in (0.05, 0.7, 2.31):  # inside the dither's ramp, in a hold, in a setpoint's ramp
        v = targets[0].at(t)[1]
        fd = (targets[0].at(t + h)[0] - targets[0].at(t - h)[0]) / (2 * h)
        np.testing.assert_allclose(v, fd, atol=1e-6)
    for k in range(1, idn.experiments):
        end = (k + 1) * idn.experiment_s
        win = (ts >= end - idn.average_s - 1e-9) & (ts < end - 1e-9)
        assert np.max(np.abs(d[0][win].mean(axis=0))) < 1e-3 * idn.dither_m


def _robot(t_robot_ms: list[int], value: float) -> Trajectory:
    K = len(t_robot_ms)
    sig = {
        "t_robot": np.asarray(t_robot_ms, float) / 1000,
        "x": np.full((K, 3), value),
        "x_des": np.zeros((K, 3)),
        "f_hat": np.tile(np.arange(K, dtype=float)[:, None], (1, 3)),
        "z": np.zeros((K, 3)),
        "q": np.zeros((K, 7)),
        "dq": np.zeros((K, 7)),
        "tau": np.zeros((K, 7)),
        "tau_sent": np.zeros((K, 7)),
        "period_ms": np.ones(K),
        "compute_us": np.ones(K),
        "missed": np.zeros(K),
    }
    return Trajectory(np.arange(K) * 1e-3, sig, {}, {})


def test_two_robots_go_on_one_time_axis(setup):
    """Robot 1 connected at server step 0, robot 2 at step 7 (each clock counts from its own
    connection); both under torque control from step 7, so t = 0 is step 10 (a 3 ms preload):
    clock 10 of robot 1, clock 3 of robot 2. Robot 2 missed its cycle at t = 3 ms. On the
    server's steps from t = 0, robot 1's samples are in order, robot 2 holds its sample of
    2 ms at the step it missed, and franky-sim's truth of each step is beside them."""
    from coforce.kinds.arm_grasp.franka import stack_robots

    steps = np.arange(20)
    truth = {
        "time_ms": np.column_stack([steps, steps - 7]),
        "torque_mode": np.column_stack([np.ones(20, bool), steps >= 7]),
        "grasp_force": np.array([[[r, 0.0, 0.0], [-r, 0.0, 0.0]] for r in steps], float),
        "grasp_p": np.tile(np.array([[-0.2, 0, 0.45], [0.2, 0, 0.45]]), (20, 1, 1)),
        "box_p": np.column_stack([steps, 0 * steps, 0 * steps]).astype(float),
        "box_quat": np.tile([1.0, 0, 0, 0], (20, 1)),
        "grasp_gap": np.zeros((20, 2)),
    }
    r1 = _robot(list(range(9)), 1.0)  # t = 0 .. 8 ms
    r2 = _robot([0, 1, 2, 4, 5, 6, 7, 8], 2.0)  # missed 3 ms
    tr = stack_robots(setup, [r1, r2], truth, [10, 3])
    np.testing.assert_allclose(tr.t, np.arange(9) * 1e-3)
    np.testing.assert_allclose(tr["box_p"][:, 0], np.arange(10, 19))
    np.testing.assert_allclose(tr["squeeze_N"], np.arange(10, 19))  # (u f1 - u f2) / 2
    np.testing.assert_allclose(tr["f_hat"][:, 2], np.arange(9))  # robot 1: z is world z
    np.testing.assert_allclose(tr["f_hat"][:, 5], [0, 1, 2, 2, 3, 4, 5, 6, 7])  # robot 2 holds
    np.testing.assert_allclose(tr["held"].sum(axis=0), [0, 1])
    np.testing.assert_allclose(tr["x_meas"][:, 2] - tr["x_meas"][:, 5], -1.0)  # own positions
    # the world axes: robot 2's base is turned by pi about z
    np.testing.assert_allclose(tr["x_meas"][0, 3:5], setup.mounts[1].base.translation[:2] - 2.0)
