"""Exceptions of coforce.

Every error says what to fix: the file and field, what was found, what is allowed.
The CLI prints ``str(error)`` as one line and exits with code 2 (bad input) or 3
(numerical trouble during a run); ``--debug`` shows the traceback.
"""

from __future__ import annotations

__all__ = [
    "CoforceError",
    "ScenarioError",
    "ModelError",
    "ConstraintError",
    "NumericalError",
    "one_line",
]


class CoforceError(Exception):
    """Base class of every error coforce raises on purpose."""


class ScenarioError(CoforceError):
    """A scenario file or override is invalid.

    Args:
        message: what is wrong and what is allowed.
        source: the file (or ``--set``) the value came from.
        field: dotted path of the offending field, e.g. ``gains.K_s``.
    """

    def __init__(self, message: str, *, source: str | None = None, field: str | None = None):
        self.source = one_line(source) if source else source
        self.field = one_line(field) if field else field
        self.message = one_line(message)
        where = ": ".join(x for x in (self.source, self.field) if x)
        super().__init__(f"{where}: {self.message}" if where else self.message)


def one_line(text: str) -> str:
    """``text`` on one line: line breaks, tabs and other control characters (e.g. from a key or a
    library's message) are shown escaped (``\\n``), so an error stays one line."""
    text = str(text)
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class ModelError(CoforceError):
    """A robot model (URDF, frame name, armature) cannot be used as asked."""


class ConstraintError(CoforceError):
    """The constraint cannot be satisfied or its Jacobian is singular (rank < M)."""


class NumericalError(CoforceError):
    """A simulation produced NaN/Inf, a singular matrix, or diverged.

    ``time_s`` is the simulated time at which the trouble was detected.
    """

    def __init__(self, message: str, *, time_s: float | None = None):
        self.time_s = time_s
        super().__init__(message if time_s is None else f"t = {time_s:.6g} s: {message}")
