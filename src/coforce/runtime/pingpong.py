"""The middleware's floor: a bare Zenoh ping-pong between two processes on loopback, paced like
the plant (coforce.runtime.realtime.sleep_until at t₀ + k·T, the answer awaited until
t₀ + (k+1)·T, the same session settings, scheduler slice and hand-off from Zenoh's thread), with
messages of about the plant's size and nothing else: no simulation, no law, no codec.

``python -m coforce.runtime.pingpong --seconds 2`` prints one JSON line (miss rate, round trip
median / p99 / max); :func:`floor` runs it from Python (the benchmark)."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time

import numpy as np

from coforce.runtime.realtime import (
    apply_scheduling,
    quiet_gc,
    set_short_slice,
    set_timer_slack,
    sleep_until,
)
from coforce.runtime.wire import zenoh_config

__all__ = ["floor", "ping", "pong"]

_PING, _PONG = "coforce/floor/ping", "coforce/floor/pong"
_STOP = (2**63 + 1).to_bytes(8, "little")  # the pinger is done


def pong(connect: str, *, idle_s: float = 5.0) -> None:
    """Answer every ping with its own bytes until the pinger is silent for ``idle_s``."""
    import zenoh

    apply_scheduling(1, who="pong")
    set_timer_slack()
    last, stop = [time.monotonic()], threading.Event()
    s = zenoh.open(zenoh_config(listen=[], connect=[connect]))
    pub = s.declare_publisher(_PONG)

    def cb(sample):
        last[0] = time.monotonic()
        b = sample.payload.to_bytes()
        if b[:8] == _STOP:
            stop.set()
        else:
            pub.put(b)

    sub = s.declare_subscriber(_PING, cb)
    set_short_slice()  # every thread, Zenoh's included, as the nodes do
    try:
        while time.monotonic() - last[0] < idle_s and not stop.wait(0.05):
            pass
    finally:
        sub.undeclare()
        s.close()


def ping(listen: str, *, seconds: float, rate_hz: float = 1000.0, size: int = 200) -> dict:
    """Ping at ``rate_hz`` for ``seconds`` once the ponger answers (30 s at most); the answer of
    ping k is awaited until the next ping's instant, else it is a miss."""
    import zenoh

    sched = apply_scheduling(0, who="ping")
    set_timer_slack()
    T = 1.0 / rate_hz
    s = zenoh.open(zenoh_config(listen=[listen], connect=[]))
    pub = s.declare_publisher(_PING)
    cv, got = threading.Condition(), {}

    def cb(sample):
        now = time.perf_counter()
        b = sample.payload.to_bytes()
        with cv:
            got[int.from_bytes(b[:8], "little")] = now
            cv.notify_all()

    sub = s.declare_subscriber(_PONG, cb)
    sched = {**sched, "slice": set_short_slice()}  # every thread, as the nodes do
    pad = bytes(max(0, size - 8))
    try:
        end = time.monotonic() + 30.0  # the ponger connects
        probe = (2**63).to_bytes(8, "little") + pad
        with cv:
            while 2**63 not in got:
                if time.monotonic() > end:
                    raise RuntimeError("no answer from the pong process within 30 s")
                pub.put(probe)
                cv.wait(timeout=0.05)
        n = int(round(seconds * rate_hz))
        rtt, misses, late_start = [], 0, 0
        with quiet_gc():
            t0 = time.perf_counter() + 0.01
            for k in range(n):
                due = t0 + k * T
                if time.perf_counter() > due + T:
                    late_start += 1
                sleep_until(due)
                sent = time.perf_counter()
                pub.put(k.to_bytes(8, "little") + pad)
                deadline = max(due, sent) + T
                with cv:
                    while k not in got:
                        left = deadline - time.perf_counter()
                        if left <= 0:
                            break
                        cv.wait(timeout=left)
                    at = got.pop(k, None)
                if at is None:
                    misses += 1
                else:
                    rtt.append(at - sent)
    finally:
        pub.put(_STOP + pad)
        time.sleep(0.02)
        sub.undeclare()
        s.close()
    r = np.asarray(rtt) * 1e6
    return {
        "rate_hz": rate_hz,
        "seconds": seconds,
        "message_bytes": size,
        "sent": n,
        "miss_rate": misses / max(1, n),
        "late_start": late_start,
        "rtt_median_us": float(np.median(r)) if r.size else None,
        "rtt_p99_us": float(np.percentile(r, 99)) if r.size else None,
        "rtt_max_us": float(r.max()) if r.size else None,
        "scheduling": sched,
    }


def floor(seconds: float, *, rate_hz: float = 1000.0, size: int = 200) -> dict:
    """Ping and pong in two child processes on 127.0.0.1, each in a session of its own as
    ``coforce launch`` starts the nodes (so the scheduler treats them alike, and the caller's
    scheduling is never changed by the opt-in environment); both are stopped by their ids."""
    from coforce.runtime.nodes import free_port

    ep = f"tcp/127.0.0.1:{free_port()}"
    mod = [sys.executable, "-m", "coforce.runtime.pingpong", "--endpoint", ep]
    env = {**os.environ}
    kids = []
    try:
        kids.append(
            subprocess.Popen(
                mod
                + ["--seconds", repr(float(seconds)), "--rate", repr(float(rate_hz))]
                + ["--size", str(int(size))],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                env=env,
                start_new_session=True,
            )
        )
        kids.append(
            subprocess.Popen(
                mod + ["--pong"],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                env=env,
                start_new_session=True,
            )
        )
        out, err = kids[0].communicate(timeout=60 + 2 * seconds)
        if kids[0].returncode != 0:
            raise RuntimeError(f"the ping process failed: {err.decode()[-2000:]}")
        return json.loads(out.decode().strip().splitlines()[-1])
    finally:
        for p in kids:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)


def main(argv=None) -> None:
    a = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    a.add_argument("--pong", action="store_true", help="be the answering process")
    a.add_argument("--endpoint", default=None, help="tcp/127.0.0.1:PORT")
    a.add_argument("--seconds", type=float, default=2.0)
    a.add_argument("--rate", type=float, default=1000.0)
    a.add_argument("--size", type=int, default=200)
    o = a.parse_args(argv)
    if o.pong:
        pong(o.endpoint)
    elif o.endpoint is None:
        print(json.dumps(floor(o.seconds, rate_hz=o.rate, size=o.size)))
    else:
        print(json.dumps(ping(o.endpoint, seconds=o.seconds, rate_hz=o.rate, size=o.size)))


if __name__ == "__main__":
    main()
