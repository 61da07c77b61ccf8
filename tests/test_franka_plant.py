"""The Franka plant's own logic without a robot (coforce.sim.franka): the robot's force estimate
mapped onto the constraint, the observer's estimate, the safety checks and the cycle's timing,
on a stand-in for libfranka's control handle that replays states."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from coforce.errors import NumericalError
from coforce.models.surfaces import TiltingPlane
from coforce.sim.franka import FrankaOptions, FrankaPlant

pytest.importorskip("franky_sim", reason="the FR3 model comes with franky-sim (the franka extra)")


@pytest.fixture(scope="module")
def fr3():
    from coforce.models.zoo import load_model

    return load_model("fr3")


def _state(q, dq, ms, F=(0.0,) * 6):
    return SimpleNamespace(
        q=list(q), dq=list(dq), O_F_ext_hat_K=list(F), time=SimpleNamespace(to_sec=lambda: ms / 1e3)
    )


class _Ctrl:
    """readOnce replays the given states; writeOnce keeps the commands written."""

    def __init__(self, states):
        self.states, self.written, self.finished = list(states), [], []

    def readOnce(self):
        return self.states.pop(0), None

    def writeOnce(self, cmd):
        self.written.append(np.array(cmd.tau_J))
        self.finished.append(cmd.motion_finished)


def _plant(fr3, surface, *, source="observer", states=()):
    p = FrankaPlant(
        fr3, surface, FrankaOptions(force_source=source), q_hold=np.zeros(7), f_hold=np.zeros(1)
    )
    p._ctrl = _Ctrl(states)
    p._fr = SimpleNamespace(Torques=lambda tau: SimpleNamespace(tau_J=tau, motion_finished=False))
    p.t0_ms = 0
    return p


def test_the_robots_wrench_is_read_on_the_surface_normal(fr3):
    """O_F_ext_hat_K = F on the robot: the constraint force is ∇φ·F/|∇φ|², whatever F's
    tangential part (the plane's normal tilted by α(0))."""
    surf = TiltingPlane(center=(0.5, 0.0, 0.3))
    q = np.array(
        fr3.model.referenceConfiguration if False else [0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785]
    )
    n, _, _ = surf.normal(0.0)
    t = np.cross(n, [0.0, 1.0, 0.0])
    F = 7.0 * n + 3.0 * t / np.linalg.norm(t)
    p = _plant(fr3, surf, source="robot", states=[_state(q, np.zeros(7), 0, [*F, 0, 0, 0])])
    s = p._read()
    (y,) = p.observe(s, 0.0)
    assert y.f == pytest.approx([7.0], abs=1e-9)
    # the robot's gravity is taken out of what is sent: τ − g(q)
    tau = np.arange(7.0)
    tr = p.truth(s, 0.0, [tau])
    g = pin.computeGeneralizedGravity(fr3.model, fr3.new_data(), q)
    np.testing.assert_allclose(tr["tau_sent"], tau - g, atol=1e-12)


def test_missed_cycles_and_the_period_come_from_the_robots_clock(fr3):
    q = np.array([0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785])
    states = [_state(q, np.zeros(7), ms) for ms in (10, 11, 14)]
    p = _plant(fr3, TiltingPlane(center=(0.5, 0.0, 0.3)), states=states)
    s = p._read()
    p.observe(s, 0.0)
    s = p.advance(s, [np.zeros(7)], 0.0, 1e-3)
    assert s.missed == 0 and s.period_ms > 0
    p.observe(s, 1e-3)
    s = p.advance(s, [np.zeros(7)], 1e-3, 1e-3)
    assert s.missed == 2 and p._t(s) == pytest.approx(0.014)  # the law reads the robot's time
    assert len(p._ctrl.written) == 2


@pytest.mark.parametrize(
    "change, message",
    [
        ({"tau_sent": np.array([0, 0, 0, 0, 13.0, 0, 0])}, "torque limit: joint 5"),
        ({"dq": np.array([0, 0, 2.5, 0, 0, 0, 0])}, "joint velocity limit: joint 3"),
        ({"f_meas": np.array([75.0])}, "contact force limit"),
        ({"phi": np.array([0.02])}, "constraint lost"),
        ({"missed": 11.0}, "missed cycles"),
    ],
)
def test_each_safety_limit_stops_the_run_with_its_reason(fr3, change, message):
    p = _plant(fr3, TiltingPlane(center=(0.5, 0.0, 0.3)))
    ok = {
        "tau_sent": np.zeros(7),
        "dq": np.zeros(7),
        "f_meas": np.array([10.0]),
        "phi": np.array([1e-4]),
        "missed": 0.0,
        "t_robot": 1.25,
    }
    p.check(ok, 1.25)  # within every limit
    with pytest.raises(NumericalError, match=message):
        p.check({**ok, **change}, 1.25)


def test_the_safe_stop_damps_then_ends_the_torque_loop(fr3):
    """stop_s of damping-only torques −D q̇ (what is sent: the robot adds gravity), then one
    command with motion_finished; a second call does nothing."""
    q = np.array([0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785])
    dq = np.array([0.5, -0.2, 0.1, 0.3, -0.4, 0.2, 0.1])
    n = int(round(FrankaOptions().stop_s * 1000))
    p = _plant(
        fr3, TiltingPlane(center=(0.5, 0.0, 0.3)), states=[_state(q, dq, k) for k in range(n + 2)]
    )
    p._read()
    ctrl = p._ctrl
    p.safe_stop()
    assert len(ctrl.written) == n + 1 and ctrl.finished == [False] * n + [True]
    np.testing.assert_allclose(ctrl.written[0], -p.D * dq, atol=1e-6)
    np.testing.assert_allclose(ctrl.written[-1], 0.0, atol=1e-6)
    p.safe_stop()
    assert len(ctrl.written) == n + 1


def test_reproduce_skips_the_franka_scenarios_without_the_extra_and_says_why(monkeypatch):
    import builtins

    from coforce import reproduce

    real_import = builtins.__import__

    def no_franka(name, *a, **k):
        if name.split(".")[0] in ("pylibfranka", "franky_sim"):
            raise ImportError(name)
        return real_import(name, *a, **k)

    names = [
        "franka-explicit-tilting-plate",
        "franka-implicit-tilting-plate",
        "liu-arimoto-explicit",
    ]
    assert reproduce.missing_extras(names) == {}  # installed here
    monkeypatch.setattr(builtins, "__import__", no_franka)
    why = reproduce.missing_extras(names)
    assert set(why) == set(names[:2])
    assert why[names[0]] == ("skipped: needs pylibfranka and franky-sim (pip install '.[franka]')")


def test_the_claims_a_reproduction_skips_are_counted(monkeypatch):
    """Without the franka extra, the Franka scenarios' claims are the ones not checked: counted
    from their files, named with the install line the README uses."""
    import tomllib

    from coforce import reproduce
    from coforce.scenarios.library import library_path

    monkeypatch.setattr(reproduce, "extra_installed", lambda extra: extra != "franka")
    names = reproduce.paper_scenarios()
    franka = [
        n
        for n in names
        if tomllib.loads(library_path(n).read_text())["scenario"]["paper"].get("extra") == "franka"
    ]
    want = sum(len(tomllib.loads(library_path(n).read_text())["claims"]) for n in franka)
    assert len(franka) == 3 and want > 0
    assert reproduce.unchecked_claims(names) == [("franka", want, franka)]
    monkeypatch.setattr(reproduce, "extra_installed", lambda extra: True)
    assert reproduce.unchecked_claims(names) == []


def test_the_report_says_which_claims_were_not_checked(tmp_path, monkeypatch):
    """`coforce report` on a folder without the Franka runs, the franka extra missing: the top
    of report.html says how many claims were not checked and the install line; with the runs
    there (or the extra installed) it says nothing of the kind."""
    from coforce import reproduce
    from coforce.cli import main

    monkeypatch.setattr(reproduce, "extra_installed", lambda extra: extra != "franka")
    (tmp_path / "out").mkdir()
    assert main(["report", str(tmp_path / "out"), "--animate", "none"]) == 0
    page = (tmp_path / "out" / "report.html").read_text()
    ((_, count, names),) = reproduce.unchecked_claims(reproduce.paper_scenarios())
    assert f"{count} claims not checked ({len(names)} scenarios skipped" in page
    assert "pip install '.[franka]'" in page
    monkeypatch.setattr(reproduce, "extra_installed", lambda extra: True)
    assert main(["report", str(tmp_path / "out"), "--animate", "none"]) == 0
    assert "claims not checked" not in (tmp_path / "out" / "report.html").read_text()
