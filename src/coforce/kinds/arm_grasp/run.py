"""Build and run the dual-arm box experiment (rigid-grasp paper, Sec. IV; ``kind = "arm-grasp"``).

Set-up (chosen where the paper gives nothing, all in the scenario files): two arms facing each
other hold a box at two points. Each tool is placed by inverse kinematics at its grasp point
with its axis towards the other arm; arm 2's grasp point and wrist are off the nominal line
by the scenario's misalignment. The grasp is a rigid *point* attachment (B2 in 3-D: position
welded, orientation free), so N(Aᵀ) has dimension 2·3 − 5 = 1 (the box's spin about the line
is not held by anything but its damping), the same count as the paper's planar 2·2 − 3.

Squeeze identification (Prop. 2) on the arms, as in the experiment: PD only (k_I = 0, the
weight feedforward on), a baseline experiment at the start pose, then random infeasible
setpoints x_i,0 + δ_k,i (each arm its own δ). For each experiment the arm's *measured* grasp
position (encoder noise included) is averaged over the last ``average_s``, and
g_k = K_p (x̄_k − x_des,k) − g_0: subtracting the baseline removes what does not depend on the
setpoint (the PD's share of an unmodelled weight). The SVD of [g_1 … g_k] gives the paper's
Fig. 15. The same is done with each arm's wrist-sensor force f̂ (an independent estimate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from coforce.control.arm_grasp import (
    ArmGraspController,
    ArmGraspGains,
    DisplacedTarget,
    SetpointSchedule,
)
from coforce.errors import CoforceError, ModelError, ScenarioError
from coforce.identify.squeeze import singular_value_history
from coforce.kinds.arm_grasp.schema import ArmGraspScenario
from coforce.kinds.base import Outcome
from coforce.models.robot import Robot, reach_m
from coforce.models.scene import joint_names
from coforce.models.zoo import load_model
from coforce.sim.arm_grasp_simulate import simulate_arm_grasp
from coforce.sim.multiarm import MassiveObjectPlant, Mount, ObjectParams
from coforce.sim.wrist_sensor import Tool, WristFTSensor, WristSensorSpec
from coforce.trajectories.ik import solve_ik
from coforce.trajectories.load import Trapezoid

__all__ = [
    "ArmGraspSetup",
    "build_arm_grasp",
    "build_arm_grasp_kind",
    "execute_arm_grasp",
    "arm_grasp_metrics",
    "arm_grasp_figures",
    "arm_grasp_controllers",
    "identify_on_arms",
    "SENSOR_FRAME",
]

SENSOR_FRAME = "flange"  # the wrist F/T sensor sits on the flange of the built-in arm
#: the flange (the wrist sensor's frame) of each zoo arm the kind takes
FLANGES = {"fr3": "fr3_link8", "panda": "panda_link8"}


@dataclass
class ArmGraspSetup:
    sc: ArmGraspScenario
    mounts: list[Mount]
    q0: list[np.ndarray]
    ctl_robots: list[Robot]
    true_line: np.ndarray  # (3,) unit, grasp point 1 → 2, world
    tool_axes: list[np.ndarray]  # each arm's tool axis at the start, world
    x0_world: list[np.ndarray]
    sensor_frame: str = SENSOR_FRAME  # the wrist sensor's frame: the arm's flange

    @property
    def period_s(self) -> float:
        return self.sc.control["period_s"]

    def base_R(self, i: int) -> np.ndarray:
        return self.mounts[i].base.rotation

    def plant(self) -> MassiveObjectPlant:
        b = self.sc.box
        g = tuple(self.mounts[0].robot.model.gravity.linear.tolist())
        return MassiveObjectPlant(
            self.mounts,
            self.q0,
            ObjectParams(b.mass_kg, tuple(b.inertia_kgm2), gravity=g, damping=tuple(b.damping)),
            rows=(0, 1, 2),
            dt_s=self.period_s,
        )

    def sensors(self) -> list[WristFTSensor]:
        s, t = self.sc.sensor, self.sc.tool
        return [
            WristFTSensor(
                m.robot,
                self.sensor_frame,
                Tool(t.mass_kg[i], tuple(t.com_m)),
                WristSensorSpec(
                    s.sample_rate_hz,
                    s.cutoff_hz,
                    s.noise_std_N,
                    s.noise_std_Nm,
                    tuple(s.bias[i]),
                    s.range_N,
                    s.range_Nm,
                    seed=self.sc.scenario.seed * 7919 + 17 + i,
                ),
            )
            for i, m in enumerate(self.mounts)
        ]

    def tares(self, sensors: list[WristFTSensor]) -> list[np.ndarray | None]:
        """Each arm's own bias estimate b̂ from taring its sensor at the start pose (or None)."""
        s, t = self.sc.sensor, self.sc.tool
        if not s.tare:
            return [None] * len(sensors)
        return [
            sen.tare(self.q0[i], Tool(t.mass_estimate_kg[i], tuple(t.com_m)), s.tare_samples)
            for i, sen in enumerate(sensors)
        ]

    def controllers(
        self,
        targets,
        f_des_world,
        directions_world,
        *,
        k_I: float | None = None,
        bias_estimates=None,
        force_input: str = "wrist",
    ) -> list[ArmGraspController]:
        g = self.sc.gains
        gains = ArmGraspGains(g.K_p, g.K_d, g.k_I if k_I is None else k_I, g.K_o, g.D_o)
        out = []
        for i, robot in enumerate(self.ctl_robots):
            Rb = self.base_R(i)
            data = robot.new_data()
            R_hold = robot.ee_pose(data, self.q0[i]).rotation
            d = None if directions_world is None else Rb.T @ directions_world[i]
            out.append(
                ArmGraspController(
                    i,
                    robot,
                    sensor_frame=self.sensor_frame,
                    tool_mass_estimate_kg=self.sc.tool.mass_estimate_kg[i],
                    target=targets[i],
                    gains=gains,
                    f_des=Rb.T @ f_des_world[i],
                    squeeze_direction=d,
                    period_s=self.period_s,
                    R_hold=R_hold,
                    bias_estimate=None if bias_estimates is None else bias_estimates[i],
                    force_input=force_input,
                )
            )
        return out

    def weight_share(self) -> np.ndarray:
        """w_i = −m̂ g / N (world): each arm's share of the load's estimated weight."""
        g = np.array(self.mounts[0].robot.model.gravity.linear, float)
        return -self.sc.force.box_mass_estimate_kg * g / len(self.mounts)

    def own_position(self, i: int) -> np.ndarray:
        """Arm i's grasp position at the start in its own base frame (its own kinematics)."""
        r = self.ctl_robots[i]
        return r.ee_position(r.new_data(), self.q0[i])


def _tool_orientation(axis: np.ndarray) -> np.ndarray:
    """A tool frame with z along ``axis`` (horizontal) and x pointing down."""
    z = axis / np.linalg.norm(axis)
    x = np.array([0.0, 0.0, -1.0])
    x = x - z * (z @ x)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def build_arm_grasp(sc: ArmGraspScenario, *, source: str = "scenario") -> ArmGraspSetup:
    a, b, t = sc.arms, sc.box, sc.tool
    if a.model is not None:
        try:
            base_robot = load_model(
                a.model, ee_frame=FLANGES[a.model], tool_offset_m=tuple(a.flange_to_grasp_m)
            )
        except ModelError as exc:
            raise ScenarioError(str(exc), source=source, field="arms.model") from None
        sensor_frame = FLANGES[a.model]
    else:
        base_robot = Robot.from_builtin(a.builtin, tool_offset_m=tuple(a.flange_to_grasp_m))
        sensor_frame = SENSOR_FRAME
    if (
        base_robot.model.frames[base_robot.model.frames[base_robot.ee_id].parentFrame].name
        != sensor_frame
    ):
        raise ScenarioError(
            f"the arm {a.model or a.builtin!r} has no {sensor_frame!r} frame for the wrist sensor",
            source=source,
            field="arms.builtin",
        )
    true_robots = [base_robot.with_payload(t.mass_kg[i], tuple(t.com_m)) for i in range(2)]
    ctl_robots = [base_robot.with_payload(t.mass_estimate_kg[i], tuple(t.com_m)) for i in range(2)]
    bases = [
        pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, bb[3]), np.array(bb[:3], float)) for bb in a.bases
    ]
    c, ex = np.asarray(b.centre_m, float), np.array([1.0, 0.0, 0.0])
    points = [
        c - b.half_length_m * ex,
        c + b.half_length_m * ex + np.asarray(b.misalignment_m, float),
    ]
    tilt = pin.exp3(np.radians(np.asarray(b.wrist_tilt_deg, float)))
    roll = pin.utils.rpyToMatrix(0.0, 0.0, math.radians(a.tool_roll_deg))  # about the tool axis
    R_tools = [_tool_orientation(ex) @ roll, tilt @ _tool_orientation(-ex) @ roll]
    q0 = []
    for i in range(2):
        seed = np.asarray(a.q_seed_rad[i], float)
        if seed.size != base_robot.n:
            raise ScenarioError(
                f"needs {base_robot.n} joint angles per arm, got {seed.size}",
                source=source,
                field=f"arms.q_seed_rad[{i}]",
            )
        Rb, tb = bases[i].rotation, bases[i].translation
        d, R = float(np.linalg.norm(points[i] - tb)), reach_m(base_robot)
        if not (np.all(np.isfinite(R_tools[i])) and np.all(np.isfinite(seed))):
            raise ScenarioError(
                f"arm {i + 1}'s tool orientation or inverse-kinematics seed is not finite; give angles of a physical size",
                source=source,
                field="box.wrist_tilt_deg" if i else f"arms.q_seed_rad[{i}]",
            )
        if not d <= R:  # before the inverse kinematics: a far target makes it diverge
            raise ScenarioError(
                f"arm {i + 1} cannot reach its grasp point: it is {d:.4g} m from its base, beyond its reach ({R:.4g} m); "
                "the grasp points must be within the arms' reach",
                source=source,
                field="box.centre_m",
            )
        try:
            if base_robot.n > 6:  # a redundant arm: the pose near the seed, within its limits
                from types import SimpleNamespace

                from coforce.trajectories.redundancy import posture_ik

                z3 = np.zeros(3)
                target = SimpleNamespace(
                    p=Rb.T @ (points[i] - tb), R=Rb.T @ R_tools[i], v=z3, a=z3, w=z3, dw=z3
                )
                q0.append(posture_ik(base_robot, target, "full", q_guess=seed, q_rest=seed))
            else:
                q0.append(
                    solve_ik(
                        base_robot,
                        base_robot.new_data(),
                        seed,
                        Rb.T @ (points[i] - tb),
                        Rb.T @ R_tools[i],
                        max_iter=200,
                    )
                )
        except (
            CoforceError,
            np.linalg.LinAlgError,
        ) as exc:  # LinAlgError: the iteration blew up on a target far out of reach
            raise ScenarioError(
                f"arm {i + 1} cannot reach its grasp point: {exc}; the grasp point must be within the arm's reach",
                source=source,
                field="box.centre_m",
            ) from None
    u = (points[1] - points[0]) / np.linalg.norm(points[1] - points[0])
    mounts = [Mount(true_robots[i], bases[i]) for i in range(2)]
    return ArmGraspSetup(
        sc, mounts, q0, ctl_robots, u, [R_tools[0][:, 2], R_tools[1][:, 2]], points, sensor_frame
    )


# ----------------------------------------------------------------------------- identification
def _offsets(setup: ArmGraspSetup, experiments: int) -> list[np.ndarray]:
    """Each arm's random setpoint offsets (K, 3) in its own base frame; row 0 = 0 (baseline)."""
    rng = np.random.default_rng(setup.sc.scenario.seed + 1000)
    out = []
    for i in range(2):
        d = rng.normal(0.0, setup.sc.identification.setpoint_std_m, size=(experiments, 3))
        d[0] = 0.0
        out.append(d)
    return out


def identification_targets(
    setup: ArmGraspSetup, experiments: int
) -> tuple[list[SetpointSchedule], list[np.ndarray]]:
    """Each arm's schedule of setpoints for the identification, and the offsets (per arm)."""
    idn = setup.sc.identification
    offs = _offsets(setup, experiments)
    targets = [
        SetpointSchedule(
            setup.own_position(i),
            offs[i],
            idn.experiment_s,
            idn.ramp_s,
            dither_m=idn.dither_m,
            dither_hz=idn.dither_hz,
            R_base=setup.base_R(i),
        )
        for i in range(2)
    ]
    return targets, offs


def identification_run(setup: ArmGraspSetup, experiments: int):
    """Simulate the identification experiments (PD only); returns (result, offsets per arm)."""
    idn = setup.sc.identification
    targets, offs = identification_targets(setup, experiments)
    sensors = setup.sensors()
    ctls = setup.controllers(
        targets, [setup.weight_share()] * 2, None, k_I=0.0, bias_estimates=setup.tares(sensors)
    )
    res = simulate_arm_grasp(
        setup.plant(),
        sensors,
        ctls,
        q0=setup.q0,
        dq0=[np.zeros_like(q) for q in setup.q0],
        duration_s=experiments * idn.experiment_s - setup.period_s,
        encoder_noise_rad=setup.sc.encoders.noise_std_rad,
        seed=setup.sc.scenario.seed,
    )
    return res, offs


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = abs(float(a @ b)) / (np.linalg.norm(a) * np.linalg.norm(b))
    return math.degrees(math.acos(min(1.0, c)))


def identify_on_arms(setup: ArmGraspSetup, tr, offs: list[np.ndarray]) -> dict:
    """Analyse an identification trajectory (module docstring): the position-based estimate
    (the paper's), the wrist-sensor-based one, and their angles to the true contact line."""
    idn, T = setup.sc.identification, setup.period_s
    K = len(offs[0])
    n_avg = max(1, int(round(idn.average_s / T)))
    xs, fs, xd = [], [], []
    for k in range(K):
        end = int(round((k + 1) * idn.experiment_s / T))
        sl = slice(max(0, end - n_avg), end)
        xs.append(np.mean(tr["x_meas"][sl], axis=0))
        fs.append(np.mean(tr["f_hat"][sl], axis=0))
        xd.append(
            np.concatenate(
                [
                    setup.base_R(i) @ (setup.own_position(i) + offs[i][k])
                    + setup.mounts[i].base.translation
                    for i in range(2)
                ]
            )
        )
    Kp = setup.sc.gains.K_p
    g = Kp * (np.array(xs) - np.array(xd))  # g_k = K_p (x* − x_des)  (Prop. 2), world axes
    G = g[1:] - g[0]  # baseline removed
    F = np.array(fs)[1:] - np.array(fs)[0]
    noise_N = (
        Kp * setup.sc.encoders.noise_std_rad * 1.0 / math.sqrt(n_avg)
    )  # chosen bound: ≤ 1 m lever from joint to grasp
    svals, dims, basis = singular_value_history(G, noise_N=noise_N, rel_tol=idn.rel_tol)
    _, _, fbasis = singular_value_history(F, rel_tol=idn.rel_tol)
    u = setup.true_line
    v_true = np.concatenate([u, -u]) / math.sqrt(2)

    def line_of(bvec):
        d = bvec[:3] - bvec[3:]
        return d / np.linalg.norm(d)

    b = basis[:, 0]
    sign = 1.0 if (b[:3] @ setup.tool_axes[0] + b[3:] @ setup.tool_axes[1]) >= 0 else -1.0
    b = sign * b
    tool_line = setup.tool_axes[0] - setup.tool_axes[1]
    s_last = svals[-1]
    line_angle = _angle_deg(line_of(b), u)
    tool_angle = max(_angle_deg(setup.tool_axes[0], u), _angle_deg(setup.tool_axes[1], u))
    return {
        "G": G,
        "F": F,
        "singular_values": svals,
        "dims": dims,
        "basis": basis,
        "directions": [b[:3] / np.linalg.norm(b[:3]), b[3:] / np.linalg.norm(b[3:])],
        "metrics": {
            "squeeze_dim_estimated": int(basis.shape[1]),
            "squeeze_dim_true": 1,
            "experiments_to_full_rank": int(np.nonzero(dims == dims[-1])[0][0]) + 1,
            "squeeze_principal_angle_deg": _angle_deg(b, v_true),
            "squeeze_line_angle_deg": line_angle,
            "force_squeeze_line_angle_deg": _angle_deg(line_of(fbasis[:, 0]), u)
            if fbasis.shape[1]
            else None,
            "tool_axis_angle_deg": tool_angle,
            "identification_gain": tool_angle / max(line_angle, 1e-9),
            "tool_line_angle_deg": _angle_deg(tool_line, u),
            "misalignment_angle_deg": _angle_deg(np.array([1.0, 0.0, 0.0]), u),
            "singular_value_ratio": float(s_last[1] / s_last[0]) if s_last[0] > 0 else None,
        },
    }


# ----------------------------------------------------------------------------- the move
def move_targets(setup: ArmGraspSetup) -> tuple[list[DisplacedTarget], list[float]]:
    """Each arm's own target for the move (its plan, in its base frame, on its own clock) and
    the clock lags."""
    sc = setup.sc
    m = sc.motion
    rng = np.random.default_rng(sc.scenario.seed)
    lags = [
        m.clock_offsets_s[i] + (rng.uniform(0.0, m.clock_jitter_s) if m.clock_jitter_s > 0 else 0.0)
        for i in range(2)
    ]
    targets = []
    for i in range(2):
        d = setup.base_R(i).T @ np.asarray(m.displacement_m, float)
        plan = Trapezoid(
            start=(0.0, 0.0, 0.0),
            goal=tuple(d.tolist()),
            move_time_s=m.move_time_s,
            accel_time_s=m.accel_time_s,
            start_s=m.start_s,
        )
        targets.append(DisplacedTarget(setup.own_position(i), plan, clock_offset_s=lags[i]))
    return targets, lags


def move_f_des(setup: ArmGraspSetup, directions_world: list[np.ndarray]) -> list[np.ndarray]:
    """Each arm's force setpoint (world): its squeeze along its direction and its weight share."""
    w = setup.weight_share()
    return [setup.sc.force.squeeze_N * directions_world[i] + w for i in range(2)]


def move_controllers(
    setup: ArmGraspSetup, directions_world: list[np.ndarray], sensors: list[WristFTSensor]
):
    sc = setup.sc
    targets, lags = move_targets(setup)
    f_des = move_f_des(setup, directions_world)
    dirs = directions_world if sc.force.integral == "squeeze" else None
    return setup.controllers(targets, f_des, dirs, bias_estimates=setup.tares(sensors)), lags, f_des


def reading_errors(
    setup: ArmGraspSetup, q_end: np.ndarray, controllers: list[ArmGraspController]
) -> list[np.ndarray]:
    """ε_i (world): the constant error of arm i's force estimate at the joint angles q_end,
    −R_WS (b_F − b̂_F) − (m_t − m̂_t) g (coforce.sim.wrist_sensor; b̂ = 0 when not tared)."""
    sc = setup.sc
    g = np.array(setup.mounts[0].robot.model.gravity.linear, float)
    out, off = [], 0
    for i, c in enumerate(controllers):
        rob = setup.mounts[i].robot
        qi = q_end[off : off + rob.n]
        off += rob.n
        data = rob.new_data()
        pin.forwardKinematics(rob.model, data, qi)
        R_WS = (
            setup.base_R(i)
            @ pin.updateFramePlacement(
                rob.model, data, rob.model.getFrameId(setup.sensor_frame)
            ).rotation
        )
        b = np.asarray(sc.sensor.bias[i][:3], float) - (
            0.0 if c.bias_estimate is None else c.bias_estimate[:3]
        )
        out.append(-R_WS @ b - (sc.tool.mass_kg[i] - sc.tool.mass_estimate_kg[i]) * g)
    return out


def offset_predictions(
    setup: ArmGraspSetup, eps: list[np.ndarray], n: list[np.ndarray]
) -> tuple[float, float]:
    """(steady squeeze offset, drift velocity along the line) predicted for the "squeeze"
    integral from the quasi-static two-arm analysis (README, "the dual-PUMA experiment"):
    the sum of the integrators settles, so σ → σ_d − (n_1ᵀε_1 + n_2ᵀε_2)/2; their difference
    has no equilibrium unless Δ = (m̂ − m) uᵀg + n_1ᵀε_1 − n_2ᵀε_2 vanishes, and the load then
    drifts along u at −k_I Δ / (2 K_p)."""
    sc = setup.sc
    g = np.array(setup.mounts[0].robot.model.gravity.linear, float)
    u = setup.true_line
    offset = -0.5 * (n[0] @ eps[0] + n[1] @ eps[1])
    delta = (
        (sc.force.box_mass_estimate_kg - sc.box.mass_kg) * (u @ g) + n[0] @ eps[0] - n[1] @ eps[1]
    )
    return float(offset), float(-sc.gains.k_I * delta / (2 * sc.gains.K_p))


def _f(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def move_metrics(
    setup: ArmGraspSetup,
    tr,
    directions_world,
    reading_errors_world,
    *,
    lags: list[float],
    wall_time_s: float,
) -> dict:
    sc, T = setup.sc, setup.period_s
    m = sc.motion
    goal = tr["box_p"][0] + np.asarray(m.displacement_m, float)
    late = tr.t >= tr.t[-1] - 0.5
    sq = tr["squeeze_N"]
    offset = float(np.mean(sq[late]) - sc.force.squeeze_N)
    pred, drift_pred = offset_predictions(setup, reading_errors_world, directions_world)
    # drift: a straight-line fit of the box position from 0.5 s after the last arm's plan ends (chosen)
    settled = tr.t >= m.start_s + m.move_time_s + max(lags) + 0.5
    vel = (
        np.polyfit(tr.t[settled], tr["box_p"][settled], 1)[0]
        if settled.sum() >= int(0.3 / T)
        else np.full(3, np.nan)
    )
    drift = float(vel @ setup.true_line)
    plan = Trapezoid(
        start=(0.0, 0.0, 0.0),
        goal=tuple(m.displacement_m),
        move_time_s=m.move_time_s,
        accel_time_s=m.accel_time_s,
        start_s=m.start_s,
    )
    ideal = tr["box_p"][0] + plan.at(tr.t)[0]
    return {
        "final_box_position_error_m": float(np.linalg.norm(tr["box_p"][-1] - goal)),
        "final_squeeze_error_N": abs(offset),
        "squeeze_offset_N": offset,
        "predicted_squeeze_offset_N": float(pred),
        "offset_prediction_error_N": abs(offset - pred),
        "max_squeeze_deviation_N": float(np.max(np.abs(sq - sc.force.squeeze_N))),
        "box_drift_velocity_m_s": _f(np.linalg.norm(vel)),
        "drift_along_line_m_s": _f(drift),
        "abs_drift_along_line_m_s": _f(abs(drift)),
        "predicted_drift_along_line_m_s": drift_pred,
        "drift_prediction_error_m_s": _f(abs(drift - drift_pred)),
        "drift_prediction_rel_error": _f(abs(drift - drift_pred) / abs(drift_pred))
        if drift_pred
        else None,
        "max_box_rotation_deg": float(np.degrees(np.max(np.linalg.norm(tr["box_rotvec"], axis=1)))),
        "rms_box_tracking_error_m": float(
            np.sqrt(np.mean(np.sum((tr["box_p"] - ideal) ** 2, axis=1)))
        ),
        "max_weld_gap_m": float(np.max(tr["residual"])),
        "max_force_estimate_error_N": float(np.max(np.abs(tr["f_hat"] - tr["f"]))),
        "wall_time_s": float(wall_time_s),
        "realtime_factor": float(tr.t[-1] / wall_time_s) if wall_time_s > 0 else None,
    }


# ----------------------------------------------------------------------------- run
def directions_for(setup: ArmGraspSetup, ident: dict | None) -> list[np.ndarray]:
    """Each arm's squeeze direction (world): the identified one, the tool axis or the true line."""
    how = setup.sc.force.direction
    if how == "true":
        return [setup.true_line, -setup.true_line]
    if how == "tool-axis":
        return [setup.tool_axes[0], setup.tool_axes[1]]
    return ident["directions"]


def _identify_task(setup: ArmGraspSetup):
    """task = "squeeze-id": the run is the identification (duration_s / experiment_s experiments)."""
    idn = setup.sc.identification
    res, offs = identification_run(
        setup, int(math.floor(setup.sc.scenario.duration_s / idn.experiment_s + 1e-9))
    )
    ident = identify_on_arms(setup, res.trajectory, offs) if res.status == "complete" else None
    return res, ident, dict(ident["metrics"]) if ident else {}


def _move_task(setup: ArmGraspSetup):
    """task = "move": (identification first, if asked), then the move with the chosen directions."""
    sc, ident, metrics = setup.sc, None, {}
    if sc.force.direction == "identify":
        res_id, offs = identification_run(setup, sc.identification.experiments)
        if res_id.status != "complete":  # the identification failed: it is the run's result
            res_id.diagnosis = (
                f"during the squeeze identification before the move: {res_id.diagnosis}"
            )
            return res_id, None, metrics
        ident = identify_on_arms(setup, res_id.trajectory, offs)
        metrics.update(identification_metrics(ident))
    dirs = directions_for(setup, ident)
    sensors = setup.sensors()
    ctls, lags, _ = move_controllers(setup, dirs, sensors)
    res = simulate_arm_grasp(
        setup.plant(),
        sensors,
        ctls,
        q0=setup.q0,
        dq0=[np.zeros_like(q) for q in setup.q0],
        duration_s=sc.scenario.duration_s,
        encoder_noise_rad=sc.encoders.noise_std_rad,
        seed=sc.scenario.seed,
    )
    res.trajectory.attrs["clock_lags_s"] = [float(x) for x in lags]
    metrics["sensor_saturated_samples"] = [
        int(x.saturated) for x in sensors
    ]  # readings clipped at the sensor's range
    if res.status == "complete":
        eps = reading_errors(setup, np.asarray(res.trajectory["q"][-1]), ctls)
        metrics.update(
            move_metrics(setup, res.trajectory, dirs, eps, lags=lags, wall_time_s=res.wall_time_s)
        )
        metrics["clock_lags_s"] = [float(x) for x in lags]
    return res, ident, metrics


def build_arm_grasp_kind(sc: ArmGraspScenario, *, path: Path | None = None, source: str):
    setup = build_arm_grasp(sc, source=source)
    (
        setup.plant(),
        setup.sensors(),
    )  # built once before the run folder: what cannot be built writes nothing
    return setup


def arm_grasp_controllers(setup: ArmGraspSetup, *, source: str) -> list:
    raise ScenarioError(
        "the dual-arm experiment runs a squeeze identification before its move (a supervisor's procedure); "
        "run it with `coforce run`",
        source=source,
        field="scenario.kind",
    )


def arm_grasp_columns(setup: ArmGraspSetup) -> dict[str, list]:
    """Signal → each arm's column names, for the signals with the arms stacked along the last
    axis (coforce's plant's and a Franka run's: Trajectory.name_stacked)."""
    joints = [joint_names(m.robot) for m in setup.mounts]
    xyz = [("x", "y", "z")] * len(joints)
    cols: dict[str, list] = {k: joints for k in ("q", "dq", "tau", "tau_sent")}
    cols.update({k: xyz for k in ("x", "x_des", "x_meas", "f", "f_hat", "z")})
    wrench = [("fx", "fy", "fz", "tx", "ty", "tz")] * len(joints)
    cols.update({k: wrench for k in ("wrench_true", "wrench_meas")})
    timing = ("t_robot", "period_ms", "compute_us", "missed", "held")  # a Franka's: one per arm
    cols.update({k: [(k,)] * len(joints) for k in timing})
    return cols


def execute_arm_grasp(setup: ArmGraspSetup, *, remote=None) -> Outcome:
    sc = setup.sc
    res, ident, metrics = (_identify_task if sc.scenario.task == "squeeze-id" else _move_task)(
        setup
    )
    res.trajectory.attrs.update(
        {
            "scenario": sc.name,
            "task": sc.scenario.task,
            "stacking": "arms stacked in order along the last axis",
        }
    )
    res.trajectory.name_stacked(arm_grasp_columns(setup))
    files = {}
    if ident is not None:
        files["identification.json"] = identification_file(setup, ident)
    # the metrics are made with the run (the identification's and the move's), also when short
    return Outcome.of(res, files=files, min_samples=0, data=(ident, metrics))


def identification_file(setup: ArmGraspSetup, ident: dict) -> dict:
    """identification.json: the experiments' g and f, the singular values, the basis found."""
    return {
        "g_N": ident["G"].tolist(),
        "f_N": ident["F"].tolist(),
        "singular_values": ident["singular_values"].tolist(),
        "dims": ident["dims"].tolist(),
        "basis": ident["basis"].tolist(),
        "true_line": setup.true_line.tolist(),
        "directions": [d.tolist() for d in ident["directions"]],
    }


def identification_metrics(ident: dict) -> dict:
    """The identification's metrics as a move's run names them."""
    return {
        k if k.startswith(("squeeze", "identification")) else f"identification_{k}": v
        for k, v in ident["metrics"].items()
    }


def arm_grasp_metrics(setup: ArmGraspSetup, out: Outcome) -> dict:
    return dict(out.data[1])


#: what the identification's forces were, by the source the robots' sessions used
FORCE_SOURCES = {
    "observer": "the momentum observers' force estimates",
    "robot": "the robots' own force estimates (O_F_ext_hat_K)",
}


def identification_force_source(sc, meta: dict | None) -> str:
    """What the identification's forces came from: the wrist sensors on coforce's plant; on
    Franka arms the source each robot's session used (meta.json), else the file's choice."""
    if sc.sim.engine != "franka":
        return "the wrist sensors' forces"
    session = ((meta or {}).get("franka") or {}).get("identification") or {}
    used = {session.get(f"robot{i + 1}", {}).get("force_source") for i in range(2)} - {None}
    if not used and sc.franka.force_source != "auto":
        used = {sc.franka.force_source}
    if len(used) == 1 and (src := used.pop()) in FORCE_SOURCES:
        return FORCE_SOURCES[src]
    return "the arms' force estimates (a robot's own or the momentum observer's)"


def arm_grasp_figures(setup: ArmGraspSetup, out: Outcome, figdir: Path) -> None:
    from coforce.kinds.arm_grasp.figures import plot_identification, plot_move

    sc, tr, ident = setup.sc, out.trajectory, out.data[0]
    if len(tr) < 2:
        return
    franka = sc.sim.engine == "franka"
    if ident is not None:
        plot_identification(
            ident,
            figdir / "fig15-singular-values.png",
            title=sc.name,
            forces=identification_force_source(sc, getattr(out, "meta", None)),
        )
    if sc.scenario.task == "move":
        what = (
            "momentum observer against franky-sim's grasp force"
            if franka
            else "noise, filter lag, bias, tool-mass error"
        )
        plot_move(tr, sc.force.squeeze_N, figdir / "overview.png", title=sc.name, estimate=what)
