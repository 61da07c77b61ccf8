"""Closed loop of arms holding a load at points, each with a wrist F/T sensor (SPEC B.5).

Timing of one control sample k (t_k = k·T), as coforce.sim.simulate:

1. The plant's multipliers under the torques held so far (τ_{k−1}) give each arm's contact
   force and joint accelerations; each arm's sensor turns them into its wrist wrench (tool
   weight and inertia included, coforce.sim.wrist_sensor) and samples it at its own rate.
2. Each controller gets a Measurement of *its own arm only*: q_i (+ encoder noise), q̇_i, its
   sensor's reading (6,), its clock. All of it in the arm's own base frame.
3. The plant integrates [t_k, t_{k+1}) with the new torques (RK4, one step per period); the
   logged true forces are those at t_k under the new torques.

Logged (world axes unless said): ``q``/``dq``/``tau`` (arms stacked), ``box_p`` and
``box_rotvec`` (log of R_o R_o,0ᵀ), ``x`` the true grasp points (K, 3L), ``x_des`` each arm's
target, ``f`` the true force each arm exerts on the load (K, 3L), ``f_hat`` each arm's own
estimate of it, ``wrench_true``/``wrench_meas`` (K, 6L, sensor axes), ``z`` the integrators,
``x_meas`` each arm's own (encoder-noisy) grasp position, ``squeeze_N`` the true internal force along the current contact line (two arms:
σ = (uᵀf_1 − uᵀf_2)/2, u from grasp point 1 to 2; > 0 squeezes), ``residual`` the welds' gap.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from coforce.errors import CoforceError, NumericalError
from coforce.results.trajectory import Trajectory
from coforce.signals import Measurement
from coforce.sim import progress as _progress
from coforce.sim.guards import ReadingGuard
from coforce.sim.multiarm import MassiveObjectPlant
from coforce.sim.simulate import SimulationResult, step_controllers

__all__ = ["simulate_arm_grasp", "squeeze_along_line"]


def squeeze_along_line(points: np.ndarray, f: np.ndarray) -> float:
    """σ = (uᵀf_1 − uᵀf_2)/2 for two arms (module docstring); points, f: (2, 3)."""
    u = points[1] - points[0]
    u = u / np.linalg.norm(u)
    return float(0.5 * (u @ f[0] - u @ f[1]))


def simulate_arm_grasp(
    plant: MassiveObjectPlant,
    sensors: list,
    controllers: list,
    *,
    q0: list[np.ndarray],
    dq0: list[np.ndarray],
    duration_s: float,
    encoder_noise_rad: float = 0.0,
    seed: int = 0,
    max_residual_m: float = 1e-3,
    max_force_N: float = 1e4,
    guard: ReadingGuard | None = None,
) -> SimulationResult:
    """Run the loop (module docstring). Stops with status "aborted" and a diagnosis when the
    welds open beyond ``max_residual_m`` or a force exceeds ``max_force_N`` (kept data up to it).
    ``guard`` (default :class:`ReadingGuard`) replaces a NaN/Inf wrist reading by that arm's last
    good reading, for at most its ``max_bad_s``."""
    T = controllers[0].period_s
    K = int(round(duration_s / T)) + 1
    L = len(controllers)
    n = sum(plant.sizes)
    Rb = [m.base.rotation for m in plant.mounts]
    nan = lambda *shape: np.full((K, *shape), np.nan)  # noqa: E731
    sig = {
        "q": nan(n),
        "dq": nan(n),
        "tau": nan(n),
        "box_p": nan(3),
        "box_rotvec": nan(3),
        "x": nan(3 * L),
        "x_des": nan(3 * L),
        "f": nan(3 * L),
        "f_hat": nan(3 * L),
        "wrench_true": nan(6 * L),
        "wrench_meas": nan(6 * L),
        "z": nan(3 * L),
        "x_meas": nan(3 * L),
        "squeeze_N": nan(),
        "residual": nan(),
    }
    units = {
        "q": "rad (arms stacked)",
        "dq": "rad/s",
        "tau": "N*m",
        "box_p": "m (world)",
        "box_rotvec": "rad (log R R0')",
        "x": "m (world, grasp points)",
        "x_des": "m (world)",
        "f": "N (world, arm on load)",
        "f_hat": "N (world, each arm's estimate)",
        "wrench_true": "N, N*m (sensor axes)",
        "wrench_meas": "N, N*m (sensor axes, filtered)",
        "z": "N*s (base axes)",
        "x_meas": "m (world, each arm's own encoder-based grasp position)",
        "squeeze_N": "N (along the contact line)",
        "residual": "m",
    }
    rng = np.random.default_rng(seed)
    q, dq = [np.array(x, float) for x in q0], [np.array(x, float) for x in dq0]
    mem = [c.initial_memory() for c in controllers]
    for s in sensors:
        s.reset()
    tau_held = [np.asarray(c_tau, float) for c_tau in _hold_torques(plant, controllers, q)]
    R0 = plant.R.copy()
    guard = guard or ReadingGuard(L)
    status, diagnosis, logged = "complete", None, 0
    wall0 = time.perf_counter()
    try:
        for k in _progress.samples(K):
            t = k * T
            ddq, lam = plant.dynamics(q, dq, tau_held)  # causal: under the torques held so far
            meas, w_true = [], []
            for i in range(L):
                Fc = (
                    Rb[i].T @ lam[3 * i : 3 * i + 3]
                )  # the load's force on the tool, arm i's base axes
                w_true.append(sensors[i].true_wrench(q[i], dq[i], ddq[i], Fc))
                reading = guard.check(
                    t, sensors[i].sample(t, w_true[i]), None, i
                )  # NaN/Inf: the last good reading
                q_meas = q[i] + (
                    rng.normal(0.0, encoder_noise_rad, q[i].shape) if encoder_noise_rad else 0.0
                )
                meas.append(Measurement(t, q_meas, dq[i].copy(), reading, robot=i))
            cmds, mem, infos = step_controllers(controllers, t, meas, mem)
            taus = []
            for i, (cmd, info) in enumerate(zip(cmds, infos)):
                tau = np.asarray(cmd.tau, float)
                if not np.all(np.isfinite(tau)):
                    raise NumericalError(
                        f"arm {i}'s controller returned a NaN/Inf torque", time_s=t
                    )
                taus.append(tau)
                reading = meas[i].f
                sl3, sl6 = slice(3 * i, 3 * i + 3), slice(6 * i, 6 * i + 6)
                tb = plant.mounts[i].base.translation
                sig["x_des"][k, sl3], sig["f_hat"][k, sl3] = (
                    Rb[i] @ info["x_des"] + tb,
                    Rb[i] @ info["f_hat"],
                )
                sig["x_meas"][k, sl3] = Rb[i] @ info["x"] + tb
                sig["wrench_true"][k, sl6], sig["wrench_meas"][k, sl6], sig["z"][k, sl3] = (
                    w_true[i],
                    reading,
                    info["z"],
                )
            pts = plant.grasp_points()
            sig["q"][k], sig["dq"][k], sig["tau"][k] = (
                np.concatenate(q),
                np.concatenate(dq),
                np.concatenate(taus),
            )
            sig["box_p"][k], sig["box_rotvec"][k], sig["x"][k] = (
                plant.p,
                pin.log3(plant.R @ R0.T),
                pts.ravel(),
            )
            res = plant.grasp_residual(q)
            sig["residual"][k] = res
            if res > max_residual_m:
                raise NumericalError(
                    f"the grasp opened: weld gap {res:.3g} m > {max_residual_m} m", time_s=t
                )
            if k < K - 1:
                q_next, dq_next, lam_after = plant.step(
                    q, dq, taus, T
                )  # λ at t_k under the new torques
            else:
                lam_after = plant.dynamics(q, dq, taus)[1]
            f = -lam_after.reshape(L, 3)  # the arms' forces on the load
            sig["f"][k] = f.ravel()
            if L == 2:
                sig["squeeze_N"][k] = squeeze_along_line(pts, f)
            if float(np.max(np.abs(f))) > max_force_N:
                raise NumericalError(
                    f"diverged: contact force {np.max(np.abs(f)):.3g} N > {max_force_N} N", time_s=t
                )
            logged = k + 1
            if k < K - 1:
                q, dq, tau_held = q_next, dq_next, taus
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


def _hold_torques(
    plant: MassiveObjectPlant, controllers: list, q: list[np.ndarray]
) -> list[np.ndarray]:
    """Torques before t = 0 (chosen): each arm's own gravity compensation plus its feedforward
    force f_des (weight share and squeeze), as if it had been holding the load at rest."""
    out = []
    for c, qi in zip(controllers, q):
        model, data = c.robot.model, c.robot.new_data()
        J = pin.computeFrameJacobian(
            model, data, qi, c.robot.ee_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        out.append(pin.computeGeneralizedGravity(model, data, qi) + J[:3].T @ c.f_des)
    return out
