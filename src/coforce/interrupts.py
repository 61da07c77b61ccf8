"""Stopping a long command on Ctrl-C (SIGINT) or SIGTERM, with one code path for both.

The command line (``coforce.cli.main``, only there, restored on return) installs
:func:`handling`: SIGINT raises ``KeyboardInterrupt`` as usual, SIGTERM raises
:class:`Terminated`, a ``KeyboardInterrupt`` subclass, so every simulation loop that keeps its
samples on Ctrl-C (status ``"interrupted"``) keeps them on SIGTERM too. The signal is also
recorded: from then on :func:`check` raises again (the loops call it through the progress
hook, so the next loop stops at its first sample), no new run folder is started
(``coforce.results.run_folder.RunFolder.create``), and the exit code is 130 (SIGINT) or 143
(SIGTERM). A library user who never enters :func:`handling` sees none of this.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

__all__ = [
    "Terminated",
    "handling",
    "deferred",
    "requested",
    "check",
    "exit_code",
    "describe",
]


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C's KeyboardInterrupt would be."""


_state: dict = {"signal": None, "defer": 0}


def requested() -> str | None:
    """ "SIGINT" or "SIGTERM" once a stop was asked for inside :func:`handling`, else None."""
    return _state["signal"]


def check(*_args) -> None:
    """Raise (KeyboardInterrupt or Terminated) if a stop was asked for. Its signature fits the
    simulation loops' progress hook (``coforce.sim.progress.reporting``)."""
    sig = _state["signal"]
    if sig == "SIGTERM":
        raise Terminated()
    if sig is not None:
        raise KeyboardInterrupt()


def exit_code() -> int:
    """The shell's convention, 128 + the signal number: 143 for SIGTERM, else 130."""
    return 143 if _state["signal"] == "SIGTERM" else 130


def describe() -> str:
    """What stopped the run, for meta.json's diagnosis."""
    if _state["signal"] == "SIGTERM":
        return "interrupted by SIGTERM"
    return "interrupted by the user (Ctrl-C)"


@contextmanager
def deferred():
    """Inside the block a SIGINT or SIGTERM is recorded (:func:`requested`, :func:`check`) but
    raises nothing, so the write in progress (a run's final files) finishes instead of being
    cut, or of the exception landing inside a library's callback where it is only printed;
    after the block the caller asks :func:`requested` and ends the run "interrupted"."""
    _state["defer"] += 1
    try:
        yield
    finally:
        _state["defer"] -= 1


@contextmanager
def handling():
    """Inside the block, SIGINT and SIGTERM stop the command as described in the module
    docstring; the previous handlers and state are restored on leaving. A signal this process
    inherited as ignored stays ignored. Outside the main thread (where handlers cannot be set)
    it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_signal(signum, _frame):
        name = "SIGTERM" if signum == signal.SIGTERM else "SIGINT"
        if _state["signal"] is None:
            _state["signal"] = name
        if _state["defer"]:
            return  # inside deferred(): recorded; the block's write finishes first
        raise Terminated() if name == "SIGTERM" else KeyboardInterrupt()

    sigs = (signal.SIGINT, signal.SIGTERM)
    old = {s: signal.getsignal(s) for s in sigs}
    before = _state["signal"]
    try:
        for s in sigs:
            if (
                old[s] != signal.SIG_IGN
            ):  # an ignored signal stays ignored (e.g. SIGINT for `cmd &` in a script)
                signal.signal(s, on_signal)
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)
        _state["signal"] = before
