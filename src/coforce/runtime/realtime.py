"""What a node does to keep its period in real-time mode (docs/runtime.md, "Keeping 1 kHz").

Measured on a 2-core machine (the plant and one arm's controller at 1 kHz), in the order of
what each cost:

- **The desired motion's chunks.** A chunked desired joint trajectory
  (coforce.trajectories.joint.ChunkedTrajectory) solves 256 samples at once when the run
  reaches them: on the PUMA ~0.15 s of inverse kinematics on the Python path (150 missed
  periods each time, in the plant (its log) and in the controller), ~5 ms compiled (still
  several periods). :func:`warm_up` solves, before the clock starts, what
  the run will ask for: a periodic motion's first period (then every sample is held), else
  every sample of the run, with the trajectory told to keep them all (a run no longer than one
  period, e.g. 2 s of the 2 s circle, is not periodic: it used to solve its chunks past the
  first second in the run, a 105 ms stall at t = 1 s).
- **Pacing.** ``time.sleep`` oversleeps by the kernel's timer slack (50 µs by default) and more;
  :func:`sleep_until` sleeps to ``SPIN_S`` before the instant, then polls the clock, and the
  node's timer slack is set to 1 µs (PR_SET_TIMERSLACK).
- **Garbage collection.** A full collection walks every object of the set-up (the scenario, the
  models): milliseconds. :func:`quiet_gc` freezes what exists (gc.freeze) and disables automatic
  collection during the run, and restores both after.
- **The scheduler slice.** With EEVDF (Linux ≥ 6.12) a node woken by a message waited out a
  busy process's slice (1.4 ms by default here); :func:`set_short_slice` gives every thread of a
  node a 0.5 ms slice (no privilege needed), so the woken node's deadline comes first.
- **Scheduling** (opt-in, environment): ``COFORCE_RUNTIME_FIFO=PRIO`` runs the node's threads
  under SCHED_FIFO at priority PRIO (1-99); ``COFORCE_RUNTIME_CPUS=A,B,...`` pins the plant to
  core A and robot i's controller to entry i + 1 (cycled). Where the OS refuses (EPERM in a
  container without CAP_SYS_NICE) the node says so in one line and runs on unchanged.
"""

from __future__ import annotations

import gc
import os
import sys
import time
from contextlib import contextmanager

__all__ = [
    "SPIN_S",
    "FIFO_ENV",
    "CPUS_ENV",
    "sleep_until",
    "warm_up",
    "quiet_gc",
    "apply_scheduling",
    "set_timer_slack",
    "SLICE_ENV",
    "SLICE_NS",
    "set_short_slice",
]

#: the last part of a wait spent polling the clock instead of sleeping [s] (chosen: above the
#: oversleep of a 1 µs timer slack measured under load, ~60 µs, well under a 1 ms period)
SPIN_S = 150e-6
#: opt-in SCHED_FIFO priority (1-99) of a node's threads
FIFO_ENV = "COFORCE_RUNTIME_FIFO"
#: opt-in cores: the plant on the first, robot i's controller on entry i + 1 (cycled)
CPUS_ENV = "COFORCE_RUNTIME_CPUS"
#: the scheduler slice of a node's threads [ns] (Linux ≥ 6.12, EEVDF; the kernel's floor, 0.1 ms)
SLICE_NS = 500_000
#: ``COFORCE_RUNTIME_SLICE=0`` keeps the kernel's default slice (else the nodes ask for SLICE_NS)
SLICE_ENV = "COFORCE_RUNTIME_SLICE"


def sleep_until(deadline: float, *, spin_s: float = SPIN_S) -> None:
    """Return at ``deadline`` (time.perf_counter) or just after: sleep while more than
    ``spin_s`` is left, then poll the clock."""
    left = deadline - time.perf_counter()
    if left > spin_s:
        time.sleep(left - spin_s)
    while time.perf_counter() < deadline:
        pass


def set_timer_slack(ns: int = 1000) -> bool:
    """This thread's (and its future threads') timer slack [ns] (Linux PR_SET_TIMERSLACK): how
    late the kernel may wake a sleep to batch wake-ups. False where that is not available."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(29, int(ns), 0, 0, 0) == 0  # PR_SET_TIMERSLACK
    except (OSError, AttributeError):
        return False


def set_short_slice(ns: int | None = None) -> dict:
    """Ask the kernel for a short scheduler slice (``sched_attr.sched_runtime`` of SCHED_OTHER,
    Linux ≥ 6.12) for every thread of this process, Zenoh's included (a slice is not inherited
    by new threads: call it once the session is open). With EEVDF a task's virtual deadline is
    its slice ahead, so a node woken by a message preempts a busy process at once instead of
    waiting out that process's slice (1.4 ms on a 2-core machine). It needs no privilege and
    leaves the policy and the nice value as they are; threads under SCHED_FIFO are left alone.
    ``COFORCE_RUNTIME_SLICE=0`` turns it off, another value gives the slice [µs]. Returns what
    held (for the reports): the slice and how many threads took it."""
    raw = os.environ.get(SLICE_ENV, "").strip()
    if ns is None:
        try:
            ns = int(float(raw) * 1000) if raw else SLICE_NS
        except ValueError:
            ns = SLICE_NS
    out = {"slice_us": None, "threads": 0}
    if ns <= 0 or not sys.platform.startswith("linux"):
        return out
    try:
        import ctypes
        import platform
        import struct

        nr = {"x86_64": (314, 315), "aarch64": (274, 275)}.get(platform.machine())
        if nr is None:
            return out
        libc = ctypes.CDLL(None, use_errno=True)
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except (OSError, AttributeError, ValueError):
        return out
    done, why = 0, None
    for tid in tids:
        try:
            if os.sched_getscheduler(tid) != os.SCHED_OTHER:
                continue  # SCHED_FIFO (opt-in) or another policy: not ours to change
            nice = os.getpriority(os.PRIO_PROCESS, tid)
        except OSError:
            continue  # the thread is gone
        # struct sched_attr (VER0, 48 bytes): size, policy, flags, nice, priority, runtime, ...
        attr = ctypes.create_string_buffer(struct.pack("<IIQiIQQQ", 48, 0, 0, nice, 0, ns, 0, 0))
        if libc.syscall(nr[0], tid, attr, 0) == 0:
            done += 1
        else:
            why = os.strerror(ctypes.get_errno())
    if done:
        out = {"slice_us": ns / 1000, "threads": done}
    elif why is not None:
        out["refused"] = why
    return out


def _sampled_attrs(law):
    from coforce.trajectories.joint import Sampled

    seen = set()
    for v in list(vars(law).values()) if hasattr(law, "__dict__") else []:
        if isinstance(v, Sampled) and id(v) not in seen:
            seen.add(id(v))
            yield v


def warm_up(laws, *, period_s: float, duration_s: float) -> dict:
    """Solve, before the clock starts, the desired-motion samples the run will look up (module
    docstring): every chunked trajectory the laws hold, at the control instants k·period_s.
    Returns what was done (for runtime.json)."""
    from coforce.trajectories.joint import ChunkedTrajectory

    t0 = time.perf_counter()
    n_steps = int(round(duration_s / period_s)) + 1
    walked = 0
    for law in laws:
        for traj in _sampled_attrs(law):
            if not isinstance(traj, ChunkedTrajectory):
                continue  # every sample already in memory
            period = traj.period
            if period is not None:
                # the first period and one sample past it: then every lookup is a held row
                last_t = min(duration_s, (period + 1) * traj.dt_s)
            else:
                # every sample of the run, kept: the trajectory holds a few chunks only, so a
                # longer run would solve its later chunks inside the run
                traj.keep_at_least(min(n_steps, traj.count))
                last_t = duration_s
            k = 0
            while k < n_steps and k * period_s <= last_t + 1e-12:
                traj.at(k * period_s)
                k += 1
            if period is not None and k < n_steps:
                traj.at(k * period_s)  # past the period: decides that the motion repeats
            traj.at(0.0)
            walked += k
    return {"samples_looked_up": walked, "seconds": time.perf_counter() - t0}


@contextmanager
def quiet_gc(enabled: bool = True):
    """No automatic garbage collection inside (what exists is frozen first); restored after."""
    if not enabled:
        yield
        return
    was = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()
        gc.unfreeze()


def _cpu_for(role_index: int) -> int | None:
    raw = os.environ.get(CPUS_ENV, "").strip()
    if not raw:
        return None
    try:
        cpus = [int(x) for x in raw.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{CPUS_ENV}={raw!r}: write core numbers, e.g. 1,0") from None
    return cpus[role_index % len(cpus)] if cpus else None


def apply_scheduling(role_index: int, *, who: str) -> dict:
    """The opt-in scheduling of this node (module docstring): ``role_index`` 0 for the plant,
    i + 1 for robot i's controller. Call before the Zenoh session opens (its threads inherit
    the policy and the affinity). Prints one line per refusal; returns what holds (for the
    reports)."""
    out: dict = {"fifo_priority": None, "cpu": None}
    try:
        cpu = _cpu_for(role_index)
    except ValueError as exc:
        print(f"coforce: {who}: {exc}; not pinned", file=sys.stderr, flush=True)
        cpu = None
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
            out["cpu"] = cpu
        except (OSError, AttributeError) as exc:
            why = getattr(exc, "strerror", None) or str(exc)
            print(
                f"coforce: {who}: cannot pin to core {cpu} ({why}); running unpinned",
                file=sys.stderr,
                flush=True,
            )
    raw = os.environ.get(FIFO_ENV, "").strip()
    if raw:
        try:
            prio = int(raw)
            if not 1 <= prio <= 99:
                raise ValueError
        except ValueError:
            print(
                f"coforce: {who}: {FIFO_ENV}={raw!r} is not a priority 1-99; normal scheduler",
                file=sys.stderr,
                flush=True,
            )
            return out
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
            out["fifo_priority"] = prio
        except (OSError, AttributeError) as exc:
            why = getattr(exc, "strerror", None) or str(exc)
            print(
                f"coforce: {who}: SCHED_FIFO refused ({why}: needs CAP_SYS_NICE or an rtprio "
                "limit, often missing in a container); running with the normal scheduler",
                file=sys.stderr,
                flush=True,
            )
    return out
