"""The same controller on a Franka FR3 through libfranka, against franky-sim (a simulator of the
robot's own protocol) started on loopback: a run's data against the simulator's own truth, and
the two ways a run can be cut short (its controller process killed, Ctrl-C) ending in a safe stop
with the data kept. Needs the franka extra (pylibfranka, franky-sim); every process a test
starts is stopped by its process id."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

pytest.importorskip("pylibfranka", reason="needs the franka extra: pip install '.[franka]'")
pytest.importorskip("franky_sim", reason="needs the franka extra: pip install '.[franka]'")

# real time: these run one after the other in one worker
pytestmark = pytest.mark.xdist_group("franka")

SCENARIO = "franka-explicit-tilting-plate"
#: a whole test's bound: start (about 8 s: two processes, the build, the preload) and the run
BOUND_S = 120.0


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _at_rest(z) -> bool:
    """The robot stands still at the end of franky-sim's record: no joint moved more than 1 mrad
    over its last 0.3 s (positions: franky-sim's own position hold, which takes over from a
    dropped client, chatters one joint's velocity at its torque limit without moving it)."""
    q = z["q"][:, 0]
    return float(np.max(np.abs(q[-1] - q[-300]))) < 1e-3


def _read(folder: Path) -> dict:
    with h5py.File(folder / "trajectory.h5") as h5:
        return {k: h5[k][()] for k in h5}


def test_a_run_matches_the_simulators_own_truth(tmp_path):
    """One second on the tilting plate: the client's joint signals are the server's at the same
    robot time (the data are aligned), the observer's estimate is the simulator's contact force
    within 0.6 N RMS, the law holds the force and the circle, the simulator's process is gone."""
    from coforce.kinds.pipeline import run_scenario

    r = run_scenario(SCENARIO, out_dir=tmp_path, duration_s=1.0, figures=True)
    assert r.status == "complete", r.diagnosis
    meta = json.loads((r.folder / "meta.json").read_text())
    fm = meta["franka"]
    assert fm["simulator"] == "franky-sim" and fm["hosts"][0].startswith("127.")
    assert fm["robot"]["force_source"] == "observer"  # franky-sim leaves O_F_ext_hat_K zero
    assert fm["robot"]["safe_stop"] == "damping, then motion finished"
    assert not _alive(fm["server_pid"]) and not any(_alive(p) for p in fm["controller_pids"])
    tr = _read(r.folder)
    assert len(tr["t"]) == 1001
    np.testing.assert_allclose(tr["q"], tr["q_server"], atol=1e-6)  # float32 on the wire
    m = r.metrics
    assert m["truth_aligned_fraction"] == 1.0
    assert m["estimate_error_rms_N"] < 0.6
    assert m["force_error_rms_late_N"] < 1.0 and m["min_contact_force_late_N"] > 0.0
    assert m["path_error_rms_late_m"] < 0.01 and m["model_vs_server_tool_max_m"] < 1e-3
    # franky-sim paces its steps at 1 ms: no faster (how much slower is the machine's, measured
    # in metrics.json and the report, not asserted here)
    assert m["period_median_ms"] > 0.9
    assert m["compute_median_us"] > 0 and np.all(np.isfinite(tr["compute_us"]))
    assert (r.folder / "franky_truth.npz").is_file() and (
        r.folder / "figures" / "overview.png"
    ).is_file()
    from coforce.report.html import write_report

    page = write_report(tmp_path, animate="none").read_text()
    assert "timing of the 1 kHz loop: period median" in page and "through libfranka" in page


def _start(
    tmp_path: Path, duration: float | None, scenario: str = SCENARIO, robots: int = 1
) -> tuple[subprocess.Popen, Path]:
    """`coforce run` in a session of its own (as a terminal's foreground job); its stderr to a
    file the test watches for the lines that say the robots are under torque control."""
    err = tmp_path / "stderr.txt"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "from coforce.cli import entry; entry()",
            "run",
            scenario,
            *([] if duration is None else ["--duration", str(duration)]),
            "--out",
            str(tmp_path / "out"),
        ],
        stdout=subprocess.DEVNULL,
        stderr=open(err, "wb"),
        start_new_session=True,
    )
    deadline = time.monotonic() + BOUND_S
    while err.read_text(errors="replace").count("under torque control") < robots:
        if proc.poll() is not None or time.monotonic() > deadline:
            os.killpg(proc.pid, signal.SIGKILL) if proc.poll() is None else None
            raise AssertionError(f"the run did not start: {err.read_text()[-2000:]}")
        time.sleep(0.1)
    return proc, err


def _children(pid: int) -> list[tuple[int, str]]:
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except (OSError, ValueError, IndexError):
            continue
        if ppid == pid:
            out.append((int(d.name), cmd))
    return out


def _finish(proc: subprocess.Popen) -> int:
    try:
        return proc.wait(timeout=BOUND_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        raise


def _kill(proc: subprocess.Popen) -> None:
    """What a test started and did not see end: its whole group, by process id."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)


@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGSTOP])
def test_a_dead_or_hung_controller_ends_in_a_stop_with_the_data_kept(tmp_path, signum):
    """The controller process killed mid-run (its connection closes: franky-sim drops it and
    holds the robot, as a real FR3 stops on a lost connection) or hung (connected but silent:
    franky-sim's watchdog stops the robot with damping, as a real FR3's communication reflex
    would, and coforce kills the hung process after 2 s). Either way the run is `aborted`
    naming the controller, the rows it sent before are in trajectory.h5, and the robot stands
    still at the end."""
    proc, _ = _start(tmp_path, 6.0)
    try:
        time.sleep(1.5)  # the loop runs
        ctrl = [p for p, cmd in _children(proc.pid) if "spawn_main" in cmd]
        assert len(ctrl) == 1, _children(proc.pid)
        os.kill(ctrl[0], signum)
        rc = _finish(proc)
    finally:
        _kill(proc)
    folder = tmp_path / "out" / SCENARIO
    meta = json.loads((folder / "meta.json").read_text())
    assert rc == 3 and meta["status"] == "aborted", meta
    what = "died" if signum == signal.SIGKILL else "stopped answering"
    assert f"controller process {what}" in meta["diagnosis"], meta["diagnosis"]
    tr = _read(folder)
    assert 500 < len(tr["t"]) < 6001  # the rows sent every 50 ms up to the kill
    z = np.load(folder / "franky_truth.npz")
    torque, stopped = z["torque_mode"][:, 0], z["stopped"][:, 0]
    on = np.flatnonzero(torque)
    if signum == signal.SIGKILL:
        assert not stopped.any() and not torque[-1]  # dropped: the server holds the robot
        end = on[-1]  # the last step under torque control
    else:
        assert stopped[-1] and not stopped[on[0]]  # the watchdog took over
        end = int(np.argmax(stopped))  # its first step
    assert np.max(np.abs(z["dq"][end - 30 : end - 20, 0])) > 0.05  # it was moving
    assert _at_rest(z)
    assert not _alive(meta["franka"]["server_pid"])
    assert not any(_alive(p) for p in meta["franka"]["controller_pids"])


@pytest.mark.parametrize("how", ["SIGINT to the group", "SIGTERM to coforce"])
def test_a_stop_request_ends_in_the_safe_stop_with_the_data_kept(tmp_path, how):
    """Ctrl-C (SIGINT to the whole foreground group, as a terminal sends it) or SIGTERM to coforce
    alone: the controller sends damping-only torques, then ends the torque loop; the run is
    `interrupted` with its samples, and the robot stands still (the watchdog was not needed)."""
    proc, _ = _start(tmp_path, 6.0)
    try:
        time.sleep(2.5)  # the preload (0.5 s), then about 2 s of the loop
        if how.startswith("SIGINT"):
            os.killpg(proc.pid, signal.SIGINT)
        else:
            os.kill(proc.pid, signal.SIGTERM)
        rc = _finish(proc)
    finally:
        _kill(proc)
    folder = tmp_path / "out" / SCENARIO
    meta = json.loads((folder / "meta.json").read_text())
    assert meta["status"] == "interrupted", meta
    assert rc == (130 if how.startswith("SIGINT") else 143)
    assert meta["franka"]["robot"]["safe_stop"] == "damping, then motion finished"
    tr = _read(folder)
    assert 500 < len(tr["t"]) < 6001  # the rows up to the stop (fewer on a busy machine)
    z = np.load(folder / "franky_truth.npz")
    assert not z["stopped"][:, 0].any()  # stopped by its controller, not by the watchdog
    assert _at_rest(z)
    assert not _alive(meta["franka"]["server_pid"])


def test_a_robot_given_by_host_runs_without_a_simulator_of_coforces(tmp_path):
    """`--host` (franka.host): coforce starts no simulator and t = 0 is preload_s after the
    first state under torque control, as on a real FR3. Here the robot is a franky-sim this test
    starts itself: the run completes on the estimate alone (no server truth in the folder), and
    its t = 0 and the simulator's own (which moves the plate) agree to the millisecond."""
    from coforce.kinds.pipeline import load_and_build, run_scenario
    from coforce.sim.franka_server import spec_json

    setup, _ = load_and_build(SCENARIO, ["scenario.duration_s=1.0"])
    spec = {**setup.job.server, "folder": str(tmp_path), "parent_pid": os.getpid()}
    (tmp_path / "spec.json").write_text(spec_json(spec))
    server = subprocess.Popen(
        [sys.executable, "-m", "coforce.sim.franka_server", str(tmp_path / "spec.json")],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + BOUND_S
        while not (tmp_path / "ready.json").is_file():
            assert server.poll() is None and time.monotonic() < deadline, "franky-sim did not start"
            time.sleep(0.05)
        host = json.loads((tmp_path / "ready.json").read_text())["hosts"][0]
        r = run_scenario(
            SCENARIO,
            out_dir=tmp_path / "out",
            duration_s=1.0,
            overrides=[f'franka.host="{host}"'],
            figures=False,
        )
    finally:
        server.send_signal(signal.SIGTERM)
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait(timeout=5)
    assert r.status == "complete", r.diagnosis
    meta = json.loads((r.folder / "meta.json").read_text())
    assert meta["franka"]["simulator"] is None and meta["franka"]["hosts"] == [host]
    assert not (r.folder / "franky_truth.npz").exists()
    tr = _read(r.folder)
    assert np.all(np.isnan(tr["f"])) and r.metrics["truth_aligned_fraction"] == 0.0
    late = tr["t"] > 0.5
    assert abs(np.mean(tr["f_meas"][late, 0]) - 10.0) < 0.5  # the law holds its estimate at f_d
    server_t0 = json.loads((tmp_path / "start.json").read_text())["t0_ms"]
    assert abs(meta["franka"]["robot"]["t0_ms"] - server_t0) <= 1


def test_two_fr3_identify_then_move_the_box(tmp_path):
    """franka-dual-box whole: two controller processes per session (the identification, then
    the move), each with its own connection to its own robot address; the robots' own grasp
    positions are franky-sim's grasp points (the alignment of the two clocks and the world
    axes), the identified direction is the contact line, and the scenario's claims hold."""
    from coforce.kinds.pipeline import run_scenario
    from coforce.reproduce import check_claims

    r = run_scenario("franka-dual-box", out_dir=tmp_path)
    assert r.status == "complete", r.diagnosis
    fm = json.loads((r.folder / "meta.json").read_text())["franka"]
    for session in ("identification", "move"):
        s = fm[session]
        assert s["simulator"] == "franky-sim" and len(set(s["hosts"])) == 2
        assert len(set(s["controller_pids"])) == 2 and not any(map(_alive, s["controller_pids"]))
        assert not _alive(s["server_pid"])
        for i in (1, 2):
            assert s[f"robot{i}"]["force_source"] == "observer"
            assert s[f"robot{i}"]["safe_stop"] == "damping, then motion finished"
    tr = _read(r.folder)
    assert np.max(np.abs(tr["x"] - tr["x_meas"])) < 2e-3  # model vs franky-sim's kinematics
    assert np.all(np.diff(tr["t"]) > 0) and tr["held"].sum() < 0.01 * tr["held"].size
    for name in ("identification.json", "franky_truth.npz", "identification_franky_truth.npz"):
        assert (r.folder / name).is_file(), name
    failed = [c for c in check_claims(r, {}) if not c.passed]
    assert not failed, [(c.id, c.measured, c.op, c.reference) for c in failed]


def test_a_dead_controller_of_two_stops_both_arms_with_the_data_kept(tmp_path):
    """franka-dual-box, one controller process killed during the identification: the run is
    `aborted` naming that robot and the identification, the other arm's controller was told to
    stop and ended in its safe stop, the rows of both sent before are in trajectory.h5, no
    move session was started, and every process is gone."""
    proc, _ = _start(tmp_path, None, "franka-dual-box", robots=2)
    try:
        time.sleep(2.0)
        ctrl = sorted(p for p, cmd in _children(proc.pid) if "spawn_main" in cmd)
        assert len(ctrl) == 2, _children(proc.pid)
        os.kill(ctrl[1], signal.SIGKILL)
        rc = _finish(proc)
    finally:
        _kill(proc)
    folder = tmp_path / "out" / "franka-dual-box"
    meta = json.loads((folder / "meta.json").read_text())
    assert meta["status"] == "aborted" and rc == 3, meta
    assert "identification" in meta["diagnosis"] and "controller process died" in meta["diagnosis"]
    fm = meta["franka"]
    assert "move" not in fm
    ident = fm["identification"]
    dead = ident["controller_pids"].index(ctrl[1]) + 1
    other = 3 - dead
    assert f"robot {dead}'s controller" in meta["diagnosis"]
    assert ident[f"robot{other}"]["safe_stop"] == "damping, then motion finished"
    tr = _read(folder)
    assert len(tr["t"]) > 500 and np.all(np.isfinite(tr["f"]))
    assert not _alive(ident["server_pid"]) and not any(map(_alive, ident["controller_pids"]))
