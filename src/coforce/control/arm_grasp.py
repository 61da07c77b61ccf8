"""Decentralized motion and squeeze-force control of an arm holding a shared load (the
rigid-grasp paper, Sec. IV).

The second paper's per-robot law (B14 + B20) in the task space of one arm's grasp point
x_i ∈ R³ (the load is held at points: the rigid point attachment (B2) in 3-D):

    F_m,i = −K_p (x_i − x_des,i(t_i)) − K_d (ẋ_i − ẋ_des,i(t_i))              (B14)
    F_s,i = −k_I P_i z_i + f_des,i,   ż_i = P_i (f̂_i − f_des,i)                  (B20), C(s) = k_I/s
    F_i   = F_m,i + F_s,i                                                      (B11)

f̂_i is the force the arm exerts on the load, from its own wrist sensor after gravity
compensation with its own tool estimate (:func:`contact_force_estimate`; the sensor is
coforce.sim.wrist_sensor; ``force_input = "wrist"``), or as the robot side estimated it
(``"estimate"``: a Franka's momentum observer, the grasp point's share of the external joint
torque, f̂ = −(J_v J_vᵀ)⁻¹ J_v r, in the arm's base axes). P_i is the projector on
the arm's own squeeze direction n_i (its block of the identified squeeze basis, a datum of the
shared plan): P_i = n_i n_iᵀ ("squeeze" integral, default), or P_i = I (B20 literally, the
"full" integral). Why the projection (chosen, a result shown in the report): (B20) has an
equilibrium only if f_des is exactly balanced by the load (docs/theory.md B.7, finding 1); a
real arm's force reading carries a bias and a tool-mass error that no arm can know, and with
P_i = I the load then drifts without end in the direction of the net reading error (mostly
vertical, the tool weight); with P_i = n_i n_iᵀ only the component along the contact line is
integrated.

f_des,i = σ_d n_i + w_i: the squeeze setpoint plus arm i's share of the load's weight
(w_i = −m̂ g_W / N, the load's estimated mass from the shared plan; chosen): the load's known
external force, without which no equilibrium exists under gravity.

The wrist orientation is held by its own PD, M_i = −K_o log(R_i R_i,0ᵀ) − D_o ω_i (the grasp
is a point: orientation is free, chosen). An arm with more than six joints (a Franka) has
self-motions the task-space PD does not see; they are damped, −D_n (I − J⁺J) q̇ with J the
6×N tool Jacobian (D_n = ``null_damping``, chosen), which does no work on the tool. The torque inner loop is task-space PD with gravity
compensation (Takegaki & Arimoto 1981), on the arm's own model:

    τ_i = Ĝ_i(q_i) + J_v,iᵀ F_i + J_ω,iᵀ M_i

chosen over computed torque and operational-space control: it needs only Ĝ (no inverse of H,
no cancellation of C q̇, which would break the passivity the energy argument of Theorem 1
uses — with it the arm's own inertia H_i plays the point robot's mass m_i of B1 and
V = ½Σ q̇ᵢᵀH_iq̇_i + ½ΔxᵀK_pΔx + … takes the place of B13).

Each controller reads only its Measurement (its q_i, q̇_i, its sensor, its clock) and its
own part of the plan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from coforce.models.robot import Robot
from coforce.signals import NO_INFO, Command, Measurement, Step
from coforce.trajectories.load import LoadPlan

__all__ = [
    "ArmGraspGains",
    "DisplacedTarget",
    "SetpointSchedule",
    "ArmGraspController",
    "contact_force_estimate",
]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def contact_force_estimate(
    reading: np.ndarray,
    R_WS: np.ndarray,
    tool_mass_estimate_kg: float,
    gravity: np.ndarray,
    bias_estimate: np.ndarray | None = None,
) -> np.ndarray:
    """f̂ = −(R_WS (F_S − b̂_F) − m̂_t g): the force the arm exerts on the load, from its own
    reading, its own tool estimate and (if tared) its own bias estimate (module docstring)."""
    F = reading[:3] if bias_estimate is None else reading[:3] - bias_estimate[:3]
    return -(R_WS @ F - tool_mass_estimate_kg * np.asarray(gravity, float))


@dataclass(frozen=True)
class ArmGraspGains:
    """K_p [N/m], K_d [N·s/m], k_I [1/s] (translation of the grasp point); K_o [N·m/rad],
    D_o [N·m·s/rad] (wrist orientation hold)."""

    K_p: float
    K_d: float
    k_I: float
    K_o: float
    D_o: float

    def __post_init__(self):
        vals = (self.K_p, self.K_d, self.k_I, self.K_o, self.D_o)
        if (
            not all(np.isfinite(v) for v in vals)
            or self.K_p <= 0
            or self.K_o <= 0
            or min(self.K_d, self.k_I, self.D_o) < 0
        ):
            raise ValueError(f"need K_p, K_o > 0 and K_d, k_I, D_o >= 0; got {self}")


@dataclass(frozen=True)
class DisplacedTarget:
    """x_des,i(t) = x_i,0 + d(t − offset): the arm's own grasp position at the start plus the
    shared plan's displacement d (a 3-D :class:`LoadPlan`, translation only), on the arm's own
    clock. Consistent with any grasp geometry for a translating load (no need to know it)."""

    x0: np.ndarray
    plan: LoadPlan
    clock_offset_s: float = 0.0

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        d, v, _ = self.plan.at(t - self.clock_offset_s)
        return self.x0 + d, v


@dataclass(frozen=True)
class SetpointSchedule:
    """Infeasible setpoints for squeeze identification (Prop. 2): experiment k occupies
    [k·T_e, (k+1)·T_e); its setpoint x_i,0 + δ_k is reached from the previous one by a
    half-cosine blend over ``ramp_s`` and then held. δ_0 = 0 (the baseline).

    ``dither_m`` > 0 adds a feasible motion shared by the arms, a translation of the load along
    a circle, d(t) = a (sin ωt, sin(ωt + 2π/3), sin(ωt + 4π/3)) in world axes (``R_base``: the
    arm's base orientation; its amplitude blended in over the first ``ramp_s``): every joint
    keeps moving, so dry joint friction changes sign each half period and cancels in an
    average over whole periods, which an arm at rest would hold as an unknown force (chosen,
    for arms with joint friction such as the FR3)."""

    x0: np.ndarray
    offsets: np.ndarray  # (K, 3), offsets[0] = 0
    experiment_s: float
    ramp_s: float
    dither_m: float = 0.0
    dither_hz: float = 0.0
    R_base: np.ndarray | None = None

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        x, v = self._schedule(t)
        if self.dither_m > 0 and t > 0:
            w = 2 * np.pi * self.dither_hz
            ph = w * t + np.array([0.0, 2 * np.pi / 3, 4 * np.pi / 3])
            r = min(1.0, t / self.ramp_s)
            a = self.dither_m * (0.5 - 0.5 * np.cos(np.pi * r))
            da = self.dither_m * 0.5 * np.pi / self.ramp_s * np.sin(np.pi * r) if r < 1 else 0.0
            d, dd = a * np.sin(ph), da * np.sin(ph) + a * w * np.cos(ph)
            Rt = np.eye(3) if self.R_base is None else self.R_base.T
            x, v = x + Rt @ d, v + Rt @ dd
        return x, v

    def _schedule(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        K = len(self.offsets)
        k = min(int(np.floor(t / self.experiment_s + 1e-12)), K - 1) if t >= 0 else 0
        tau = t - k * self.experiment_s
        prev = self.offsets[max(k - 1, 0)]
        if tau >= self.ramp_s or k == 0:
            return self.x0 + self.offsets[k], np.zeros(3)
        s = 0.5 - 0.5 * np.cos(np.pi * tau / self.ramp_s)
        ds = 0.5 * np.pi / self.ramp_s * np.sin(np.pi * tau / self.ramp_s)
        return self.x0 + prev + s * (self.offsets[k] - prev), ds * (self.offsets[k] - prev)


class ArmGraspController:
    """One arm's law (module docstring). ``robot`` is the controller's own model (with its own
    tool estimate attached); ``sensor_frame`` the wrist sensor's frame; ``squeeze_direction``
    n_i (None: the "full" integral, P_i = I); ``f_des`` f_des,i (3,) [N]; ``bias_estimate`` the
    sensor's tare b̂ (6,) or None (not tared)."""

    def __init__(
        self,
        robot_index: int,
        robot: Robot,
        *,
        sensor_frame: str,
        tool_mass_estimate_kg: float,
        target,
        gains: ArmGraspGains,
        f_des: np.ndarray,
        squeeze_direction: np.ndarray | None,
        period_s: float,
        R_hold: np.ndarray,
        bias_estimate: np.ndarray | None = None,
        null_damping: float = 1.0,
        force_input: str = "wrist",
    ):
        if not period_s > 0:
            raise ValueError("period_s must be > 0")
        self.robot, self.robot_index, self.target, self.gains = (
            robot,
            int(robot_index),
            target,
            gains,
        )
        self.period_s, self.m_tool = float(period_s), float(tool_mass_estimate_kg)
        self.f_des = np.asarray(f_des, float).copy()
        if squeeze_direction is None:
            self.P = np.eye(3)
        else:
            n = np.asarray(squeeze_direction, float)
            n = n / np.linalg.norm(n)
            self.P = np.outer(n, n)
        self.R_hold = np.asarray(R_hold, float).copy()
        self.bias_estimate = (
            None if bias_estimate is None else np.asarray(bias_estimate, float).copy()
        )
        self._data = robot.new_data()
        self._S = robot.model.getFrameId(sensor_frame)
        self._g = np.array(robot.model.gravity.linear, float)
        self.null_damping = float(null_damping) if robot.n > 6 else 0.0
        if force_input not in ("wrist", "estimate"):
            raise ValueError(f"force_input must be 'wrist' or 'estimate', got {force_input!r}")
        self.force_input = force_input

    def initial_memory(self) -> np.ndarray:
        return np.zeros(3)

    def step(
        self, t: float, meas: Measurement, z: np.ndarray, /, *, want_info: bool = False
    ) -> Step:
        model, data, g = self.robot.model, self._data, self.gains
        q, dq = meas.q, meas.dq
        pin.computeJointJacobians(model, data, q)  # forward kinematics and every joint Jacobian
        E = pin.updateFramePlacement(model, data, self.robot.ee_id)
        S = pin.updateFramePlacement(model, data, self._S)
        J = pin.getFrameJacobian(model, data, self.robot.ee_id, _LWA)
        x, v, w = E.translation, J[:3] @ dq, J[3:] @ dq
        x_des, v_des = self.target.at(t)
        F_m = -g.K_p * (x - x_des) - g.K_d * (v - v_des)  # (B14)
        if self.force_input == "estimate":  # already the force on the load, base axes
            f_hat = np.asarray(meas.f, float)  # (a robot's observer, coforce.sim.franka)
        else:
            f_hat = contact_force_estimate(
                meas.f, S.rotation, self.m_tool, self._g, self.bias_estimate
            )  # own sensor, own tool estimate
        F_s = -g.k_I * (self.P @ z) + self.f_des  # (B20)
        F = F_m + F_s  # (B11)
        M = -g.K_o * pin.log3(E.rotation @ self.R_hold.T) - g.D_o * w
        tau = (
            pin.computeGeneralizedGravity(model, data, q) + J[:3].T @ F + J[3:].T @ M
        )  # task-space PD + gravity compensation
        if self.null_damping:  # self-motions of a redundant arm (module docstring)
            # J⁺ = Jᵀ(J Jᵀ)⁻¹ (J has full row rank away from singularities)
            tau = tau - self.null_damping * (dq - J.T @ np.linalg.solve(J @ J.T, J @ dq))
        z_new = z + self.period_s * (
            self.P @ (f_hat - self.f_des)
        )  # (B20) integrator, rectangle rule
        info = (
            {"x": x, "x_des": x_des, "f_hat": f_hat, "F": F, "z": z_new} if want_info else NO_INFO
        )
        return Step(Command(tau, robot=self.robot_index), z_new, info)
