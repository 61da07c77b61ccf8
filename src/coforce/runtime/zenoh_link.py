"""The plant's link to controller processes over Zenoh (coforce.runtime.link, .wire)."""

from __future__ import annotations

import gc
import json
import os
import queue
import tempfile
import threading
import time

import numpy as np

from coforce.errors import CoforceError
from coforce.runtime.link import Fallback, Link
from coforce.runtime.realtime import set_short_slice, sleep_until
from coforce.runtime.wire import (
    BYE,
    CMD,
    CONTROLLER_USER,
    HELLO,
    MEAS,
    STOP,
    Message,
    WireError,
    command_key,
    decode,
    encode,
    measurement_key,
    zenoh_config,
)

__all__ = ["ZenohPlantLink"]


class ZenohPlantLink(Link):
    """Publishes robot i's measurement on its own key and takes its command from its own key.

    ``listen``: the plant's endpoint (tcp/127.0.0.1:PORT unless the user names another);
    controllers connect to it. ``run_id`` (32 hex digits) is in every key and message;
    ``scenario_hash`` must match every controller's (they build the same scenario)."""

    def __init__(
        self,
        locals_: list,
        *,
        listen: str,
        run_id: str,
        scenario_hash: str,
        mode: str = "lockstep",
        lockstep_timeout_s: float = 1.0,
        hello_timeout_s: float = 30.0,
        secret: str | None = None,
        run_steps: int | None = None,
        **kw,
    ):
        import zenoh

        if mode not in ("lockstep", "realtime"):
            raise CoforceError(f"mode must be lockstep or realtime, got {mode!r}")
        super().__init__(
            len(locals_),
            period_s=locals_[0].period_s,
            fallbacks=[Fallback(c) for c in locals_],
            **kw,
        )
        self.mode, self.lockstep_timeout_s, self.hello_timeout_s = (
            mode,
            float(lockstep_timeout_s),
            float(hello_timeout_s),
        )
        self.run_id, self._rid, self.scenario_hash, self.listen = (
            run_id,
            bytes.fromhex(run_id),
            scenario_hash,
            listen,
        )
        self._cv = threading.Condition()
        # a command's arrival wakes the run's thread through this queue, put once Zenoh's thread
        # has let go of the lock: a Condition notified under its lock woke the run's thread
        # only to wait for that lock (the plant's hand-off was ~90 µs, now in runtime.json)
        self._wake: queue.SimpleQueue = queue.SimpleQueue()
        self._inbox: list[dict[int, tuple]] = [{} for _ in range(self.n)]
        self._hello: list[dict | None] = [None] * self.n
        self._node: list[int | None] = [None] * self.n  # the accepted controller's node id
        self._refused: list[list[dict]] = [[] for _ in range(self.n)]
        self._intruder: list[str | None] = [None] * self.n
        self._bye: list[dict | None] = [None] * self.n
        self._sent_at: list[dict[int, float]] = [{} for _ in range(self.n)]
        self._auth_dir = None
        dictionary = None
        if secret is not None:  # only the controllers that hold the run's secret connect
            self._auth_dir = tempfile.TemporaryDirectory(prefix="coforce-auth-")
            dictionary = os.path.join(self._auth_dir.name, "peers")
            fd = os.open(dictionary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            with os.fdopen(fd, "w") as f:
                f.write(f"{CONTROLLER_USER}:{secret}\n")
        self.authenticated = secret is not None
        try:
            self._session = zenoh.open(
                zenoh_config(listen=[listen], connect=[], secret=secret, dictionary_file=dictionary)
            )
        finally:
            if self._auth_dir is not None:  # read when the session opened: not kept on disk
                self._auth_dir.cleanup()
        self._pubs = [
            self._session.declare_publisher(measurement_key(run_id, i)) for i in range(self.n)
        ]
        self._subs = [
            self._session.declare_subscriber(command_key(run_id, i), self._on_command(i))
            for i in range(self.n)
        ]
        # every thread of this process, Zenoh's now included: a short scheduler slice
        self.slice = set_short_slice()
        self._t0: float | None = None
        self.plant_overruns = 0
        self.run_steps = run_steps  # samples of the run: automatic GC returns after the last
        self.warm_up: dict | None = None  # what the plant node solved ahead (realtime.warm_up)
        self.scheduling: dict | None = None  # what realtime.apply_scheduling set
        self._gc_off = False
        self._returned: float | None = None  # when the last exchange handed its commands back
        self._plant_s: list[float] = []  # the plant's own time between two exchanges
        self._put_s: list[float] = []  # how long Zenoh's put of a measurement took
        self._arrived = 0.0  # when Zenoh's thread took the last command in (perf_counter)
        self._handoff_s: list[float] = []  # from then to this thread's taking the commands
        self._start_late_s: list[float] = []  # how late each real-time sample was published

    # ------------------------------------------------------------------ receiving (Zenoh's threads)
    def _on_command(self, i: int):
        def cb(sample):
            now = time.perf_counter()
            try:
                m = decode(sample.payload.to_bytes())
            except WireError:
                with self._cv:
                    self.stats[i].ignored += 1
                return
            with self._cv:
                if m.run_id != self._rid or m.robot != i:
                    self.stats[i].ignored += 1  # another run or another robot: never acted on
                elif m.kind == HELLO:
                    self._on_hello(i, m.text)
                elif m.kind == BYE:
                    bye = _json_object(m.text) if m.text else {}
                    if bye is None:  # not the controller's report: it does not end its part
                        self.stats[i].malformed += 1
                    else:
                        self._bye[i] = bye
                elif m.kind == CMD:
                    self._on_cmd(i, m, now)
                else:
                    self.stats[i].ignored += 1
                self._cv.notify_all()
            if m.kind == CMD:
                self._wake.put(None)

        return cb

    def _on_hello(self, i: int, text: str) -> None:
        """The first well-formed HELLO for robot i is its controller (its node id); a later one
        from another node is refused and counted; a malformed one is counted."""
        h = _json_object(text)
        if h is None or not isinstance(h.get("node"), int) or "scenario_hash" not in h:
            self.stats[i].malformed += 1
        elif self._hello[i] is None:
            self._hello[i], self._node[i] = h, h["node"]
        elif h["node"] != self._node[i]:
            self.stats[i].refused += 1  # exactly one controller per robot: the first
            if len(self._refused[i]) < 10:
                self._refused[i].append({"node": h["node"], "pid": h.get("pid")})

    def _on_cmd(self, i: int, m, now: float) -> None:
        node = m.arrays.get("node")
        tau = m.arrays.get("tau")
        if node is None or node.shape != (1,) or tau is None or tau.ndim != 1:
            self.stats[i].malformed += 1
            return
        if self._node[i] is None or int(node[0]) != self._node[i]:
            # not the controller this robot accepted: an intruder, a fault of the run
            if self._intruder[i] is None:
                self._intruder[i] = (
                    f"received a command from an unexpected source (node {int(node[0])}; "
                    f"robot {i}'s controller is node {self._node[i]})"
                )
            return
        sent = self._sent_at[i].pop(m.k, None)
        if sent is None:
            self.stats[i].late += 1  # a command for a sample already given up on
            return
        info = {
            k[2:]: (v if v.ndim else float(v)) for k, v in m.arrays.items() if k.startswith("i:")
        }
        self._inbox[i][m.k] = (tau, info)
        self._arrived = now
        self.stats[i].rtt_s.append(now - sent)

    # ------------------------------------------------------------------ the run
    def wait_for_controllers(self) -> None:
        """Every robot's controller said hello with the same scenario (or a one-line error)."""
        end = time.monotonic() + self.hello_timeout_s
        with self._cv:
            while any(h is None for h in self._hello):
                left = end - time.monotonic()
                if left <= 0:
                    missing = [i for i, h in enumerate(self._hello) if h is None]
                    raise CoforceError(
                        f"no controller for robot(s) {missing} connected to {self.listen} within {self.hello_timeout_s:g} s"
                    )
                self._cv.wait(timeout=min(left, 0.1))
        for i, h in enumerate(self._hello):
            theirs = h.get("scenario_hash")
            if theirs != self.scenario_hash:
                raise CoforceError(
                    f"robot {i}'s controller runs a different scenario (hash {str(theirs)[:12]}…, the plant's "
                    f"{self.scenario_hash[:12]}…): start every node with the same file and --set options"
                )

    def _round(self, k, t, sends):
        if self._returned is not None:
            self._plant_s.append(time.perf_counter() - self._returned)
        first = self.mode == "realtime" and self._t0 is None
        if first:
            # the clock starts once every controller has answered once (this first sample is
            # awaited as in lock-step): no robot starts on the fallback of a slow first answer
            self._quiet_gc(True)  # no collection pause in the run (realtime.quiet_gc)
        elif self.mode == "realtime":
            due = self._t0 + k * self.period_s
            now = time.perf_counter()
            if now < due:
                sleep_until(due)  # pace the plant on the wall clock (sleep, then poll the clock)
            elif now > due + self.period_s:
                self.plant_overruns += 1  # the plant itself is slower than real time here
            self._start_late_s.append(max(0.0, time.perf_counter() - due))
        wake = self._wake
        while not wake.empty():  # tokens of earlier commands: none of this sample's yet
            wake.get_nowait()
        for i, y in sends.items():
            msg = Message(
                MEAS,
                self._rid,
                i,
                k,
                float(y.t),
                {
                    "q": np.asarray(y.q, float),
                    "dq": np.asarray(y.dq, float),
                    "f": np.asarray(y.f, float),
                },
            )
            b = encode(msg)
            with self._cv:
                self._sent_at[i][k] = ts = time.perf_counter()
            self._pubs[i].put(b)
            self._put_s.append(time.perf_counter() - ts)
            self.stats[i].sent += 1
        wait = self.lockstep_timeout_s if self.mode == "lockstep" or first else self.period_s
        end = time.perf_counter() + wait
        out = {}
        while True:
            with self._cv:
                for i in sends:
                    if self._intruder[i] is not None and self._fault_t[i] is None:
                        self._declare_fault(i, t, self._intruder[i])
                    if i not in out and k in self._inbox[i]:
                        tau, info = self._inbox[i].pop(k)
                        if tau.shape != np.shape(sends[i].q):  # not a command for this robot
                            self.stats[i].malformed += 1
                            continue
                        out[i] = (tau, info)
                        self.stats[i].answered += 1
                left = end - time.perf_counter()
                if len(out) == len(sends) or left <= 0:
                    for i in sends:  # given up on: a command that still comes is late
                        self._sent_at[i].pop(k, None)
                    break
            try:
                wake.get(timeout=left)
            except queue.Empty:
                pass
        now = time.perf_counter()
        if out and len(out) == len(sends):
            self._handoff_s.append(now - self._arrived)
        if first:
            self._t0 = now - k * self.period_s  # sample k + 1 is due in T
        if self.run_steps is not None and k + 1 >= self.run_steps:
            self._quiet_gc(False)  # the run's last sample: figures and files follow
        self._returned = time.perf_counter()
        return out

    def _quiet_gc(self, on: bool) -> None:
        if on and not self._gc_off and gc.isenabled():
            gc.collect()
            gc.freeze()
            gc.disable()
            self._gc_off = True
        elif not on and self._gc_off:
            gc.enable()
            gc.unfreeze()
            self._gc_off = False

    def close(self) -> None:
        """Tell every controller the run is over and collect what it reports (2 s at most)."""
        self._quiet_gc(False)
        for i in range(self.n):
            self._pubs[i].put(encode(Message(STOP, self._rid, i, 0, 0.0)))
        end = time.monotonic() + 2.0
        with self._cv:
            while (
                any(b is None for b, s in zip(self._bye, self.stats) if s.fault is None)
                and time.monotonic() < end
            ):
                self._cv.wait(timeout=0.05)
            for i, b in enumerate(self._bye):
                self.stats[i].controller = b
        self._session.close()

    def report(self) -> dict:
        r = super().report()
        r.update(
            {
                "run_id": self.run_id,
                "listen": self.listen,
                "plant_overruns": self.plant_overruns,
                "plant_step_us": _quantiles(self._plant_s),
                "put_us": _quantiles(self._put_s),
                "handoff_us": _quantiles(self._handoff_s),
                "publish_late_us": _quantiles(self._start_late_s),
                "warm_up": self.warm_up,
                "scheduling": {**(self.scheduling or {}), "slice": self.slice},
                "authenticated": self.authenticated,
                "keys": {
                    "measurement": measurement_key(self.run_id, 0).replace("robot0", "robot<i>"),
                    "command": command_key(self.run_id, 0).replace("robot0", "robot<i>"),
                },
            }
        )
        for rb, refused in zip(r["robots"], self._refused):
            rb["refused_controllers"] = refused  # HELLOs of a second controller (node, pid)
        if self.mode == "lockstep":
            r["lockstep_timeout_s"] = self.lockstep_timeout_s
        return r


def _quantiles(seconds: list[float]) -> dict | None:
    """Median, p99 and max of durations [s], in µs (None without any)."""
    if not seconds:
        return None
    us = np.asarray(seconds) * 1e6
    return {
        "median": float(np.median(us)),
        "p99": float(np.percentile(us, 99)),
        "max": float(us.max()),
    }


def _json_object(text: str) -> dict | None:
    """``text`` as a JSON object, or None (not JSON, or not an object)."""
    try:
        d = json.loads(text) if text else None
    except ValueError:
        return None
    return d if isinstance(d, dict) else None
