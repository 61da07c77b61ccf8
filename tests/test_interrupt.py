"""Stopping a long command never loses or corrupts what was done.

Real processes (``python -m coforce.cli``, nothing but files and 127.0.0.1) are stopped with
SIGINT, SIGTERM or SIGKILL by process id after a seeded random wait; every file they leave must
open and ``meta.json`` must tell the truth: "interrupted" with the samples up to the stop,
"complete" if the run finished first, or, after SIGKILL, "running" in the file and
"incomplete" through ``read_meta`` (its process is gone). ``coforce reproduce`` leaves finished
runs byte for byte as they were and, run again, skips them and re-runs the interrupted one.
Also: the output-folder safety checks (a folder that is not coforce's, an unwritable place, a
full disk during the final writes). Every process started here is bounded in time and killed
by its pid in a ``finally``.
"""

from __future__ import annotations

import errno
import json
import os
import random
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest

from coforce.cli import main
from coforce.results.run_folder import read_meta

RNG = random.Random(20261213)  # the waits before each signal: random, but the same on every run
ENV = dict(
    os.environ,
    PYTHONWARNINGS="ignore",
    MPLBACKEND="Agg",
    OMP_NUM_THREADS="1",
    OPENBLAS_NUM_THREADS="1",
)
EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}
SCENARIO, DURATION_S = (
    "liu-arimoto-explicit",
    30.0,
)  # about 1 s of simulation on the compiled inner loop (its first 2 s period solved, then held):
# long enough to be caught in it


def _default_sigint():
    signal.signal(
        signal.SIGINT, signal.SIG_DFL
    )  # a child of a backgrounded pytest would inherit SIGINT ignored


class Cli:
    """``python -m coforce.cli ARGS`` in the background; on leaving, killed (SIGKILL, by pid) if still alive."""

    def __init__(self, args: list[str], log: Path):
        self.args, self.log = [str(a) for a in args], log

    def __enter__(self):
        self.err = open(self.log, "w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "coforce.cli", *self.args],
            stdout=subprocess.DEVNULL,
            stderr=self.err,
            env=ENV,
            preexec_fn=_default_sigint,
        )
        return self

    def signal(self, sig) -> None:
        if self.proc.poll() is None:
            os.kill(self.proc.pid, sig)

    def wait(self, timeout: float = 60.0) -> int:
        return self.proc.wait(timeout=timeout)

    def __exit__(self, *exc):
        try:
            if self.proc.poll() is None:
                os.kill(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=10)
        finally:
            self.err.close()
        return False

    def stderr(self) -> str:
        return self.log.read_text()


def _wait_for(pred, timeout: float = 60.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    return False


def _running(folder: Path) -> bool:
    try:
        return json.loads((folder / "meta.json").read_text())["status"] == "running"
    except (OSError, ValueError, KeyError):
        return False


def _snapshot(folder: Path) -> dict:
    """Every file under ``folder``: (bytes, mtime in ns)."""
    return {
        str(p.relative_to(folder)): (p.read_bytes(), p.stat().st_mtime_ns)
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _check_files(folder: Path, duration_s: float | None = None) -> dict:
    """Every file left in a run folder opens; the status is truthful. Returns read_meta's view."""
    meta_file = json.loads((folder / "meta.json").read_text())
    meta = read_meta(folder)
    assert (
        meta_file["pid"] > 0
        and meta_file["host"]
        and meta_file["scenario_hash"]
        and meta_file["coforce_version"]
    )
    tomllib.loads((folder / "scenario.toml").read_text())
    if (folder / "metrics.json").exists():
        json.loads((folder / "metrics.json").read_text())
    for png in (folder / "figures").glob("*.png"):  # whole PNGs: signature first, IEND chunk last
        data = png.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[-12:-4] == b"\x00\x00\x00\x00IEND", png
    t = None
    if (folder / "trajectory.h5").exists():
        with h5py.File(folder / "trajectory.h5", "r") as h5:
            t = h5["t"][()]
            assert all(h5[k].shape[0] == len(t) for k in h5.keys())
            if "q" in h5:
                assert np.all(np.isfinite(h5["q"][()]))
    status = meta["status"]
    if status == "complete":
        assert (
            meta_file["status"] == "complete"
            and t is not None
            and (duration_s is None or abs(t[-1] - duration_s) < 1e-9)
        )
    elif status == "interrupted":
        assert "interrupted" in meta["diagnosis"]
        if t is not None:  # the samples up to the stop, every one of them
            # (all of them when the stop came after the last sample, while writing)
            assert np.all(np.diff(t) > 0) and (duration_s is None or t[-1] <= duration_s + 1e-9)
            if "simulated_s" in meta:
                assert t[-1] == pytest.approx(meta["simulated_s"])
            period = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
            assert len(t) == round(t[-1] / period) + 1
        else:
            assert "before the run's files were all written" in meta["diagnosis"]
    else:  # killed hard: the file still says running, its process is gone
        assert status == "incomplete" and meta_file["status"] == "running", meta
        assert str(meta_file["pid"]) in meta["diagnosis"] and "gone" in meta["diagnosis"]
    return meta


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_run_stopped_during_the_simulation(tmp_path, sig):
    out = tmp_path / "out"
    folder = out / SCENARIO
    with Cli(
        ["run", SCENARIO, "--out", out, "--duration", DURATION_S], tmp_path / "err.log"
    ) as cli:
        assert _wait_for(lambda: _running(folder)), cli.stderr()
        time.sleep(RNG.uniform(0.0, 0.8))
        cli.signal(sig)
        rc = cli.wait()
    meta = _check_files(folder, DURATION_S)
    if meta["status"] == "interrupted":
        assert rc == EXIT[sig], cli.stderr()
        assert ("SIGTERM" if sig == signal.SIGTERM else "Ctrl-C") in meta["diagnosis"]
        assert "interrupted" in cli.stderr() and "Traceback" not in cli.stderr()
    else:  # it finished before the signal came
        assert meta["status"] == "complete" and rc in (0, EXIT[sig])


def test_a_long_run_starts_at_once_and_stops_within_a_second(tmp_path):
    """A 600 s run does not solve its desired motion before it starts (it is solved in chunks as
    the run goes): it is stepping within seconds, and SIGINT ends the process within about a
    second, leaving the samples so far (interrupted, no figures)."""
    out = tmp_path / "out"
    folder = out / SCENARIO
    t0 = time.monotonic()
    with Cli(["run", SCENARIO, "--out", out, "--duration", 600], tmp_path / "err.log") as cli:
        assert _wait_for(lambda: _running(folder), timeout=60.0), cli.stderr()
        started = time.monotonic() - t0
        time.sleep(1.5)  # stepping
        t_sig = time.monotonic()
        cli.signal(signal.SIGINT)
        rc = cli.wait(timeout=30)
        stopped = time.monotonic() - t_sig
    meta = _check_files(folder, 600.0)
    assert rc == EXIT[signal.SIGINT] and meta["status"] == "interrupted", cli.stderr()
    assert 0 < meta["simulated_s"] < 600 and not list((folder / "figures").glob("*.png"))
    # bounds with room for a loaded 2-core machine (quiet: about 2 s to start, 0.3 s to stop;
    # before the chunked solve the start took more than 10 minutes)
    assert started < 20.0, f"started stepping after {started:.1f} s"
    assert stopped < 3.0, f"stopped {stopped:.2f} s after SIGINT"


def test_run_stopped_at_any_moment(tmp_path):
    """The signal lands anywhere: while importing, building, simulating or writing. Whatever is
    left is valid; nothing is left half-written."""
    out = tmp_path / "out"
    sig = RNG.choice([signal.SIGINT, signal.SIGTERM])
    with Cli(
        ["run", SCENARIO, "--out", out, "--duration", DURATION_S], tmp_path / "err.log"
    ) as cli:
        time.sleep(RNG.uniform(0.5, 4.0))
        cli.signal(sig)
        rc = cli.wait()
    assert rc in (0, EXIT[sig], -sig), (
        cli.stderr()
    )  # -sig: stopped before coforce's handler was installed
    if (out / SCENARIO / "meta.json").exists():
        _check_files(out / SCENARIO, DURATION_S)
        assert not list((out / SCENARIO).glob("*.tmp"))


def test_sigkill_leaves_a_folder_read_as_incomplete(tmp_path, capsys):
    out = tmp_path / "out"
    folder = out / SCENARIO
    with Cli(
        ["run", SCENARIO, "--out", out, "--duration", DURATION_S], tmp_path / "err.log"
    ) as cli:
        assert _wait_for(lambda: _running(folder)), cli.stderr()
        time.sleep(RNG.uniform(0.0, 0.5))
        cli.signal(signal.SIGKILL)
        cli.wait()
    meta = _check_files(folder, DURATION_S)
    if meta["status"] == "complete":
        pytest.skip("the run finished before SIGKILL")
    assert meta["status"] == "incomplete"
    assert main(["report", str(out), "--animate", "none"]) == 0
    html = (out / "report.html").read_text()
    assert "status <b>incomplete</b>" in html and "is gone" in html
    # a new run in the same folder replaces it and clears what the killed process left
    assert main(["run", SCENARIO, "--out", str(out), "--duration", "0.2"]) == 0
    assert read_meta(folder)["status"] == "complete"
    assert not list(folder.glob(".*")) and not list((folder / "figures").glob(".*"))


def test_reproduce_interrupted_keeps_finished_runs_and_resumes(tmp_path, capsys):
    out = tmp_path / "out"
    first, second = out / "liu-arimoto-implicit", out / "liu-arimoto-explicit"
    sig = RNG.choice([signal.SIGINT, signal.SIGTERM])
    args = [
        "reproduce",
        "liu-arimoto-implicit",
        "liu-arimoto-explicit",
        "--out",
        out,
        "--duration",
        DURATION_S,
        "--animate",
        "none",
    ]
    with Cli(args, tmp_path / "err.log") as cli:
        assert _wait_for(lambda: _running(second)), cli.stderr()  # the first run is finished
        before = _snapshot(first)
        time.sleep(RNG.uniform(0.0, 0.8))
        cli.signal(sig)
        rc = cli.wait()
    assert (
        read_meta(first)["status"] == "complete" and _snapshot(first) == before
    )  # untouched, byte for byte
    interrupted = _check_files(second, DURATION_S)["status"] == "interrupted"
    assert rc == EXIT[sig] if interrupted else rc in (0, 1, EXIT[sig]), cli.stderr()
    # run again: the finished run is skipped and read back, the interrupted one is run
    capsys.readouterr()
    assert main([str(a) for a in args]) in (0, 1)
    said = " ".join(capsys.readouterr().out.split())  # rich wraps long lines (tmp paths) at 150
    assert "liu-arimoto-implicit (skipped: complete" in said
    if interrupted:
        assert "liu-arimoto-explicit (re-running: " in said and "is interrupted" in said
    assert _snapshot(first) == before
    assert _check_files(second, DURATION_S)["status"] == "complete"
    assert (
        "liu-arimoto-implicit" in said and "claims hold" in said
    )  # the claims table, from the skipped run's metrics too
    # --fresh runs it again
    assert main(
        [
            "reproduce",
            "liu-arimoto-implicit",
            "--out",
            str(out),
            "--duration",
            str(DURATION_S),
            "--animate",
            "none",
            "--fresh",
        ]
    ) in (0, 1)
    assert "skipped" not in capsys.readouterr().out
    assert (
        json.loads((first / "meta.json").read_text())["started_utc"]
        >= json.loads(before["meta.json"][0])["started_utc"]
    )
    assert _snapshot(first)["meta.json"][1] != before["meta.json"][1]


def test_serial_sweep_interrupted_then_resumed(tmp_path, capsys):
    out = tmp_path / "out"
    args = [
        "sweep",
        SCENARIO,
        "--param",
        "gains.lam=0.005,0.01",
        "--set",
        "scenario.duration_s=4.0",
        "--serial",
        "--out",
        str(out),
    ]
    runs = out / "sweep-liu-arimoto-explicit-lam" / "runs"
    folders = lambda: sorted(runs.glob(f"*/{SCENARIO}"))  # noqa: E731
    with Cli(args, tmp_path / "err.log") as cli:
        assert _wait_for(lambda: any(_running(f) for f in folders())), cli.stderr()
        time.sleep(RNG.uniform(0.0, 0.5))
        cli.signal(signal.SIGINT)
        rc = cli.wait()
    states = {f.parent.name: _check_files(f, 4.0)["status"] for f in folders()}
    assert rc in (0, 130), cli.stderr()
    from coforce.sweep import SweepSpec, grid, parse_param

    order = [
        p["id"]
        for p in grid(
            SweepSpec(
                SCENARIO, [parse_param("gains.lam=0.005,0.01")], fixed=["scenario.duration_s=4.0"]
            )
        )
    ]
    ran = [i for i in order if i in states]
    assert ran == order[: len(ran)], (
        order,
        states,
    )  # the points in grid order, none started after the stop
    assert all(states[i] == "complete" for i in ran[:-1]), (
        states
    )  # only the last one started may be interrupted
    if rc == 0:
        assert [states[i] for i in ran] == ["complete"] * len(order), states
    done = {
        f.parent.name: _snapshot(f)
        for f in folders()  # finished and recorded in point.json: the sweep skips them
        if (f.parent / "point.json").exists()
        and json.loads((f.parent / "point.json").read_text())["status"] == "complete"
    }
    capsys.readouterr()
    assert main(args) == 0
    said = " ".join(capsys.readouterr().out.split())  # rich wraps long lines (tmp paths) at 150
    assert f"({len(done)} already done, {2 - len(done)} run" in said
    for f in folders():
        assert read_meta(f)["status"] == "complete"
        if f.parent.name in done:
            assert _snapshot(f) == done[f.parent.name]


def test_identification_stopped_keeps_the_experiments_done(tmp_path, capsys, monkeypatch):
    """Ctrl-C during the 4th squeeze-identification experiment: the three finished ones are in
    trajectory.h5 and metrics.json (their singular values), meta.json says interrupted, exit 130."""
    import coforce.identify.squeeze as sq

    real, calls = sq.steady_state, []

    def stop_at_fourth(*a, **k):
        calls.append(1)
        if len(calls) == 4:
            raise KeyboardInterrupt()
        return real(*a, **k)

    monkeypatch.setattr(sq, "steady_state", stop_at_fourth)
    assert (
        main(
            [
                "run",
                "rigid-grasp-squeeze-id",
                "--out",
                str(tmp_path),
                "--set",
                "identify.settle_s=0.3",
            ]
        )
        == 130
    )
    assert "interrupted" in capsys.readouterr().err
    folder = tmp_path / "rigid-grasp-squeeze-id"
    meta = read_meta(folder)
    assert (
        meta["status"] == "interrupted"
        and "experiment 4 of 45" in meta["diagnosis"]
        and meta["experiments"] == 3
    )
    with h5py.File(folder / "trajectory.h5") as f:
        g = f["g"][()]
        assert g.shape == (3, 6) and np.all(np.isfinite(g)) and np.all(np.abs(g) > 0)
        np.testing.assert_allclose(f["t"][()], [1, 2, 3])
    m = json.loads((folder / "metrics.json").read_text())
    assert (
        m["status"] == "interrupted" and m["squeeze_dim_estimated"] == 3
    )  # three infeasible setpoints already span N(Aᵀ)


def test_identification_stopped_in_the_first_experiment_keeps_an_empty_record(
    tmp_path, capsys, monkeypatch
):
    import coforce.identify.squeeze as sq

    def stop(*a, **k):
        raise KeyboardInterrupt()

    monkeypatch.setattr(sq, "steady_state", stop)
    assert main(["run", "rigid-grasp-squeeze-id", "--out", str(tmp_path)]) == 130
    folder = tmp_path / "rigid-grasp-squeeze-id"
    assert read_meta(folder)["status"] == "interrupted"
    with h5py.File(folder / "trajectory.h5") as f:
        assert f["g"].shape == (0, 6)


# ------------------------------------------------------------------------- output folder safety
def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def test_a_folder_coforce_did_not_make_is_not_overwritten(tmp_path, capsys):
    mine = tmp_path / SCENARIO
    mine.mkdir()
    (mine / "notes.txt").write_text("my own notes")
    (mine / "meta.json").write_text('{"author": "me"}')
    assert main(["run", SCENARIO, "--out", str(tmp_path), "--duration", "0.2"]) == 2
    err = _one_line(capsys)
    assert str(mine) in err and "not a coforce run folder" in err
    assert (
        sorted(p.name for p in mine.iterdir()) == ["meta.json", "notes.txt"]
        and (mine / "notes.txt").read_text() == "my own notes"
    )


def test_a_folder_killed_before_its_meta_landed_is_reused(tmp_path, capsys):
    """SIGKILL between mkdir and the rename of meta.json leaves only a staged temporary file: that
    folder is coforce's debris, so a rerun (or a resumed sweep) takes it, and removes the debris."""
    killed = tmp_path / SCENARIO
    killed.mkdir()
    (killed / ".meta.json.k3x9q2.tmp").write_text('{"coforce_ver')  # half a staged meta.json
    (killed / ".figures-ab12").mkdir()
    assert main(["run", SCENARIO, "--out", str(tmp_path), "--duration", "0.2"]) == 0, (
        capsys.readouterr().err
    )
    assert read_meta(killed)["status"] == "complete"
    assert not list(killed.glob(".*"))
    other = tmp_path / "other" / SCENARIO
    other.mkdir(parents=True)
    (other / ".meta.json.k3x9q2.tmp").write_text("x")
    (other / "notes.txt").write_text(
        "mine"
    )  # and something that is not coforce's: refused as before
    assert main(["run", SCENARIO, "--out", str(other.parent), "--duration", "0.2"]) == 2
    assert "not a coforce run folder" in _one_line(capsys)


def test_a_run_another_process_is_writing_is_refused(tmp_path, capsys):
    import socket

    from coforce.results.liveness import process_start_time

    busy = tmp_path / SCENARIO
    busy.mkdir()
    other = os.getppid()  # alive for as long as this test runs
    (busy / "meta.json").write_text(
        json.dumps(
            {
                "coforce_version": "0",
                "status": "running",
                "pid": other,
                "host": socket.gethostname(),
                "pid_start": process_start_time(other),
            }
        )
    )
    assert main(["run", SCENARIO, "--out", str(tmp_path), "--duration", "0.2"]) == 2
    assert f"process {other}" in _one_line(capsys)
    assert read_meta(busy)["status"] == "running"


def _no_build(monkeypatch):
    import coforce.kinds.pipeline

    def fail(*a, **k):
        raise AssertionError("the scenario was built although the output folder cannot be written")

    monkeypatch.setattr(coforce.kinds.pipeline, "load_and_build", fail)


def test_output_under_a_regular_file_fails_before_anything_runs(tmp_path, capsys, monkeypatch):
    _no_build(monkeypatch)
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    for cmd in (
        ["run", SCENARIO],
        ["reproduce", "liu-arimoto-implicit"],
        ["sweep", SCENARIO, "--param", "gains.lam=0.01", "--serial"],
    ):
        assert main([*cmd, "--out", str(blocker / "out")]) == 2, cmd
        err = _one_line(capsys)
        assert "a_file" in err and "is a file" in err, err


@pytest.mark.skipif(
    hasattr(os, "geteuid") and os.geteuid() == 0,
    reason="root ignores permissions (the regular-file case covers root)",
)
def test_unwritable_output_folder_fails_before_anything_runs(tmp_path, capsys, monkeypatch):
    _no_build(monkeypatch)
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        assert main(["run", SCENARIO, "--out", str(ro)]) == 2
        assert "not writable" in _one_line(capsys)
        assert main(["run", SCENARIO, "--out", str(ro / "deeper")]) == 2
        assert "not writable" in _one_line(capsys)
    finally:
        ro.chmod(0o700)


def test_full_disk_during_the_final_writes(tmp_path, capsys, monkeypatch):
    """trajectory.h5 cannot be written (ENOSPC): one line naming the file, exit 2; the other
    files are written, meta.json says aborted and why, no temporary file is left."""
    import coforce.results.run_folder as run_folder

    real = run_folder.h5py.File

    def full_disk(name, mode="r", *a, **k):
        if mode != "r":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(name))
        return real(name, mode, *a, **k)

    monkeypatch.setattr(run_folder.h5py, "File", full_disk)
    assert main(["run", SCENARIO, "--out", str(tmp_path), "--duration", "0.3"]) == 2
    err = _one_line(capsys)
    folder = tmp_path / SCENARIO
    assert f"{folder / 'trajectory.h5'}: cannot write: No space left on device" in err
    meta = read_meta(folder)
    assert (
        meta["status"] == "aborted"
        and "trajectory.h5" in meta["diagnosis"]
        and "No space left" in meta["diagnosis"]
    )
    assert (
        json.loads((folder / "metrics.json").read_text())["final_force_error_N"] is not None
    )  # what could be written is kept
    assert (folder / "figures" / "overview.png").exists()
    assert not (folder / "trajectory.h5").exists() and not list(folder.glob(".*"))


def test_atomic_write_interrupted_leaves_the_old_file(tmp_path):
    from coforce.results.atomic import atomic_write

    target = tmp_path / "metrics.json"
    target.write_text('{"old": 1}')

    def stopped(p: Path):
        p.write_text('{"new": ')
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, stopped)
    assert target.read_text() == '{"old": 1}' and [p.name for p in tmp_path.iterdir()] == [
        "metrics.json"
    ]


def test_reproduce_recognises_a_current_speed_study(tmp_path, monkeypatch):
    """The 40 s speed study is skipped on resume only if its folder is current: the hash
    reproduce expects is the one speed_study stores (its simulations stubbed out here)."""
    import coforce.studies as studies
    from coforce.reproduce import _speed_study_hash, reusable

    row = {
        "status": "complete",
        "max_force_deviation_N": 1.0,
        "final_load_position_error_m": 0.0,
        "rms_tracking_error_m": 0.0,
        "max_contact_angle_deg": 0.0,
        "final_squeeze_error_N": 0.0,
    }
    monkeypatch.setattr(
        studies, "_one", lambda scenario, mt, extra=None: {"move_time_s": mt, **row}
    )
    studies.speed_study(tmp_path)
    ok, why = reusable(tmp_path / "rigid-grasp-speed-study", _speed_study_hash(), ("study.json",))
    assert ok, why
