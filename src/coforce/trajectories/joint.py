"""Desired joint trajectories q_d(t), q̇_d(t), q̈_d(t) and desired force f_d(t), sampled on a grid."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["DesiredTrajectory", "DesiredSample"]


@dataclass(frozen=True, slots=True)
class DesiredSample:
    q: np.ndarray  # (N,) q_d [rad]
    dq: np.ndarray  # (N,) q̇_d [rad/s]
    ddq: np.ndarray  # (N,) q̈_d [rad/s²]
    f: np.ndarray  # (M,) f_d [N]


@dataclass(frozen=True)
class DesiredTrajectory:
    """Uniformly sampled desired trajectory (Assumption 1: bounded q_d, q̇_d, q̈_d, f_d).

    ``at(t)`` returns the grid sample when t is on the grid (the controller samples at
    k·period, and the grid is built at that period) and otherwise interpolates: cubic
    Hermite for q_d from (q_d, q̇_d), and linear for q̇_d, q̈_d and f_d. Past the end the
    last sample is held with zero velocity and acceleration.
    """

    dt_s: float
    q: np.ndarray  # (K, N)
    dq: np.ndarray  # (K, N)
    ddq: np.ndarray  # (K, N)
    f: np.ndarray  # (K, M)

    def __post_init__(self):
        # one DesiredSample per grid point (row views), so the on-grid lookup the controller
        # does every period allocates nothing
        object.__setattr__(
            self,
            "_samples",
            [DesiredSample(*row) for row in zip(self.q, self.dq, self.ddq, self.f)],
        )

    @property
    def duration_s(self) -> float:
        return (len(self.q) - 1) * self.dt_s

    def at(self, t: float) -> DesiredSample:
        u = t / self.dt_s
        k = int(round(u))
        last = len(self.q) - 1
        if 0 <= k <= last and abs(u - k) < 1e-9:
            return self._samples[k]
        if k > last or (k == last and u > last + 1e-9):
            z = np.zeros_like(self.q[-1])
            return DesiredSample(self.q[-1], z, z, self.f[-1])
        if k < 0:
            k, u = 0, 0.0
        if abs(u - k) < 1e-9:
            return DesiredSample(self.q[k], self.dq[k], self.ddq[k], self.f[k])
        i = min(int(np.floor(u)), last - 1)
        s = u - i
        h = self.dt_s
        h00, h10, h01, h11 = (
            2 * s**3 - 3 * s**2 + 1,
            s**3 - 2 * s**2 + s,
            -2 * s**3 + 3 * s**2,
            s**3 - s**2,
        )
        q = h00 * self.q[i] + h10 * h * self.dq[i] + h01 * self.q[i + 1] + h11 * h * self.dq[i + 1]
        lin = lambda a: (1 - s) * a[i] + s * a[i + 1]  # noqa: E731
        return DesiredSample(q, lin(self.dq), lin(self.ddq), lin(self.f))
