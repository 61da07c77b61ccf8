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
import uuid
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


# -- two runs racing for one folder ------------------------------------------------------------


def test_two_runs_racing_for_one_folder(tmp_path):
    """Two `coforce run`s of one scenario with different durations, started together into one
    --out, again and again: each folder left is one run's (scenario.toml, meta.json, the
    samples agree); a run that found the folder taken was refused in one line (exit 2)."""
    import tomllib

    from coforce.results.run_folder import scenario_hash

    rounds = int(os.environ.get("COFORCE_ATTACK_ROUNDS", "3"))
    for k in range(rounds):
        out = tmp_path / f"round{k}"
        procs = [
            _start(["run", SCENARIO, "--duration", d, "--out", out], tmp_path / f"err{k}-{i}.log")
            for i, d in enumerate(("0.3", "0.6"))
        ]
        try:
            rcs = [p.wait(timeout=120) for p in procs]
        finally:
            for p in procs:
                _stop(p)
        errs = [(tmp_path / f"err{k}-{i}.log").read_text() for i in range(2)]
        assert 0 in rcs and set(rcs) <= {0, 2}, (rcs, errs)
        for rc, err in zip(rcs, errs):
            if rc == 2:
                assert len(err.strip().splitlines()) == 1, err
                assert "is writing this run now" in err, err
        folder = out / SCENARIO
        raw = tomllib.loads((folder / "scenario.toml").read_text())
        meta = read_meta(folder)
        assert meta["status"] == "complete" and meta["scenario_hash"] == scenario_hash(raw)
        with h5py.File(folder / "trajectory.h5", "r") as h5:
            t_end = float(h5["t"][-1])
        assert abs(t_end - raw["scenario"]["duration_s"]) < 1e-9
        assert abs(meta["simulated_s"] - t_end) < 1e-9


# -- folders that are not coforce's ------------------------------------------------------------


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def _sweep_file(tmp_path: Path, name: str) -> Path:
    f = tmp_path / "s.toml"
    f.write_text(
        f'[sweep]\nname = {json.dumps(name)}\nscenario = "{SCENARIO}"\n'
        'set = ["scenario.duration_s=0.05"]\n\n[[param]]\nkey = "gains.gamma"\nvalues = [2.0]\n'
    )
    return f


@pytest.mark.parametrize("name", ["../../x", "/tmp/coforce-attack-abs", "a/b", "..", "-x", "a b"])
def test_sweep_name_cannot_leave_out(tmp_path, capsys, name):
    """A sweep's name is its folder under --out: one that would leave it (or is not a folder
    name) is refused in one line naming the field, and nothing is written anywhere."""
    from coforce.cli import main

    out, f = tmp_path / "a" / "b" / "out", _sweep_file(tmp_path, name)
    before = set(tmp_path.rglob("*"))
    assert main(["sweep", str(f), "--out", str(out), "--serial"]) == 2
    assert "sweep.name" in _one_line(capsys)
    assert set(tmp_path.rglob("*")) == before
    assert not Path("/tmp/coforce-attack-abs").exists()


def test_sweep_never_writes_into_a_foreign_folder(tmp_path, capsys):
    """An existing <out>/<sweep>/ with a user's sweep.json and a PNG: refused, left as it was."""
    from coforce.cli import main

    mine = tmp_path / "out" / "mine"
    (mine / "figures").mkdir(parents=True)
    (mine / "sweep.json").write_text('{"my": "data"}')
    (mine / "figures" / "plot.png").write_bytes(b"png")
    f = _sweep_file(tmp_path, "mine")
    assert main(["sweep", str(f), "--out", str(tmp_path / "out"), "--serial"]) == 2
    assert "not a coforce sweep" in _one_line(capsys)
    assert (mine / "sweep.json").read_text() == '{"my": "data"}'
    assert (mine / "figures" / "plot.png").read_bytes() == b"png"
    assert sorted(p.name for p in mine.rglob("*")) == ["figures", "plot.png", "sweep.json"]


@pytest.mark.parametrize("where", ["figures", "run folder"])
def test_symlinks_in_a_run_folder_are_never_followed(tmp_path, capsys, where):
    """A `figures` link inside a run folder (or the run folder itself a link) to a user's folder:
    the next run refuses in one line; the user's PNGs and GIFs are untouched."""
    from coforce.cli import main

    out = tmp_path / "out"
    args = ["run", SCENARIO, "--duration", "0.05", "--out", str(out)]
    assert main(args) == 0
    capsys.readouterr()
    user = tmp_path / "user-pictures"
    user.mkdir()
    (user / "holiday.png").write_bytes(b"png")
    (user / "cat.gif").write_bytes(b"gif")
    folder = out / SCENARIO
    if where == "figures":
        import shutil

        shutil.rmtree(folder / "figures")
        (folder / "figures").symlink_to(user, target_is_directory=True)
    else:
        import shutil

        shutil.rmtree(folder)
        folder.symlink_to(user, target_is_directory=True)
    assert main(args) == 2
    assert "symbolic link" in _one_line(capsys)
    assert sorted(p.name for p in user.iterdir()) == ["cat.gif", "holiday.png"]
    assert (user / "holiday.png").read_bytes() == b"png"


# -- what is written reads back ------------------------------------------------------------------

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_scalars = st.text() | st.integers(-(2**63), 2**63 - 1) | st.floats(allow_nan=False) | st.booleans()
_values = (
    _scalars
    | st.lists(_scalars, max_size=4)
    | st.dictionaries(st.text(min_size=1), _scalars, max_size=3)
)


@settings(max_examples=300, deadline=None)
@given(
    top=st.dictionaries(st.text(min_size=1), _scalars, max_size=3),
    table=st.dictionaries(st.text(min_size=1), _values, max_size=6),
    rows=st.lists(
        st.dictionaries(st.text(min_size=1), _scalars, min_size=1, max_size=3), max_size=2
    ),
)
def test_written_toml_reads_back(top, table, rows):
    """scenario.toml as written parses back to the same dict: every string (control characters,
    DEL, quotes, backslashes, any key) is escaped as TOML needs (a DEL was written raw)."""
    import tomllib

    from coforce.results.toml_writer import write_toml

    data = {**{k: v for k, v in top.items() if k not in ("t", "rows")}, "t": table}
    if rows:
        data["rows"] = rows
    assert tomllib.loads(write_toml(data)) == data


def test_set_with_del_writes_a_valid_scenario_file(tmp_path, capsys):
    """`--set 'scenario.description="a\\u007fb"'`: the folder's scenario.toml runs again."""
    from coforce.cli import main

    args = ["--duration", "0.05", "--out", str(tmp_path)]
    assert main(["run", SCENARIO, *args, "--set", 'scenario.description="a\\u007fb\\u0001c"']) == 0
    written = tmp_path / SCENARIO / "scenario.toml"
    assert main(["run", str(written), *args[:2], "--out", str(tmp_path / "again")]) == 0
    capsys.readouterr()


# -- corrupt content read back -------------------------------------------------------------------


@pytest.mark.parametrize("content", ["not json {", "[]", '"a string"'])
def test_report_with_a_broken_sweep_json(tmp_path, capsys, content):
    """A sweep folder whose sweep.json is not JSON, or not an object: the report is written and
    says the sweep cannot be read (it was a traceback, exit 1)."""
    from coforce.cli import main

    (tmp_path / "my-sweep").mkdir()
    (tmp_path / "my-sweep" / "sweep.json").write_text(content)
    assert main(["report", str(tmp_path), "--animate", "none"]) == 0
    capsys.readouterr()
    html = (tmp_path / "report.html").read_text()
    assert "my-sweep" in html and "its sweep.json cannot be read" in html


def test_reproduce_reruns_a_folder_with_broken_metrics(tmp_path, capsys):
    """A complete, current run folder whose metrics.json is ``[]``: reproduce runs it again
    (it raised AttributeError)."""
    from coforce.cli import main

    args = ["reproduce", "liu-arimoto-implicit", "--out", str(tmp_path), "--duration", "0.2"]
    args += ["--animate", "none"]
    assert main(args) in (0, 1)  # the claims need the full run
    folder = tmp_path / "liu-arimoto-implicit"
    (folder / "metrics.json").write_text("[]")
    capsys.readouterr()
    assert main(args) in (0, 1)
    out = " ".join(capsys.readouterr().out.split())
    assert "liu-arimoto-implicit (re-running: " in out and "unreadable" in out
    assert isinstance(json.loads((folder / "metrics.json").read_text()), dict)


@pytest.mark.parametrize(
    "value", ["2.0\n[sim]\ndt_s=1", "2.0\nmore = 3", "2.0\r\nx=1", '"""a\nb"""']
)
def test_set_takes_one_value(value):
    """`--set 'gains.gamma=2.0\\n[sim]\\ndt_s=1'` dropped what followed the first value: refused."""
    from coforce.errors import ScenarioError
    from coforce.scenarios.files import apply_overrides

    with pytest.raises(ScenarioError, match="one value expected"):
        apply_overrides({"gains": {"gamma": 1.0}}, [f"gains.gamma={value}"])


def test_a_too_long_name_writes_nothing(tmp_path, capsys):
    """A 300-character scenario name: refused in one line naming the field, before --out is
    made (it left an empty --out)."""
    from coforce.cli import main

    out = tmp_path / "out"
    rc = main(["run", SCENARIO, "--out", str(out), "--set", f"scenario.name={'a' * 300}"])
    assert rc == 2 and "scenario.name" in _one_line(capsys)
    assert not out.exists()


# -- the distributed runtime: messages with the right run id --------------------------------------

zenoh = pytest.importorskip("zenoh")


INSIDER = "fedcba9876543210fedcba9876543210"  # the run's secret, known to the injecting peer


def _inject(messages_of, *, after: int = 100, secret: str | None = INSIDER):
    """``on_started`` for coforce.runtime.nodes.launch: once the plant has sent ``after``
    measurements to robot 0, publish ``messages_of(run_id)`` ((key, bytes) pairs) from a peer
    of this test on 127.0.0.1."""
    import threading

    from coforce.runtime.wire import measurement_key, zenoh_config

    def on_started(procs, ep, run_id):
        def go():
            seen = threading.Semaphore(0)
            s = zenoh.open(zenoh_config(listen=[], connect=[ep], secret=secret))
            sub = s.declare_subscriber(measurement_key(run_id, 0), lambda _: seen.release())
            try:
                for _ in range(after):
                    if not seen.acquire(timeout=5 if secret is None else 60):
                        break  # without the secret it is never connected: it sends anyway
                if not after:
                    time.sleep(1.0)
                for key, payload in messages_of(run_id):
                    s.put(key, payload)
                time.sleep(0.3)
            finally:
                sub.undeclare()
                s.close()

        threading.Thread(target=go, daemon=True).start()

    return on_started


def _launch(tmp_path, duration_s: float = 2.0, **kw):
    from coforce.runtime.nodes import launch

    out = tmp_path / "dist"
    kw.setdefault("secret", INSIDER)  # the injecting peer is an insider unless a test says not
    return launch(
        "rigid-grasp-trapezoid", out_dir=out, timeout_s=120.0, duration_s=duration_s, **kw
    )


def test_malformed_messages_with_the_right_run_id_are_counted(tmp_path):
    """Commands without τ or with τ of another shape, HELLOs that are not JSON objects, a BYE
    that is not JSON, all with the run's id and robot 0's index: ignored and counted as
    malformed by the plant; the run completes with every sample (they stopped or crashed it)."""
    import numpy as np

    from coforce.runtime.wire import BYE, CMD, HELLO, Message, command_key, encode

    def messages(run_id):
        rid, key = bytes.fromhex(run_id), command_key(run_id, 0)
        bad = [
            Message(CMD, rid, 0, 150, 0.0, {"x": np.zeros(2)}),  # no tau
            Message(CMD, rid, 0, 150, 0.0, {"tau": np.zeros((2, 2))}),  # tau of another shape
            Message(HELLO, rid, 0, 0, 0.0, text="not json {"),
            Message(HELLO, rid, 0, 0, 0.0, text="[1, 2]"),
            Message(BYE, rid, 0, 0, 0.0, text="]["),
        ]
        return [(key, encode(m)) for m in bad]

    rc, folder, logs = _launch(tmp_path, duration_s=6.0, on_started=_inject(messages))
    assert rc == 0 and folder is not None, (logs / "plant.log").read_text()[-2000:]
    rt = json.loads((folder / "runtime.json").read_text())
    assert rt["robots"][0]["malformed"] == 5 and rt["robots"][1]["malformed"] == 0, json.dumps(
        rt["robots"][0]
    )[:600]
    # the controllers listen on nothing and Zenoh peers do not forward for others: a peer on the
    # plant's port cannot reach a controller at all
    assert all(r["controller"]["ignored"] == 0 for r in rt["robots"])
    assert read_meta(folder)["status"] == "complete"
    with h5py.File(folder / "trajectory.h5", "r") as h5:
        assert h5["t"].shape == (6001,)
    assert (folder / "logs" / "plant.log").is_file()  # the nodes' logs are kept with the run


def test_a_rogue_command_ends_the_run_aborted(tmp_path):
    """A peer that sends well-formed commands for robot 0 one step ahead (the right run id, a
    node id of its own): a fault of the run, which ends "aborted" naming the unexpected source
    (it drove the contact force to 148 N and the run ended "complete")."""
    import numpy as np

    from coforce.runtime.wire import CMD, Message, command_key, encode

    def messages(run_id):
        rid = bytes.fromhex(run_id)
        node = np.array([12345.0])
        return [
            (
                command_key(run_id, 0),
                encode(Message(CMD, rid, 0, k, 0.0, {"tau": np.full(2, 50.0), "node": node})),
            )
            for k in range(101, 400)
        ]

    # a long run: the injecting peer may connect late on a busy machine (Zenoh's retry backoff)
    rc, folder, logs = _launch(tmp_path, duration_s=8.0, on_started=_inject(messages))
    assert folder is not None, (logs / "plant.log").read_text()[-2000:]
    meta = read_meta(folder)
    assert rc != 0 and meta["status"] == "aborted", (rc, meta)
    assert "unexpected source" in meta["diagnosis"] and "node 12345" in meta["diagnosis"]


def test_a_peer_without_the_runs_secret_is_never_heard(tmp_path):
    """The 148 N attack from outside: a peer on the plant's port with the right run id but not
    the run's secret (coforce launch hands its nodes one; Zenoh's user/password authentication)
    sends commands one step ahead: none arrives, the run completes as if it were not there."""
    import numpy as np

    from coforce.runtime.wire import CMD, Message, command_key, encode

    def messages(run_id):
        rid = bytes.fromhex(run_id)
        return [
            (
                command_key(run_id, 0),
                encode(Message(CMD, rid, 0, k, 0.0, {"tau": np.full(2, 50.0)})),
            )
            for k in range(1, 2000)
        ]

    rc, folder, logs = _launch(
        tmp_path, on_started=_inject(messages, secret=None), secret=uuid.uuid4().hex
    )
    assert rc == 0 and folder is not None, (logs / "plant.log").read_text()[-2000:]
    rt = json.loads((folder / "runtime.json").read_text())
    assert rt["authenticated"] is True
    r0 = rt["robots"][0]
    assert r0["ignored"] == r0["malformed"] == 0 and r0["late"] == 0 and r0["fault"] is None, r0
    assert read_meta(folder)["status"] == "complete"


def test_a_second_controller_for_one_robot_is_refused(tmp_path):
    """A second `coforce node controller --robot 0` with the right run id, started mid-run: its
    HELLO is refused and logged (runtime.json), and its first command makes the run a fault
    ("aborted", never "complete")."""
    import subprocess

    def on_started(procs, ep, run_id):
        import threading

        def go():
            time.sleep(1.5)
            extra = subprocess.Popen(
                [sys.executable, "-m", "coforce.cli", "node", "controller", "--robot", "0",
                 "--connect", ep, "--run-id", run_id, "--set", "scenario.duration_s=20.0",
                 "rigid-grasp-trapezoid"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                env={**os.environ, "COFORCE_RUNTIME_SECRET": INSIDER},
            )  # fmt: skip
            procs["extra"] = extra

        threading.Thread(target=go, daemon=True).start()

    rc, folder, logs = _launch(tmp_path, duration_s=20.0, on_started=on_started)
    assert folder is not None, (logs / "plant.log").read_text()[-2000:]
    meta = read_meta(folder)
    if meta["status"] == "complete":  # the run ended before the second controller said hello
        pytest.skip("the run finished before the second controller connected (machine too fast)")
    assert meta["status"] == "aborted" and "unexpected source" in meta["diagnosis"], meta
    rt = json.loads((folder / "runtime.json").read_text())
    assert rt["robots"][0]["refused"] >= 1 and rt["robots"][0]["refused_controllers"]


def test_nodes_stop_when_their_launcher_is_killed(tmp_path):
    """SIGKILL of `coforce launch`: its plant and controllers stop within seconds (they ran on
    to the end in their own sessions)."""
    out, log = tmp_path / "out", tmp_path / "launch.log"
    proc = _start(
        ["launch", "rigid-grasp-trapezoid", "--duration", "60", "--mode", "realtime", "--out", out],
        log,
    )
    try:
        folder = out / "rigid-grasp-trapezoid"

        def running() -> bool:  # every node built and connected: the run is stepping
            try:
                return read_meta(folder)["status"] == "running"
            except (OSError, ValueError, KeyError):
                return False

        # (a node still building, e.g. compiling its kernels into a cold numba cache, answers
        # SIGTERM only when the compiler returns: the run's nodes are what this is about)
        end = time.monotonic() + 180
        while time.monotonic() < end and not running():
            time.sleep(0.1)
        assert running(), log.read_text()[-2000:]
        nodes = _children(proc.pid)
        assert len(nodes) >= 2, nodes
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        end = time.monotonic() + 15
        while time.monotonic() < end and any(_alive(p) for p in nodes):
            time.sleep(0.1)
        left = [p for p in nodes if _alive(p)]
        assert not left, f"nodes still running after their launcher died: {left}"
    finally:
        _stop(proc)
        for p in _children_by_cmd(str(out)):
            os.kill(p, signal.SIGKILL)


def _children(pid: int) -> list[int]:
    kids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    kids.append(int(d.name))
            except (OSError, ValueError, IndexError):
                pass
    return kids


def _children_by_cmd(needle: str) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if needle in (d / "cmdline").read_bytes().decode(errors="replace"):
                    out.append(int(d.name))
            except OSError:
                pass
    return out


def _alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_a_stop_while_animating_leaves_no_partial_gif(tmp_path, capsys, monkeypatch):
    """Ctrl-C while the report draws a run's GIF: no truncated GIF is left in the folder (an
    ``animation.tmp.gif`` was), the folder's files are as they were."""
    from matplotlib.animation import PillowWriter

    from coforce.cli import main
    from coforce.report.animate import animate_run

    assert main(["run", SCENARIO, "--duration", "0.2", "--out", str(tmp_path)]) == 0
    folder = tmp_path / SCENARIO
    before = sorted(p.name for p in (folder / "figures").iterdir())
    real = PillowWriter.grab_frame
    calls = {"n": 0}

    def stop_midway(self, **kw):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(self, **kw)

    monkeypatch.setattr(PillowWriter, "grab_frame", stop_midway)
    with pytest.raises(KeyboardInterrupt):
        animate_run(folder, frames=10)
    assert sorted(p.name for p in (folder / "figures").iterdir()) == before
    capsys.readouterr()


# -- bad URDFs -----------------------------------------------------------------------------------

_RRR = Path(__file__).resolve().parents[1] / "examples" / "assets" / "rrr_arm.urdf"


def _edited_urdf(tmp_path: Path, pattern: str, repl: str) -> Path:
    import re

    text, n = re.subn(pattern, repl, _RRR.read_text(), count=1)
    assert n == 1, pattern
    f = tmp_path / "arm.urdf"
    f.write_text(text)
    return f


@pytest.mark.parametrize(
    "pattern,repl,says",
    [
        (r'<mass value="[^"]*"', '<mass value="nan"', "mass value must be a finite number"),
        (r'<mass value="[^"]*"', '<mass value="abc"', "mass value must be a finite number"),
        (r'<mass value="[^"]*"', '<mass value="-2"', "mass value must be >= 0"),
        (r'ixx="[^"]*"', 'ixx="nan"', "ixx must be a finite number"),
        (r'ixx="[^"]*"', 'ixx="-5"', "not positive semi-definite"),
        (r'lower="[^"]*" upper="[^"]*"', 'lower="1" upper="-1"', "is above upper"),
    ],
)
def test_a_bad_urdf_is_one_line_naming_the_link(tmp_path, capfd, pattern, repl, says):
    """A URDF whose inertia or limits are not physical: one error naming the link (or joint)
    and the field, and nothing printed by urdfdom (it dropped a 17 kg link's inertia and the run
    ended "complete")."""
    from coforce.errors import ModelError
    from coforce.models.robot import Robot

    f = _edited_urdf(tmp_path, pattern, repl)
    with pytest.raises(ModelError, match=says) as e:
        Robot.from_urdf(f, "tip")
    assert str(f) in str(e.value) and ("link '" in str(e.value) or "joint '" in str(e.value))
    out, err = capfd.readouterr()
    assert not out.strip() and not err.strip(), (out, err)


def test_a_cyclic_urdf_is_one_line_and_quiet(tmp_path, capfd):
    """A URDF whose joints make a cycle: one error; urdfdom's own lines are not printed."""
    from coforce.errors import ModelError
    from coforce.models.robot import Robot

    text = _RRR.read_text().replace(
        "</robot>",
        '<joint name="loop" type="fixed"><parent link="tip"/><child link="column"/></joint>'
        "</robot>",
    )
    f = tmp_path / "cyclic.urdf"
    f.write_text(text)
    with pytest.raises(ModelError):
        Robot.from_urdf(f, "tip")
    out, err = capfd.readouterr()
    assert not err.strip() and not out.strip(), err


@pytest.mark.parametrize(
    "override,field",
    [
        ("gains.gamma=1e308", "gains.gamma"),
        ("gains.K_s=[1e308, 1, 1, 1, 1, 1]", "gains.K_s"),
        ("task.f_d_N=[1e308]", "task.f_d_N"),
    ],
)
def test_huge_gains_and_forces_are_refused(tmp_path, capsys, override, field):
    """γ = 1e308 or f_d = 1e308 passed validation and aborted at t = 0: refused in one line."""
    from coforce.cli import main

    rc = main(["run", SCENARIO, "--out", str(tmp_path), "--set", override])
    assert rc == 2 and field in _one_line(capsys)
    assert not (tmp_path / SCENARIO).exists()
