"""Desired load motions x_c,des(t) = [θ, x, y](t) (the rigid-grasp paper, Sec. III.C), vectorised
over time.

Each plan's ``at(t)`` takes a scalar or an array of times and returns (pose, velocity,
acceleration), each of shape ``t.shape + (3,)``. Before its start a plan holds its first
pose; after its end, its last.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["LoadPlan", "Hold", "Trapezoid", "Circle"]


class LoadPlan:
    def at(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError


@dataclass(frozen=True)
class Hold(LoadPlan):
    """A constant pose (used by squeeze identification)."""

    pose: tuple[float, float, float]

    def at(self, t):
        t = np.asarray(t, float)
        p = np.broadcast_to(np.asarray(self.pose, float), t.shape + (3,)).copy()
        z = np.zeros_like(p)
        return p, z, z.copy()


@dataclass(frozen=True)
class Trapezoid(LoadPlan):
    """Rest-to-rest straight-line motion with a trapezoidal velocity profile (the paper's
    Sec. III.C, case (a)).

    The path parameter s(t) ∈ [0, 1] accelerates uniformly for ``accel_time_s``, cruises,
    and decelerates symmetrically, reaching 1 at ``start_s + move_time_s``; the pose is
    start + s(t)·(goal − start) in all three coordinates.
    """

    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    move_time_s: float
    accel_time_s: float
    start_s: float = 0.0

    def __post_init__(self):
        if not self.move_time_s > 0 or not 0 < self.accel_time_s <= self.move_time_s / 2:
            raise ValueError("need move_time_s > 0 and 0 < accel_time_s <= move_time_s / 2")
        p0 = np.asarray(self.start, float)
        object.__setattr__(self, "_p0_d", (p0, np.asarray(self.goal, float) - p0))

    def _s_scalar(self, t: float) -> tuple[float, float, float]:
        T, ta = self.move_time_s, self.accel_time_s
        vmax = 1.0 / (T - ta)
        a = vmax / ta
        tau = t - self.start_s
        if tau <= 0.0:
            return 0.0, 0.0, 0.0
        if tau >= T:
            return 1.0, 0.0, 0.0
        if tau < ta:
            return 0.5 * a * tau * tau, a * tau, a
        if tau < T - ta:
            return 0.5 * a * ta * ta + vmax * (tau - ta), vmax, 0.0
        return 1.0 - 0.5 * a * (T - tau) ** 2, a * (T - tau), -a

    def _s(self, t):
        if np.ndim(t) == 0:
            return tuple(np.float64(x) for x in self._s_scalar(float(t)))
        T, ta = self.move_time_s, self.accel_time_s
        vmax = 1.0 / (T - ta)  # area of the trapezoid = 1
        a = vmax / ta
        tau = np.clip(np.asarray(t, float) - self.start_s, 0.0, T)
        s = np.where(
            tau < ta,
            0.5 * a * tau**2,
            np.where(
                tau < T - ta, 0.5 * a * ta**2 + vmax * (tau - ta), 1.0 - 0.5 * a * (T - tau) ** 2
            ),
        )
        ds = np.where(tau < ta, a * tau, np.where(tau < T - ta, vmax, a * (T - tau)))
        dds = np.where(tau < ta, a, np.where(tau < T - ta, 0.0, -a))
        moving = (np.asarray(t, float) - self.start_s > 0) & (
            np.asarray(t, float) - self.start_s < T
        )
        return s, ds * moving, dds * moving

    def at(self, t):
        p0, d = self._p0_d  # start and goal − start, as arrays
        if (
            isinstance(t, float) or np.ndim(t) == 0
        ):  # one time (a robot's own clock): scalars, no array temporaries
            s, ds, dds = self._s_scalar(float(t))
            return p0 + s * d, ds * d, dds * d
        s, ds, dds = self._s(t)
        return p0 + s[..., None] * d, ds[..., None] * d, dds[..., None] * d


@dataclass(frozen=True)
class Circle(LoadPlan):
    """The load's centre on a circle at constant orientation (Sec. III.C, case (b);
    radius and period are not legible in the paper: chosen in the scenario).

    Starts at ``start`` = (θ, x, y), the leftmost point of the circle of centre (x + R, y),
    and goes round it clockwise: p = (x + R − R cos φ, y + R sin φ). The phase rate ramps
    linearly from 0 to ω = 2π/period over ``ramp_s`` (chosen default 0.5 s), so the desired
    velocity starts at zero; τ = t − start_s.
    """

    start: tuple[float, float, float]
    radius_m: float
    period_s: float
    ramp_s: float = 0.5
    start_s: float = 0.0

    def __post_init__(self):
        if not self.radius_m > 0 or not self.period_s > 0 or not self.ramp_s >= 0:
            raise ValueError("need radius_m > 0, period_s > 0, ramp_s >= 0")

    def _phase(self, tau):
        w = 2 * np.pi / self.period_s
        r = self.ramp_s
        if r == 0:
            return w * tau, np.full_like(tau, w), np.zeros_like(tau)
        ph = np.where(tau < r, 0.5 * w * tau**2 / r, w * (tau - 0.5 * r))
        dph = np.where(tau < r, w * tau / r, w)
        ddph = np.where(tau < r, w / r, 0.0)
        return ph, dph, ddph

    def _at_scalar(self, t: float):
        tau = max(t - self.start_s, 0.0)
        w, r = 2 * math.pi / self.period_s, self.ramp_s
        if r > 0 and tau < r:
            ph, dph, ddph = 0.5 * w * tau * tau / r, w * tau / r, w / r
        else:
            ph, dph, ddph = w * (tau - 0.5 * r), w, 0.0
        R = self.radius_m
        th, x0, y0 = self.start
        c, s = math.cos(ph), math.sin(ph)
        return (
            np.array([th, x0 + R - R * c, y0 + R * s]),
            np.array([0.0, R * s * dph, R * c * dph]),
            np.array([0.0, R * (c * dph * dph + s * ddph), R * (-s * dph * dph + c * ddph)]),
        )

    def at(self, t):
        if np.ndim(t) == 0:
            return self._at_scalar(float(t))
        tau = np.maximum(np.asarray(t, float) - self.start_s, 0.0)
        ph, dph, ddph = self._phase(tau)
        R = self.radius_m
        th, x0, y0 = self.start
        c, s = np.cos(ph), np.sin(ph)
        zero = np.zeros_like(ph)
        p = np.stack([zero + th, x0 + R - R * c, y0 + R * s], axis=-1)
        v = np.stack([zero, R * s * dph, R * c * dph], axis=-1)
        a = np.stack([zero, R * (c * dph**2 + s * ddph), R * (-s * dph**2 + c * ddph)], axis=-1)
        return p, v, a
