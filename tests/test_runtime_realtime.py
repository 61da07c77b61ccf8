"""What keeps the distributed runtime's period (coforce.runtime.realtime, .pingpong, the codec):
pacing, the opt-in scheduling and its refusal, the desired motion solved ahead, GC, the floor.
No timing threshold is asserted: speed is the benchmark's (coforce bench)."""

from __future__ import annotations

import errno
import gc
import time

import numpy as np
import pytest

from coforce.runtime import realtime
from coforce.runtime.wire import CMD, Message, WireError, decode, encode
from coforce.trajectories.joint import ChunkedTrajectory


def test_sleep_until_never_returns_early():
    for dt in (0.0, 20e-6, 300e-6, 2e-3):
        deadline = time.perf_counter() + dt
        realtime.sleep_until(deadline)
        assert time.perf_counter() >= deadline
    realtime.sleep_until(time.perf_counter() - 1.0)  # already past: returns at once


def test_fifo_refused_is_one_line_and_the_node_runs_on(monkeypatch, capsys):
    def refuse(*a):
        raise PermissionError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(realtime.os, "sched_setscheduler", refuse)
    monkeypatch.setenv(realtime.FIFO_ENV, "50")
    monkeypatch.delenv(realtime.CPUS_ENV, raising=False)
    out = realtime.apply_scheduling(0, who="plant")
    err = capsys.readouterr().err.strip().splitlines()
    assert out == {"fifo_priority": None, "cpu": None}
    assert len(err) == 1 and "SCHED_FIFO refused" in err[0] and "normal scheduler" in err[0]
    monkeypatch.setenv(realtime.FIFO_ENV, "high")
    realtime.apply_scheduling(0, who="plant")
    assert "not a priority 1-99" in capsys.readouterr().err


def test_fifo_and_cores_from_the_environment(monkeypatch, capsys):
    calls = []
    monkeypatch.setattr(realtime.os, "sched_setscheduler", lambda pid, pol, p: calls.append(pol))
    monkeypatch.setattr(realtime.os, "sched_setaffinity", lambda pid, cpus: calls.append(cpus))
    monkeypatch.setenv(realtime.FIFO_ENV, "20")
    monkeypatch.setenv(realtime.CPUS_ENV, "1,0")
    # the plant on the first core, robot i's controller on entry i + 1, cycled
    got = [realtime.apply_scheduling(r, who="x")["cpu"] for r in (0, 1, 2)]
    assert got == [1, 0, 1] and calls.count(realtime.os.SCHED_FIFO) == 3
    assert {1} in calls and {0} in calls
    monkeypatch.setattr(
        realtime.os,
        "sched_setaffinity",
        lambda *a: (_ for _ in ()).throw(OSError(errno.EINVAL, "Invalid argument")),
    )
    assert realtime.apply_scheduling(0, who="plant")["cpu"] is None
    assert "cannot pin to core 1" in capsys.readouterr().err


def _rows(count, calls):
    """A deterministic 'solver' counting its solves: rows of a 2-joint motion of period 40."""

    def source():
        for k in range(count):
            calls[0] += 1
            a = 2 * np.pi * (k % 40) / 40
            yield np.array([np.sin(a), np.cos(a)]), np.array([a, 0.0]), np.zeros(2)

    return source


class _Law:
    """What warm_up reads of a law: its period and the trajectories it holds."""

    def __init__(self, desired, period_s):
        self.desired, self.period_s = desired, period_s


@pytest.mark.parametrize("period", [40, None])
def test_warm_up_solves_ahead_what_the_run_looks_up_and_the_numbers_are_the_same(period):
    dt, count = 0.01, 400
    calls, fresh_calls = [0], [0]
    traj = ChunkedTrajectory(dt, count, _rows(count, calls), f=np.ones(1), chunk=25, period=period)
    fresh = ChunkedTrajectory(dt, count, _rows(count, fresh_calls), f=np.ones(1), chunk=25)

    done = realtime.warm_up([_Law(traj, dt)], period_s=dt, duration_s=(count - 1) * dt)
    assert done["samples_looked_up"] > 0
    solved = calls[0]
    for k in range(count):  # what the run looks up: nothing left to solve, in order
        d, e = traj.at(k * dt), fresh.at(k * dt)
        assert all(np.array_equal(x, y) for x, y in zip((d.q, d.dq, d.ddq), (e.q, e.dq, e.ddq)))
    assert calls[0] == solved
    # periodic: the first period (and the chunk past it), not the whole run; else the whole run
    # (longer than the 4 chunks the trajectory keeps), each sample solved once
    assert solved <= period + 25 if period else solved == count


def test_warm_up_never_solves_past_the_run():
    calls = [0]
    traj = ChunkedTrajectory(0.01, 1000, _rows(1000, calls), f=np.ones(1), chunk=25)

    realtime.warm_up(
        [_Law(traj, 0.01)], period_s=0.01, duration_s=0.2
    )  # 21 samples: the first chunk
    assert calls[0] == 25


def test_quiet_gc_freezes_and_restores():
    assert gc.isenabled()
    with realtime.quiet_gc():
        assert not gc.isenabled() and gc.get_freeze_count() > 0
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_every_cut_message_is_a_wire_error():
    b = encode(
        Message(CMD, bytes(16), 1, 7, 0.5, {"tau": np.arange(6.0), "i:V": np.asarray(1.0)}, "{}")
    )
    assert decode(b).arrays["tau"].tolist() == list(range(6))
    for cut in range(len(b)):
        with pytest.raises(WireError):
            decode(b[:cut])


def test_zenoh_floor_pings_every_period():
    pytest.importorskip("zenoh", reason="the floor needs eclipse-zenoh")
    from coforce.runtime.pingpong import floor

    r = floor(0.3, rate_hz=1000.0, size=200)  # two processes on 127.0.0.1; the child is waited
    assert r["sent"] == 300 and 0.0 <= r["miss_rate"] <= 1.0
    assert r["rtt_median_us"] is not None and r["rtt_median_us"] > 0


_SLICE_PROBE = """
import ctypes, json, os, struct, sys, threading
from coforce.runtime import realtime
ev = threading.Event()
th = threading.Thread(target=ev.wait)
th.start()
nice = os.getpriority(os.PRIO_PROCESS, 0)
out = realtime.set_short_slice()
libc = ctypes.CDLL(None, use_errno=True)
got = []
for tid in sorted(int(t) for t in os.listdir("/proc/self/task")):
    b = ctypes.create_string_buffer(56)
    libc.syscall(315, tid, b, 56, 0)  # sched_getattr (x86_64)
    got.append(struct.unpack_from("<IIQiIQ", b.raw)[5])
ev.set()
th.join()
print(json.dumps({"out": out, "runtime_ns": got, "nice": [nice, os.getpriority(os.PRIO_PROCESS, 0)]}))
"""


@pytest.mark.parametrize(
    "env,want_us", [(None, realtime.SLICE_NS / 1000), ("0", None), ("250", 250.0)]
)
def test_short_slice_reaches_every_thread_and_can_be_turned_off(env, want_us):
    import json
    import os
    import platform
    import subprocess
    import sys

    if not sys.platform.startswith("linux") or platform.machine() != "x86_64":
        pytest.skip("the probe reads sched_getattr on x86-64 Linux")
    e = {k: v for k, v in os.environ.items() if k != realtime.SLICE_ENV}
    if env is not None:
        e[realtime.SLICE_ENV] = env
    r = subprocess.run(
        [sys.executable, "-c", _SLICE_PROBE], env=e, capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    if want_us is None:
        assert d["out"]["slice_us"] is None and d["out"]["threads"] == 0
        return
    if d["out"]["slice_us"] is None or not any(d["runtime_ns"]):
        pytest.skip(f"this kernel takes no slice for SCHED_OTHER ({d['out']})")
    assert d["out"] == {"slice_us": want_us, "threads": len(d["runtime_ns"])}
    assert d["nice"][0] == d["nice"][1]  # the nice value is left as it was
    assert d["runtime_ns"] == [int(want_us * 1000)] * len(d["runtime_ns"])  # both threads


def test_a_layout_read_before_decodes_the_same_and_a_new_one_is_parsed():
    from coforce.runtime import wire

    def msg(names, shapes, k):
        rng = np.random.default_rng(k)
        return Message(
            CMD, bytes(16), 1, k, 0.1 * k, {n: rng.normal(size=s) for n, s in zip(names, shapes)}
        )

    first = msg(("tau", "i:V", "i:M"), ((6,), (), (2, 3)), 1)
    again = msg(("tau", "i:V", "i:M"), ((6,), (), (2, 3)), 2)  # the same layout, other numbers
    other = msg(("tax", "i:W", "i:M"), ((6,), (), (3, 2)), 3)  # the same length, other layout
    assert len(encode(first)) == len(encode(again)) == len(encode(other))
    for m in (first, again, other, again):
        b = encode(m)
        got, ref = decode(b), wire._parse(b, *wire._HEAD.unpack_from(b, 0)[2:])
        assert (
            (got.k, got.t, list(got.arrays))
            == (m.k, m.t, list(m.arrays))
            == (ref.k, ref.t, list(ref.arrays))
        )
        for name, a in m.arrays.items():
            g = got.arrays[name]
            assert g.shape == a.shape and g.tobytes() == a.tobytes()  # bit for bit
            assert g.flags.writeable and g.flags.aligned
    b = bytearray(encode(again))
    b[wire._HEAD.size + 2] ^= 1  # a name's byte changed: not the layout seen, parsed again
    assert list(decode(bytes(b)).arrays)[0] != "tau"
