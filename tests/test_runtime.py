"""The distributed runtime (coforce.runtime): wire codec, link and proxies in-process, then real
processes over Zenoh on 127.0.0.1 (ports from the OS, every process stopped by its id, every
wait bounded)."""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import numpy as np
import pytest

from coforce.kinds.pipeline import run_scenario
from coforce.results.run_folder import read_trajectory
from coforce.runtime.link import FALLBACK_DAMPING, LocalLink, NetworkModel
from coforce.runtime.nodes import Remote
from coforce.runtime.wire import CMD, MEAS, Message, WireError, check_endpoint, decode, encode

zenoh = pytest.importorskip(
    "zenoh", reason="the distributed runtime needs eclipse-zenoh (pip install '.[runtime]')"
)


def _max_diff(a, b) -> float:
    assert set(a.signals) == set(b.signals) and len(a) == len(b)
    return max(float(np.nanmax(np.abs(a[k] - b[k]))) if a[k].size else 0.0 for k in a.signals)


# ----------------------------------------------------------------------------- no network
def test_wire_round_trip_is_bit_exact_and_rejects_garbage():
    rng = np.random.default_rng(0)
    m = Message(
        CMD,
        bytes(range(16)),
        3,
        123456789,
        0.123456789,
        {"tau": rng.standard_normal(6), "i:V": np.asarray(2.5), "i:H": rng.standard_normal((6, 6))},
        text='{"a": 1}',
    )
    d = decode(encode(m))
    assert (d.kind, d.run_id, d.robot, d.k, d.t, d.text) == (
        m.kind,
        m.run_id,
        m.robot,
        m.k,
        m.t,
        m.text,
    )
    assert d.arrays["i:V"].shape == () and all(
        np.array_equal(d.arrays[k], m.arrays[k]) for k in m.arrays
    )  # bit for bit
    for junk in (b"", b"hello", b"CFRC" + bytes(40), encode(m)[:-5]):
        with pytest.raises(WireError):
            decode(junk)
    with pytest.raises(WireError, match="tcp/HOST:PORT"):
        check_endpoint("127.0.0.1:7447", what="--listen")


def test_local_link_equals_the_plain_run_and_models_delay_and_loss(tmp_path):
    """The proxies over an in-process link are the plain run, bit for bit; a delay and a loss
    change the run (reproducibly, from the seed)."""
    plain = read_trajectory(
        run_scenario(
            "rigid-grasp-trapezoid", out_dir=tmp_path / "a", duration_s=0.3, figures=False
        ).folder
        / "trajectory.h5"
    )
    via = read_trajectory(
        run_scenario(
            "rigid-grasp-trapezoid",
            out_dir=tmp_path / "b",
            duration_s=0.3,
            figures=False,
            remote=Remote(lambda c: LocalLink(c)),
        ).folder
        / "trajectory.h5"
    )
    assert _max_diff(plain, via) == 0.0
    net = NetworkModel(delay_periods=(2,), loss=(0.0, 0.2), seed=5)
    runs = []
    for name in ("c", "d"):
        rem = Remote(lambda c: LocalLink(c, net=net))
        r = run_scenario(
            "rigid-grasp-trapezoid",
            out_dir=tmp_path / name,
            duration_s=0.3,
            figures=False,
            remote=rem,
        )
        runs.append((read_trajectory(r.folder / "trajectory.h5"), rem.link.report()))
    assert _max_diff(runs[0][0], runs[1][0]) == 0.0  # reproducible
    circle = read_trajectory(
        run_scenario(
            "rigid-grasp-circle", out_dir=tmp_path / "e", duration_s=0.3, figures=False
        ).folder
        / "trajectory.h5"
    )
    assert _max_diff(circle, runs[0][0]) > 1e-6  # and it does change the run
    lost = runs[0][1]["robots"][1]["lost_injected"]
    assert (
        0.2 * 301 - 4 * np.sqrt(301 * 0.16) < lost < 0.2 * 301 + 4 * np.sqrt(301 * 0.16)
    )  # binomial, 4σ


# ----------------------------------------------------------------------------- processes
#: a run's secret the test knows: its forger is an insider (a peer without it never connects,
#: tests/test_attacks.py)
INSIDER = "0123456789abcdef0123456789abcdef"


def _launch(tmp_path, name, **kw):
    from coforce.runtime.nodes import launch

    return launch(name, out_dir=tmp_path / "dist", timeout_s=120.0, **kw)


@pytest.mark.parametrize(
    "name,duration",
    [
        ("rigid-grasp-trapezoid", 0.3),
        ("cooperation-planar-explicit", 0.2),
        ("liu-arimoto-explicit", 0.1),
    ],
)
def test_lockstep_launch_reproduces_the_in_process_run(tmp_path, name, duration):
    rc, folder, logs = _launch(tmp_path, name, duration_s=duration)
    assert rc == 0 and folder is not None, (logs / "plant.log").read_text()[-2000:]
    ref = run_scenario(name, out_dir=tmp_path / "inproc", duration_s=duration, figures=False)
    assert (
        _max_diff(
            read_trajectory(ref.folder / "trajectory.h5"), read_trajectory(folder / "trajectory.h5")
        )
        <= 1e-9
    )
    rt = json.loads((folder / "runtime.json").read_text())
    meta = json.loads((folder / "meta.json").read_text())
    assert meta["status"] == "complete" and rt["mode"] == "lockstep"
    steps = int(round(duration / rt["period_s"])) + 1
    for i, r in enumerate(
        rt["robots"]
    ):  # decentralization on the wire: each process heard its own key only
        assert (
            r["sent"] == r["answered"] == steps and r["deadline_misses"] == 0 and r["fault"] is None
        )
        keys = r["controller"]["keys_seen"]
        assert list(keys) == [f"coforce/{rt['run_id']}/robot{i}/measurement"], keys
        assert r["controller"]["measurements"] == steps and r["controller"]["ignored"] == 0


def test_killed_controller_watchdog_fallback_and_kept_data(tmp_path):
    from coforce.runtime.wire import measurement_key, zenoh_config

    def kill_later(procs, ep, run_id):
        def go():  # listen to robot 1's measurements too; kill its controller 300 samples in
            seen = threading.Semaphore(0)
            s = zenoh.open(zenoh_config(listen=[], connect=[ep], secret=INSIDER))
            sub = s.declare_subscriber(measurement_key(run_id, 1), lambda _: seen.release())
            try:
                for _ in range(300):
                    if not seen.acquire(timeout=60):
                        return
                os.kill(procs[1].pid, signal.SIGKILL)
            finally:
                sub.undeclare()
                s.close()

        threading.Thread(target=go, daemon=True).start()

    rc, folder, logs = _launch(
        tmp_path,
        "rigid-grasp-trapezoid",
        duration_s=30.0,
        lockstep_timeout_s=0.5,
        on_started=kill_later,
        secret=INSIDER,
    )
    assert rc == 3 and folder is not None, (logs / "plant.log").read_text()[-2000:]
    meta = json.loads((folder / "meta.json").read_text())
    rt = json.loads((folder / "runtime.json").read_text())
    assert (
        meta["status"] == "aborted"
        and "robot 1" in meta["diagnosis"]
        and "cannot rejoin" in meta["diagnosis"]
    )
    fault = rt["robots"][1]["fault"]
    assert fault and "within 0.5 s" in fault["reason"] and rt["robots"][0]["fault"] is None
    tr = read_trajectory(folder / "trajectory.h5")
    t_f = fault["t_s"]
    assert (
        0.05 < t_f < 29.0 and abs(tr.t[-1] - (t_f + rt["fallback_s"])) < 2e-3
    )  # kept up to the end of the fallback
    after = tr.t >= t_f
    F1, v1 = tr["F"][after][:, 2:4], None
    # the fallback is pure damping on robot 1's own velocity: F = −b ẋ (coforce.runtime.link)
    from coforce.kinds.pipeline import load_and_build

    setup, _ = load_and_build("rigid-grasp-trapezoid")
    v1 = np.array(
        [setup.grasp.velocities(xc, vc)[1] for xc, vc in zip(tr["x_c"][after], tr["v_c"][after])]
    )
    assert np.allclose(F1, -FALLBACK_DAMPING * v1, atol=1e-9)
    assert np.all(np.isfinite(tr["x_c"])) and len(tr) > 100


def test_injected_delay_and_loss_equal_the_in_process_network_model(tmp_path):
    net = NetworkModel(delay_periods=(0, 3), loss=(0.1,), seed=7)
    rc, folder, logs = _launch(
        tmp_path,
        "rigid-grasp-circle",
        duration_s=0.3,
        net_args=["--delay", "1=3", "--loss", "0=0.1", "--net-seed", "7"],
    )
    assert rc == 0, (logs / "plant.log").read_text()[-2000:]
    rem = Remote(lambda c: LocalLink(c, net=net))
    ref = run_scenario(
        "rigid-grasp-circle", out_dir=tmp_path / "inproc", duration_s=0.3, figures=False, remote=rem
    )
    assert (
        _max_diff(
            read_trajectory(ref.folder / "trajectory.h5"), read_trajectory(folder / "trajectory.h5")
        )
        <= 1e-9
    )
    rt = json.loads((folder / "runtime.json").read_text())
    assert (
        rt["network_model"]["delay_periods"] == [0, 3, 0]
        and rt["robots"][0]["lost_injected"] == rem.link.stats[0].lost_injected > 0
    )
    assert rt["robots"][0]["held"] >= rt["robots"][0]["lost_injected"]


def test_messages_of_another_run_or_robot_are_ignored_and_counted(tmp_path):
    from coforce.runtime.wire import command_key, measurement_key, zenoh_config

    def forge(procs, ep, run_id):
        def go():  # once the run is going (100 samples seen), publish forged messages on the run's keys
            seen = threading.Semaphore(0)
            s = zenoh.open(zenoh_config(listen=[], connect=[ep], secret=INSIDER))
            sub = s.declare_subscriber(measurement_key(run_id, 0), lambda _: seen.release())
            try:
                for _ in range(100):
                    if not seen.acquire(timeout=60):
                        return
                rid = bytes.fromhex(run_id)
                bad = [
                    Message(CMD, bytes(16), 0, 5, 0.0, {"tau": np.zeros(2)}),  # another run's id
                    Message(CMD, rid, 1, 5, 0.0, {"tau": np.zeros(2)}),
                ]  # robot 1's command on robot 0's key
                for m in bad:
                    s.put(command_key(run_id, 0), encode(m))
                s.put(command_key(run_id, 0), b"not a coforce message")
                time.sleep(0.3)
            finally:
                sub.undeclare()
                s.close()

        threading.Thread(target=go, daemon=True).start()

    rc, folder, logs = _launch(
        tmp_path, "rigid-grasp-trapezoid", duration_s=3.0, on_started=forge, secret=INSIDER
    )
    assert rc == 0, (logs / "plant.log").read_text()[-2000:]
    rt = json.loads((folder / "runtime.json").read_text())
    assert rt["robots"][0]["ignored"] == 3 and rt["robots"][1]["ignored"] == 0
    assert all(
        r["controller"]["ignored"] == 0 for r in rt["robots"]
    )  # peers do not route: only the plant reaches a controller
    ref = run_scenario(
        "rigid-grasp-trapezoid", out_dir=tmp_path / "inproc", duration_s=3.0, figures=False
    )
    assert (
        _max_diff(
            read_trajectory(ref.folder / "trajectory.h5"), read_trajectory(folder / "trajectory.h5")
        )
        <= 1e-9
    )  # never acted on


def test_controller_node_ignores_foreign_measurements():
    """A fake plant sends robot 1's controller two foreign measurements, one of its own, and
    stop: it answers only its own, counts the others, and reports its keys."""
    from coforce.runtime.nodes import free_port, serve_controller
    from coforce.runtime.wire import BYE, STOP, command_key, measurement_key, zenoh_config

    ep, run_id = f"tcp/127.0.0.1:{free_port()}", "ab" * 16
    rid = bytes.fromhex(run_id)
    s = zenoh.open(zenoh_config(listen=[ep], connect=[]))
    got = []
    sub = s.declare_subscriber(
        command_key(run_id, 1), lambda smp: got.append(decode(smp.payload.to_bytes()))
    )
    out = {}
    th = threading.Thread(
        target=lambda: out.update(
            serve_controller(
                "rigid-grasp-trapezoid", robot=1, connect=ep, run_id=run_id, idle_timeout_s=20.0
            )
        ),
        daemon=True,
    )
    th.start()
    try:
        end = time.monotonic() + 60
        while not any(m.kind == 3 for m in got) and time.monotonic() < end:  # its HELLO
            time.sleep(0.05)
        y = {"q": np.array([0.1, 0.0]), "dq": np.zeros(2), "f": np.zeros(2)}
        for m in (Message(MEAS, bytes(16), 1, 0, 0.0, y), Message(MEAS, rid, 2, 0, 0.0, y)):
            s.put(measurement_key(run_id, 1), encode(m))
        time.sleep(0.3)
        s.put(measurement_key(run_id, 1), encode(Message(MEAS, rid, 1, 7, 0.0, y)))
        time.sleep(0.3)
        s.put(measurement_key(run_id, 1), encode(Message(STOP, rid, 1, 0, 0.0)))
        th.join(timeout=30)
    finally:
        sub.undeclare()
        s.close()
    assert not th.is_alive()
    cmds = [m for m in got if m.kind == CMD]
    assert [m.k for m in cmds] == [7] and any(m.kind == BYE for m in got)
    assert (
        out["ignored"] == 2
        and out["measurements"] == 1
        and list(out["keys_seen"]) == [measurement_key(run_id, 1)]
    )


def test_realtime_mode_paces_on_the_wall_clock_and_counts_misses(tmp_path):
    rc, folder, logs = _launch(
        tmp_path,
        "rigid-grasp-trapezoid",
        mode="realtime",
        duration_s=1.0,
        overrides=["control.period_s=0.004"],
        watchdog_periods=1000,
    )
    assert folder is not None, (logs / "plant.log").read_text()[-2000:]
    rt = json.loads((folder / "runtime.json").read_text())
    meta = json.loads((folder / "meta.json").read_text())
    assert rt["mode"] == "realtime" and meta["status"] == "complete"
    assert meta["wall_time_s"] >= 0.95  # paced: 1 s simulated took at least about 1 s
    assert rt["plant_step_us"]["median"] > 0 and rt["warm_up"] is not None
    assert set(rt["scheduling"]) == {"fifo_priority", "cpu", "slice"}
    for r in rt["robots"]:  # the controller says what held in its process too
        assert set(r["controller"]["scheduling"]) == {"fifo_priority", "cpu", "slice"}
    for r in rt["robots"]:
        assert (
            r["sent"] == 251
            and r["answered"] + r["deadline_misses"] == r["sent"]
            and r["rtt_median_us"] > 0
        )


@pytest.mark.parametrize(
    "argv,words",
    [
        (["launch", "rigid-grasp-centralized"], "every robot's force"),
        (["launch", "rigid-grasp-squeeze-id"], "supervisor's procedure"),
        (["launch", "rigid-grasp-trapezoid", "--mode", "fast"], "lockstep or realtime"),
        (["launch", "rigid-grasp-trapezoid", "--loss", "1=x"], "ROBOT=VALUE"),
        (["node", "plant", "rigid-grasp-trapezoid", "--run-id", "abc"], "32 hex digits"),
        (
            [
                "node",
                "plant",
                "rigid-grasp-trapezoid",
                "--run-id",
                "0" * 32,
                "--listen",
                "localhost",
            ],
            "tcp/HOST:PORT",
        ),
    ],
)
def test_bad_runtime_input_is_one_line(tmp_path, capsys, argv, words):
    from coforce.cli import main

    rc = main(argv + ["--out", str(tmp_path / "out")] if argv[0] == "launch" else argv)
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and words in err, err


def test_launch_command_prints_the_per_robot_summary(tmp_path, capsys):
    from coforce.cli import main

    rc = main(
        ["launch", "cooperation-planar-implicit", "--duration", "0.1", "--out", str(tmp_path)]
    )
    out = capsys.readouterr().out
    assert rc == 0, out
    assert (
        "complete (lockstep)" in out
        and "robot 0:" in out
        and "robot 1:" in out
        and "101/101 answered" in out
    )
    assert (tmp_path / "cooperation-planar-implicit" / "runtime.json").exists()


def test_nodes_started_by_hand_agree_on_the_run(tmp_path):
    """`coforce node plant` and `coforce node controller` as separate commands, no run id given:
    they derive the same one from the scenario as run."""
    import subprocess
    import sys

    from coforce.runtime.nodes import free_port

    ep = f"tcp/127.0.0.1:{free_port()}"
    base = [sys.executable, "-m", "coforce.cli", "node"]
    args = ["--duration", "0.1", "cooperation-planar-implicit"]
    procs = [
        subprocess.Popen(
            base + ["plant", "--listen", ep, "--out", str(tmp_path), *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    ]
    try:
        time.sleep(0.3)
        procs += [
            subprocess.Popen(
                base + ["controller", "--robot", str(i), "--connect", ep, *args],
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
            for i in range(2)
        ]
        out, _ = procs[0].communicate(timeout=120)
        assert procs[0].returncode == 0, out.decode()[-2000:]
        for p in procs[1:]:
            p.wait(timeout=30)
            assert p.returncode == 0
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=5)
    assert (
        json.loads((tmp_path / "cooperation-planar-implicit" / "meta.json").read_text())["status"]
        == "complete"
    )


def test_launch_stopped_early_leaves_the_plant_folder_interrupted_with_its_data(tmp_path):
    """When launch stops the nodes before the plant is done (here: its timeout), the plant gets
    SIGTERM first and writes what it has, marked "interrupted" (it used to be SIGKILLed and left a
    folder with no data, read as incomplete)."""
    from coforce.errors import CoforceError
    from coforce.runtime.nodes import launch

    with pytest.raises(CoforceError, match="did not finish"):
        launch("rigid-grasp-trapezoid", out_dir=tmp_path / "dist", timeout_s=6.0, duration_s=60.0)
    folder = tmp_path / "dist" / "rigid-grasp-trapezoid"
    meta = json.loads((folder / "meta.json").read_text())
    assert meta["status"] == "interrupted" and "SIGTERM" in meta["diagnosis"]
    tr = read_trajectory(folder / "trajectory.h5")
    assert len(tr) >= 50 and np.all(np.isfinite(tr["x_c"]))


def test_miss_runs_tell_one_long_stall_from_many_short_ones():
    from coforce.runtime.link import _runs

    assert _runs([]) == {"count": 0, "longest": []}
    r = _runs([3, 4, 5, 9, 20, 21], top=2)
    assert r == {"count": 3, "longest": [{"k": 3, "length": 3}, {"k": 20, "length": 2}]}
