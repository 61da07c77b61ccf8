"""The controller contract (DESIGN.md): period, explicit memory, a pure-ish step."""

from __future__ import annotations

from typing import Protocol, TypeVar

from coforce.signals import Command, Measurement

Memory = TypeVar("Memory")

__all__ = ["Controller"]


class Controller(Protocol[Memory]):
    """A sampled control law.

    ``__call__`` takes the sample time, this robot's own measurement and the memory
    (integrators), and returns the command (held until the next sample) and the new
    memory. It must not keep hidden state between calls: the memory is all there is.
    """

    period_s: float

    def initial_memory(self) -> Memory: ...

    def __call__(self, t: float, y: Measurement, m: Memory) -> tuple[Command, Memory]: ...
