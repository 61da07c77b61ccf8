"""A run on Franka arms through libfranka: the processes, their start and stop, and the data.

``coforce run`` (this process) is the orchestrator:

1. Unless the scenario names a robot (``[franka] host``), it starts franky-sim
   (:mod:`coforce.sim.franka_server`) in a process of its own on loopback, its scene built from
   the scenario, and waits for its ``ready.json``.
2. It starts one controller process per robot (``multiprocessing``, spawn). Each builds the
   scenario's objects itself, opens its own libfranka connection, and runs the unchanged law in
   the one stepping loop (:func:`coforce.sim.loop.run_loop` on a
   :class:`~coforce.sim.franka.FrankaPlant`). Controllers share nothing with each other; each
   sends its logged rows here every 50 ms.
3. It collects the rows until every controller reports its end. A controller process that dies
   is a fault: its robot is stopped by the robot itself (franky-sim's watchdog here, a real
   robot's communication reflex), the run is ``aborted`` and the rows received are kept. Ctrl-C
   and SIGTERM reach the controllers, which stop their robots safely and report ``interrupted``.
4. It stops franky-sim (SIGTERM, by process id) and merges its server-side truth (contact force,
   tool sphere, surface angle) into the rows by robot time.

Nothing listens beyond 127.0.0.x unless the scenario names a robot's address.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from coforce import interrupts
from coforce.errors import CoforceError
from coforce.results.trajectory import Trajectory

__all__ = [
    "FrankaRun",
    "need_franka",
    "check_friction",
    "run_franka",
    "controller_main",
    "franka_options",
    "server_spec",
    "timing_metrics",
    "finite_stat",
    "SERVER_START_S",
]

#: how long franky-sim may take to build its scene and bind its ports (chosen; it takes ~3 s)
SERVER_START_S = 60.0
#: how long a controller may take to build, connect and finish its preload (chosen)
CONTROLLER_START_S = 120.0
#: how long the controllers get to stop their robots after Ctrl-C or a fault (chosen)
STOP_GRACE_S = 10.0
#: a controller under torque control that sends nothing for this long is hung (it sends its
#: rows every 50 ms): it is killed and the run aborted (chosen; its robot's watchdog has
#: stopped the robot long before)
SILENT_S = 2.0
#: franky-sim runs on this long after the controllers end, so its record shows the robots come
#: to rest (after a safe stop, a lost connection or the watchdog's stop) (chosen)
LINGER_S = 1.0


def need_franka(f, *, source: str) -> None:
    """Before the build: pylibfranka (and franky-sim without a host) installed; a ScenarioError
    (one line: what to install) otherwise."""
    from coforce.errors import ScenarioError
    from coforce.sim.franka import need_pylibfranka

    try:
        need_pylibfranka()
        if f.host is None:
            import franky_sim  # noqa: F401
    except Exception as exc:  # noqa: BLE001 - one line: what to install
        raise ScenarioError(
            f"{exc}" if "pip install" in str(exc) else f"{exc}; pip install '.[franka]'",
            source=source,
            field="sim.engine",
        ) from None


def check_friction(f, *, n_joints: int, arm: str, source: str) -> None:
    """The observer's friction model has one value per joint of the arm (ScenarioError if not)."""
    from coforce.errors import ScenarioError

    for name in ("friction_viscous_Nms", "friction_coulomb_Nm"):
        v = getattr(f, name)
        if v is not None and len(v) != n_joints:
            raise ScenarioError(
                f"needs {n_joints} values (one per joint of {arm}), got {len(v)}",
                source=source,
                field=f"franka.{name}",
            )


def franka_options(f, *, host: str | None = None, robot_index: int = 0):
    """The plant's options from a scenario's ``[franka]`` table (coforce.scenarios.fields.FrankaSpec)."""
    from coforce.sim.franka import FrankaLimits, FrankaOptions

    return FrankaOptions(
        host=host or "127.0.0.1",
        observer_gain_per_s=f.observer_gain_per_s,
        friction_viscous=None if f.friction_viscous_Nms is None else tuple(f.friction_viscous_Nms),
        friction_coulomb=None if f.friction_coulomb_Nm is None else tuple(f.friction_coulomb_Nm),
        force_source=f.force_source,
        preload_s=f.preload_s,
        stop_s=f.stop_s,
        enforce_realtime=f.enforce_realtime,
        robot_index=robot_index,
        limits=FrankaLimits(
            velocity_fraction=f.velocity_fraction,
            force_N=f.max_force_N,
            surface_distance_m=f.max_surface_distance_m,
            missed_in_row=f.missed_in_row,
        ),
    )


def server_spec(f, robots: list[dict], *, surface=None, box: dict | None = None) -> dict:
    """franky-sim's spec (coforce.sim.franka_server.SPEC_KEYS) from a ``[franka]`` table."""
    from coforce.sim.franka import FrankaOptions

    return {
        "robots": robots,
        "box": box,
        "surface": surface,
        "sphere_radius_m": f.sphere_radius_m,
        "solref": [f.contact_timeconst_s, 1.0],
        "preload_s": f.preload_s,
        "watchdog_ms": f.watchdog_ms,
        "stop_damping": list(FrankaOptions().stop_damping),
        "hosts": None,  # the first free loopback addresses
        "realtime": f.realtime,
    }


def finite_stat(fn, x) -> float | None:
    """fn over the finite values of x (None when there are none, or fn gives no finite value)."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if not x.size:
        return None
    v = float(fn(x))
    return v if np.isfinite(v) else None


def timing_metrics(period_ms, missed, compute_us, *, late_budget: float) -> dict:
    """The timing of a Franka run's cycles (every robot's together): the period from readOnce to
    readOnce, late cycles (period > LATE_PERIOD_MS), missed cycles, the controller's compute time."""
    from coforce.sim.franka import LATE_PERIOD_MS

    period = np.asarray(period_ms, float).ravel()
    n_late = int(np.sum(period > LATE_PERIOD_MS))
    cycles = int(np.sum(np.isfinite(period)))
    late_share = n_late / cycles if cycles else None
    missed = np.asarray(missed, float)
    return {
        "period_median_ms": finite_stat(lambda v: np.percentile(v, 50), period),
        "period_p99_ms": finite_stat(lambda v: np.percentile(v, 99), period),
        "period_max_ms": finite_stat(np.max, period),
        "late_cycles": n_late,
        "late_share": late_share,
        "missed_cycles": int(np.nansum(missed)),
        "missed_share": float(np.nansum(missed) / max(missed.size, 1)),
        "compute_median_us": finite_stat(lambda v: np.percentile(v, 50), compute_us),
        "compute_p99_us": finite_stat(lambda v: np.percentile(v, 99), compute_us),
        "timing_flagged": bool(late_share is not None and late_share > late_budget),
        "late_budget": late_budget,
    }


@dataclass
class FrankaRun:
    """What :func:`run_franka` needs from a kind.

    builder: a module-level function ``builder(payload, robot_index, send)``, run in the
        controller process (multiprocessing passes it by its qualified name); it returns
        ``(plant, controller, log, duration_s, guard)``.
    payload: picklable data the builder gets (the scenario's validated fields, its folder).
    server: the franky-sim spec (:data:`coforce.sim.franka_server.SPEC_KEYS`), None with a host.
    hosts: the robots' addresses when the scenario names them (a real robot).
    period_s, units, attrs: the trajectory's.
    """

    builder: Callable
    payload: Any
    n_robots: int
    period_s: float
    units: Mapping[str, str]
    server: dict | None = None
    hosts: list[str] | None = None
    attrs: dict = field(default_factory=dict)


def _send_safely(conn, msg) -> None:
    try:
        conn.send(msg)
    except (BrokenPipeError, OSError):  # the orchestrator is gone: nothing to tell
        pass


def controller_main(build: Callable, payload, index: int, host: str, start_file, conn) -> None:
    """The controller process of robot ``index`` (module docstring, step 2)."""
    from coforce.sim.loop import run_loop

    status, diagnosis, summary, wall = "aborted", None, {}, 0.0
    plant = log = None
    with interrupts.handling():
        try:

            def send(rows):
                _send_safely(conn, ("rows", index, rows))

            plant, controller, log, duration_s, guard = build(payload, index, send)
            plant.options = dataclasses.replace(plant.options, host=host, start_file=start_file)
            _send_safely(conn, ("built", index))
            plant.start()
            _send_safely(conn, ("started", index, dict(plant.summary)))
            res = run_loop(plant, controller, duration_s=duration_s, log=log, guard=guard)
            status, diagnosis, wall = res.status, res.diagnosis, res.wall_time_s
        except KeyboardInterrupt:
            status, diagnosis = "interrupted", interrupts.describe()
        except CoforceError as exc:
            status, diagnosis = "aborted", str(exc)
        except Exception as exc:  # noqa: BLE001 - reported to the orchestrator, which keeps the rows
            status, diagnosis = "aborted", f"{type(exc).__name__}: {exc}"
        finally:
            # the safe stop is not interrupted: a second Ctrl-C (or the orchestrator passing a
            # SIGTERM on as SIGINT) must not leave the robot under the last torque
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            if plant is not None:
                try:
                    plant.safe_stop()
                except BaseException as exc:  # noqa: BLE001 - the robot's own reflex takes over
                    summary["safe_stop_error"] = f"{type(exc).__name__}: {exc}"
                summary.update(plant.summary)
            if log is not None:
                log.flush()
            _send_safely(conn, ("done", index, status, diagnosis, summary, wall))
            conn.close()


class _Server:
    """franky-sim in its own process (its own session: a terminal's Ctrl-C does not reach it)."""

    def __init__(self, spec: dict, folder: Path):
        self.folder = folder
        from coforce.sim.franka_server import spec_json

        spec = {**spec, "folder": str(folder), "parent_pid": os.getpid()}
        path = folder / "spec.json"
        path.write_text(spec_json(spec))
        self.log = open(folder / "server.log", "wb")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "coforce.sim.franka_server", str(path)],
            stdout=self.log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    def wait_ready(self) -> dict:
        ready = self.folder / "ready.json"
        deadline = time.monotonic() + SERVER_START_S
        while time.monotonic() < deadline:
            if ready.is_file():
                return json.loads(ready.read_text())
            if self.proc.poll() is not None:
                raise CoforceError(
                    f"franky-sim exited with code {self.proc.returncode}: {self.tail()}"
                )
            time.sleep(0.05)
        raise CoforceError(f"franky-sim did not start within {SERVER_START_S:g} s: {self.tail()}")

    def tail(self) -> str:
        try:
            if not self.log.closed:
                self.log.flush()
            text = (self.folder / "server.log").read_text(errors="replace").strip().splitlines()
        except OSError:
            return "(no log)"
        return text[-1] if text else "(no output)"

    def stop(self) -> dict | None:
        """SIGTERM by process id, then the truth it wrote (None if it wrote none)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self.log.close()
        path = self.folder / "truth.npz"
        if not path.is_file():
            return None
        with np.load(path) as z:
            return {k: z[k] for k in z.files}


def _collect(procs, conns, n: int):
    """Rows and reports from the controllers until each is done or dead (module docstring)."""
    rows: list[list] = [[] for _ in range(n)]  # per robot: batches {signal: (k, ...) array}
    done: dict[int, tuple] = {}
    summaries: dict[int, dict] = {}
    stop_asked = None
    deadline_stop = None
    open_conns = dict(enumerate(conns))
    heard: dict[int, float] = {}  # last message from each controller under torque control
    hung: dict[int, float] = {}
    while open_conns:
        try:
            for i, c in list(open_conns.items()):
                while c.poll(0.02 if len(open_conns) == 1 else 0.005):
                    try:
                        msg = c.recv()
                    except (EOFError, OSError):
                        del open_conns[i]
                        break
                    kind = msg[0]
                    if msg[1] in heard or kind == "started":
                        heard[msg[1]] = time.monotonic()
                    if kind == "rows":
                        rows[msg[1]].append(msg[2])
                    elif kind == "started":
                        summaries[msg[1]] = msg[2]
                        print(
                            f"franka: robot {msg[1] + 1} under torque control "
                            f"({msg[2].get('host', '?')})",
                            file=sys.stderr,
                            flush=True,
                        )
                    elif kind == "done":
                        done[msg[1]] = msg[2:]
                        del open_conns[i]
                        break
                if i in open_conns and not procs[i].is_alive() and not c.poll(0):
                    del open_conns[i]
            if done and stop_asked is None:  # one robot stopped: stop the others too
                if any(d[0] != "complete" for d in done.values()):
                    stop_asked = "fault"
            now = time.monotonic()
            for i, last in heard.items():
                if (
                    i not in done
                    and i not in hung
                    and now - last > SILENT_S
                    and procs[i].is_alive()
                ):
                    hung[i] = now - last
                    procs[i].kill()  # the robot's own watchdog has stopped the robot
            dead = [i for i in range(n) if i not in done and not procs[i].is_alive()]
            if dead and stop_asked is None:
                stop_asked = "fault"
            if stop_asked is not None:
                if deadline_stop is None:
                    deadline_stop = time.monotonic() + STOP_GRACE_S
                    for i, p in enumerate(procs):
                        if i not in done and p.is_alive():
                            os.kill(p.pid, signal.SIGINT)
                elif time.monotonic() > deadline_stop:
                    break
        except KeyboardInterrupt:  # Ctrl-C/SIGTERM here: the controllers stop their robots
            stop_asked = "interrupt"
            deadline_stop = None
    return rows, done, summaries, hung


def _merge(
    batches: list[dict], units: Mapping[str, str], period_s: float, attrs: dict
) -> Trajectory:
    sig: dict[str, np.ndarray] = {}
    if batches:
        for name in batches[0]:
            sig[name] = np.concatenate([b[name] for b in batches])
    K = len(next(iter(sig.values()))) if sig else 0
    return Trajectory(np.arange(K) * period_s, sig, dict(units), {"period_s": period_s, **attrs})


def _add_truth(tr: Trajectory, truth: dict | None, robot: int, t0_ms: int | None) -> dict:
    """The server-side truth of ``robot`` at each sample's robot time: f (contact force on the
    normal), tip_server (sphere centre) and q_server; returns what it found. Only the steps of
    the robot's torque-control session count (its clock restarts with each connection)."""
    if truth is None or t0_ms is None or len(tr.t) == 0:
        return {"truth": "none"}
    session = np.flatnonzero(truth["torque_mode"][:, robot])
    if session.size == 0:
        return {"truth": "none"}
    ms = np.asarray(truth["time_ms"][session, robot], np.int64)
    order = np.argsort(ms, kind="stable")
    ms, rows = ms[order], session[order]
    want = np.round(tr["t_robot"] * 1000).astype(np.int64) + int(t0_ms)
    pos = np.minimum(np.searchsorted(ms, want), len(ms) - 1)
    ok, idx = ms[pos] == want, rows[pos]
    tr.signals["f"] = np.where(ok, truth["f_normal"][idx, robot], np.nan)[:, None]
    tr.signals["q_server"] = np.where(ok[:, None], truth["q"][idx, robot], np.nan)
    tr.signals["tip_server"] = np.where(ok[:, None], truth["tip"][idx, robot], np.nan)
    tr.units["q_server"] = "rad (server-side, at the same robot time)"
    tr.units["tip_server"] = "m (server-side tool sphere centre)"
    return {"truth": "franky-sim", "aligned_fraction": float(np.mean(ok))}


def run_franka(job: FrankaRun) -> tuple[list[Trajectory], str, str | None, dict, dict]:
    """Run the job (module docstring); returns each robot's trajectory (the server's truth
    merged), the run's status and diagnosis, what meta.json keeps, and the simulator's own
    files for the run folder (``franky_truth.npz``: its truth at every step; its log)."""
    n = job.n_robots
    wall0 = time.perf_counter()
    files: dict[str, bytes] = {}
    with tempfile.TemporaryDirectory(prefix="coforce-franka-") as tmp:
        folder = Path(tmp)
        server = None
        procs, conns = [], []
        meta: dict[str, Any] = {"robots": n}
        truth = None
        try:
            if job.hosts is None:
                server = _Server(job.server, folder)
                ready = server.wait_ready()
                hosts, start_file = ready["hosts"], str(folder / "start.json")
                meta["simulator"] = "franky-sim"
                meta["server_pid"] = ready["pid"]
            else:
                hosts, start_file = list(job.hosts), None
                meta["simulator"] = None
            meta["hosts"] = hosts
            ctx = mp.get_context("spawn")
            for i in range(n):
                parent, child = ctx.Pipe(duplex=False)
                p = ctx.Process(
                    target=controller_main,
                    args=(job.builder, job.payload, i, hosts[i], start_file, child),
                    daemon=True,
                )
                p.start()
                child.close()
                procs.append(p)
                conns.append(parent)
            meta["controller_pids"] = [p.pid for p in procs]
            rows, done, summaries, hung = _collect(procs, conns, n)
        finally:
            for p in procs:
                p.join(timeout=STOP_GRACE_S)
                if p.is_alive():
                    p.kill()
                    p.join(timeout=5)
            if server is not None:
                if server.proc.poll() is None:
                    try:
                        time.sleep(LINGER_S)
                    except KeyboardInterrupt:  # a second Ctrl-C: stop now
                        pass
                truth = server.stop()
                meta["server_log"] = server.tail()
                for name in ("truth.npz", "server.log"):
                    if (folder / name).is_file():
                        files[f"franky_{name}"] = (folder / name).read_bytes()
    status, diagnosis = "complete", None
    for i in range(n):
        if i not in done:
            status = "aborted"
            if i in hung:
                diagnosis = (
                    f"robot {i + 1}'s controller process stopped answering ({hung[i]:.1f} s "
                    "without a message) and was killed; the robot's watchdog had stopped the "
                    "robot; the rows received so far are kept"
                )
            else:
                diagnosis = (
                    f"robot {i + 1}'s controller process died (exit code {procs[i].exitcode}); "
                    "the robot stopped itself (lost connection); the rows received so far "
                    "are kept"
                )
            break
    if status == "complete":
        for i in range(n):
            st, diag = done[i][0], done[i][1]
            if st != "complete":
                status, diagnosis = st, (diag if n == 1 else f"robot {i + 1}: {diag}")
                if st == "aborted":
                    break
    trs = []
    for i in range(n):
        s = {**summaries.get(i, {}), **(done[i][2] if i in done else {})}
        tr = _merge(rows[i], job.units, job.period_s, dict(job.attrs))
        s.update(_add_truth(tr, truth, i, s.get("t0_ms")))
        meta[f"robot{i + 1}" if n > 1 else "robot"] = s
        trs.append(tr)
    meta["wall_time_s"] = time.perf_counter() - wall0
    return trs, status, diagnosis, meta, files
