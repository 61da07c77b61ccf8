"""A simulated or measured trajectory: time plus named arrays with units (SI)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Trajectory"]


@dataclass
class Trajectory:
    """``t`` (K,) [s] and ``signals[name]`` (K, ...) with ``units[name]``.

    Computing returns this; plotting and metrics consume it (never re-simulate).
    """

    t: np.ndarray
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    attrs: dict[str, object] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "t":
            return self.t
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(
                f"no signal {name!r}; signals are: t, {', '.join(self.signals)}"
            ) from None

    def __contains__(self, name: str) -> bool:
        return name == "t" or name in self.signals

    def __len__(self) -> int:
        return len(self.t)

    def truncated(self, k: int) -> Trajectory:
        """The first k samples."""
        return Trajectory(
            self.t[:k].copy(),
            {n: a[:k].copy() for n, a in self.signals.items()},
            dict(self.units),
            dict(self.attrs),
        )
