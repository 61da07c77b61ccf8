"""Sensor models. Ideal by default; noise, bias and delay as options (all chosen values)."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

__all__ = ["ForceSensor"]


@dataclass
class ForceSensor:
    """Contact-force sensor: f_meas(t_k) = f(t_k − d) + bias + N(0, σ²), d = delay.

    The delay is a whole number of controller samples (rounded; ``delay_s`` = 0 is ideal).
    The first readings of a delayed sensor repeat the first true value. ``seed`` fixes the
    noise so runs are reproducible.

    Faults, to test the guards (:mod:`coforce.sim.guards`): ``range_N`` clips every component
    to ±range_N (a saturated sensor reads its rail); ``dropout_s`` lists windows ``(t0, t1)`` of
    the sample clock in which the reading is NaN (dropped frames).
    """

    period_s: float
    noise_std_N: float = 0.0
    bias_N: float = 0.0
    delay_s: float = 0.0
    seed: int = 0
    range_N: float = float("inf")
    dropout_s: tuple = ()
    #: read by the loop's ReadingGuard: how long readings may stay bad (coforce.sim.guards)
    max_bad_s: float = 0.05
    _buf: deque = field(init=False, repr=False)
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self):
        if self.noise_std_N < 0 or self.delay_s < 0:
            raise ValueError("noise_std_N and delay_s must be >= 0")
        self.delay_samples = int(round(self.delay_s / self.period_s))
        self.reset()

    @property
    def ideal(self) -> bool:
        return (
            self.noise_std_N == 0
            and self.bias_N == 0
            and self.delay_samples == 0
            and self.range_N == float("inf")
            and not self.dropout_s
        )

    def reset(self) -> None:
        self._buf = deque(maxlen=self.delay_samples + 1)
        self._rng = np.random.default_rng(self.seed)
        self._k = 0

    def measure(self, f_true: np.ndarray) -> np.ndarray:
        """Take one sample (call once per controller period, in order)."""
        if self.ideal:
            return f_true.copy()
        t = self._k * self.period_s
        self._k += 1
        out = self._sample(f_true)
        if self.range_N != float("inf"):
            out = np.clip(out, -self.range_N, self.range_N)
        if any(t0 - 1e-12 <= t < t1 - 1e-12 for t0, t1 in self.dropout_s):
            out = np.full_like(out, np.nan)
        return out

    def _sample(self, f_true: np.ndarray) -> np.ndarray:
        if not self._buf:
            self._buf.extend([f_true.copy()] * (self.delay_samples + 1))
        else:
            self._buf.append(f_true.copy())
        out = self._buf[0] + self.bias_N
        if self.noise_std_N:
            out = out + self._rng.normal(0.0, self.noise_std_N, size=out.shape)
        return out
