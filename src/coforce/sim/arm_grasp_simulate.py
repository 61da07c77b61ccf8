"""Arms holding a load at points, each with a wrist F/T sensor (the rigid-grasp paper, Sec. IV),
in the one loop (coforce.sim.loop).

Timing of one control sample k (t_k = k·T), as the loop defines it:

1. The plant's multipliers under the torques held so far (τ_{k−1}) give each arm's contact
   force and joint accelerations; each arm's sensor turns them into its wrist wrench (tool
   weight and inertia included, coforce.sim.wrist_sensor) and samples it at its own rate.
2. Each controller gets a Measurement of *its own arm only*: q_i (+ encoder noise), q̇_i, its
   sensor's reading (6,), its clock. All of it in the arm's own base frame.
3. The plant integrates [t_k, t_{k+1}) with the new torques (RK4 at the plant's step); the
   logged true forces are those at t_k under the new torques (the first stage, computed once).

Logged (world axes unless said): ``q``/``dq``/``tau`` (arms stacked), ``box_p`` and
``box_rotvec`` (log of R_o R_o,0ᵀ), ``x`` the true grasp points (K, 3L), ``x_des`` each arm's
target, ``f`` the true force each arm exerts on the load (K, 3L), ``f_hat`` each arm's own
estimate of it, ``wrench_true``/``wrench_meas`` (K, 6L, sensor axes), ``z`` the integrators,
``x_meas`` each arm's own (encoder-noisy) grasp position, ``squeeze_N`` the true internal force
along the current contact line (two arms: σ = (uᵀf_1 − uᵀf_2)/2, u from grasp point 1 to 2;
> 0 squeezes), ``residual`` the welds' gap.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from coforce.errors import NumericalError
from coforce.signals import GroupStep, Measurement
from coforce.sim.guards import ReadingGuard
from coforce.sim.loop import HeldSteps, SimulationResult, run_loop
from coforce.sim.multiarm import MassiveObjectPlant

__all__ = ["simulate_arm_grasp", "squeeze_along_line", "HeldBox", "ArmGraspLog", "ARM_GRASP_UNITS"]

ARM_GRASP_UNITS = {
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


def squeeze_along_line(points: np.ndarray, f: np.ndarray) -> float:
    """σ = (uᵀf_1 − uᵀf_2)/2 for two arms (module docstring); points, f: (2, 3)."""
    u = points[1] - points[0]
    u = u / np.linalg.norm(u)
    return float(0.5 * (u @ f[0] - u @ f[1]))


@dataclass(slots=True)
class HeldBoxState:
    """The arms' q, q̇ and held torques (the box's state lives in the MassiveObjectPlant)."""

    q: list
    dq: list
    tau: list
    w_true: list | None = None
    start: tuple | None = None


class HeldBox:
    """The loop's plant: arms welded at points to a box with mass (MassiveObjectPlant), each
    arm behind its own wrist F/T sensor and encoders (noise ``encoder_noise_rad``, seeded).
    Stops when the welds open beyond ``max_residual_m`` or a force exceeds ``max_force_N``."""

    def __init__(
        self,
        plant: MassiveObjectPlant,
        sensors: list,
        *,
        q0,
        dq0,
        tau_init,
        encoder_noise_rad: float = 0.0,
        seed: int = 0,
        max_residual_m: float = 1e-3,
        max_force_N: float = 1e4,
    ):
        self.plant, self.sensors = plant, sensors
        self.q0 = [np.array(x, float) for x in q0]
        self.dq0 = [np.array(x, float) for x in dq0]
        self.tau_init = [np.asarray(x, float) for x in tau_init]
        self.noise, self.seed = float(encoder_noise_rad), seed
        self.max_residual_m, self.max_force_N = float(max_residual_m), float(max_force_N)
        self.Rb = [m.base.rotation for m in plant.mounts]
        self.L = len(plant.mounts)
        self._steps = HeldSteps(plant.dt_s)

    def initial_state(self) -> HeldBoxState:
        self._rng = np.random.default_rng(self.seed)
        for s in self.sensors:
            s.reset()
        self.R0 = self.plant.R.copy()
        return HeldBoxState(list(self.q0), list(self.dq0), list(self.tau_init))

    def observe(self, s: HeldBoxState, t: float) -> list[Measurement]:
        q, dq = s.q, s.dq
        ddq, lam = self.plant.dynamics(q, dq, s.tau)  # causal: under the torques held so far
        meas, s.w_true = [], []
        for i in range(self.L):
            Fc = self.Rb[i].T @ lam[3 * i : 3 * i + 3]  # the load's force on the tool, base axes
            w = self.sensors[i].true_wrench(q[i], dq[i], ddq[i], Fc)
            s.w_true.append(w)
            reading = self.sensors[i].sample(t, w)
            q_meas = q[i] + (self._rng.normal(0.0, self.noise, q[i].shape) if self.noise else 0.0)
            meas.append(Measurement(t, q_meas, dq[i].copy(), reading, robot=i))
        return meas

    def truth(self, s: HeldBoxState, t: float, commands) -> dict[str, Any]:
        taus = list(commands)
        plant = self.plant
        s.start = plant.first_stage(s.q, s.dq, taus)  # λ at t_k under the new torques
        f = -s.start[2].reshape(self.L, 3)  # the arms' forces on the load
        pts = plant.grasp_points()
        return {
            "q": np.concatenate(s.q),
            "dq": np.concatenate(s.dq),
            "tau": np.concatenate(taus),
            "box_p": plant.p,
            "box_rotvec": pin.log3(plant.R @ self.R0.T),
            "x": pts.ravel(),
            "f": f.ravel(),
            "wrench_true": np.concatenate(s.w_true),
            "squeeze_N": squeeze_along_line(pts, f) if self.L == 2 else np.nan,
            "residual": plant.grasp_residual(s.q),
        }

    def check(self, truth: Mapping[str, Any], t: float) -> None:
        res = truth["residual"]
        if res > self.max_residual_m:
            raise NumericalError(
                f"the grasp opened: weld gap {res:.3g} m > {self.max_residual_m} m", time_s=t
            )
        f = float(np.max(np.abs(truth["f"])))
        if f > self.max_force_N:
            raise NumericalError(
                f"diverged: contact force {f:.3g} N > {self.max_force_N} N", time_s=t
            )

    def advance(self, s: HeldBoxState, commands, t: float, T: float) -> HeldBoxState:
        taus = list(commands)
        q, dq = self._steps.run(self.plant.step, s.q, s.dq, taus, T, start=s.start)
        return HeldBoxState(q, dq, taus)


class ArmGraspLog:
    """What the dual-arm experiment logs beside the plant's truth: each arm's own target,
    force estimate and integrator (from its law's info, turned into world axes), its own
    encoder-based grasp position and the (guarded) wrist readings. The guard's safe value is
    each arm's last good reading."""

    units = ARM_GRASP_UNITS

    def __init__(self, mounts):
        self.Rb = [m.base.rotation for m in mounts]
        self.tb = [m.base.translation for m in mounts]
        self._safe = [None] * len(mounts)

    def setpoints(self, t: float) -> list:
        return self._safe

    def row(self, t: float, ys, step: GroupStep, truth: Mapping[str, Any]) -> dict[str, Any]:
        x_des, f_hat, x_meas, z = [], [], [], []
        for i, info in enumerate(step.info.robots):
            Rb, tb = self.Rb[i], self.tb[i]
            x_des.append(Rb @ info["x_des"] + tb)
            f_hat.append(Rb @ info["f_hat"])
            x_meas.append(Rb @ info["x"] + tb)
            z.append(info["z"])
        return {
            "q": truth["q"],
            "dq": truth["dq"],
            "tau": truth["tau"],
            "box_p": truth["box_p"],
            "box_rotvec": truth["box_rotvec"],
            "x": truth["x"],
            "x_des": np.concatenate(x_des),
            "f": truth["f"],
            "f_hat": np.concatenate(f_hat),
            "wrench_true": truth["wrench_true"],
            "wrench_meas": np.concatenate([y.f for y in ys]),
            "z": np.concatenate(z),
            "x_meas": np.concatenate(x_meas),
            "squeeze_N": truth["squeeze_N"],
            "residual": truth["residual"],
        }

    def check(self, row, t: float) -> None:
        pass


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
    laws = getattr(controllers, "controllers", controllers)
    box = HeldBox(
        plant,
        sensors,
        q0=q0,
        dq0=dq0,
        tau_init=_hold_torques(laws, q0),
        encoder_noise_rad=encoder_noise_rad,
        seed=seed,
        max_residual_m=max_residual_m,
        max_force_N=max_force_N,
    )
    log = ArmGraspLog(plant.mounts)
    return run_loop(
        box,
        controllers,
        duration_s=duration_s,
        log=log,
        guard=guard or ReadingGuard(len(laws)),
        attrs={"arms": len(laws)},
    )


def _hold_torques(controllers: list, q: list[np.ndarray]) -> list[np.ndarray]:
    """Torques before t = 0 (chosen): each arm's own gravity compensation plus its feedforward
    force f_des (weight share and squeeze), as if it had been holding the load at rest."""
    out = []
    for c, qi in zip(controllers, q):
        model, data = c.robot.model, c.robot.new_data()
        J = pin.computeFrameJacobian(
            model, data, qi, c.robot.ee_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        out.append(
            pin.computeGeneralizedGravity(model, data, np.asarray(qi, float)) + J[:3].T @ c.f_des
        )
    return out
