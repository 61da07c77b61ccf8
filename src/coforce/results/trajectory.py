"""A simulated or measured trajectory: time plus named arrays with units (SI)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Trajectory", "robot_columns"]


def robot_columns(per_robot: Sequence[Sequence[str]]) -> list[str]:
    """The column names of a signal with the robots stacked along its last axis:
    ``robot1/<c>`` for robot 1's columns ``c``, then ``robot2/<c>``…"""
    return [f"robot{i + 1}/{c}" for i, cols in enumerate(per_robot) for c in cols]


@dataclass
class Trajectory:
    """``t`` (K,) [s] and ``signals[name]`` (K, ...) with ``units[name]``; ``names[name]``: the
    names of a signal's columns (its last axis), e.g. ``robot1/joint1`` … ``robot2/joint6`` of
    the arms' stacked ``q`` (trajectory.h5's dataset attribute ``names``).

    Computing returns this; plotting and metrics consume it (never re-simulate).
    """

    t: np.ndarray
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    attrs: dict[str, object] = field(default_factory=dict)
    names: dict[str, list[str]] = field(default_factory=dict)

    def name_stacked(self, per_robot: Mapping[str, Sequence[Sequence[str]]]) -> Trajectory:
        """Name the columns of each signal of ``per_robot`` (signal → each robot's column
        names, robots stacked in order) that the trajectory has; returns self. ValueError when a
        signal's last axis is not as wide as its names (an empty log is left unnamed)."""
        for name, cols in per_robot.items():
            a = self.signals.get(name)
            if a is None or a.ndim < 2 or len(a) == 0:
                continue
            names = robot_columns(cols)
            if a.shape[-1] != len(names):
                raise ValueError(
                    f"signal {name!r}: {a.shape[-1]} columns, {len(names)} names ({names[0]}…)"
                )
            self.names[name] = names
        return self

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
            {n: list(c) for n, c in self.names.items()},
        )
