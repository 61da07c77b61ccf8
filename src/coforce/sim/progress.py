"""Progress of the simulation loops, for the command line's progress bars.

The loops call :func:`tick` every :data:`EVERY` samples (one integer test per sample when
nobody listens). ``with reporting(callback):`` makes ``callback(k, K)`` receive the sample
index and the sample count of whatever loop is running, in this thread only. The library never
prints: the callback decides (``coforce run`` draws a rich bar for long runs).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from contextlib import contextmanager

__all__ = ["EVERY", "tick", "samples", "reporting"]

#: the loops report every this many samples (a power of two: ``k & (EVERY - 1) == 0``)
EVERY = 256

_local = threading.local()


def tick(k: int, K: int) -> None:
    """Report that sample ``k`` of ``K`` is being computed (no-op without a listener)."""
    cb = getattr(_local, "callback", None)
    if cb is not None:
        cb(k, K)


def samples(K: int):
    """``for k in samples(K):`` is ``for k in range(K):`` that reports (:func:`tick`) every
    :data:`EVERY` samples: the loops' one way to report progress and to be stopped
    (``coforce.interrupts.check`` listens through it)."""
    for k in range(K):
        if not k & (EVERY - 1):
            tick(k, K)
        yield k


@contextmanager
def reporting(callback: Callable[[int, int], None]):
    """Send the loops' progress to ``callback(k, K)`` while the block runs (this thread)."""
    prev = getattr(_local, "callback", None)
    _local.callback = callback
    try:
        yield
    finally:
        _local.callback = prev
