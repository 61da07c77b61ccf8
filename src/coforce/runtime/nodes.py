"""The plant node, the controller node and the launcher (``coforce node …``, ``coforce launch``).

Every node builds the *same* scenario from the same file and ``--set`` options (checked by a
hash of the scenario as run), so the controller objects in the controller nodes are exactly the
ones an in-process run would make; the plant node makes them too, but only reads their
attributes for logging (its loop calls proxies, coforce.runtime.link).

Supported: single-arm (liu-arimoto) scenarios, decentralized and leader/follower rigid-grasp
scenarios and the cooperation scenarios — one controller process per robot. The centralized
rigid-grasp law needs every robot's force, and squeeze identification is a supervisor's
procedure: both are refused with a one-line reason.
"""

from __future__ import annotations

import functools
import json
import os
import queue
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

from coforce.errors import CoforceError
from coforce.kinds.pipeline import local_controllers as pipeline_local_controllers
from coforce.kinds.pipeline import prepare
from coforce.results.run_folder import (
    scenario_hash,  # moved to the run folder's module; re-exported here
)
from coforce.runtime.link import NetworkModel, RemoteGroup
from coforce.runtime.realtime import (
    apply_scheduling,
    quiet_gc,
    set_short_slice,
    set_timer_slack,
    warm_up,
)
from coforce.runtime.wire import (
    BYE,
    CMD,
    HELLO,
    MEAS,
    SECRET_ENV,
    STOP,
    Message,
    WireError,
    check_endpoint,
    command_key,
    decode,
    encode,
    measurement_key,
    zenoh_config,
)
from coforce.signals import Measurement

__all__ = [
    "scenario_hash",
    "local_controllers",
    "serve_controller",
    "run_plant_node",
    "launch",
    "free_port",
    "Remote",
]


def local_controllers(name_or_file: str, overrides: list[str] | None = None) -> list:
    """The per-robot laws of a scenario, in robot order, as its kind builds them (module
    docstring); ScenarioError (one line) for what cannot be distributed."""
    p = prepare(name_or_file, overrides)
    return _laws(p.kind, p.setup, name_or_file)


def _laws(kind, setup, name_or_file) -> list:
    return pipeline_local_controllers(kind, setup, source=str(name_or_file))


class Remote:
    """What the runners receive to put proxies in place of their controllers (coforce.kinds.pipeline).
    ``make_link(locals)`` opens the link (and waits for the controllers)."""

    def __init__(self, make_link):
        self._make_link = make_link
        self.link = None

    def _open(self, locals_):
        self.link = self._make_link(locals_)
        return self.link

    def wrap(self, controllers, *, local_info=None) -> RemoteGroup:
        """The group of remote proxies for these laws (one law, a list, or a bank of them)."""
        laws = list(
            getattr(controllers, "controllers", None)
            or ([controllers] if hasattr(controllers, "step") else controllers)
        )
        return RemoteGroup(laws, self._open(laws), local_info=local_info)


def _warm_up(laws, raw: dict) -> dict:
    """coforce.runtime.realtime.warm_up over the scenario's run; a failure it meets (a gain
    check along the motion) is left to the run, which reports it at its time."""
    try:
        return warm_up(
            laws,
            period_s=float(laws[0].period_s),
            duration_s=float(raw["scenario"]["duration_s"]),
        )
    except CoforceError as exc:
        return {"stopped": str(exc)}


# ----------------------------------------------------------------------------- controller node
def serve_controller(
    name_or_file: str,
    *,
    robot: int,
    connect: str,
    run_id: str,
    overrides: list[str] | None = None,
    idle_timeout_s: float = 30.0,
    hello_period_s: float = 0.2,
    secret: str | None = None,
    start_timeout_s: float = 300.0,
) -> dict:
    """Run robot ``robot``'s controller until the plant says stop (or is silent for
    ``idle_timeout_s`` once the run has started; before the plant's first message, for
    ``start_timeout_s``: the plant may still be building a scenario whose set-up grows with the
    run, ~80 s for 60 s of a cooperation). Returns the statistics it also sends to the plant
    (BYE)."""
    import zenoh

    check_endpoint(connect, what="--connect")
    p = prepare(name_or_file, overrides)
    ctls = _laws(p.kind, p.setup, name_or_file)
    if not 0 <= robot < len(ctls):
        raise CoforceError(f"--robot must be in 0..{len(ctls) - 1} for this scenario, got {robot}")
    c = ctls[robot]
    sched = apply_scheduling(robot + 1, who=f"robot {robot}'s controller")
    set_timer_slack()
    warm = _warm_up([c], p.raw)  # before its hello: the plant starts only once it is ready
    mem = c.initial_memory()
    rid = bytes.fromhex(run_id)
    # this controller's identity: in its HELLO and every command; the plant accepts one per
    # robot (the first) and takes a command from any other node as a fault of the run
    node = secrets.randbelow(2**52)
    node_arr = np.array([float(node)])
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    keys_seen: dict[str, int] = {}

    def on_sample(sample):
        key = str(sample.key_expr)
        keys_seen[key] = keys_seen.get(key, 0) + 1
        inbox.put((time.perf_counter(), sample.payload.to_bytes()))

    session = zenoh.open(zenoh_config(listen=[], connect=[connect], secret=secret))
    sub = session.declare_subscriber(measurement_key(run_id, robot), on_sample)  # its own key only
    pub = session.declare_publisher(command_key(run_id, robot))
    sched["slice"] = set_short_slice()  # every thread, Zenoh's now included
    hello = encode(
        Message(
            HELLO,
            rid,
            robot,
            0,
            0.0,
            text=json.dumps(
                {"scenario_hash": scenario_hash(p.raw), "pid": os.getpid(), "node": node}
            ),
        )
    )
    stats = {
        "measurements": 0,
        "ignored": 0,
        "skipped_stale": 0,
        "compute_us": [],
        "handoff_us": [],  # from Zenoh's thread to this one
        "keys_seen": keys_seen,
        "warm_up": warm,
        "scheduling": sched,
    }
    started, last = False, time.monotonic()
    try:
        with quiet_gc():  # no collection pause between a measurement and its command
            while True:
                try:
                    b = inbox.get(timeout=hello_period_s if not started else 0.5)
                except queue.Empty:
                    if not started:
                        pub.put(hello)  # until the plant's first measurement
                    silent = idle_timeout_s if started else max(idle_timeout_s, start_timeout_s)
                    if time.monotonic() - last > silent:
                        stats["ended"] = f"no message from the plant for {silent:g} s"
                        break
                    continue
                last = time.monotonic()
                stats["handoff_us"].append((time.perf_counter() - b[0]) * 1e6)
                msgs = [b[1]]
                while True:  # take the newest measurement (real time: a stale one is worth nothing)
                    try:
                        msgs.append(inbox.get_nowait()[1])
                    except queue.Empty:
                        break
                stop, meas = False, None
                for raw_b in msgs:
                    try:
                        m = decode(raw_b)
                    except WireError:
                        stats["ignored"] += 1
                        continue
                    if m.run_id != rid or m.robot != robot:
                        stats["ignored"] += 1  # another run or robot: never acted on
                    elif m.kind == STOP:
                        stop = True
                    elif m.kind == MEAS:
                        if not all(
                            a in m.arrays and m.arrays[a].ndim == 1 for a in ("q", "dq", "f")
                        ):
                            stats["ignored"] += 1  # not a measurement this controller can use
                            continue
                        if meas is not None:
                            stats["skipped_stale"] += 1
                        meas = m
                    else:
                        stats["ignored"] += 1
                if meas is not None:
                    if not started:  # connected now: its HELLO goes before its first command
                        pub.put(hello)
                    started = True
                    t0 = time.perf_counter()
                    y = Measurement(
                        meas.t, meas.arrays["q"], meas.arrays["dq"], meas.arrays["f"], robot=robot
                    )
                    cmd, mem, info = c.step(meas.t, y, mem, want_info=True)
                    arrays = {"tau": np.asarray(cmd.tau, float), "node": node_arr}
                    arrays.update(
                        {
                            f"i:{k}": np.asarray(v, float)
                            for k, v in info.items()
                            if np.asarray(v).dtype.kind in "fiub"
                        }
                    )
                    pub.put(encode(Message(CMD, rid, robot, meas.k, meas.t, arrays)))
                    stats["measurements"] += 1
                    stats["compute_us"].append((time.perf_counter() - t0) * 1e6)
                if stop:
                    stats["ended"] = "the plant said stop"
                    break
        for what in ("compute", "handoff"):
            us = np.asarray(stats.pop(f"{what}_us"))
            stats[f"{what}_median_us"] = float(np.median(us)) if us.size else None
            stats[f"{what}_p99_us"] = float(np.percentile(us, 99)) if us.size else None
        pub.put(encode(Message(BYE, rid, robot, 0, 0.0, text=json.dumps(stats))))
        time.sleep(0.05)
    finally:
        sub.undeclare()
        session.close()
    return stats


# ----------------------------------------------------------------------------- plant node
def run_plant_node(
    name_or_file: str,
    *,
    listen: str,
    run_id: str,
    out_dir: Path,
    mode: str = "lockstep",
    overrides: list[str] | None = None,
    duration_s: float | None = None,
    net: NetworkModel | None = None,
    lockstep_timeout_s: float = 1.0,
    watchdog_periods: int | None = None,
    hello_timeout_s: float = 30.0,
    figures: bool = True,
    secret: str | None = None,
):
    """Run the scenario's plant with every controller remote; writes the run folder and
    ``runtime.json`` (per robot: messages, round trips, misses, faults, what the controller saw)."""
    from coforce.kinds.pipeline import run_scenario
    from coforce.results.run_folder import RunFolder
    from coforce.runtime.zenoh_link import ZenohPlantLink

    check_endpoint(listen, what="--listen")
    ov = list(overrides or []) + (
        [f"scenario.duration_s={float(duration_s)!r}"] if duration_s is not None else []
    )
    raw = prepare(name_or_file, ov).raw  # validates before anything is opened
    h = scenario_hash(raw)
    sched = apply_scheduling(0, who="plant")  # before the session: its threads inherit it
    set_timer_slack()

    def make_link(locals_):
        warm = _warm_up(locals_, raw)  # the desired motion the plant logs, solved ahead
        link = ZenohPlantLink(
            locals_,
            listen=listen,
            run_id=run_id,
            scenario_hash=h,
            mode=mode,
            lockstep_timeout_s=lockstep_timeout_s,
            hello_timeout_s=hello_timeout_s,
            net=net,
            watchdog_periods=watchdog_periods,
            secret=secret,
            run_steps=int(round(float(raw["scenario"]["duration_s"]) / locals_[0].period_s)) + 1,
        )
        link.warm_up, link.scheduling = warm, sched
        try:
            link.wait_for_controllers()
        except BaseException:
            link.close()
            raise
        return link

    remote = Remote(make_link)
    try:
        result = run_scenario(
            name_or_file, out_dir=out_dir, overrides=ov, figures=figures, remote=remote
        )
    finally:
        if remote.link is not None:
            remote.link.close()
    if remote.link is not None:
        RunFolder(result.folder).write_json("runtime.json", remote.link.report())
    return result


# ----------------------------------------------------------------------------- launcher
def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free now (the OS picks it, so parallel runs do not collide)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def launch(
    name_or_file: str,
    *,
    out_dir: Path,
    mode: str = "lockstep",
    overrides: list[str] | None = None,
    duration_s: float | None = None,
    timeout_s: float = 600.0,
    net_args: list[str] | None = None,
    lockstep_timeout_s: float = 1.0,
    watchdog_periods: int | None = None,
    on_started=None,
    secret: str | None = None,
):
    """Start the plant and one controller per robot as processes on this machine, wait for the
    plant, stop everything by process id. Returns (plant exit code, run folder or None, logs).

    ``on_started(procs, endpoint, run_id)`` (tests) is called with {"plant": Popen, 0: Popen, …}
    once every process is started. ``secret``: the run's secret (default: a new random one,
    handed to the nodes in their environment; tests give their own to act as an insider)."""
    ov = list(overrides or []) + (
        [f"scenario.duration_s={float(duration_s)!r}"] if duration_s is not None else []
    )
    built = time.perf_counter()
    p = prepare(name_or_file, ov)  # bad input: one line, nothing started
    n = len(_laws(p.kind, p.setup, name_or_file))
    # the controllers build the same scenario while the plant waits for their hellos: a set-up
    # that grows with the run (60 s of a cooperation: ~40 s) outlasted the plant's 30 s, run
    # side by side with the plant's and each other's on a shared machine
    hello_s = max(30.0, 30.0 + 4.0 * (time.perf_counter() - built))
    port, run_id = free_port(), uuid.uuid4().hex
    ep = f"tcp/127.0.0.1:{port}"
    sets = [a for o in ov for a in ("--set", o)]
    exe = [sys.executable, "-m", "coforce.cli", "node"]
    logs = Path(tempfile.mkdtemp(prefix="coforce-launch-"))
    procs: dict = {}
    # the run's secret: the plant accepts only the peers that hold it (Zenoh's user/password
    # authentication); handed to the nodes in their environment, never on a command line
    env = {**os.environ, SECRET_ENV: secret or secrets.token_hex(16)}

    def start(key, args):
        f = open(logs / f"{key}.log", "w")
        procs[key] = subprocess.Popen(
            exe + args,
            stdout=f,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            preexec_fn=functools.partial(_die_with_parent, os.getpid()),
            env=env,
        )

    try:
        start(
            "plant",
            [
                "plant",
                "--listen",
                ep,
                "--run-id",
                run_id,
                "--mode",
                mode,
                "--out",
                str(out_dir),
                "--lockstep-timeout",
                str(lockstep_timeout_s),
                "--hello-timeout",
                f"{hello_s:.0f}",
                *(["--watchdog-periods", str(watchdog_periods)] if watchdog_periods else []),
                *(net_args or []),
                *sets,
                str(name_or_file),
            ],
        )
        time.sleep(0.3)  # let the plant bind before the controllers connect (they retry anyway)
        for i in range(n):
            start(
                i,
                [
                    "controller",
                    "--robot",
                    str(i),
                    "--connect",
                    ep,
                    "--run-id",
                    run_id,
                    *sets,
                    str(name_or_file),
                ],
            )
        if on_started:
            on_started(procs, ep, run_id)
        try:
            rc = procs["plant"].wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            rc = None
        deadline = time.monotonic() + 5.0
        for key, p in procs.items():
            if key != "plant" and p.poll() is None:
                try:
                    p.wait(timeout=max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
    finally:
        # stop whatever is left, by process (group) id: SIGTERM first, so that a plant stopped early
        # (Ctrl-C on launch, a timeout) writes its samples marked "interrupted"; SIGKILL after 5 s
        for p in procs.values():
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 5.0
        for p in procs.values():
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(timeout=5)
    if rc is None:
        raise CoforceError(f"the plant did not finish within {timeout_s:g} s; logs in {logs}")
    from coforce.kinds import load_scenario
    from coforce.scenarios.library import resolve_scenario

    name = load_scenario(resolve_scenario(name_or_file), ov)[0].name
    folder = Path(out_dir) / name
    if not (folder / "meta.json").exists():
        return rc, None, logs  # the plant made no run folder: the logs stay where they are
    return rc, folder, _keep_logs(logs, folder)


def _keep_logs(logs: Path, folder: Path) -> Path:
    """Move the nodes' logs into the run folder (``logs/``, replacing an older run's); where
    that fails they stay in the temporary folder, whose path is returned."""
    import shutil

    dest = folder / "logs"
    try:
        if dest.is_symlink() or dest.is_file():
            return logs  # not coforce's: never written through or replaced
        if dest.is_dir():
            shutil.rmtree(dest)
        shutil.move(str(logs), str(dest))
        return dest
    except OSError:
        return logs


def _die_with_parent(launcher_pid: int) -> None:
    """In a node process just started by ``launch``: ask Linux to send it SIGTERM when the
    launcher dies (even by SIGKILL), so no node runs on for its own; if the launcher is already
    gone, stop now. Elsewhere (no prctl) the nodes end by their own timeouts."""
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != launcher_pid:
        os._exit(143)
