"""Attacks on the promises of the README's "When things go wrong", kept as tests: each is what
a hostile user tried, and what must happen instead of a crash, a lie or a lost file.

Processes are started as ``python -m coforce.cli``, bounded in time and killed by process id;
disks are real tmpfs mounts (skipped with the reason where mounting is not allowed).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest

from coforce.results.run_folder import read_meta

ENV = dict(os.environ, PYTHONWARNINGS="ignore", MPLBACKEND="Agg", OMP_NUM_THREADS="1")
SCENARIO = "liu-arimoto-explicit"
EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}


def _default_sigint():
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(args, log: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "coforce.cli", *map(str, args)],
        stdout=subprocess.DEVNULL,
        stderr=open(log, "w"),
        env=ENV,
        preexec_fn=_default_sigint,
    )


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)


# -- a full disk -------------------------------------------------------------------------


@pytest.fixture
def small_disk(tmp_path):
    """A tmpfs of a given size, mounted under tmp_path; unmounted after the test."""
    mounts = []

    def make(size: str) -> Path:
        m = tmp_path / f"disk-{size}"
        m.mkdir()
        r = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(m)],
            capture_output=True,
            text=True,
        )
        if r.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip() or 'not allowed'})")
        mounts.append(m)
        return m

    yield make
    for m in mounts:
        subprocess.run(["umount", "-l", str(m)], capture_output=True)


@pytest.mark.parametrize("size", ["12k", "64k", "200k", "900k"])
def test_full_disk_during_the_run_files(small_disk, tmp_path, size):
    """A disk that fills while the run's files are written: exit 2, one line naming the file,
    no traceback, no crash; meta.json says "aborted" where it could be written. (A disk large
    enough for every file: the run completes, and its files read back.)"""
    disk = small_disk(size)
    log = tmp_path / "err.log"
    proc = _start(["run", SCENARIO, "--duration", "2", "--out", disk / "out"], log)
    try:
        rc = proc.wait(timeout=120)
    finally:
        _stop(proc)
    err = log.read_text()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    if rc == 0:
        folder = disk / "out" / SCENARIO
        assert read_meta(folder)["status"] == "complete" and not err
        with h5py.File(folder / "trajectory.h5", "r") as h5:
            assert h5["t"].shape == (2001,)
        return
    assert rc == 2, (rc, err[-2000:])
    assert "Traceback" not in err and "Segmentation" not in err, err[-2000:]
    assert len(lines) == 1 and "No space left on device" in lines[0], err
    assert str(disk / "out") in lines[0]  # names the file (or the folder) it could not write
    meta_file = disk / "out" / SCENARIO / "meta.json"
    if meta_file.exists():
        meta = json.loads(meta_file.read_text())
        assert meta["status"] in ("aborted", "running"), meta
        if meta["status"] == "running":  # its last update did not fit either: shown incomplete
            assert read_meta(meta_file.parent)["status"] == "incomplete"


# -- signals timed to the final writes -------------------------------------------------------


def _wait_for_file(folder: Path, names: tuple[str, ...], timeout: float = 90.0) -> str | None:
    """Poll (fast) until an entry of ``folder`` starts with one of ``names``; its name."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            for e in os.scandir(folder):
                if e.name.startswith(names):
                    return e.name
        except FileNotFoundError:
            pass
        time.sleep(0.0005)
    return None


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("target", ["trajectory.h5", "metrics.json"])
def test_signal_during_the_final_writes_keeps_the_samples(tmp_path, sig, target):
    """A SIGINT or SIGTERM sent the moment the run starts writing ``target`` (its staged file
    appears): the write finishes, every sample is kept, the run ends "interrupted" with the
    signal's exit code, and nothing is printed from inside a library's callback."""
    out, log = tmp_path / "out", tmp_path / "err.log"
    folder = out / SCENARIO
    proc = _start(["run", SCENARIO, "--duration", "2", "--out", out], log)
    try:
        seen = _wait_for_file(folder, (f".{target}", target))
        assert seen, log.read_text()[-2000:]
        os.kill(proc.pid, sig)
        rc = proc.wait(timeout=60)
    finally:
        _stop(proc)
    err = log.read_text()
    assert "Traceback" not in err and "Exception ignored" not in err, err[-2000:]
    meta = read_meta(folder)
    assert rc == EXIT[sig] and meta["status"] == "interrupted", (rc, meta, err[-1000:])
    with h5py.File(folder / "trajectory.h5", "r") as h5:
        assert h5["t"].shape == (2001,) and abs(h5["t"][-1] - 2.0) < 1e-9
    assert json.loads((folder / "metrics.json").read_text())["status"] in (
        "interrupted",
        "complete",  # the signal came while metrics.json itself was written
    )
    assert not [e for e in os.listdir(folder) if e.endswith(".tmp")]


def test_deferred_signal_is_taken_after_the_block():
    """coforce.interrupts.deferred: inside, the signal is recorded, not raised; check() raises."""
    from coforce import interrupts

    with interrupts.handling():
        with interrupts.deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.01)  # the handler runs: it records and returns
            assert interrupts.requested() == "SIGTERM"
        with pytest.raises(interrupts.Terminated):
            interrupts.check()
    assert interrupts.requested() is None  # restored on leaving handling()
