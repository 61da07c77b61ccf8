"""Numerical guards (coforce.sim.guards and the loops' stops): bad force readings never reach a
law, singular constraints and divergence stop the run with a diagnosis, the data is kept."""

from __future__ import annotations

import numpy as np
import pytest

from coforce.kinds.pipeline import load_and_build
from coforce.scenarios.library import library_path
from coforce.sim.grasp_simulate import simulate_grasp
from coforce.sim.guards import MAX_EVENTS, ReadingGuard
from coforce.sim.simulate import simulate


def _run_arm(name: str, over: list[str], duration: float = 1.0):
    setup, _ = load_and_build(str(library_path(name)), [f"scenario.duration_s={duration}", *over])
    res = simulate(
        setup.plant,
        setup.controller,
        q0=setup.q0,
        dq0=setup.dq0,
        duration_s=duration,
        desired=setup.desired,
        sensor=setup.sensor,
        tau_init=setup.tau_init,
        divergence_rad=setup.scenario.sim.divergence_rad,
        max_force_N=setup.scenario.sim.max_force_N,
    )
    return setup, res


def test_guard_unit_nan_inf_saturation_and_safe_values():
    g = ReadingGuard(2, range_N=50.0, max_bad_s=0.01)
    good = np.array([1.0, 2.0])
    assert g.check(0.0, good, np.zeros(2), 0) is good  # a good reading passes untouched
    out = g.check(0.001, np.array([np.nan, 1.0]), np.array([7.0, 8.0]), 1)
    np.testing.assert_array_equal(out, [7.0, 8.0])  # replaced by the setpoint
    np.testing.assert_array_equal(
        g.check(0.002, np.array([np.inf, 0.0]), None, 0), good
    )  # None: robot 0's last good reading
    np.testing.assert_array_equal(
        g.check(0.003, np.array([50.0, 0.0]), np.array([3.0, 3.0]), 0), [3.0, 3.0]
    )  # on the rail
    kinds = [(e["robot"], e["kind"]) for e in g.events]
    assert kinds == [
        (1, "force reading nan"),
        (0, "force reading inf"),
        (0, "force reading saturated"),
    ]
    assert g.events[0]["t_s"] == 0.001 and g.events[0]["reading"] == ["nan", 1.0]
    with pytest.raises(
        Exception, match="robot 0's force sensor failed: readings saturated since t = 0.002"
    ):
        for k in range(
            4, 20
        ):  # robot 0 has been bad since t = 0.002: 10 ms later it is a failed sensor
            g.check(k * 1e-3, np.array([99.0, 0.0]), np.zeros(2), 0)
    assert g.summary()["bad_force_readings"][0] >= 10
    # finite readings whose sum overflows are good, not "inf"
    big = np.array([1.7e308, 1.7e308])
    with np.errstate(over="ignore"):
        assert ReadingGuard(1).check(0.0, big, np.zeros(2)) is big


def test_guard_rows_vectorised_equals_one_by_one():
    rng = np.random.default_rng(3)
    f = rng.normal(size=(5, 2))
    safe = np.ones((5, 2))
    f_bad = f.copy()
    f_bad[3, 1] = np.nan
    a, b = ReadingGuard(5), ReadingGuard(5)
    np.testing.assert_array_equal(a.check_rows(0.1, f, safe), f)
    rows = a.check_rows(0.2, f_bad, safe)
    one = np.stack([b.check(0.2, f_bad[i], safe[i], i) for i in range(5)])
    np.testing.assert_array_equal(rows, one)
    np.testing.assert_array_equal(rows[3], safe[3])
    assert [e["robot"] for e in a.events] == [3]


def test_dropped_frames_hold_the_force_integral_and_the_run_completes():
    """Liu & Arimoto's explicit law with the sensor dropping 20 frames (NaN): during the gap the
    integral ΔF of (A20) holds (the safe command: the implicit law with a held feedforward), the
    torques stay finite, every bad sample is an event, and the force error recovers after it."""
    setup, res = _run_arm("liu-arimoto-explicit", ["sensor.dropout_s=[[0.50, 0.52]]"])
    tr = res.trajectory
    assert res.status == "complete", res.diagnosis
    t = tr.t
    gap = (t >= 0.50 - 1e-9) & (t < 0.52 - 1e-9)
    assert gap.sum() == 20 and np.all(
        np.isnan(tr["f_meas"][gap])
    )  # the raw readings are logged as they were
    dF = tr["dF"][:, 0]  # ΔF at the start of each sample
    i0, i1 = np.flatnonzero(gap)[[0, -1]]
    assert np.all(dF[i0 : i1 + 2] == dF[i0])  # held through the gap (no update from a non-force)
    assert dF[i0 - 1] != dF[i0] and dF[i1 + 2] != dF[i1 + 1]  # and integrating before and after
    assert np.all(np.isfinite(tr["tau"]))
    g = res.guards
    assert g["bad_force_readings"] == [20] and len(g["events"]) == 20
    assert g["events"][0]["t_s"] == pytest.approx(0.50) and g["events"][0]["robot"] == 0
    err = np.abs(tr["f"][:, 0] - tr["f_d"][:, 0])
    assert err[-1] < 0.1  # recovered


def test_a_failed_sensor_stops_the_run_with_a_diagnosis_and_the_data_kept():
    setup, res = _run_arm("liu-arimoto-explicit", ["sensor.dropout_s=[[0.30, 0.90]]"])
    assert res.status == "aborted"
    assert "force sensor failed: readings nan since t = 0.3 s" in res.diagnosis
    tr = res.trajectory
    assert tr.t[-1] == pytest.approx(
        0.30 + 0.05 - 1e-3, abs=1.5e-3
    )  # max_bad_s = 50 ms of bad samples, then stop
    assert np.all(np.isfinite(tr["q"])) and len(tr) == len(tr["q"])


def test_saturated_sensor_is_detected():
    """A sensor whose range (8 N) is below the setpoint (10 N) reads its rail: not a force."""
    _, res = _run_arm("liu-arimoto-explicit", ["sensor.range_N=8.0"], duration=0.5)
    assert res.status == "aborted" and "readings saturated" in res.diagnosis
    assert res.guards["events"][0]["kind"] == "force reading saturated"
    assert np.nanmax(np.abs(res.trajectory["f_meas"])) == 8.0  # clipped at the rail


def test_divergence_of_the_contact_force_stops_the_run():
    _, res = _run_arm(
        "liu-arimoto-explicit", ["sim.max_force_N=9.0"], duration=0.5
    )  # f ≈ 10 N from the start
    assert (
        res.status == "aborted"
        and "diverged: contact force" in res.diagnosis
        and "q = [" in res.diagnosis
    )
    assert len(res.trajectory) >= 1


def test_singular_constraint_in_the_loop_stops_with_time_state_and_condition():
    """A plane whose normal turns, at t = 0.2 s, into the one direction the arm cannot move its
    tool along (the left null vector of J_v at a singular pose) would make the KKT solve divide by
    zero: the loop stops with the diagnosis instead, data up to then kept."""
    from coforce.models import Robot, Surface
    from coforce.sim.plant import ConstrainedPlant

    arm = Robot.from_builtin("puma560")
    d = arm.new_data()
    q = np.array([0.0, 0.3, -1.5708, 0.0, 0.0, 0.0])
    from scipy.optimize import minimize_scalar

    def smin(q3):
        return np.linalg.svd(
            arm.terms(d, np.array([0.0, 0.3, q3, 0, 0, 0]), np.zeros(6), dynamics=False).J_v,
            compute_uv=False,
        )[-1]

    q[2] = minimize_scalar(smin, bounds=(-2.5, -0.5), method="bounded", options={"xatol": 1e-12}).x
    rt = arm.terms(d, q, np.zeros(6), dynamics=False)
    U, S, _ = np.linalg.svd(rt.J_v)
    n_sing, p0 = U[:, -1], rt.p_WE.copy()
    n_ok = U[:, 0]

    class Turning(Surface):  # φ = n(t)·(x − p0), n from a movable direction to the immovable one
        m = 1

        def _n(self, t):
            s = min(1.0, t / 0.2)
            n = (1 - s) * n_ok + s * n_sing
            return n / np.linalg.norm(n)

        def phi(self, x, t):
            return np.array([self._n(t) @ (np.asarray(x) - p0)])

    class Hold:  # holds the arm still with gravity compensation
        period_s = 1e-3

        def initial_memory(self):
            return None

        def step(self, t, y, m, /, *, want_info=False):
            from coforce.signals import NO_INFO, Command, Step

            return Step(
                Command(tau=arm.terms(arm.new_data(), y.q, y.dq).G - 5.0 * y.dq), m, NO_INFO
            )

    plant = ConstrainedPlant(arm, Turning())
    res = simulate(plant, Hold(), q0=q, dq0=np.zeros(6), duration_s=0.5)
    assert res.status == "aborted", res.diagnosis
    assert (
        "rank-deficient" in res.diagnosis
        and "cond(J_v)" in res.diagnosis
        and "q = [" in res.diagnosis
    )
    t_stop = float(res.diagnosis.split("t = ")[1].split(" s")[0])
    assert 0.1 < t_stop <= 0.2 + 1e-9 and len(res.trajectory) >= 100


def test_rigid_grasp_dropout_holds_each_robots_squeeze_integral():
    setup, _ = load_and_build(
        str(library_path("rigid-grasp-trapezoid")),
        ["scenario.duration_s=2.0", "sensor.dropout_s=[[1.0, 1.03]]"],
    )
    sc = setup.scenario
    res = simulate_grasp(
        setup.plant,
        setup.controller,
        plan=setup.plan,
        duration_s=2.0,
        f_des=setup.f_des,
        clock_offsets_s=setup.offsets,
        sensor=setup.sensor,
        divergence_m=sc.sim.divergence_m,
        max_force_N=sc.sim.max_force_N,
    )
    assert res.status == "complete", res.diagnosis
    n = setup.grasp.n
    assert res.guards["bad_force_readings"] == [30] * n
    assert sorted({e["robot"] for e in res.guards["events"]}) == list(range(n))
    assert all(np.isfinite(res.trajectory["F"]).ravel())


def test_event_log_is_bounded():
    g = ReadingGuard(1, max_bad_s=10.0)
    for k in range(MAX_EVENTS + 50):
        g.check(k * 1e-3, np.array([np.nan]), np.zeros(1))
    s = g.summary()
    assert (
        len(s["events"]) == MAX_EVENTS
        and s["events_dropped"] == 50
        and s["bad_force_readings"] == [MAX_EVENTS + 50]
    )


def test_run_folder_records_the_sensor_events(tmp_path):
    """`coforce run` with dropped frames: meta.json lists each event (time, robot, kind) and the
    run is complete; with a dead sensor it is aborted, the diagnosis says why, the data is kept."""
    import json

    from coforce.cli import main

    assert (
        main(
            [
                "run",
                "liu-arimoto-explicit",
                "--out",
                str(tmp_path),
                "--duration",
                "0.8",
                "--set",
                "sensor.dropout_s=[[0.4, 0.41]]",
            ]
        )
        == 0
    )
    meta = json.loads((tmp_path / "liu-arimoto-explicit" / "meta.json").read_text())
    assert meta["status"] == "complete" and meta["bad_force_readings"] == [10]
    ev = meta["sensor_events"]
    assert (
        len(ev) == 10
        and ev[0]["t_s"] == pytest.approx(0.4)
        and ev[0]["robot"] == 0
        and ev[0]["kind"] == "force reading nan"
    )
    assert (
        main(
            [
                "run",
                "rigid-grasp-trapezoid",
                "--out",
                str(tmp_path),
                "--duration",
                "1.0",
                "--set",
                "sensor.dropout_s=[[0.5, 0.7]]",
            ]
        )
        == 3
    )  # 200 ms of NaN: a failed sensor
    meta = json.loads((tmp_path / "rigid-grasp-trapezoid" / "meta.json").read_text())
    assert meta["status"] == "aborted" and "force sensor failed" in meta["diagnosis"]
    from coforce.results.run_folder import read_trajectory

    tr = read_trajectory(tmp_path / "rigid-grasp-trapezoid" / "trajectory.h5")
    assert tr.t[-1] == pytest.approx(0.549, abs=2e-3) and set(
        e["robot"] for e in meta["sensor_events"]
    ) == {0, 1, 2}
