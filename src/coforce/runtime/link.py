"""The plant's side of the controller link, and the proxies the simulation loops call.

The one loop (coforce.sim.loop) is unchanged: it steps a controller group. For a distributed
run the plant node hands it a :class:`RemoteGroup`, a group whose ``step_all`` sends each robot
its own Measurement over a :class:`Link` and returns the commands that come back.

One exchange per control sample k (:meth:`Link.exchange`):

1. **Network model** (chosen, reproducible from its seed, the same in both clock modes):
   robot i's measurement reaches it ``delay_periods[i]`` samples late (it then carries its
   original time stamp), and is lost with probability ``loss[i]``; a robot whose measurement was
   lost is not waited for, and the plant holds its last command.
2. **Clock mode.** *Lock-step* (default): the plant waits until every robot it sent a
   measurement to has answered, so the run is the in-process run exactly; a robot that does not
   answer within ``lockstep_timeout_s`` of wall time is declared faulty. *Real-time*: the plant
   publishes at wall-clock instants t₀ + k·T and waits until t₀ + (k+1)·T; a command not there
   by then is a deadline miss (the last command is held); ``watchdog_periods`` misses in a row
   make a fault. Commands for older samples are dropped and counted as late.
3. **Fault.** The faulty robot gets the documented safe fallback from then on — arms: gravity
   compensation with joint damping, τ = G(q) − D q̇ (D = ``FALLBACK_DAMPING`` N·m·s/rad, on the
   nominal model); point robots: pure damping, F = −b ẋ — while the others keep running; after
   ``fallback_s`` of simulated time the run stops with :class:`ControllerFault` (status
   "aborted", data kept). A controller that restarts cannot rejoin: its memory (integrators)
   died with it, and resuming from a zero memory would step the torque; the run says so.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from coforce.control.base import StackedInfo
from coforce.errors import CoforceError
from coforce.signals import NO_INFO, GroupStep, Measurement

__all__ = [
    "NetworkModel",
    "Link",
    "LocalLink",
    "ControllerFault",
    "Fallback",
    "RemoteGroup",
    "FALLBACK_DAMPING",
]

#: joint damping of the arms' fallback [N·m·s/rad] and the point robots' [N·s/m] (chosen)
FALLBACK_DAMPING = 20.0


class ControllerFault(CoforceError):
    """A controller stopped answering (watchdog) or sent nothing usable; the run is aborted."""


@dataclass(frozen=True)
class NetworkModel:
    """Per-robot measurement delay [samples] and loss probability, drawn from ``seed``."""

    delay_periods: tuple[int, ...] = ()
    loss: tuple[float, ...] = ()
    seed: int = 0

    def for_robots(self, n: int) -> NetworkModel:
        d = tuple(self.delay_periods) + (0,) * (n - len(self.delay_periods))
        p = tuple(self.loss) + (0.0,) * (n - len(self.loss))
        if len(d) > n or len(p) > n or any(x < 0 for x in d) or any(not 0 <= x < 1 for x in p):
            raise CoforceError(
                f"network model: need at most {n} delays >= 0 and loss probabilities in [0, 1)"
            )
        return NetworkModel(d, p, self.seed)


@dataclass
class RobotStats:
    sent: int = 0
    answered: int = 0
    lost_injected: int = 0
    deadline_misses: int = 0
    late: int = 0
    ignored: int = 0
    malformed: int = 0  # ours (run id, robot) but not a well-formed message of its kind
    refused: int = 0  # a second controller's HELLO for this robot (only the first is accepted)
    held: int = 0
    rtt_s: list = field(default_factory=list)
    miss_k: list = field(default_factory=list)  # the samples missed (the first 100000)
    fault: dict | None = None
    controller: dict | None = None  # what the controller reported when it left (BYE)

    def summary(self) -> dict:
        r = np.asarray(self.rtt_s) * 1e6
        out = {
            k: getattr(self, k)
            for k in (
                "sent",
                "answered",
                "lost_injected",
                "deadline_misses",
                "late",
                "ignored",
                "malformed",
                "refused",
                "held",
            )
        }
        out.update(
            {
                "rtt_median_us": float(np.median(r)) if r.size else None,
                "rtt_p99_us": float(np.percentile(r, 99)) if r.size else None,
                "rtt_max_us": float(r.max()) if r.size else None,
                # runs of consecutive misses: one long stall or many short ones
                "miss_runs": _runs(self.miss_k),
                "fault": self.fault,
                "controller": self.controller,
            }
        )
        return out


def _runs(ks: list, top: int = 5) -> dict:
    """Runs of consecutive sample indices: how many, the longest ``top`` (first sample,
    length)."""
    runs: list[list[int]] = []
    for k in ks:
        if runs and k == runs[-1][0] + runs[-1][1]:
            runs[-1][1] += 1
        else:
            runs.append([k, 1])
    longest = sorted(runs, key=lambda r: (-r[1], r[0]))[:top]
    return {"count": len(runs), "longest": [{"k": k, "length": n} for k, n in longest]}


class Fallback:
    """The safe command for a robot whose controller is gone (module docstring)."""

    def __init__(self, local):
        robot = getattr(local, "robot", None)
        if robot is not None and hasattr(robot, "model"):
            self._robot, self._data = robot, robot.new_data()
            self.label = f"gravity compensation with joint damping {FALLBACK_DAMPING:g} N*m*s/rad"
        else:
            self._robot, self.label = None, f"damping {FALLBACK_DAMPING:g} N*s/m"

    def __call__(self, y: Measurement) -> np.ndarray:
        if self._robot is None:
            return -FALLBACK_DAMPING * np.asarray(y.dq, float)
        return (
            pin.computeGeneralizedGravity(self._robot.model, self._data, y.q)
            - FALLBACK_DAMPING * y.dq
        )


class Link:
    """Common part: network model, held commands, watchdog, fallback, statistics. Subclasses
    implement :meth:`_round` (send these measurements, return the answers that came)."""

    mode = "lockstep"
    lockstep_timeout_s = 1.0

    def __init__(
        self,
        n: int,
        *,
        period_s: float,
        fallbacks: list,
        net: NetworkModel | None = None,
        watchdog_periods: int | None = None,
        fallback_s: float = 0.1,
    ):
        self.n, self.period_s = n, float(period_s)
        self.net = (net or NetworkModel()).for_robots(n)
        self.fallbacks = fallbacks
        self.watchdog = (
            int(watchdog_periods)
            if watchdog_periods
            else max(1, math.ceil(0.010 / self.period_s - 1e-9))
        )  # default: 10 ms
        self.fallback_s = float(fallback_s)
        self._rng = np.random.default_rng(self.net.seed)
        self._fifo = [deque(maxlen=d + 1) for d in self.net.delay_periods]
        self._last: list[tuple[np.ndarray, dict] | None] = [None] * n
        self._misses = [0] * n
        self._fault_t: list[float | None] = [None] * n
        self.stats = [RobotStats() for _ in range(n)]

    def _round(
        self, k: int, t: float, sends: dict[int, Measurement]
    ) -> dict[int, tuple[np.ndarray, dict]]:
        raise NotImplementedError

    def exchange(self, k: int, t: float, meas: list[Measurement]) -> list[tuple[np.ndarray, dict]]:
        """Commands (τ_i, info_i) for sample k at plant time t (module docstring)."""
        sends = {}
        for i, y in enumerate(meas):
            if self._fault_t[i] is not None:
                continue
            self._fifo[i].append(y)
            y_out = self._fifo[i][0]  # delay_periods[i] samples old once the FIFO is full
            if self.net.loss[i] > 0 and self._rng.random() < self.net.loss[i]:
                self.stats[i].lost_injected += 1
                continue
            sends[i] = y_out
        got = self._round(k, t, sends)
        out = []
        for i, y in enumerate(meas):
            if i in got:
                self._last[i], self._misses[i] = got[i], 0
            elif i in sends and self._fault_t[i] is None:
                self._misses[i] += 1
                self.stats[i].deadline_misses += 1
                if len(self.stats[i].miss_k) < 100_000:
                    self.stats[i].miss_k.append(k)
                if self.mode == "lockstep" or self._misses[i] >= self.watchdog:
                    self._declare_fault(
                        i,
                        t,
                        "did not answer"
                        + (
                            f" within {self.lockstep_timeout_s:g} s (lock-step)"
                            if self.mode == "lockstep"
                            else f" for {self._misses[i]} periods in a row (watchdog)"
                        ),
                    )
            if self._fault_t[i] is not None:
                if t - self._fault_t[i] >= self.fallback_s - 1e-12:
                    f = self.stats[i].fault
                    raise ControllerFault(
                        f"robot {i}'s controller {f['reason']} at t = {f['t_s']:.4g} s; the fallback ({f['fallback']}) "
                        f"held it for {self.fallback_s:g} s, then the run stopped. A restarted controller cannot rejoin: "
                        "its integrators died with it"
                    )
                info = self._last[i][1] if self._last[i] is not None else {}
                out.append((np.asarray(self.fallbacks[i](y), float), info))
            elif self._last[i] is None:
                self.stats[i].held += 1
                out.append((np.asarray(self.fallbacks[i](y), float), {}))
            else:
                if i not in got:
                    self.stats[i].held += 1
                out.append(self._last[i])
        return out

    def _declare_fault(self, i: int, t: float, reason: str) -> None:
        self._fault_t[i] = t
        self.stats[i].fault = {"t_s": t, "reason": reason, "fallback": self.fallbacks[i].label}

    def report(self) -> dict:
        return {
            "mode": self.mode,
            "period_s": self.period_s,
            "watchdog_periods": self.watchdog,
            "fallback_s": self.fallback_s,
            "network_model": {
                "delay_periods": list(self.net.delay_periods),
                "loss": list(self.net.loss),
                "seed": self.net.seed,
            },
            "robots": [s.summary() for s in self.stats],
        }

    def close(self) -> None:
        pass


class LocalLink(Link):
    """The controllers in this process, behind the same network model (for tests and studies:
    a distributed lock-step run with delay and loss equals the in-process run with this link)."""

    lockstep_timeout_s = 0.0

    def __init__(self, controllers: list, **kw):
        super().__init__(
            len(controllers),
            period_s=controllers[0].period_s,
            fallbacks=[Fallback(c) for c in controllers],
            **kw,
        )
        self.controllers = controllers
        self.memories = [c.initial_memory() for c in controllers]

    def _round(self, k, t, sends):
        out = {}
        for i, y in sends.items():
            cmd, self.memories[i], info = self.controllers[i].step(
                y.t, y, self.memories[i], want_info=True
            )
            out[i] = (np.asarray(cmd.tau, float), info)
            self.stats[i].sent += 1
            self.stats[i].answered += 1
        return out


# ----------------------------------------------------------------------------- proxies
class RemoteGroup:
    """The controllers of an experiment's robots, each in its own process, as one
    :class:`~coforce.signals.ControllerGroup`: :meth:`step_all` sends robot i its own
    Measurement over the :class:`Link` (one exchange per sample) and returns the commands that
    come back, with each robot's info from the wire. ``local_info(ys)``, if given, computes the
    logged info here instead (the rigid grasp's desired states, from the shared plan, exactly
    as the in-process bank does). The locally built laws are kept (``controllers``) for their
    attributes (plans, gains), never stepped. Memory: the remote processes hold it; the loop's
    memory is None."""

    def __init__(self, locals_: list, link: Link, *, local_info=None):
        self.controllers = list(locals_)
        self.link = link
        self.period_s = float(self.controllers[0].period_s)
        self._local_info = local_info
        self._k = 0

    def __len__(self) -> int:
        return len(self.controllers)

    def initial_memory(self) -> None:
        return None

    def step_all(self, t: float, ys, m, /, *, want_info: bool = False) -> GroupStep:
        answers = self.link.exchange(self._k, float(t), list(ys))
        self._k += 1
        cmds = [tau for tau, _ in answers]
        if not want_info:
            return GroupStep(cmds, m, NO_INFO)
        if self._local_info is not None:
            return GroupStep(cmds, m, self._local_info(ys))
        return GroupStep(cmds, m, StackedInfo([info for _, info in answers]))
