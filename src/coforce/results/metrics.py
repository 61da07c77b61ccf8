"""Metrics of a run: a dict of named numbers, computed from the Trajectory alone.

Definitions (errors use the true contact force ``f``, not the sensor's):

- ``final_joint_error_rad``: max_i |Δq_i| at the last sample.
- ``final_force_error_N``: max_j |Δf_j| at the last sample.
- ``max_constraint_residual``: max |φ| over the run.
- ``joint_error_decay_rate_per_s`` / ``force_error_decay_rate_per_s``: exponential rate
  fitted to the error envelope over an early window, before the sampling floor. With
  e(t) = max-abs error and env(t_k) = max_{j≥k} e(t_j) (the upper envelope, which removes
  oscillation; non-increasing), the window runs from t = 0 to the first time env falls below
  max(1e-2 · env(peak), 5 · floor), floor = max of e over the last 10 % of the run; the rate
  is −(least-squares slope of ln env) over the window. NaN if the window has < 10 samples.
- ``force_settling_time_s``: the time after which |Δf| stays below 2 % of max|f_d|
  (null if it never settles within the run).
- ``force_error_time_to_1N_s`` / ``..._0p1N_s``: the same with bands of 1 N and 0.1 N.
- ``lyapunov_increase_fraction``: among samples with V > 1e-3·V(0), the fraction where
  V(t_{k+1}) > V(t_k).
- ``lyapunov_first_increase_ratio``: V(t_k)/V(0) at the first k with V(t_{k+1}) > V(t_k)
  (0 if V never increases): V decreases strictly down to this fraction of V(0).
- ``joint_error_reduction``: e_q(0) / e_q(end); ``force_error_reduction``: e_f(0) / max of
  e_f over the last 10 % of the run.
- ``min_contact_force_N``: min of f (contact keeping needs f > 0; the paper assumes it).
- ``wall_time_s`` (the simulation loop only) and ``realtime_factor`` = simulated / wall time.
"""

from __future__ import annotations

import math

import numpy as np

from coforce.results.trajectory import Trajectory

__all__ = ["compute_metrics", "decay_rate", "settling_time"]


def decay_rate(t: np.ndarray, e: np.ndarray) -> float:
    """Exponential decay rate [1/s] of the envelope of e over the early window (see module)."""
    if len(e) < 10:
        return math.nan
    env = np.maximum.accumulate(e[::-1])[::-1]
    k0 = 0  # env is non-increasing: its peak is the first sample
    floor = float(np.max(e[int(0.9 * len(e)) :]))
    stop = max(1e-2 * env[k0], 5 * floor)
    below = np.nonzero(env[k0:] <= stop)[0]
    k1 = k0 + (int(below[0]) if below.size else len(env) - 1 - k0)
    if k1 - k0 < 10 or env[k1] <= 0:
        return math.nan
    tt, ln = t[k0 : k1 + 1], np.log(np.maximum(env[k0 : k1 + 1], 1e-300))
    slope = np.polyfit(tt, ln, 1)[0]
    return float(-slope)


def settling_time(t: np.ndarray, e: np.ndarray, band: float) -> float | None:
    """Time after which e stays ≤ band; 0 if always; None if not settled at the end."""
    above = np.nonzero(e > band)[0]
    if above.size == 0:
        return 0.0
    k = int(above[-1])
    return None if k == len(e) - 1 else float(t[k + 1])


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def compute_metrics(tr: Trajectory, *, wall_time_s: float) -> dict[str, float | None]:
    t = tr.t
    eq = np.max(np.abs(tr["q"] - tr["q_d"]), axis=1)
    ef = np.max(np.abs(tr["f"] - tr["f_d"]), axis=1)
    tail = slice(int(0.9 * len(t)), None)
    V = tr["V"]
    out: dict[str, float | None] = {
        "final_joint_error_rad": _f(eq[-1]),
        "final_force_error_N": _f(ef[-1]),
        "initial_joint_error_rad": _f(eq[0]),
        "initial_force_error_N": _f(ef[0]),
        "max_constraint_residual": _f(np.max(np.abs(tr["phi"]))),
        "joint_error_decay_rate_per_s": _f(decay_rate(t, eq)),
        "force_error_decay_rate_per_s": _f(decay_rate(t, ef)),
        "force_settling_time_s": settling_time(t, ef, 0.02 * float(np.max(np.abs(tr["f_d"])))),
        "force_error_time_to_1N_s": settling_time(t, ef, 1.0),
        "force_error_time_to_0p1N_s": settling_time(t, ef, 0.1),
        "joint_error_reduction": _f(eq[0] / eq[-1]) if eq[-1] > 0 else None,
        "force_error_reduction": _f(ef[0] / np.max(ef[tail])) if np.max(ef[tail]) > 0 else None,
        "min_contact_force_N": _f(np.min(tr["f"])),
        "wall_time_s": float(wall_time_s),
        "realtime_factor": _f(t[-1] / wall_time_s) if wall_time_s > 0 else None,
    }
    if np.all(np.isfinite(V)) and V[0] > 0:
        dV = np.diff(V)
        live = V[:-1] > 1e-3 * V[0]
        out["lyapunov_increase_fraction"] = float(np.mean(dV[live] > 0)) if live.any() else 0.0
        inc = np.nonzero(dV > 0)[0]
        out["lyapunov_first_increase_ratio"] = float(V[inc[0]] / V[0]) if inc.size else 0.0
    else:
        out["lyapunov_increase_fraction"] = None
        out["lyapunov_first_increase_ratio"] = None
    return out
