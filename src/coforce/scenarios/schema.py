"""Scenario files: typed, validated data (TOML → pydantic). No code is executed from files.

Every field has its unit in its name or description. Unknown keys, wrong types and
out-of-range values are rejected with one line naming the file and the dotted field.
Values the paper does not give are marked ``# chosen`` in the shipped files.
"""

from __future__ import annotations

import math
import re
import sys
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal, get_args, get_origin

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic.fields import FieldInfo

from coforce.errors import ScenarioError

__all__ = ["Scenario", "load_scenario", "parse_scenario", "apply_overrides", "METRIC_NAMES"]


def _not_subnormal(x: float) -> float:
    """Refuse subnormal numbers (0 < |x| < 2.2e-308): no physical value, and some consumers (e.g.
    MuJoCo's model parser) fail on them."""
    if x != 0 and abs(x) < sys.float_info.min:
        raise ValueError(
            f"must be 0 or at least {sys.float_info.min:.3g} in size (a subnormal number is no physical value)"
        )
    return x


Pos = Annotated[float, Field(gt=0, allow_inf_nan=False), AfterValidator(_not_subnormal)]
NonNeg = Annotated[float, Field(ge=0, allow_inf_nan=False), AfterValidator(_not_subnormal)]
Finite = Annotated[float, Field(allow_inf_nan=False), AfterValidator(_not_subnormal)]
Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
#: a tool offset: each component within ±10 m (chosen: no tool is longer; beyond it the kinematics lose all precision)
ToolOffset = Annotated[
    list[Annotated[Finite, Field(ge=-10.0, le=10.0)]], Field(min_length=3, max_length=3)
]

#: metrics a claim may name (see coforce.results.metrics)
METRIC_NAMES = (
    "final_joint_error_rad",
    "final_force_error_N",
    "max_constraint_residual",
    "joint_error_decay_rate_per_s",
    "force_error_decay_rate_per_s",
    "force_settling_time_s",
    "lyapunov_increase_fraction",
    "lyapunov_first_increase_ratio",
    "initial_joint_error_rad",
    "joint_error_reduction",
    "force_error_reduction",
    "min_contact_force_N",
    "force_error_time_to_1N_s",
    "force_error_time_to_0p1N_s",
    "wall_time_s",
    "realtime_factor",
    # MuJoCo cross-check (coforce.mujoco_runner)
    "crosscheck_max_joint_diff_rad",
    "crosscheck_force_rms_diff_N",
    "crosscheck_max_load_diff_m",
    "contact_open_fraction",
    # rigid grasp (coforce.results.grasp_metrics)
    "final_load_error",
    "final_load_position_error_m",
    "final_load_angle_error_rad",
    "final_squeeze_error_N",
    "max_force_deviation_N",
    "late_force_deviation_N",
    "max_contact_angle_deg",
    "friction_coefficient_required",
    "rms_tracking_error_m",
    "rms_tracking_error_late_m",
    "max_load_angle_rad",
    "predicted_final_load_error_m",
    "offset_prediction_error_m",
    "setpoint_residual_N",
    "squeeze_dim_estimated",
    "squeeze_dim_true",
    "squeeze_principal_angle_deg",
    "experiments_to_full_rank",
    "identified_setpoint_angle_to_B21_deg",
    # cooperation (coforce.coop_runner)
    "sum_dP_max",
    "s_decay_rate_per_s",
    "s_reduction",
    # the dual-arm box experiment (coforce.arm_grasp_runner)
    "squeeze_line_angle_deg",
    "force_squeeze_line_angle_deg",
    "tool_axis_angle_deg",
    "misalignment_angle_deg",
    "singular_value_ratio",
    "identification_gain",
    "final_box_position_error_m",
    "squeeze_offset_N",
    "predicted_squeeze_offset_N",
    "offset_prediction_error_N",
    "max_squeeze_deviation_N",
    "box_drift_velocity_m_s",
    "drift_along_line_m_s",
    "abs_drift_along_line_m_s",
    "drift_prediction_error_m_s",
    "drift_prediction_rel_error",
    "max_box_rotation_deg",
    "rms_box_tracking_error_m",
    "max_weld_gap_m",
)


#: at most this many control samples per run (memory: ~0.5 kB per sample is logged)
MAX_SAMPLES = 10_000_000
#: at least this many samples, so that metrics and figures mean something
MIN_SAMPLES = 10


class _Strict(BaseModel):
    # strict: a string or a boolean is never silently turned into a number (ints are accepted
    # for floats); extra="forbid": a misspelt key is an error, not a silent default.
    # use_attribute_docstrings: the string under each field is its description, with its unit in
    # [brackets] at the end when the name's suffix does not give it; docs/scenario-format.md is
    # generated from them (python tools/make_scenario_doc.py; tests/test_scenario_doc.py checks it)
    model_config = ConfigDict(
        extra="forbid", frozen=True, strict=True, use_attribute_docstrings=True
    )


class MetaBase(_Strict):
    """The ``[scenario]`` table every kind shares (each kind adds ``controller`` and ``kind``)."""

    name: Annotated[str, Field(pattern=r"^[a-z0-9][a-z0-9._-]*$")]
    """Run name, and the run folder ``<out>/<name>/``: lowercase letters, digits, ``.``, ``_`` and ``-``, starting with a letter or digit."""
    description: str = ""
    """One-line summary, shown by ``coforce list`` and in the report."""
    citation: str = ""
    """The paper (section, figure) this scenario reproduces, shown in the report."""
    duration_s: Pos
    """Simulated time; at least 10 and at most 10⁷ control periods."""
    seed: Annotated[int, Field(ge=0)] = 0
    """Seed of the run's random numbers (sensor noise, identification setpoints, initial velocity error, clock jitter: whichever the kind has) [1]."""
    notes: list[str] = []
    """Free-text remarks (what was chosen and why); kept in the run folder's scenario.toml, not interpreted."""


class ScenarioMeta(MetaBase):
    controller: Literal["implicit", "explicit"]
    """The force law: "implicit" (A10–A13, reads no force sensor) or "explicit" (A19–A22, integral feedback of the sensed force; needs gains.lam and gains.K_f)."""


class RobotSpec(_Strict):
    """Either ``builtin`` (a shipped model) or ``urdf`` (a path, relative to the scenario file)."""

    builtin: Literal["puma560"] | None = "puma560"
    """A shipped arm model (its joint limits, motor inertia and end-effector frame included); leave it out when giving urdf."""
    urdf: str | None = None
    """A URDF file of a fixed-base arm, relative to the scenario file (or absolute); needs ee_frame."""
    ee_frame: str | None = None
    """With urdf (required there): the end-effector frame, a link or joint name of the URDF. A built-in arm has its own (use tool_offset_m instead)."""
    armature: bool = True
    """Built-in arm only: add the reflected motor inertia J_m·G² to H (needed at a 1 ms period, SPEC A.6); false drops it."""
    armature_kgm2: list[NonNeg] | None = None
    """URDF arm only: reflected motor inertia, one per joint, added to H's diagonal (not set: none)."""
    tool_offset_m: ToolOffset | None = None
    """A tool point at this offset in the end-effector frame's axes becomes the end-effector (e.g. a probe); not set: the frame itself."""

    @model_validator(mode="after")
    def _one_source(self):
        if self.urdf is not None and self.ee_frame is None:
            raise ValueError("ee_frame is required with urdf")
        return self


class TiltingPlaneSpec(_Strict):
    """A plane through ``center_m`` whose unit normal tilts (A38–A39): n(α) = cos α·n0 + sin α·b0,
    α(t) = alpha0_rad + amplitude_rad·sin(omega_rad_s·t + phase_rad); the defaults are the paper's plane."""

    type: Literal["tilting_plane"]
    """Selects this surface."""
    center_m: Vec3 = [0.55, 0.0, 0.2]
    """A point of the plane, world frame: the centre of the circle task."""
    alpha0_rad: Finite = math.pi / 4
    """Mean tilt angle α0."""
    amplitude_rad: Finite = math.pi / 12
    """Amplitude A of the sinusoidal tilt."""
    omega_rad_s: Finite = math.pi
    """Angular frequency ω of the tilt."""
    phase_rad: Finite = 0.0
    """Phase ψ of the tilt."""
    n0: Vec3 = [0.0, 0.0, 1.0]
    """Unit normal at α = 0, world frame; orthonormal to b0 [1]."""
    b0: Vec3 = [-1.0, 0.0, 0.0]
    """Unit vector the normal tilts towards (the sin α part), orthonormal to n0; the plane turns about n0 × b0 [1]."""

    @model_validator(mode="after")
    def _orthonormal(self):
        n, b = self.n0, self.b0
        if (
            abs(math.fsum(x * x for x in n) - 1) > 1e-9
            or abs(math.fsum(x * x for x in b) - 1) > 1e-9
            or abs(math.fsum(x * y for x, y in zip(n, b))) > 1e-9
        ):
            raise ValueError("n0 and b0 must be orthonormal unit vectors")
        return self


class MovingSphereSpec(_Strict):
    """A sphere whose centre oscillates, c(t) = center_m + amplitude_m·sin(omega_rad_s·t); φ = ‖x − c(t)‖ − R.
    Accepted here, but no task uses it yet: the only task (circle) needs a tilting_plane."""

    type: Literal["moving_sphere"]
    """Selects this surface."""
    center_m: Vec3
    """Mean position of the sphere's centre, world frame."""
    radius_m: Pos
    """Sphere radius R."""
    amplitude_m: Vec3 = [0.0, 0.0, 0.0]
    """Amplitude of the centre's oscillation along each world axis."""
    omega_rad_s: Finite = 0.0
    """Angular frequency of the centre's oscillation."""


class CircleTask(_Strict):
    """The paper's circle in the moving plane (needs a tilting_plane surface)."""

    type: Literal["circle"]
    """Selects this task: x_d(t) = c + r (cos θ·u(α) + sin θ·b), θ = omega_rad_s·t + phase_rad, about the plane's centre (SPEC A.6)."""
    radius_m: Pos
    """Circle radius r."""
    omega_rad_s: Finite
    """Angular velocity of the desired point on the circle."""
    phase_rad: Finite = 0.0
    """Starting angle θ0 on the circle."""
    f_d_N: Annotated[
        list[Annotated[float, Field(gt=0, allow_inf_nan=False)]], Field(min_length=1)
    ]  # pressing (unilateral contact)
    """Desired contact force, one per constraint (1 for a plane); > 0 presses on the surface."""
    ik_guess_rad: list[Finite]
    """Starting guess of the inverse kinematics, one per joint: picks the arm's branch (the desired motion must stay inside the joint limits)."""
    orient: bool = True
    """Also prescribe the tool orientation (tool z into the surface, turning with it); false: the tool position only."""


class InitialSpec(_Strict):
    """Initial joint error Δq(0) = Q·joint_offset_rad (projected on the tangent space, then
    corrected onto φ = 0); q̇(0) = Q q̇_d(0) + J⁺p (consistent with J_φ q̇ = p)."""

    joint_offset_rad: list[Finite]
    """Initial joint error before its projection on the tangent space, one per joint; each below sim.divergence_rad."""


class GainsSpec(_Strict):
    """Gains of the Liu–Arimoto laws (coforce.control.liu_arimoto)."""

    gamma: Pos
    """γ: position-error feedback in the reference velocity (A10, A19) [1/s]."""
    K_s: Annotated[list[Pos], Field(min_length=1)]
    """Diagonal of K_s, one per joint (A13, A22) [N·m·s/rad]."""
    lam: Pos | None = None
    """Explicit law only, required there: λ, weight of the integrated force error ΔF in the reference velocity (A19); small (Remark 4) [m/(N·s²)]."""
    K_f: list[Pos] | None = None
    """Explicit law only, required there: diagonal of K_f, the integral force feedback (A22), one per constraint [1/s]."""


class ControlSpec(_Strict):
    period_s: Pos = 1e-3
    """Controller sample period (zero-order hold); sim.dt_s must divide it."""


class EngineSpec(_Strict):
    """The ``[sim]`` fields every kind with an independent plant shares (coforce.sim.mujoco_plant):
    ``engine = "mujoco"`` runs MuJoCo *and* coforce's plant and reports the cross-check;
    MuJoCo's contact is soft: its time constant [s] and damping ratio (solref)."""

    engine: Literal["coforce", "mujoco"] = "coforce"
    """"coforce": coforce's rigid-contact plant; "mujoco": the same controller also against MuJoCo, side by side, with the cross-check metrics (needs the mujoco extra)."""
    mujoco_timestep_s: Pos = 2.5e-4
    """MuJoCo's integration step (engine = "mujoco" only): at most control.period_s and at least 1/1000 of it."""
    contact_timeconst_s: Pos = 0.002
    """Time constant of MuJoCo's soft contact, solref[0] (engine = "mujoco" only): at least 2 × mujoco_timestep_s."""
    contact_dampratio: Pos = 1.0
    """Damping ratio of MuJoCo's soft contact, solref[1] (engine = "mujoco" only), between 0.001 and 1000 [1]."""


class SimSpec(EngineSpec):
    dt_s: Pos = 1e-3
    """Integrator step of coforce's plant; must divide control.period_s."""
    integrator: Literal["rk4", "rk2", "euler"] = "rk4"
    """"rk4", "rk2" (Heun) or "euler" (semi-implicit Euler)."""
    baumgarte_alpha_per_s: NonNeg = 20.0
    """Constraint drift stabilisation: α of φ̈ + 2αφ̇ + β²φ = 0; at most 1 / dt_s."""
    baumgarte_beta_per_s: NonNeg = 20.0
    """Constraint drift stabilisation: β of φ̈ + 2αφ̇ + β²φ = 0; at most 1 / dt_s."""
    project: bool = False
    """Project (q, q̇) onto φ = 0, J_φ q̇ = p after every step (off: RK4 at 1 ms with Baumgarte keeps |φ| ≈ 1e-12)."""
    divergence_rad: Pos = 1.0
    """Abort the run when max |q − q_d| exceeds this; also the bound on initial.joint_offset_rad."""
    max_force_N: Pos = 1e4
    """Abort the run when the contact force |f| exceeds this (diverged)."""
    # model error between plant and controller (robustness studies): an unmodelled point mass at
    # the tool [kg], and the plant's surface swinging with amplitude × this factor while the
    # controller believes the scenario's motion law
    plant_payload_kg: NonNeg = 0.0
    """Model error: a point mass at the tool in the plant that the controller does not know."""
    plant_amplitude_scale: NonNeg = 1.0
    """Model error: the plant's plane swings with amplitude_rad × this factor, the controller assumes the scenario's (tilting_plane only) [1]."""


class SensorSpec(_Strict):
    """The contact-force sensor the controllers read: f_meas(t_k) = f(t_k − delay) + bias + noise (coforce.sim.sensors)."""

    noise_std_N: NonNeg = 0.0
    """Standard deviation of the white Gaussian noise on each force reading (seeded by scenario.seed)."""
    bias_N: Finite = 0.0
    """Constant bias added to each force reading."""
    delay_s: NonNeg = 0.0
    """Delay of the readings, a whole number of control periods, at most the run."""
    range_N: Pos | None = None
    """The sensor's range: readings are clipped to ±range_N, and a reading on the rail counts as saturated (coforce.sim.guards); none: no limit."""
    dropout_s: list[Annotated[list[NonNeg], Field(min_length=2, max_length=2)]] = []
    """Fault injection: windows [t0, t1] of the run in which every reading is NaN (dropped frames) [s]."""
    max_bad_s: NonNeg = 0.05
    """How long a robot's readings may stay NaN/Inf or saturated (each replaced by its force setpoint, the force integral held) before the run stops as a failed sensor."""

    @model_validator(mode="after")
    def _windows(self):
        for i, (t0, t1) in enumerate(self.dropout_s):
            if not t1 > t0:
                raise ValueError(
                    f"dropout_s[{i}]: a window [t0, t1] needs t1 > t0, got [{t0}, {t1}]"
                )
        return self


class Claim(_Strict):
    """A published claim checked by ``coforce reproduce``: ``metric op value`` or, with
    ``other``, ``metric op (the same metric of scenario other)``."""

    id: Annotated[str, Field(pattern=r"^[a-z0-9][a-z0-9_-]*$")]
    """The claim's id: lowercase letters, digits, ``_`` and ``-``."""
    text: str
    """The claim in words, shown by ``coforce reproduce`` and in the report."""
    source: str = ""
    """Where the claim comes from (section, figure, equation)."""
    metric: str
    """The metric tested: one of METRIC_NAMES (coforce.scenarios.schema; an unknown name is rejected with the list)."""
    op: Literal["<", "<=", ">", ">=", "=="]
    """The comparison: metric op value, or metric op (the other scenario's metric)."""
    value: Finite | None = None
    """The threshold; exactly one of value and other [the metric's unit]."""
    other: str | None = None
    """Another shipped scenario (run first by ``coforce reproduce``) whose same metric is the threshold; exactly one of value and other."""

    @field_validator("metric")
    @classmethod
    def _known(cls, v):
        if v not in METRIC_NAMES:
            raise ValueError(f"unknown metric {v!r}; metrics are: {', '.join(METRIC_NAMES)}")
        return v

    @model_validator(mode="after")
    def _one_rhs(self):
        if (self.value is None) == (self.other is None):
            raise ValueError("give exactly one of value or other")
        return self


class Scenario(_Strict):
    """One arm on a moving surface under the Liu–Arimoto implicit or explicit force law (SPEC Part A)."""

    scenario: ScenarioMeta
    """Name, duration, seed and the force law."""
    robot: RobotSpec = RobotSpec()
    """The arm: a built-in model or a URDF file."""
    surface: Annotated[TiltingPlaneSpec | MovingSphereSpec, Field(discriminator="type")]
    """The moving surface the end-effector is held on; ``type`` selects which."""
    task: CircleTask
    """The desired motion and contact force."""
    initial: InitialSpec
    """The initial joint error."""
    gains: GainsSpec
    """The controller's gains."""
    control: ControlSpec = ControlSpec()
    """The controller's sample period."""
    sim: SimSpec = SimSpec()
    """The plant: engine, integrator, divergence limit and model error."""
    sensor: SensorSpec = SensorSpec()
    """The force sensor: noise, bias, delay."""
    claims: list[Claim] = []
    """Published claims, checked by ``coforce reproduce`` (none: the run is only simulated)."""

    @model_validator(mode="after")
    def _consistent(self):
        # messages start with the dotted field they are about (see _first_error)
        if self.scenario.controller == "explicit" and self.gains.lam is None:
            raise ValueError("gains.lam: the explicit controller needs lam (λ > 0)")
        if self.scenario.controller == "explicit" and self.gains.K_f is None:
            raise ValueError(
                "gains.K_f: the explicit controller needs K_f (one entry per constraint)"
            )
        if self.scenario.controller == "implicit" and (
            self.gains.lam is not None or self.gains.K_f is not None
        ):
            raise ValueError(
                "gains.lam: lam and K_f belong to the explicit controller; remove them for controller = 'implicit'"
            )
        if self.task.type == "circle" and self.surface.type != "tilting_plane":
            raise ValueError(
                "surface.type: task.type = 'circle' needs surface.type = 'tilting_plane'"
            )
        check_timing(self.scenario.duration_s, self.control.period_s, self.sim.dt_s)
        check_engine(self.sim, self.control.period_s)
        for name in ("baumgarte_alpha_per_s", "baumgarte_beta_per_s"):
            if getattr(self.sim, name) * self.sim.dt_s > 1:
                raise ValueError(
                    f"sim.{name}: must be at most 1 / sim.dt_s = {1 / self.sim.dt_s:g} 1/s (faster drift correction than "
                    f"the step makes the integration unstable), got {getattr(self.sim, name)}"
                )
        check_sensor_delay(self.sensor.delay_s, self.control.period_s, self.scenario.duration_s)
        if (
            max((abs(x) for x in self.initial.joint_offset_rad), default=0.0)
            > self.sim.divergence_rad
        ):
            raise ValueError(
                f"initial.joint_offset_rad: offsets must stay below sim.divergence_rad = {self.sim.divergence_rad} rad"
            )
        if self.robot.urdf is not None and "builtin" in self.robot.model_fields_set:
            raise ValueError("robot.builtin: give either builtin or urdf, not both")
        if self.robot.urdf is None and self.robot.armature_kgm2 is not None:
            raise ValueError(
                "robot.armature_kgm2: only with urdf (a built-in robot has its own motor inertia; use armature = false to drop it)"
            )
        if self.robot.urdf is not None and "armature" in self.robot.model_fields_set:
            raise ValueError(
                "robot.armature: only for a built-in robot; with urdf give armature_kgm2"
            )
        return self

    @property
    def name(self) -> str:
        return self.scenario.name


#: at most this many integrator steps per control period
MAX_SUBSTEPS = 1000


def unwrap_annotated(tp) -> tuple[Any, list]:
    """A field type without its ``Annotated`` layers, and their metadata (a FieldInfo's flattened):
    the constraints of a field, for the scenario-format document and the fuzz test."""
    meta: list = []
    while get_origin(tp) is Annotated:
        base, *extra = get_args(tp)
        for m in extra:
            meta.extend(m.metadata if isinstance(m, FieldInfo) else [m])
        tp = base
    return tp, meta


def check_sensor_delay(delay_s: float, period_s: float, duration_s: float) -> None:
    """[sensor] delay_s: a whole number of control periods (the sensor delays by samples), at most the run."""
    if delay_s > duration_s:  # first: a huge delay overflows the test below
        raise ValueError(
            f"sensor.delay_s: must be at most scenario.duration_s ({duration_s} s), got {delay_s}"
        )
    if delay_s > 0 and abs(delay_s / period_s - round(delay_s / period_s)) > 1e-9:
        raise ValueError(
            f"sensor.delay_s: must be a whole number of control periods ({period_s} s), got {delay_s}"
        )


def check_timing(duration_s: float, period_s: float, dt_s: float) -> None:
    """Shared checks of [scenario] duration_s, [control] period_s and [sim] dt_s."""
    n_sub = period_s / dt_s
    if not math.isfinite(n_sub) or abs(n_sub - round(n_sub)) > 1e-9 or round(n_sub) < 1:
        raise ValueError(f"sim.dt_s: must divide control.period_s ({period_s} s), got {dt_s}")
    if round(n_sub) > MAX_SUBSTEPS:
        raise ValueError(
            f"sim.dt_s: at most {MAX_SUBSTEPS} integrator steps per control period ({period_s} s), got {dt_s} s, {n_sub:.3g} steps"
        )
    samples = duration_s / period_s
    if samples > MAX_SAMPLES:
        raise ValueError(
            f"scenario.duration_s: {duration_s} s at a period of {period_s} s is {samples:.3g} samples; at most {MAX_SAMPLES:.0e}"
        )
    if samples < MIN_SAMPLES:
        raise ValueError(
            f"scenario.duration_s: must cover at least {MIN_SAMPLES} control periods ({MIN_SAMPLES * period_s:g} s)"
        )


def check_engine(sim: EngineSpec, period_s: float) -> None:
    """Shared checks of the MuJoCo [sim] fields, when ``engine = "mujoco"`` (else they are unused)."""
    if sim.engine != "mujoco":
        return
    h = sim.mujoco_timestep_s
    if h > period_s * (1 + 1e-9) or period_s / h > MAX_SUBSTEPS:
        raise ValueError(
            f"sim.mujoco_timestep_s: must be at most control.period_s ({period_s} s) and at least 1/{MAX_SUBSTEPS} of it, got {h} s"
        )
    if sim.contact_timeconst_s < 2 * h:
        raise ValueError(
            f"sim.contact_timeconst_s: must be at least 2 × sim.mujoco_timestep_s ({2 * h:g} s), got {sim.contact_timeconst_s} s"
        )
    if not 1e-3 <= sim.contact_dampratio <= 1e3:
        raise ValueError(
            f"sim.contact_dampratio: must be between 0.001 and 1000, got {sim.contact_dampratio}"
        )


_TYPE_TAGS = {
    "float",
    "int",
    "bool",
    "str",
    "list",
    "dict",
    "tilting_plane",
    "moving_sphere",
    "trapezoid",
    "circle",
    "hold",
}


def _loc(loc: tuple) -> str:
    """Dotted field path of a pydantic error location (type tags of unions dropped)."""
    parts: list[str] = []
    for x in loc:
        if isinstance(x, int):
            parts[-1:] = [f"{parts[-1]}[{x}]"] if parts else [f"[{x}]"]
        elif x in _TYPE_TAGS or "[" in str(x) or "(" in str(x) or str(x).startswith("constrained-"):
            continue  # e.g. 'float', 'list[...]', 'function-after[...]' inserted by pydantic
        else:
            parts.append(str(x))
    return ".".join(parts)


def _dotted_head(msg: str, field: str | None) -> bool:
    """Whether ``msg`` starts with ``dotted.field: `` inside ``field`` (the model that checked it)."""
    head, sep, _ = msg.partition(": ")
    if not (
        sep
        and "." in head
        and head.replace(".", "").replace("_", "").replace("[", "").replace("]", "").isalnum()
    ):
        return False
    return field is None or head.startswith(field + ".")


def _tags_at(model, loc: tuple) -> str:
    """The ``type`` values of the tagged tables that the field at ``loc`` of ``model`` accepts."""
    from typing import get_args

    def models_in(tp):
        out, todo = [], [tp]
        while todo:
            t = todo.pop()
            if isinstance(t, type) and issubclass(t, BaseModel):
                out.append(t)
            else:
                todo += [a for a in get_args(t) if a is not type(None)]
        return out

    tps = [model]
    for part in loc:
        if isinstance(part, int):
            continue  # an item of an array of tables: the same models
        nxt = []
        for m in (m for t in tps for m in models_in(t)):
            f = m.model_fields.get(part)
            if f is not None:
                nxt.append(f.annotation)
        if not nxt:
            break
        tps = nxt
    tags = [
        v
        for m in (m for t in tps for m in models_in(t))
        if "type" in m.model_fields
        for v in get_args(m.model_fields["type"].annotation)
    ]
    return ", ".join(repr(t) for t in dict.fromkeys(tags))


def _first_error(exc: ValidationError, source: str, model=None) -> ScenarioError:
    errors = exc.errors()
    errors.sort(key=lambda e: e["type"] != "extra_forbidden")  # a misspelt key explains the rest
    err = errors[0]
    f0 = _loc(err["loc"])
    if (
        err["type"] != "extra_forbidden"
    ):  # a union (e.g. a number or a list): the member that looked inside says more
        err = max(
            (
                e
                for e in errors
                if (g := _loc(e["loc"])) == f0 or (f0 and g.startswith((f0 + ".", f0 + "[")))
            ),
            key=lambda e: len(_loc(e["loc"])),
            default=err,
        )
    field = _loc(err["loc"]) or None
    if (
        err["type"] == "extra_forbidden" and err["loc"]
    ):  # the last part is the file's own key, whatever it is called
        head = _loc(err["loc"][:-1])
        field = f"{head}.{err['loc'][-1]}" if head else str(err["loc"][-1])
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "extra_forbidden":
        msg = "unknown key (check its spelling; see the shipped scenarios for the allowed keys)"
    elif err["type"] == "missing":
        msg = "required field is missing"
    elif err["type"] in (
        "union_tag_not_found",
        "union_tag_invalid",
    ):  # a table whose `type` selects its schema
        ctx = err.get("ctx") or {}
        disc = ctx.get("discriminator", "type").strip("'")
        field = f"{field}.{disc}" if field else disc
        tags = ctx.get("expected_tags") or (
            _tags_at(model, err["loc"]) if model is not None else ""
        )
        if err["type"] == "union_tag_not_found":
            msg = f"required field is missing: it selects the table's kind, one of {tags}"
        else:
            msg = f"must be one of {tags}, got {ctx.get('tag')!r}"
    elif err["type"] == "value_error" and _dotted_head(msg, field):
        # model-level checks start their message with the dotted field they are about
        field, _, msg = msg.partition(": ")
    elif (
        "input" in err and not isinstance(err["input"], dict) and err["type"] not in ("model_type",)
    ):
        shown = repr(err["input"])
        msg = f"{msg} (got {shown if len(shown) < 80 else shown[:77] + '...'})"
    n = len(errors)
    if n > 1:
        msg += f" (and {n - 1} more error{'s' if n > 2 else ''})"
    return ScenarioError(msg, source=source, field=field)


def parse_scenario(data: dict, *, source: str):
    """Validate a scenario dict; raise :class:`ScenarioError` with file and field.

    ``[scenario] kind`` selects the schema: "liu-arimoto" (default, :class:`Scenario`) or
    "rigid-grasp" (:class:`coforce.scenarios.grasp_schema.GraspScenario`)."""
    meta = data.get("scenario") if isinstance(data, dict) else None
    kind = meta.get("kind", "liu-arimoto") if isinstance(meta, dict) else "liu-arimoto"
    if not isinstance(kind, str):
        raise ScenarioError(
            f"must be a string, one of {', '.join(map(repr, KINDS))}, got {kind!r:.60}",
            source=source,
            field="scenario.kind",
        )
    if kind == "rigid-grasp":
        from coforce.scenarios.grasp_schema import GraspScenario as model
    elif kind == "cooperation":
        from coforce.scenarios.coop_schema import CoopScenario as model
    elif kind == "arm-grasp":
        from coforce.scenarios.arm_grasp_schema import ArmGraspScenario as model
    elif kind == "liu-arimoto":
        model = Scenario
        if isinstance(meta, dict) and "kind" in meta:
            data = {**data, "scenario": {k: v for k, v in meta.items() if k != "kind"}}
    else:
        raise ScenarioError(
            f"unknown kind {kind!r:.60}; kinds are: liu-arimoto, rigid-grasp, cooperation, arm-grasp",
            source=source,
            field="scenario.kind",
        )
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        if model is Scenario and not (isinstance(meta, dict) and "kind" in meta):
            _kind_hint(data, source)
        raise _first_error(exc, source, model) from None


#: the values of [scenario] kind
KINDS = ("liu-arimoto", "rigid-grasp", "cooperation", "arm-grasp")


def _kind_hint(data: dict, source: str) -> None:
    """A file without ``scenario.kind`` is read as a single-arm scenario; when its tables are
    another kind's, say that kind is missing instead of listing its tables as unknown keys."""
    if not isinstance(data, dict):
        return
    from coforce.scenarios.arm_grasp_schema import ArmGraspScenario
    from coforce.scenarios.coop_schema import CoopScenario
    from coforce.scenarios.grasp_schema import GraspScenario

    foreign = [k for k in data if k not in Scenario.model_fields]
    if not foreign:
        return
    for kind, model in (
        ("rigid-grasp", GraspScenario),
        ("cooperation", CoopScenario),
        ("arm-grasp", ArmGraspScenario),
    ):
        if all(k in model.model_fields for k in data):
            tables = ", ".join(f"[{k}]" for k in foreign)
            raise ScenarioError(
                f"required field is missing: without it the file is read as kind 'liu-arimoto', which has no {tables}; "
                f"give kind = {kind!r} (kinds are: {', '.join(KINDS)})",
                source=source,
                field="scenario.kind",
            )


#: tables and arrays may nest at most this deep (a scenario needs 4)
MAX_DEPTH = 32


def read_toml(path: Path) -> dict:
    """The TOML file as data: one ScenarioError (file, and line where TOML says it) for a file
    that is missing, not UTF-8 text, not TOML, or nested absurdly deep."""
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ScenarioError("file not found", source=str(path)) from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            f"not a text file: a scenario must be UTF-8 encoded TOML (invalid byte at offset {exc.start})",
            source=str(path),
        ) from None
    _check_text(text, source=str(path))
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(
            f"not valid TOML: {exc} (expected TOML key = value lines and [tables])",
            source=str(path),
        ) from None
    except RecursionError:
        raise ScenarioError(
            f"not a scenario: arrays or tables nested too deeply (at most {MAX_DEPTH} levels)",
            source=str(path),
        ) from None
    except ValueError as exc:  # e.g. an integer of thousands of digits
        raise ScenarioError(
            f"not valid TOML: {exc} (TOML integers are 64-bit)", source=str(path)
        ) from None
    check_depth(data, source=str(path))
    return data


#: a scenario file is a few kB; larger text is refused before it is parsed
MAX_TEXT_BYTES = 1 << 20
# a dotted key of more than MAX_DEPTH parts, where a key starts (line start, a [table] header, or
# inside an inline table): TOML parsers take quadratic time on thousands of parts
_DEEP_KEY = re.compile(
    r"(?:^|[{,])[ \t]*\[*[ \t]*(?:(?:[A-Za-z0-9_-]+|\"[^\"\n]*\"|'[^'\n]*')[ \t]*\.[ \t]*){%d,}"
    % MAX_DEPTH,
    re.MULTILINE,
)


def _check_text(text: str, *, source: str, field: str | None = None) -> None:
    """Refuse, before parsing, text that is too large or has absurdly deep dotted keys."""
    if len(text) > MAX_TEXT_BYTES:
        raise ScenarioError(
            f"too large for a scenario: {len(text)} characters, at most {MAX_TEXT_BYTES}",
            source=source,
            field=field,
        )
    m = _DEEP_KEY.search(text)
    if m:
        line = text.count("\n", 0, m.start() + 1) + 1
        raise ScenarioError(
            f"nested too deeply: a dotted key of more than {MAX_DEPTH} parts (line {line}); at most {MAX_DEPTH} levels "
            "of tables and arrays are read",
            source=source,
            field=field,
        )


def check_depth(data, *, source: str, where: str = "", depth: int = 0) -> None:
    """Refuse data nested deeper than MAX_DEPTH (no scenario field is), naming the deep field;
    ``where`` and ``depth``: the dotted path and depth of ``data`` itself."""
    stack = [(data, where, depth)]
    while stack:
        node, where, depth = stack.pop()
        if depth > MAX_DEPTH:  # named by its first keys (the field that holds it)
            shown = ".".join(where.split(".")[:4])[:120]
            raise ScenarioError(
                f"nested too deeply: at most {MAX_DEPTH} levels of tables and arrays are read (no scenario field nests more than 4)",
                source=source,
                field=shown or None,
            )
        if isinstance(node, dict):
            stack += [(v, f"{where}.{k}" if where else str(k), depth + 1) for k, v in node.items()]
        elif isinstance(node, list):
            stack += [(v, where, depth + 1) for v in node]


def apply_overrides(data: dict, overrides: list[str], *, source: str = "--set") -> dict:
    """Apply ``dotted.key=value`` overrides (value in TOML syntax; bare words are strings).
    ``source``: named in the errors (the file the overrides apply to)."""
    import copy

    check_depth(data, source=source)
    data = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise ScenarioError(f"--set expected dotted.key=value, got {item!r:.80}", source=source)
        key, raw = item.split("=", 1)
        key = key.strip()
        parts = key.split(".")
        if not all(p.strip() for p in parts):
            raise ScenarioError(
                f"--set expected dotted.key=value with no empty key part, got {item!r:.80}",
                source=source,
                field=key or None,
            )
        if len(parts) > MAX_DEPTH:
            raise ScenarioError(
                f"--set key nested too deeply: at most {MAX_DEPTH} parts, got {len(parts)}",
                source=source,
                field=".".join(parts[:4]),
            )
        _check_text(raw, source=source, field=key)
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        except RecursionError:
            raise ScenarioError(
                f"--set value nested too deeply (at most {MAX_DEPTH} levels)",
                source=source,
                field=key,
            ) from None
        except ValueError as exc:  # e.g. an integer of thousands of digits
            raise ScenarioError(
                f"--set value is not a valid TOML value: {exc} (TOML integers are 64-bit)",
                source=source,
                field=key,
            ) from None
        check_depth(value, source=source, where=key, depth=len(parts))
        node = data
        for i, p in enumerate(parts[:-1]):
            if p not in node or not isinstance(node[p], dict):
                if p in node:
                    raise ScenarioError(
                        f"--set {key}: {'.'.join(parts[: i + 1])} is not a table, so it has no key {parts[i + 1]!r}",
                        source=source,
                        field=key,
                    )
                node[p] = {}
            node = node[p]
        node[parts[-1]] = value
    return data


def load_scenario(path: str | Path, overrides: list[str] | None = None) -> tuple[Scenario, dict]:
    """Read, override and validate a scenario file. Returns (scenario, raw dict as run)."""
    path = Path(path)
    source = str(path) if not overrides else f"{path} (with --set)"
    data = apply_overrides(read_toml(path), overrides or [], source=source)
    return parse_scenario(data, source=source), data
