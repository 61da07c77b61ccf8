"""Guards on the measurement path: a force reading that cannot be trusted never reaches a law.

A real force/torque sensor can return NaN/Inf (a dropped or corrupt frame) or sit on its rail
(saturated: the true force is beyond its range, the reading is not the force). Each loop passes
every robot's reading through :class:`ReadingGuard` before its controller sees it.

**The safe command (documented choice).** A bad reading is replaced by that robot's *force
setpoint* (f_d for an arm on a surface, f_des for a robot holding the load). The force error
the law sees is then zero, so its force integral holds its value (ΔF of (A20)/(A21), the
squeeze integral of (B20)) and the law runs on motion feedback alone for that sample. For the
arm this is Liu & Arimoto's implicit controller (A10)–(A13) with a held force feedforward, whose
stability (Theorem 1) needs no sensor at all; for the grasp it is the PD law (B14) with the
held integral (Theorem 1 of Part B). No torque is invented from a reading that is not a force.
The wrist sensors of the dual-arm experiment read a wrench in sensor axes that includes the
tool's weight and inertia, so there the loop has no setpoint in the sensor's terms: a bad wrist
reading is replaced by that arm's *last good reading* (sample-and-hold), for at most ``max_bad_s``.

Every bad sample is recorded as an event (time, robot, kind, the reading). When a robot's
readings stay bad for longer than ``max_bad_s`` (chosen: 50 ms = 50 samples at 1 kHz, long
enough to ride out a dropped frame, short against the force loop's ~0.1 s settling) the run
stops with a diagnosis: the sensor is not dropping frames, it has failed.
"""

from __future__ import annotations

import math

import numpy as np

from coforce.errors import NumericalError

__all__ = ["ReadingGuard", "MAX_EVENTS", "guard_meta"]

#: at most this many events are kept per run (the count goes on; a failing sensor at 1 kHz
#: would otherwise log thousands of identical lines)
MAX_EVENTS = 200


class ReadingGuard:
    """Check each robot's force reading; replace a bad one by the safe value (module docstring).

    Args:
        n_robots: readings per sample.
        range_N: the sensor's range; a reading with a component at or beyond ±range_N is
            saturated (``inf``: no range).
        max_bad_s: how long a robot's readings may stay bad before the run stops.
    """

    def __init__(self, n_robots: int = 1, *, range_N: float = math.inf, max_bad_s: float = 0.05):
        if not max_bad_s >= 0:
            raise ValueError("max_bad_s must be >= 0")
        self.n, self.range_N, self.max_bad_s = n_robots, float(range_N), float(max_bad_s)
        self.events: list[dict] = []
        self.bad_samples = [0] * n_robots
        self._bad_since: dict[int, float] = {}  # robot → when its current run of bad readings began
        self._last: list[np.ndarray | None] = [None] * n_robots

    def _all_good(self, f: np.ndarray) -> bool:
        """One vectorised test: every value finite (NaN/Inf anywhere makes the sum non-finite,
        tot - tot != 0) and inside the range."""
        tot = float(np.sum(f))
        return tot - tot == 0.0 and (
            self.range_N == math.inf or float(np.max(np.abs(f))) < self.range_N
        )

    def _kind(self, f: np.ndarray) -> str | None:
        if not np.all(np.isfinite(f)):
            return "nan" if np.any(np.isnan(f)) else "inf"
        if np.any(np.abs(f) >= self.range_N):
            return "saturated"
        return None

    def good(self, robot: int, f: np.ndarray) -> None:
        """Record a good reading that :meth:`check` did not see (the compiled inner loop
        checks its readings itself and hands over the last one)."""
        self._last[robot] = f
        if self._bad_since:
            self._bad_since.pop(robot, None)

    def check(self, t: float, f: np.ndarray, safe: np.ndarray | None, robot: int = 0) -> np.ndarray:
        """The reading to hand to robot ``robot``'s controller at time ``t``: ``f`` if it is good,
        else ``safe`` (its force setpoint; None, or a setpoint of another shape than the reading:
        its last good reading, zeros before the first).
        Raises NumericalError when the readings stayed bad for ``max_bad_s``."""
        kind = (
            None if self._all_good(f) else self._kind(f)
        )  # _kind: finite values whose sum overflowed are good
        if kind is None:
            self._last[robot] = f
            if self._bad_since:
                self._bad_since.pop(robot, None)
            return f
        if safe is not None and np.shape(safe) != np.shape(f):
            safe = None  # a setpoint of another shape than the reading is no substitute for it
        safe_is_setpoint = safe is not None
        if safe is None:
            safe = self._last[robot] if self._last[robot] is not None else np.zeros_like(f)
        self.bad_samples[robot] += 1
        if len(self.events) < MAX_EVENTS:
            self.events.append(
                {
                    "t_s": float(t),
                    "robot": robot,
                    "kind": f"force reading {kind}",
                    "reading": [float(x) if math.isfinite(x) else str(x) for x in np.ravel(f)],
                    "action": "replaced by the force setpoint (force integral held)"
                    if safe_is_setpoint
                    else "replaced by the last good reading",
                }
            )
        since = self._bad_since.setdefault(robot, t)
        if t - since >= self.max_bad_s - 1e-12:
            raise NumericalError(
                f"robot {robot}'s force sensor failed: readings {kind} since t = {since:.6g} s "
                f"({self.bad_samples[robot]} bad samples, limit {self.max_bad_s:g} s); each was replaced by the safe value "
                "until then",
                time_s=t,
            )
        return np.asarray(safe, float).copy()

    def check_rows(self, t: float, f: np.ndarray, safe: np.ndarray) -> np.ndarray:
        """:meth:`check` for every robot at once: row i of ``f`` (N, m) is robot i's reading, row i
        of ``safe`` its setpoint. One vectorised test when every reading is good (the usual case)."""
        if self._all_good(
            f
        ):  # no per-robot work on the hot path (the last good reading is only needed when safe is None)
            if self._bad_since:
                self._bad_since.clear()
            return f
        return np.stack([self.check(t, f[i], safe[i], i) for i in range(self.n)])

    def summary(self) -> dict:
        """For metrics/meta: bad samples per robot and the kept events."""
        return {
            "bad_force_readings": list(self.bad_samples),
            "events": list(self.events),
            "events_dropped": max(0, sum(self.bad_samples) - len(self.events)),
        }


def guard_meta(summary: dict | None) -> dict:
    """What a run folder's meta.json records of the guards: nothing when every reading was good,
    else ``sensor_events`` (time, robot, kind, reading, action; at most MAX_EVENTS),
    ``bad_force_readings`` (per robot) and ``sensor_events_dropped``."""
    if not summary or not any(summary.get("bad_force_readings", ())):
        return {}
    return {
        "sensor_events": summary["events"],
        "bad_force_readings": summary["bad_force_readings"],
        "sensor_events_dropped": summary["events_dropped"],
    }
