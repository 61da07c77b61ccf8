"""Scenario files for arms holding a load at points with wrist sensors (the rigid-grasp paper,
Sec. IV; docs/theory.md B.8): ``[scenario] kind = "arm-grasp"``.

``task = "squeeze-id"``: the run *is* the identification (Prop. 2): experiment 0 holds the
start (the baseline), experiments 1, 2, … apply random infeasible setpoints, one every
``identification.experiment_s``; the number of experiments is duration_s / experiment_s.
``task = "move"``: the load is moved by ``motion`` for duration_s; with ``force.direction =
"identify"`` a separate identification run (``identification.experiments`` experiments, from
the same start) comes first and its estimate gives each arm's squeeze direction.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field, model_validator

from coforce.scenarios.fields import (
    MAX_SAMPLES,
    MAX_SUBSTEPS,
    Claim,
    Finite,
    FrankaSpec,
    MetaBase,
    NonNeg,
    PeriodTable,
    Pos,
    Strict,
    Vec3,
    check_bases,
    check_franka,
    check_period_table,
    check_timing,
)

__all__ = ["ArmGraspScenario"]

Vec6 = Annotated[list[Finite], Field(min_length=6, max_length=6)]


#: the two grasp points on the box at least this far apart
MIN_GRASP_GAP_M = 1e-3


class ArmGraspMeta(MetaBase):
    kind: Literal["arm-grasp"]
    """Selects this schema: two arms with wrist sensors holding a box at two points (the
    rigid-grasp paper, Sec. IV)."""
    controller: Literal["decentralized"]  # B14 + B20 on every arm
    """The only law: "decentralized", B14 + B20 on every arm."""
    task: Literal["squeeze-id", "move"]
    """"squeeze-id": the run is the identification, duration_s / identification.experiment_s experiments (at least 3); "move": the box moves by [motion], after an identification run when force.direction = "identify"."""


class ArmsSpec(Strict):
    """Two copies of a built-in arm. ``bases``: [x, y, z, yaw] (m, rad) of each base in the world;
    ``flange_to_grasp_m``: the grasp point in the flange (sensor) frame; ``q_seed_rad``: the
    starting guess of each arm's inverse kinematics (which places each tool at its grasp point,
    tool axis towards the other arm)."""

    builtin: Literal["puma560"] | None = "puma560"
    """The arm model, both arms; its flange carries the wrist sensor."""
    model: Literal["fr3", "panda"] | None = None
    """Instead of builtin: an arm of coforce.models.zoo (fr3 needs the franka extra, panda the robots extra), fingers locked; its flange carries the wrist sensor."""
    bases: Annotated[
        list[Annotated[list[Finite], Field(min_length=4, max_length=4)]],
        Field(min_length=2, max_length=2),
    ]
    """Each arm's base pose in the world, [x, y, z, yaw], two arms [m, rad]."""
    flange_to_grasp_m: Vec3 = [0.0, 0.0, 0.1]
    """The grasp point in the flange (sensor) frame."""
    q_seed_rad: Annotated[list[list[Finite]], Field(min_length=2, max_length=2)]
    """Starting guess of each arm's inverse kinematics, one list of joint angles per arm."""
    tool_roll_deg: Annotated[float, Field(ge=-180.0, le=180.0)] = 0.0
    """Each tool frame turned about its axis from x pointing down (a point grasp leaves the turn free; a redundant arm's wrist may need it to stay within its joint limits) [deg]."""


class BoxSpec(Strict):
    """The load: a rigid box held at two points. Nominal grasp points: centre ∓ half_length·x̂
    (world). ``misalignment_m`` moves arm 2's grasp point off that line and ``wrist_tilt_deg``
    (a rotation vector, degrees) tilts arm 2's tool axis: the wrists are not aligned (as in
    the rigid-grasp paper, Sec. IV). ``damping``: viscous [translation N·s/m, rotation N·m·s]
    on the box (the point grasp leaves its spin about the contact line free)."""

    mass_kg: Pos
    """Box mass in the plant (the controllers assume force.box_mass_estimate_kg)."""
    inertia_kgm2: Annotated[list[Pos], Field(min_length=3, max_length=3)]
    """Principal moments of inertia of the box."""
    centre_m: Vec3
    """Box centre at the start, world frame."""
    half_length_m: Pos
    """Half the distance between the nominal grasp points (centre ∓ half_length_m·x̂)."""
    misalignment_m: Vec3 = [0.0, 0.0, 0.0]
    """Offset of arm 2's grasp point off the nominal line, world frame."""
    wrist_tilt_deg: Vec3 = [0.0, 0.0, 0.0]
    """Tilt of arm 2's tool axis, a rotation vector in degrees (at most 180)."""
    damping: Annotated[list[NonNeg], Field(min_length=2, max_length=2)] = [0.0, 0.01]
    """Viscous damping on the box, [translation, rotation] [N·s/m, N·m·s]."""


class ToolSpec(Strict):
    """The tool between each wrist sensor and its grasp point: true mass and centre of mass (sensor
    axes) in the plant; ``mass_estimate_kg``: what each controller compensates (its own guess)."""

    mass_kg: Annotated[list[NonNeg], Field(min_length=2, max_length=2)]
    """True tool mass of each arm, in the plant."""
    com_m: Vec3 = [0.0, 0.0, 0.05]
    """Tool centre of mass in the sensor (flange) axes, both arms."""
    mass_estimate_kg: Annotated[list[NonNeg], Field(min_length=2, max_length=2)]
    """Each arm's own estimate of its tool mass: what its controller compensates."""


class WristSensorSpecTOML(Strict):
    """Each arm's 6-axis wrist sensor: rate [Hz], first-order low-pass cutoff [Hz] (none if
    omitted), noise σ [N, N·m], bias per arm (6 values, sensor axes), range, and taring."""

    sample_rate_hz: Pos = 1000.0
    """Sample rate of each sensor; at most 1000 samples per control period."""
    cutoff_hz: Pos | None = None
    """Cutoff of the first-order low-pass filter, below sample_rate_hz / 2 (not set: no filter)."""
    noise_std_N: NonNeg = 0.0
    """Standard deviation of the white noise on each force component."""
    noise_std_Nm: NonNeg = 0.0
    """Standard deviation of the white noise on each torque component."""
    bias: Annotated[list[Vec6], Field(min_length=2, max_length=2)] = [[0.0] * 6, [0.0] * 6]
    """Constant bias of each arm's sensor, [Fx, Fy, Fz, Mx, My, Mz] in sensor axes, one list per arm [N, N·m]."""
    range_N: Pos = 660.0  # chosen: the range of a common 6-axis wrist sensor class
    """Force range: readings are clipped there (and the clipped samples counted)."""
    range_Nm: Pos = 60.0
    """Torque range: readings are clipped there."""
    tare: bool = False  # zero each sensor before grasping (coforce.sim.wrist_sensor)
    """Tare each sensor before grasping: its bias estimate is the mean of tare_samples readings at the start pose, without contact, minus its own tool estimate's weight."""
    tare_samples: Annotated[int, Field(ge=1, le=100_000)] = 200
    """Readings averaged by the tare [1]."""


class EncoderSpec(Strict):
    noise_std_rad: NonNeg = 0.0
    """Standard deviation of the white noise on each joint-angle reading."""


class ArmGainsSpec(Strict):
    """Every arm's gains (coforce.control.arm_grasp), the same on both arms."""

    K_p: Pos
    """Stiffness of the grasp point's position (B14) [N/m]."""
    K_d: NonNeg
    """Damping on the grasp point's velocity error (B14) [N·s/m]."""
    k_I: NonNeg
    """Integral squeeze-force gain (B20), C(s) = k_I/s; 0 during the identification [1/s]."""
    K_o: Pos
    """Stiffness of the wrist-orientation hold [N·m/rad]."""
    D_o: NonNeg
    """Damping of the wrist-orientation hold [N·m·s/rad]."""


class ForceSpec(Strict):
    """Squeeze setpoint σ_d [N] along each arm's squeeze direction: ``identify`` (the
    identification's estimate), ``tool-axis`` (each arm's own tool axis at the start: the guess
    without identification) or ``true`` (the true contact line: an oracle, for comparison).
    ``integral``: "squeeze" (P_i = n_i n_iᵀ) or "full" (P_i = I, B20 literally).
    ``box_mass_estimate_kg``: the load's mass in the plan (weight feedforward; 0: none)."""

    squeeze_N: Finite
    """Squeeze setpoint σ_d along each arm's squeeze direction."""
    direction: Literal["identify", "tool-axis", "true"] = "identify"
    """Each arm's squeeze direction: the identification's estimate, its own tool axis at the start, or the true contact line (an oracle)."""
    integral: Literal["squeeze", "full"] = "squeeze"
    """"squeeze": integrate only the force error along the squeeze direction (P_i = n_i n_iᵀ); "full": all of it (P_i = I, B20 literally)."""
    box_mass_estimate_kg: NonNeg = 0.0
    """The box mass in the plan: each arm feeds its share of the weight forward (0: none)."""


class MotionSpec(Strict):
    """A rest-to-rest translation of the box by ``displacement_m`` (world), trapezoidal velocity;
    ``clock_offsets_s``: each arm's clock lag (its trajectory starts that much later);
    ``clock_jitter_s``: plus a random lag U(0, jitter) per arm from ``scenario.seed``."""

    type: Literal["trapezoid"] = "trapezoid"
    """The only motion: a trapezoidal velocity profile."""
    displacement_m: Vec3 = [0.0, 0.0, 0.0]
    """Translation of the box, world frame."""
    move_time_s: Pos = 1.0
    """Duration of the move."""
    accel_time_s: Pos = 0.25
    """Acceleration (and deceleration) time; at most move_time_s / 2."""
    start_s: NonNeg = 0.0
    """Time the move starts."""
    clock_offsets_s: Annotated[list[NonNeg], Field(min_length=2, max_length=2)] = [0.0, 0.0]
    """Each arm's clock lag: its trajectory starts that much later."""
    clock_jitter_s: NonNeg = 0.0
    """Plus a random lag U(0, clock_jitter_s) per arm (seeded by scenario.seed)."""


class IdentificationSpec(Strict):
    """Squeeze identification on the arms (Prop. 2; module docstring of coforce.kinds.arm_grasp.run):
    PD only, experiment 0 holds the start, then random infeasible setpoints, one per experiment."""

    experiments: Annotated[int, Field(ge=3, le=1000)] = 6
    """task = "move" with force.direction = "identify": the experiments of the identification run (with task = "squeeze-id" their number is duration_s / experiment_s) [1]."""
    experiment_s: Pos = 0.8
    """Duration of each experiment."""
    ramp_s: Pos = 0.2
    """Each new setpoint is reached by a half-cosine blend over this time."""
    average_s: Pos = 0.2
    """The measured grasp position (and force) is averaged over the last average_s of each experiment; ramp_s + average_s ≤ experiment_s."""
    setpoint_std_m: Pos = 0.004
    """Standard deviation of each arm's random setpoint offset, per axis."""
    dither_m: NonNeg = 0.0
    """A feasible dither shared by the arms during the identification: the load translated along a circle of this amplitude per axis (coforce.control.arm_grasp.SetpointSchedule), so that dry joint friction cancels in the averages; 0: none [m]."""
    dither_hz: NonNeg = 2.0
    """The dither's frequency; average_s must span whole periods of it [Hz]."""
    rel_tol: Annotated[float, Field(gt=0, lt=1)] = 0.1
    """Singular values below rel_tol × the largest count as zero in the estimated dimension [1]."""


class ArmGraspSimSpec(Strict):
    """Where the two arms run."""

    engine: Literal["coforce", "franka"] = "coforce"
    """"coforce": coforce's plant (the arms held at points on the box, wrist F/T sensors); "franka": two Franka FR3 through libfranka, franky-sim's or real ones ([franka]; needs arms.model = "fr3" and the franka extra): each controller in a process of its own with its own connection, its force the robot's estimate or coforce's momentum observer."""


class ArmGraspScenario(Strict):
    """Two arms with wrist force/torque sensors holding a box at two points (the rigid-grasp
    paper, Sec. IV; docs/theory.md B.8)."""

    scenario: ArmGraspMeta
    """Name, duration, seed, kind, the law and the task."""
    arms: ArmsSpec
    """The two arms."""
    box: BoxSpec
    """The box and the grasp geometry."""
    tool: ToolSpec
    """The tools between the sensors and the grasp points."""
    sensor: WristSensorSpecTOML = WristSensorSpecTOML()
    """The wrist force/torque sensors."""
    encoders: EncoderSpec = EncoderSpec()
    """The joint encoders."""
    gains: ArmGainsSpec
    """The controllers' gains."""
    force: ForceSpec
    """The squeeze setpoint and how its direction is found."""
    motion: MotionSpec = MotionSpec()
    """The box's desired motion (task = "move")."""
    identification: IdentificationSpec = IdentificationSpec()
    """The squeeze identification."""
    control: PeriodTable = {"period_s": 1e-3}
    """period_s: the controllers' sample period, also the plant's step; a [control] table must give it [s]."""
    sim: ArmGraspSimSpec = ArmGraspSimSpec()
    """The plant: coforce's, or Franka arms through libfranka."""
    franka: FrankaSpec = FrankaSpec()
    """The robots of ``sim.engine = "franka"``: their addresses (none: franky-sim; two robots: comma-separated, in arm order), the force estimate, the safety limits."""
    claims: list[Claim] = []
    """Published claims, checked by ``coforce reproduce``."""

    @model_validator(mode="after")
    def _consistent(self):
        check_period_table(self.control)
        check_timing(self.scenario.duration_s, self.control["period_s"], self.control["period_s"])
        check_bases(self.arms.bases, "arms.bases")
        if self.arms.model is not None and "builtin" in self.arms.model_fields_set:
            raise ValueError("arms.builtin: give either builtin or model, not both")
        T = self.control["period_s"]
        if self.sensor.sample_rate_hz * T > MAX_SUBSTEPS:
            raise ValueError(
                f"sensor.sample_rate_hz: at most {MAX_SUBSTEPS} samples per control period ({MAX_SUBSTEPS / T:g} Hz), "
                f"got {self.sensor.sample_rate_hz}"
            )
        idn = self.identification
        if (
            self.scenario.task == "move"
            and self.force.direction == "identify"
            and idn.experiments * idn.experiment_s / T > MAX_SAMPLES
        ):
            raise ValueError(
                f"identification.experiment_s: {idn.experiments} experiments of {idn.experiment_s} s are "
                f"{idn.experiments * idn.experiment_s / T:.3g} control periods; at most {MAX_SAMPLES:.0e}"
            )
        b = self.box
        if math.hypot(*b.wrist_tilt_deg) > 180:
            raise ValueError(
                f"box.wrist_tilt_deg: a rotation vector of at most 180 degrees, got {math.hypot(*b.wrist_tilt_deg):.4g}"
            )
        gap = math.dist(
            [-b.half_length_m, 0.0, 0.0],
            [b.half_length_m + b.misalignment_m[0], b.misalignment_m[1], b.misalignment_m[2]],
        )
        if not gap >= MIN_GRASP_GAP_M:
            raise ValueError(
                f"box.half_length_m: the two grasp points (centre ∓ half_length_m·x̂, arm 2's moved by misalignment_m) are "
                f"{gap:.3g} m apart; they must be at least {MIN_GRASP_GAP_M * 1e3:g} mm apart"
            )
        idn = self.identification
        if idn.ramp_s + idn.average_s > idn.experiment_s:
            raise ValueError(
                "identification.average_s: ramp_s + average_s must fit in experiment_s"
            )
        if idn.dither_m > 0:
            periods = idn.average_s * idn.dither_hz
            if not (
                idn.dither_hz > 0 and abs(periods - round(periods)) < 1e-6 and round(periods) >= 1
            ):
                raise ValueError(
                    f"identification.dither_hz: average_s must span whole periods of the dither (average_s * dither_hz a whole number, at least 1), got {periods:.4g}"
                )
        if self.scenario.task == "squeeze-id" and self.scenario.duration_s < 3 * idn.experiment_s:
            raise ValueError(
                f"scenario.duration_s: the identification needs at least 3 experiments of {idn.experiment_s} s"
            )
        self._check_franka()
        if self.motion.accel_time_s > self.motion.move_time_s / 2:
            raise ValueError("motion.accel_time_s: must be at most half of move_time_s")
        if (
            self.sensor.cutoff_hz is not None
            and self.sensor.cutoff_hz >= self.sensor.sample_rate_hz / 2
        ):
            raise ValueError(
                "sensor.cutoff_hz: must be below the Nyquist frequency (sample_rate_hz / 2)"
            )
        return self

    def _check_franka(self) -> None:
        check_franka(
            self.franka,
            self.control["period_s"],
            engine=self.sim.engine,
            sensor_given=self.sensor != WristSensorSpecTOML(),
        )
        if self.sim.engine != "franka":
            return
        if self.arms.model not in ("fr3", "panda"):
            raise ValueError(
                "arms.model: a Franka run needs the arms' model: 'fr3' (franky-sim's) or 'panda' (a real Panda, franka.host)"
            )
        if self.arms.model != "fr3" and self.franka.host is None:
            raise ValueError(
                "arms.model: franky-sim simulates the FR3: arms.model must be 'fr3' (or give franka.host)"
            )
        if any(self.tool.mass_kg) or any(self.tool.mass_estimate_kg):
            raise ValueError(
                "tool.mass_kg: a Franka's hand is in its model (fingers locked); the tool masses must be 0 on a Franka run"
            )
        if self.franka.host is not None and len(self.franka.host.split(",")) != 2:
            raise ValueError(
                "franka.host: two robots need two addresses, comma-separated in arm order (e.g. '172.16.0.2,172.16.0.3')"
            )

    @property
    def name(self) -> str:
        return self.scenario.name
