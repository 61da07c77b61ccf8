"""The one stepping loop: a sampled controller group (zero-order hold) driving a plant.

Every experiment kind, every plant (coforce's constrained plants, MuJoCo, the distributed
runtime's link) and every controller group run through :func:`run_loop`. Timing of one
control sample k (t_k = k·T, T the group's period):

1. ``plant.observe(s, t_k)``: each robot's measurement through its sensor models, under the
   commands held *so far* (u_{k−1}; before t = 0 the plant's initial hold): causal readings.
2. Each reading passes the :class:`~coforce.sim.guards.ReadingGuard`: a NaN/Inf or saturated
   force is replaced by the experiment's safe value (``log.setpoints``) before a law sees it.
3. ``group.step_all``: the commands u_k, the new memory and (``want_info``) the diagnostics.
4. ``plant.truth(s, t_k, u_k)``: the logged truth at t_k under u_k (*after* the update: the
   force that acts at the start of [t_k, t_{k+1})); ``log.row`` adds the experiment's own
   signals (desired values, diagnostics). The sample is logged, then the limits are checked
   (``plant.check``, ``log.check``): the sample that shows the trouble is kept.
5. ``plant.advance(s, u_k, t_k, T)``: the plant integrates [t_k, t_{k+1}) with u_k held, in
   integrator steps of its own (the control period and the integrator step are independent).

Numerical trouble (a :class:`~coforce.errors.CoforceError` raised anywhere in the sample)
stops the loop with a diagnosis; Ctrl-C/SIGTERM (``KeyboardInterrupt``) stops it too. Either
way the samples logged so far are kept (status "aborted" or "interrupted"). Progress is
reported through :mod:`coforce.sim.progress`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar

import numpy as np

from coforce import interrupts
from coforce.control.base import StackedInfo, as_group
from coforce.errors import CoforceError, NumericalError
from coforce.results.trajectory import Trajectory
from coforce.signals import NO_INFO, ControllerGroup, GroupStep, Measurement, StackedMeasurements
from coforce.sim import progress as _progress
from coforce.sim.guards import ReadingGuard

__all__ = [
    "Plant",
    "Log",
    "SimulationResult",
    "run_loop",
    "substeps",
    "HeldSteps",
    "check_finite_commands",
]

S = TypeVar("S")


class Plant(Protocol[S]):
    """What the loop drives (module docstring). ``S`` is the plant's state; the plant may keep
    in it what one sample computes twice (the terms of t_k shared by observe, truth and the
    first integrator stage)."""

    def initial_state(self) -> S: ...

    def observe(self, s: S, t: float) -> Sequence[Measurement]: ...

    def truth(self, s: S, t: float, commands: Sequence[np.ndarray]) -> Mapping[str, Any]: ...

    def check(self, truth: Mapping[str, Any], t: float) -> None: ...

    def advance(self, s: S, commands: Sequence[np.ndarray], t: float, T: float) -> S: ...


class Log(Protocol):
    """The experiment's side of the loop: the guard's safe values, what it logs beside the
    plant's truth, its own limits. ``units`` names every logged signal's unit."""

    units: Mapping[str, str]

    def setpoints(self, t: float) -> Sequence[np.ndarray | None]: ...

    def row(
        self, t: float, ys: Sequence[Measurement], step: GroupStep, truth: Mapping[str, Any]
    ) -> Mapping[str, Any]: ...

    def check(self, row: Mapping[str, Any], t: float) -> None: ...


@dataclass
class SimulationResult:
    trajectory: Trajectory
    status: str  # "complete" | "aborted" | "interrupted"
    diagnosis: str | None
    wall_time_s: float
    #: what the guards saw (coforce.sim.guards.ReadingGuard.summary): bad readings per robot, events
    guards: dict | None = None
    #: the final memory of the controller group and the final plant state
    memory: Any = None
    state: Any = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        return self.status == "complete"


def substeps(T: float, dt_s: float) -> tuple[int, float]:
    """(n, h): the integrator steps of one control period T, h = T/n; dt_s must divide T."""
    n = int(round(T / dt_s))
    if n < 1 or abs(n * dt_s - T) > 1e-12 * max(1.0, T):
        raise CoforceError(f"integrator step {dt_s} s must divide the control period {T} s")
    return n, T / n


class HeldSteps:
    """The integrator substeps of one control period under held commands (zero-order hold),
    for a plant whose ``step(x, v, u, h, start=None) -> (x, v, f)`` takes one step of size h
    (``start``: the first stage, already computed). (n, h) is computed once per period."""

    def __init__(self, dt_s: float):
        self.dt_s, self.T, self.n, self.h = dt_s, None, 1, 0.0

    def of(self, T: float) -> tuple[int, float]:
        if T != self.T:
            self.T, (self.n, self.h) = T, substeps(T, self.dt_s)
        return self.n, self.h

    def run(self, step, x, v, u, T: float, *, start=None):
        """(x, v) after the period T from (x, v) under the held command u."""
        n, h = self.of(T)
        x, v, _ = step(x, v, u, h, start=start)
        for _ in range(1, n):
            x, v, _ = step(x, v, u, h)
        return x, v


def check_finite_commands(commands: Sequence[np.ndarray], t: float) -> None:
    """Stop on a NaN/Inf command: one sum per command (NaN/Inf anywhere makes it non-finite,
    tot - tot != 0), one for all the robots when the commands are one (N, n) array; only
    then the elementwise test, which names the robot (a finite sum may also have overflowed)."""
    if type(commands) is tuple or type(commands) is list:
        for u in commands:
            if type(u) is np.ndarray and u.ndim == 1:
                tot = sum(u.tolist())  # on a short vector, cheaper than u.sum()
            else:
                tot = float(np.sum(u))
            if tot - tot != 0.0:
                break
        else:
            return
    else:
        tot = sum(np.ravel(commands).tolist())
        if tot - tot == 0.0:
            return
    for i, u in enumerate(commands):
        if not np.all(np.isfinite(u)):
            who = "the controller" if len(commands) == 1 else f"robot {i}'s controller"
            raise NumericalError(f"{who} returned a NaN/Inf command", time_s=t)


def _guarded(
    guard: ReadingGuard, t: float, ys: Sequence[Measurement], safe: Sequence
) -> Sequence[Measurement]:
    """The measurements with each bad force reading replaced (ReadingGuard)."""
    if type(ys) is not list and isinstance(ys, StackedMeasurements):
        f = guard.check_rows(t, ys.f, safe)
        return ys if f is ys.f else ys.replace_f(f)
    out = None  # copied on the first replaced reading only
    for i, y in enumerate(ys):
        f = guard.check(t, y.f, safe[i], i)
        if f is not y.f:
            if out is None:
                out = list(ys)
            out[i] = Measurement(y.t, y.q, y.dq, f, robot=y.robot)
    return ys if out is None else out


class _OneLaw:
    """A group of one law: what :class:`~coforce.control.base.Bank` of one does (memory: a list
    of one; info: a :class:`~coforce.control.base.StackedInfo` of one), without its loop."""

    __slots__ = ("law", "period_s")

    def __init__(self, law):
        self.law, self.period_s = law, float(law.period_s)

    def initial_memory(self) -> list:
        return [self.law.initial_memory()]

    def step_all(self, t: float, ys, m: list, /, *, want_info: bool = False) -> GroupStep:
        y = ys[0]
        cmd, mem, info = self.law.step(y.t, y, m[0], want_info=want_info)
        return GroupStep((cmd.tau,), [mem], StackedInfo((info,)) if want_info else NO_INFO)


def _group(controllers) -> ControllerGroup:
    if hasattr(controllers, "step") and not hasattr(controllers, "step_all"):
        return _OneLaw(controllers)  # the single-arm loop: one law, no bank around it
    return as_group(controllers)


class _Rows:
    """The logged arrays, allocated (NaN) from the first row's shapes."""

    def __init__(self, K: int):
        self.K, self.sig = K, None

    def put(self, k: int, row: Mapping[str, Any]) -> None:
        sig = self.sig
        if sig is None:
            sig = self.sig = {
                name: np.full((self.K, *np.shape(v)), np.nan) for name, v in row.items()
            }
        for name, v in row.items():
            sig[name][k] = v


def run_loop(
    plant: Plant,
    controllers,
    *,
    duration_s: float,
    log: Log,
    guard: ReadingGuard | None = None,
    state=None,
    memory=None,
    want_info: bool = True,
    attrs: Mapping[str, Any] | None = None,
    on_sample: Callable[[int, float], None] | None = None,
) -> SimulationResult:
    """Run the closed loop for ``duration_s`` (module docstring) and return what was logged.

    Args:
        plant: a :class:`Plant`.
        controllers: a :class:`~coforce.signals.ControllerGroup`, one law, or a list of laws
            (stepped as a :class:`~coforce.control.base.Bank`).
        log: the experiment's :class:`Log`.
        guard: the force-reading guard (default: no range, 50 ms of bad readings at most).
        state, memory: start from these (default: the plant's initial state, the group's
            initial memory).
        want_info: ask the laws for their diagnostics every sample (what ``log.row`` logs).
        attrs: attributes of the trajectory (``period_s`` is added).
    """
    group: ControllerGroup = _group(controllers)
    T = float(group.period_s)
    K = int(round(duration_s / T)) + 1
    s = plant.initial_state() if state is None else state
    mem = group.initial_memory() if memory is None else memory
    rows = _Rows(K)
    status, diagnosis, logged = "complete", None, 0
    t_axis = np.arange(K) * T
    guard = guard or ReadingGuard(1)
    row_of, setpoints, log_check = log.row, log.setpoints, log.check
    observe, truth_of, plant_check, advance = plant.observe, plant.truth, plant.check, plant.advance
    # the plant's compiled inner loop, if it has one for this group and log: it runs runs of
    # ordinary samples (at most EVERY at a time, so progress and Ctrl-C are seen as often as
    # here) and stops before any sample that needs more; this loop runs that one itself
    fast = getattr(plant, "fast_samples", None)
    fast = fast(group, log, guard, want_info, T) if fast is not None else None
    wall0 = time.perf_counter()
    try:
        k, next_tick, every = 0, 0, _progress.EVERY
        while True:
            if k >= next_tick:
                _progress.tick(k, K)
                next_tick = (k // every + 1) * every
            if fast is not None and rows.sig is not None and k < K - 1 and on_sample is None:
                k2, s, mem = fast(k, min(next_tick, K - 1), s, mem, rows.sig)
                if k2 > k:
                    k = logged = k2
                    continue
            t = k * T
            ys = _guarded(guard, t, observe(s, t), setpoints(t))
            gs = group.step_all(t, ys, mem, want_info=want_info)
            mem = gs.memory
            check_finite_commands(gs.commands, t)
            truth = truth_of(s, t, gs.commands)
            row = row_of(t, ys, gs, truth)
            rows.put(k, row)
            logged = k + 1  # sample k is complete: it is kept whatever happens next
            plant_check(truth, t)
            log_check(row, t)
            if on_sample is not None:
                on_sample(k, t)
            if k == K - 1:
                break
            s = advance(s, gs.commands, t, T)
            k += 1
    except CoforceError as exc:
        status, diagnosis = "aborted", str(exc)
    except KeyboardInterrupt:
        status, diagnosis = "interrupted", interrupts.describe()
    wall = time.perf_counter() - wall0
    sig = rows.sig or {}
    tr = Trajectory(t_axis, sig, dict(log.units), {"period_s": T, **(attrs or {})})
    if logged < K:
        tr = tr.truncated(logged)
    return SimulationResult(tr, status, diagnosis, wall, guard.summary(), mem, s)
