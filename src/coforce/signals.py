"""The vocabulary that control, sim and runtime share: measurements, commands and the
controller contracts (docs/architecture.md).

This is the lowest layer: controllers import only this (and models), never the simulator. A
decentralized controller's :class:`Measurement` holds only that robot's own signals.

The two contracts every law and every group of laws implements::

    Controller.step(t, y, m, /, *, want_info=False)       -> Step(command, memory, info)
    ControllerGroup.step_all(t, ys, m, /, *, want_info=False) -> GroupStep(commands, memory, info)

``info`` holds the diagnostics to log (a Lyapunov function, the sliding variable…); a law
computes them only when ``want_info`` is true and returns an empty mapping otherwise.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol, TypeVar

import numpy as np

__all__ = [
    "Measurement",
    "StackedMeasurements",
    "Command",
    "Step",
    "GroupStep",
    "Controller",
    "ControllerGroup",
    "NO_INFO",
]

M = TypeVar("M")

#: the ``info`` of a step that was not asked for diagnostics
NO_INFO: Mapping[str, Any] = {}


@dataclass(frozen=True, slots=True)
class Measurement:
    """What one robot's controller sees at a sample instant.

    Attributes:
        t: the robot's own clock reading [s].
        q: joint angles [rad], shape (N,) (for a robot modelled as a point: its position [m]).
        dq: joint velocities [rad/s], shape (N,).
        f: measured contact force [N], shape (M,) (the force sensor; the implicit
            controller ignores it). For a normalised surface this is the normal force.
        robot: index of the robot this measurement belongs to.
    """

    t: float
    q: np.ndarray
    dq: np.ndarray
    f: np.ndarray
    robot: int = 0


@dataclass(frozen=True, slots=True)
class StackedMeasurements(Sequence):
    """The measurements of N robots whose signals have equal shapes, stacked: row i of every
    array is robot i's own signal (``t`` (N,), ``q``/``dq`` (N, n), ``f`` (N, m)). It is a
    sequence of :class:`Measurement` (``ys[i]`` is robot i's), so any group can use it; a
    vectorised group (coforce.control.rigid_grasp.RobotBank) reads the stacked arrays directly."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    f: np.ndarray

    def __len__(self) -> int:
        return len(self.q)

    def __getitem__(self, i):  # type: ignore[override]
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        return Measurement(float(self.t[i]), self.q[i], self.dq[i], self.f[i], robot=int(i))

    def __iter__(self) -> Iterator[Measurement]:
        return (self[i] for i in range(len(self)))

    def replace_f(self, f: np.ndarray) -> StackedMeasurements:
        return StackedMeasurements(self.t, self.q, self.dq, f)

    @staticmethod
    def stack(ys: Sequence[Measurement]) -> StackedMeasurements:
        """The stacked form of any sequence of equal-shaped measurements (itself if it is one)."""
        if isinstance(ys, StackedMeasurements):
            return ys
        return StackedMeasurements(
            np.array([y.t for y in ys], float),
            np.array([y.q for y in ys]),
            np.array([y.dq for y in ys]),
            np.array([y.f for y in ys]),
        )


@dataclass(frozen=True, slots=True)
class Command:
    """What one robot's controller sends: joint torques [N·m] (forces [N] for a robot modelled
    as a point), shape (N,), held (zero-order hold) until the next sample."""

    tau: np.ndarray
    robot: int = 0


class Step(NamedTuple):
    """One sample of one law: the command, the memory for the next sample, the diagnostics."""

    command: Command
    memory: Any
    info: Mapping[str, Any]


class GroupStep(NamedTuple):
    """One sample of a group of laws.

    ``commands``: row i is robot i's command (torques or forces): a list of arrays, or one
    (N, n) array when every robot's command has the same size. ``memory``: the group's memory
    (opaque to the loop). ``info``: the diagnostics, each key an array with the robot along the
    first axis (``info["V"][i]`` is robot i's V), empty when not asked for.
    """

    commands: Sequence[np.ndarray]
    memory: Any
    info: Mapping[str, Any]


class Controller(Protocol[M]):
    """A sampled control law for one robot (docs/architecture.md).

    ``step`` takes the sample time, this robot's own measurement and the memory (integrators),
    and returns the command (held until the next sample), the new memory and, when
    ``want_info``, the diagnostics to log. It keeps no hidden state between calls: the memory
    is all there is.
    """

    period_s: float

    def initial_memory(self) -> M: ...

    def step(self, t: float, y: Measurement, m: M, /, *, want_info: bool = False) -> Step: ...


class ControllerGroup(Protocol):
    """The laws of all robots of an experiment, stepped together once per sample: a bank of
    per-robot laws (coforce.control.base.Bank), a vectorised bank, a centralized law, or the
    proxies of laws that run in other processes (coforce.runtime.link.RemoteGroup)."""

    period_s: float

    def initial_memory(self) -> Any: ...

    def step_all(
        self, t: float, ys: Sequence[Measurement], m: Any, /, *, want_info: bool = False
    ) -> GroupStep: ...
