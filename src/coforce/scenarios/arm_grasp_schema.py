"""Scenario files for arms holding a load at points with wrist sensors (SPEC B.5):
``[scenario] kind = "arm-grasp"``.

``task = "squeeze-id"``: the run *is* the identification (Prop. 2): experiment 0 holds the
start (the baseline), experiments 1, 2, … apply random infeasible setpoints, one every
``identification.experiment_s``; the number of experiments is duration_s / experiment_s.
``task = "move"``: the load is moved by ``motion`` for duration_s; with ``force.direction =
"identify"`` a separate identification run (``identification.experiments`` experiments, from
the same start) comes first and its estimate gives each arm's squeeze direction.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from coforce.scenarios.schema import Claim, Finite, MetaBase, NonNeg, Pos, Vec3, _Strict, check_timing

__all__ = ["ArmGraspScenario"]

Vec6 = Annotated[list[Finite], Field(min_length=6, max_length=6)]


class ArmGraspMeta(MetaBase):
    kind: Literal["arm-grasp"]
    controller: Literal["decentralized"]  # B14 + B20 on every arm
    task: Literal["squeeze-id", "move"]


class ArmsSpec(_Strict):
    """Two copies of a built-in arm. ``bases``: [x, y, z, yaw] (m, rad) of each base in the world;
    ``flange_to_grasp_m``: the grasp point in the flange (sensor) frame; ``q_seed_rad``: the
    starting guess of each arm's inverse kinematics (which places each tool at its grasp point,
    tool axis towards the other arm)."""

    builtin: Literal["puma560"]
    bases: Annotated[list[Annotated[list[Finite], Field(min_length=4, max_length=4)]], Field(min_length=2, max_length=2)]
    flange_to_grasp_m: Vec3 = [0.0, 0.0, 0.1]
    q_seed_rad: Annotated[list[list[Finite]], Field(min_length=2, max_length=2)]


class BoxSpec(_Strict):
    """The load: a rigid box held at two points. Nominal grasp points: centre ∓ half_length·x̂
    (world). ``misalignment_m`` moves arm 2's grasp point off that line and ``wrist_tilt_deg``
    (a rotation vector, degrees) tilts arm 2's tool axis: the wrists are not aligned (SPEC B.5).
    ``damping``: viscous [translation N·s/m, rotation N·m·s] on the box (the point grasp leaves
    its spin about the contact line free)."""

    mass_kg: Pos
    inertia_kgm2: Annotated[list[Pos], Field(min_length=3, max_length=3)]
    centre_m: Vec3
    half_length_m: Pos
    misalignment_m: Vec3 = [0.0, 0.0, 0.0]
    wrist_tilt_deg: Vec3 = [0.0, 0.0, 0.0]
    damping: Annotated[list[NonNeg], Field(min_length=2, max_length=2)] = [0.0, 0.01]


class ToolSpec(_Strict):
    """The tool between each wrist sensor and its grasp point: true mass and centre of mass (sensor
    axes) in the plant; ``mass_estimate_kg``: what each controller compensates (its own guess)."""

    mass_kg: Annotated[list[NonNeg], Field(min_length=2, max_length=2)]
    com_m: Vec3 = [0.0, 0.0, 0.05]
    mass_estimate_kg: Annotated[list[NonNeg], Field(min_length=2, max_length=2)]


class WristSensorSpecTOML(_Strict):
    """Each arm's 6-axis wrist sensor: rate [Hz], first-order low-pass cutoff [Hz] (none if
    omitted), noise σ [N, N·m], bias per arm (6 values, sensor axes), range, and taring."""

    sample_rate_hz: Pos = 1000.0
    cutoff_hz: Pos | None = None
    noise_std_N: NonNeg = 0.0
    noise_std_Nm: NonNeg = 0.0
    bias: Annotated[list[Vec6], Field(min_length=2, max_length=2)] = [[0.0] * 6, [0.0] * 6]
    range_N: Pos = 660.0  # chosen: the range of a common 6-axis wrist sensor class
    range_Nm: Pos = 60.0
    tare: bool = False  # zero each sensor before grasping (coforce.sim.wrist_sensor)
    tare_samples: Annotated[int, Field(ge=1, le=100_000)] = 200


class EncoderSpec(_Strict):
    noise_std_rad: NonNeg = 0.0


class ArmGainsSpec(_Strict):
    K_p: Pos
    K_d: NonNeg
    k_I: NonNeg
    K_o: Pos
    D_o: NonNeg


class ForceSpec(_Strict):
    """Squeeze setpoint σ_d [N] along each arm's squeeze direction: ``identify`` (the
    identification's estimate), ``tool-axis`` (each arm's own tool axis at the start: the guess
    without identification) or ``true`` (the true contact line: an oracle, for comparison).
    ``integral``: "squeeze" (P_i = n_i n_iᵀ) or "full" (P_i = I, B20 literally).
    ``box_mass_estimate_kg``: the load's mass in the plan (weight feedforward; 0: none)."""

    squeeze_N: Finite
    direction: Literal["identify", "tool-axis", "true"] = "identify"
    integral: Literal["squeeze", "full"] = "squeeze"
    box_mass_estimate_kg: NonNeg = 0.0


class MotionSpec(_Strict):
    """A rest-to-rest translation of the box by ``displacement_m`` (world), trapezoidal velocity;
    ``clock_offsets_s``: each arm's clock lag (its trajectory starts that much later);
    ``clock_jitter_s``: plus a random lag U(0, jitter) per arm from ``scenario.seed``."""

    type: Literal["trapezoid"] = "trapezoid"
    displacement_m: Vec3 = [0.0, 0.0, 0.0]
    move_time_s: Pos = 1.0
    accel_time_s: Pos = 0.25
    start_s: NonNeg = 0.0
    clock_offsets_s: Annotated[list[NonNeg], Field(min_length=2, max_length=2)] = [0.0, 0.0]
    clock_jitter_s: NonNeg = 0.0


class IdentificationSpec(_Strict):
    experiments: Annotated[int, Field(ge=3, le=1000)] = 6
    experiment_s: Pos = 0.8
    ramp_s: Pos = 0.2
    average_s: Pos = 0.2
    setpoint_std_m: Pos = 0.004
    rel_tol: Annotated[float, Field(gt=0, lt=1)] = 0.1


class ArmGraspScenario(_Strict):
    scenario: ArmGraspMeta
    arms: ArmsSpec
    box: BoxSpec
    tool: ToolSpec
    sensor: WristSensorSpecTOML = WristSensorSpecTOML()
    encoders: EncoderSpec = EncoderSpec()
    gains: ArmGainsSpec
    force: ForceSpec
    motion: MotionSpec = MotionSpec()
    identification: IdentificationSpec = IdentificationSpec()
    control: dict[Literal["period_s"], Pos] = {"period_s": 1e-3}
    claims: list[Claim] = []

    @model_validator(mode="after")
    def _consistent(self):
        check_timing(self.scenario.duration_s, self.control["period_s"], self.control["period_s"])
        idn = self.identification
        if idn.ramp_s + idn.average_s > idn.experiment_s:
            raise ValueError("identification.average_s: ramp_s + average_s must fit in experiment_s")
        if self.scenario.task == "squeeze-id" and self.scenario.duration_s < 3 * idn.experiment_s:
            raise ValueError(f"scenario.duration_s: the identification needs at least 3 experiments of {idn.experiment_s} s")
        if self.motion.accel_time_s > self.motion.move_time_s / 2:
            raise ValueError("motion.accel_time_s: must be at most half of move_time_s")
        if self.sensor.cutoff_hz is not None and self.sensor.cutoff_hz >= self.sensor.sample_rate_hz / 2:
            raise ValueError("sensor.cutoff_hz: must be below the Nyquist frequency (sample_rate_hz / 2)")
        return self

    @property
    def name(self) -> str:
        return self.scenario.name
