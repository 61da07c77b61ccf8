"""The rigid-grasp closed loop: each robot's controller (own clock, own signals) + the load.

Timing per control sample k, as for the arm (coforce.sim.simulate): the force sensors read
f under the forces held so far (before the update); the controllers compute F_k; the logged
true ``f`` is the contact force under F_k (after the update); the plant integrates with F_k
held. Robot i's clock reads t + offset_i (SPEC B.4 (c): robot 1's plan runs ahead).
"""

from __future__ import annotations

import time

import numpy as np

from coforce.errors import CoforceError, NumericalError
from coforce.results.trajectory import Trajectory
from coforce.signals import StackedMeasurements
from coforce.sim import progress as _progress
from coforce.sim.grasp_plant import GraspPlant
from coforce.sim.guards import ReadingGuard
from coforce.sim.sensors import ForceSensor
from coforce.sim.simulate import SimulationResult
from coforce.trajectories.load import LoadPlan

__all__ = ["simulate_grasp", "contact_angles_deg"]


def contact_angles_deg(f: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Angle between each contact force f_i and its inward contact normal n_i [deg] (N,).
    0° is a pure squeeze along the normal; above 90° the robot pulls."""
    dot = np.sum(f * normals, axis=-1)
    cross = f[..., 0] * normals[..., 1] - f[..., 1] * normals[..., 0]
    return np.degrees(np.arctan2(np.abs(cross), dot))


def simulate_grasp(
    plant: GraspPlant,
    controller,
    *,
    plan: LoadPlan,
    duration_s: float,
    f_des: np.ndarray,
    clock_offsets_s: np.ndarray | None = None,
    sensor: ForceSensor | None = None,
    xc0: np.ndarray | None = None,
    vc0: np.ndarray | None = None,
    Kp: np.ndarray | None = None,
    divergence_m: float = 1.0,
    max_force_N: float = 1e5,
    guard: ReadingGuard | None = None,
) -> SimulationResult:
    """Run the loop; ``controller.step_all(t, ys, memory, want_info=True) -> (F, memory, info)``.

    ``f_des`` (N, 2) is logged as the force setpoint (the controllers hold their own copies);
    ``Kp`` (N,), if given, logs the PD energy V of (B13) (meaningful for constant setpoints).
    ``guard`` (a default :class:`ReadingGuard` if None) replaces a robot's NaN/Inf or saturated
    force reading by its setpoint f_des, so its squeeze integral (B20) holds; ``max_force_N``
    (chosen: 1e5 N) and ``divergence_m`` stop a diverging run.
    """
    grasp = plant.grasp
    n = grasp.n
    T = controller.period_s
    n_sub = int(round(T / plant.dt_s))
    if n_sub < 1 or abs(n_sub * plant.dt_s - T) > 1e-12 * max(1.0, T):
        raise CoforceError(f"integrator step {plant.dt_s} s must divide the control period {T} s")
    h = T / n_sub
    K = int(round(duration_s / T)) + 1
    offsets = np.zeros(n) if clock_offsets_s is None else np.asarray(clock_offsets_s, float)
    sensor = sensor or ForceSensor(period_s=T)
    sensor.reset()
    guard = guard or ReadingGuard(n, range_N=sensor.range_N, max_bad_s=sensor.max_bad_s)
    p0, _, _ = plan.at(0.0)
    xc = np.array(p0 if xc0 is None else xc0, float)
    vc = np.zeros(3) if vc0 is None else np.array(vc0, float)
    f_des = np.asarray(f_des, float).reshape(n, 2)
    nan = lambda *s: np.full(s, np.nan)  # noqa: E731
    sig = {
        "x_c": nan(K, 3),
        "x_c_des": nan(K, 3),
        "x": nan(K, 2 * n),
        "x_des": nan(K, 2 * n),
        "F": nan(K, 2 * n),
        "f": nan(K, 2 * n),
        "f_meas": nan(K, 2 * n),
        "f_des": nan(K, 2 * n),
        "contact_angle_deg": nan(K, n),
        "v_c": nan(K, 3),
        "V": nan(K),
    }
    units = {
        "x_c": "rad, m, m",
        "x_c_des": "rad, m, m",
        "x": "m",
        "x_des": "m",
        "F": "N",
        "f": "N",
        "f_meas": "N",
        "f_des": "N",
        "contact_angle_deg": "deg (0 = along the inward normal; f·n > 0 squeezes)",
        "v_c": "rad/s, m/s, m/s",
        "V": "J (B13, with the logged x_des)",
    }
    plan_des = plan.at(np.arange(K) * T)[0]
    mem = controller.initial_memory()
    F_held = f_des.copy()  # chosen: before t = 0 the robots hold the squeeze setpoint
    status, diagnosis, k_done = "complete", None, K
    wall0 = time.perf_counter()
    k, logged = 0, 0
    try:
        for k in _progress.samples(K):
            t = k * T
            _, f_before = plant.accel(xc, vc, F_held)
            f_meas = sensor.measure(f_before)
            x = grasp.positions(xc)
            v = grasp.velocities(xc, vc)
            ys = StackedMeasurements(t + offsets, x, v, guard.check_rows(t, f_meas, f_des))
            # today's group contract, with the info every sample as the old loop had it
            F, mem, info = controller.step_all(t, ys, mem, want_info=True)
            if not np.all(np.isfinite(F)):
                raise NumericalError("a controller returned a NaN/Inf force", time_s=t)
            if k == K - 1:
                _, f_after = plant.accel(xc, vc, F)
            else:  # the first integration stage is the force after the update: reuse it
                xn, vn, f_after = plant.step(xc, vc, F, h)
            sig["x_c"][k], sig["v_c"][k], sig["x_c_des"][k] = xc, vc, plan_des[k]
            sig["x"][k], sig["x_des"][k], sig["F"][k] = x.ravel(), info["x_des"].ravel(), F.ravel()
            sig["f"][k], sig["f_meas"][k], sig["f_des"][k] = (
                f_after.ravel(),
                f_meas.ravel(),
                f_des.ravel(),
            )
            sig["contact_angle_deg"][k] = contact_angles_deg(f_after, grasp.inward_normals(xc[0]))
            if Kp is not None:
                dx = x - info["x_des"]
                sig["V"][k] = plant.energy(xc, vc) + 0.5 * float(
                    np.sum(Kp[:, None] * dx * dx)
                )  # (B13)
            logged = k + 1
            err = float(np.hypot(*(xc[1:3] - plan_des[k][1:3])))
            if not err <= divergence_m:
                raise NumericalError(
                    f"diverged: load position error {err:.3g} m > {divergence_m} m", time_s=t
                )
            if not float(np.max(np.abs(f_after))) <= max_force_N:
                raise NumericalError(
                    f"diverged: contact force {np.max(np.abs(f_after)):.3g} N > {max_force_N:g} N",
                    time_s=t,
                )
            if k == K - 1:
                break
            xc, vc = xn, vn
            for i in range(1, n_sub):
                xc, vc, _ = plant.step(xc, vc, F, h)
            F_held = F
    except CoforceError as exc:
        status, diagnosis, k_done = "aborted", str(exc), logged
    except KeyboardInterrupt:
        status, diagnosis, k_done = "interrupted", "interrupted by the user (Ctrl-C)", logged
    wall = time.perf_counter() - wall0
    tr = Trajectory(np.arange(K) * T, sig, units, {"period_s": T, "dt_s": h, "robots": n})
    if k_done < K:
        tr = tr.truncated(k_done)
    return SimulationResult(
        trajectory=tr, status=status, diagnosis=diagnosis, wall_time_s=wall, guards=guard.summary()
    )
