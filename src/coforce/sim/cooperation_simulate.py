"""Closed loop of cooperating arms: each arm's controller sees only its own Measurement.

Per sample (as coforce.sim.simulate): the force reading is the shared multiplier f under the
torques held so far (massless object: for two arms either wrist sensor determines f, so every
arm is given f itself; object with mass: each arm reads its own wrist wrench through the
massless relation, MassiveObjectPlant.readings), the controllers act, and the plant integrates
the whole chain with the new torques. The logged ``f`` is the multiplier (massless) or the
wrenches on arms 1 … L−1 (with mass).
Arm i's Measurement holds q_i, q̇_i, f and its own clock — nothing of the other arms.
"""

from __future__ import annotations

import time

import numpy as np

from coforce.errors import CoforceError, NumericalError
from coforce.results.trajectory import Trajectory
from coforce.signals import Measurement
from coforce.sim import progress as _progress
from coforce.sim.guards import ReadingGuard
from coforce.sim.multiarm import MultiArmPlant
from coforce.sim.simulate import SimulationResult, step_controllers

__all__ = ["simulate_cooperation"]


def simulate_cooperation(
    plant: MultiArmPlant,
    controllers: list,
    *,
    q0: list[np.ndarray],
    dq0: list[np.ndarray],
    duration_s: float,
    memories: list | None = None,
    guard: ReadingGuard | None = None,
    max_force_N: float = 1e5,
) -> SimulationResult:
    """Run the arms' loop. ``guard`` (default :class:`ReadingGuard`) replaces an arm's NaN/Inf or
    saturated reading by its force setpoint f_d (its integral of (A35) holds); a force beyond
    ``max_force_N`` (chosen: 1e5 N) or a NaN/Inf torque stops the run (status "aborted", data kept);
    Ctrl-C stops it with status "interrupted"."""
    T = controllers[0].period_s
    K = int(round(duration_s / T)) + 1
    L, M = len(controllers), plant.chain.m
    n = sum(plant.sizes)
    sig = {
        "q": np.full((K, n), np.nan),
        "dq": np.full((K, n), np.nan),
        "q_d": np.full((K, n), np.nan),
        "tau": np.full((K, n), np.nan),
        "f": np.full((K, M), np.nan),
        "f_d": np.full((K, M), np.nan),
        "phi": np.full((K, M), np.nan),
        "V": np.full(K, np.nan),
        "s_norm": np.full(K, np.nan),
        "sum_dP": np.full((K, M), np.nan),
    }
    units = {
        "q": "rad (arms stacked in order)",
        "dq": "rad/s",
        "q_d": "rad",
        "tau": "N*m",
        "f": "N, N*m (shared multiplier)",
        "f_d": "N, N*m",
        "phi": "m, rad",
        "V": "J (A36)",
        "s_norm": "rad/s (|s| over all arms)",
        "sum_dP": "Σ_i ΔP_i (A35)",
    }
    q, dq = [np.array(x, float) for x in q0], [np.array(x, float) for x in dq0]
    mem = list(memories) if memories is not None else [c.initial_memory() for c in controllers]
    tau_held = [np.zeros_like(x) for x in q]
    status, diagnosis, logged = "complete", None, 0
    massive = hasattr(plant, "readings")
    guard = guard or ReadingGuard(L)
    wall0 = time.perf_counter()
    try:
        for k in _progress.samples(K):
            t = k * T
            _, f_before = plant.dynamics(q, dq, tau_held)
            if massive:  # each arm reads its own wrist wrench (MassiveObjectPlant.readings)
                reads, _ = plant.readings(q, f_before)
            else:
                reads = [f_before] * L
            taus, V, s2, sdp = [], 0.0, 0.0, np.zeros(M)
            meas = []
            for i in range(L):
                fd = controllers[i].plan.f_d
                safe = (
                    fd if np.shape(fd) == np.shape(reads[i]) else None
                )  # the setpoint, else the last good reading
                meas.append(
                    Measurement(
                        t,
                        q[i].copy(),
                        dq[i].copy(),
                        guard.check(t, reads[i].copy(), safe, i),
                        robot=i,
                    )
                )
            cmds, mem, infos = step_controllers(controllers, t, meas, mem)
            for i, (cmd, info) in enumerate(zip(cmds, infos)):
                taus.append(np.asarray(cmd.tau, float))
                if not np.all(np.isfinite(taus[-1])):
                    raise NumericalError(
                        f"arm {i}'s controller returned a NaN/Inf torque", time_s=t
                    )
                V, s2, sdp = (
                    V + float(info["V"]),
                    s2 + float(info["s"] @ info["s"]),
                    sdp + info["dP"],
                )
            _, f_after = plant.dynamics(q, dq, taus)
            if massive:
                f_after = plant.readings(q, f_after)[1]
            sig["q"][k], sig["dq"][k], sig["tau"][k] = (
                np.concatenate(q),
                np.concatenate(dq),
                np.concatenate(taus),
            )
            sig["q_d"][k] = np.concatenate([c.plan.q[c.plan.index(t)] for c in controllers])
            sig["f"][k], sig["f_d"][k], sig["phi"][k] = (
                f_after,
                controllers[0].plan.f_d,
                plant.chain.terms(q, dq).phi,
            )
            sig["V"][k], sig["s_norm"][k], sig["sum_dP"][k] = V, np.sqrt(s2), sdp
            logged = k + 1
            if not float(np.max(np.abs(f_after))) <= max_force_N:
                raise NumericalError(
                    f"diverged: force {np.max(np.abs(f_after)):.3g} > {max_force_N:g} N", time_s=t
                )
            if k < K - 1:
                q, dq, _ = plant.step(q, dq, taus, T)
                tau_held = taus
    except CoforceError as exc:
        status, diagnosis = "aborted", str(exc)
    except KeyboardInterrupt:
        status, diagnosis = "interrupted", "interrupted by the user (Ctrl-C)"
    wall = time.perf_counter() - wall0
    tr = Trajectory(np.arange(K) * T, sig, units, {"period_s": T, "arms": L})
    if logged < K:
        tr = tr.truncated(logged)
    return SimulationResult(
        trajectory=tr, status=status, diagnosis=diagnosis, wall_time_s=wall, guards=guard.summary()
    )
