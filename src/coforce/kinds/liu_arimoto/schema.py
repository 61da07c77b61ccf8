"""The single-arm scenario (Liu & Arimoto 1996): ``[scenario] kind = "liu-arimoto"`` (the default
when ``kind`` is left out): one arm on a moving surface under the Liu–Arimoto implicit or
explicit force law.

Every field has its unit in its name or description. Unknown keys, wrong types and
out-of-range values are rejected. Values the paper does not give are marked ``# chosen`` in the
shipped files.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field, model_validator

from coforce.models.zoo import MODELS
from coforce.scenarios.fields import (
    Claim,
    ControlSpec,
    EngineSpec,
    Finite,
    Force,
    FrankaSpec,
    Gain,
    MetaBase,
    NonNeg,
    Pos,
    SensorSpec,
    Strict,
    ToolOffset,
    Vec3,
    check_engine,
    check_franka,
    check_sensor_delay,
    check_timing,
)

__all__ = ["Scenario"]

MODEL_NAMES = tuple(MODELS)


class ScenarioMeta(MetaBase):
    controller: Literal["implicit", "explicit"]
    """The force law: "implicit" (A10–A13, reads no force sensor) or "explicit" (A19–A22, integral feedback of the sensed force; needs gains.lam and gains.K_f)."""


class RobotSpec(Strict):
    """One of ``builtin`` (a model shipped with coforce), ``model`` (an arm of the
    example-robot-data package, the ``[robots]`` extra) or ``urdf`` (a path, relative to the
    scenario file)."""

    builtin: Literal["puma560"] | None = "puma560"
    """A shipped arm model (its joint limits, motor inertia and end-effector frame included); leave it out when giving model or urdf."""
    model: Literal[MODEL_NAMES] | None = None  # type: ignore[valid-type]
    """An arm people have, from the example-robot-data package (pip install '.[robots]'): its URDF, tool frame, rest posture and a chosen motor inertia (coforce.models.zoo); grippers locked."""
    urdf: str | None = None
    """A URDF file of a fixed-base arm, relative to the scenario file (or absolute); needs ee_frame."""
    ee_frame: str | None = None
    """With urdf (required there): the end-effector frame, a link or joint name of the URDF; with model: another frame than the model's tool frame. A built-in arm has its own (use tool_offset_m instead)."""
    armature: bool = True
    """Built-in or model arm: add the reflected motor inertia J_m·G² to H (needed at a 1 ms period:
    without it the paper's gains diverge); false drops it."""
    armature_kgm2: list[NonNeg] | None = None
    """URDF arm only: reflected motor inertia, one per joint, added to H's diagonal (not set: none)."""
    tool_offset_m: ToolOffset | None = None
    """A tool point at this offset in the end-effector frame's axes becomes the end-effector (e.g. a probe); not set: the frame itself."""
    locked_joints: dict[str, Finite] | None = None
    """URDF arm only: joints held at a value, joint name = value (e.g. a gripper's fingers; a prismatic joint's value in m); the arm is the URDF without them (their links stay, rigidly attached), and armature_kgm2 has one entry per remaining joint [rad]."""

    @model_validator(mode="after")
    def _one_source(self):
        if self.model is not None and self.urdf is not None:
            raise ValueError("give either model or urdf, not both")
        if self.urdf is not None and self.ee_frame is None:
            raise ValueError("ee_frame is required with urdf")
        if self.locked_joints is not None and self.urdf is None:
            raise ValueError("locked_joints can only be set with urdf")
        return self


class TiltingPlaneSpec(Strict):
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
        _orthonormal_pair(self.n0, self.b0, "n0 and b0")
        return self


def _orthonormal_pair(a, b, names: str) -> None:
    if (
        abs(math.fsum(x * x for x in a) - 1) > 1e-9
        or abs(math.fsum(x * x for x in b) - 1) > 1e-9
        or abs(math.fsum(x * y for x, y in zip(a, b))) > 1e-9
    ):
        raise ValueError(f"{names} must be orthonormal unit vectors")


class PlaneSpec(Strict):
    """A plane of fixed normal n0 through c(t) = center_m + amplitude_m·sin(omega_rad_s·t),
    turning about its normal at spin_rad_s (a turntable: the plane stays, the tasks drawn on it
    turn); static when both are zero. Task coordinates: s1 along b0, s2 along n0 × b0 (both
    turning with the spin), from the centre."""

    type: Literal["plane"]
    """Selects this surface."""
    center_m: Vec3
    """Mean position of the plane's centre (the origin of the task coordinates), world frame."""
    n0: Vec3 = [0.0, 0.0, 1.0]
    """Unit normal, world frame; the tool presses along −n0 [1]."""
    b0: Vec3 = [1.0, 0.0, 0.0]
    """In-plane unit vector, orthonormal to n0: the task's first axis at t = 0 [1]."""
    amplitude_m: Vec3 = [0.0, 0.0, 0.0]
    """Amplitude of the centre's oscillation along each world axis."""
    omega_rad_s: Finite = 0.0
    """Angular frequency of the centre's oscillation."""
    spin_rad_s: Finite = 0.0
    """Rate at which the plane (and every task on it) turns about n0."""

    @model_validator(mode="after")
    def _orthonormal(self):
        _orthonormal_pair(self.n0, self.b0, "n0 and b0")
        return self


class MovingSphereSpec(Strict):
    """A sphere whose centre oscillates and whose radius breathes, c(t) = center_m +
    amplitude_m·sin(omega_rad_s·t), R(t) = radius_m + radius_amplitude_m·sin(omega_rad_s·t);
    φ = ‖x − c(t)‖ − R(t). Task coordinates: around the pole (gnomonic), s1 along b0, s2 along
    pole × b0."""

    type: Literal["moving_sphere"]
    """Selects this surface."""
    center_m: Vec3
    """Mean position of the sphere's centre, world frame."""
    radius_m: Pos
    """Mean sphere radius R."""
    amplitude_m: Vec3 = [0.0, 0.0, 0.0]
    """Amplitude of the centre's oscillation along each world axis."""
    omega_rad_s: Finite = 0.0
    """Angular frequency of the centre's oscillation and of the radius."""
    radius_amplitude_m: Finite = 0.0
    """Amplitude of the radius's oscillation; below radius_m."""
    pole: Vec3 = [0.0, 0.0, 1.0]
    """Unit vector from the centre to the task coordinates' origin (the point tasks are drawn around) [1]."""
    b0: Vec3 = [1.0, 0.0, 0.0]
    """Unit vector orthonormal to pole: the task's first axis [1]."""

    @model_validator(mode="after")
    def _valid(self):
        _orthonormal_pair(self.pole, self.b0, "pole and b0")
        if not abs(self.radius_amplitude_m) < self.radius_m:
            raise ValueError("radius_amplitude_m must be smaller than radius_m in size")
        return self


class CylinderSpec(Strict):
    """A cylinder about the line through c(t) along axis, radius R(t): c(t) = center_m +
    amplitude_m·sin(omega_rad_s·t), R(t) = radius_m + radius_amplitude_m·sin(omega_rad_s·t);
    φ = distance from the axis − R(t). Task coordinates: s1 the arc length around the axis from
    b0 (at the mean radius), s2 along the axis."""

    type: Literal["cylinder"]
    """Selects this surface."""
    center_m: Vec3
    """A point of the axis (the task coordinates' origin, projected), world frame."""
    axis: Vec3 = [0.0, 0.0, 1.0]
    """Unit vector along the cylinder's axis [1]."""
    radius_m: Pos
    """Mean radius R."""
    b0: Vec3 = [1.0, 0.0, 0.0]
    """Unit vector orthonormal to axis: where the arc length s1 starts [1]."""
    amplitude_m: Vec3 = [0.0, 0.0, 0.0]
    """Amplitude of the axis's oscillation along each world axis."""
    omega_rad_s: Finite = 0.0
    """Angular frequency of the axis's oscillation and of the radius."""
    radius_amplitude_m: Finite = 0.0
    """Amplitude of the radius's oscillation; below radius_m."""

    @model_validator(mode="after")
    def _valid(self):
        _orthonormal_pair(self.axis, self.b0, "axis and b0")
        if not abs(self.radius_amplitude_m) < self.radius_m:
            raise ValueError("radius_amplitude_m must be smaller than radius_m in size")
        return self


UserRef = Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_.]*:[A-Za-z_][A-Za-z0-9_.]*$")]


class UserSurfaceSpec(Strict):
    """A surface of your own code: ``code = "package.module:Name"`` names a subclass of
    coforce.models.surfaces.Surface, built as Name(**params). The module is imported (from the
    scenario file's folder first, then the installed packages), never evaluated from text; it
    runs that code. Only a task of your own (task.type = "user") can be drawn on it."""

    type: Literal["user"]
    """Selects this surface."""
    code: UserRef
    """The class, "package.module:Name" (a module beside the scenario file, or installed)."""
    params: dict[str, object] = {}
    """Keyword arguments of Name(...), as TOML values."""


class ForceProfile(Strict):
    """f_d(t) = task.f_d_N × factor(t), factor piecewise linear through (times_s, factor), held
    before the first time and after the last."""

    times_s: Annotated[list[NonNeg], Field(min_length=2)]
    """Times of the profile's points, strictly increasing [s]."""
    factor: Annotated[list[Annotated[float, Field(gt=0, allow_inf_nan=False)]], Field(min_length=2)]
    """The factor on f_d_N at each time, > 0 (the tool keeps pressing) [1]."""

    @model_validator(mode="after")
    def _valid(self):
        if len(self.times_s) != len(self.factor):
            raise ValueError("times_s and factor need one entry each per point")
        if any(b <= a for a, b in zip(self.times_s, self.times_s[1:])):
            raise ValueError("times_s must be strictly increasing")
        return self


class TaskBase(Strict):
    """What every task gives besides its path: the force, the arm's branch and posture, and what
    is prescribed of the tool's orientation."""

    f_d_N: Annotated[list[Force], Field(min_length=1)]  # pressing (unilateral contact)
    """Desired contact force, one per constraint (1 for a surface); > 0 presses on the surface, at most 1e6 N."""
    f_profile: ForceProfile | None = None
    """A force profile over time (f_d = f_d_N × factor(t)); not set: f_d_N throughout."""
    ik_guess_rad: list[Finite] | None = None
    """Starting guess of the inverse kinematics, one per joint: picks the arm's branch (the desired motion must stay inside the joint limits); not set: a model arm's rest posture (required for other arms)."""
    rest_posture_rad: list[Finite] | None = None
    """An arm with more joints than the task's coordinates: the posture the redundancy resolution pulls toward, one per joint; not set: ik_guess_rad (or a model arm's rest posture)."""
    orientation: Literal["full", "normal", "free"] = "full"
    """What the task prescribes besides the tool position: "full" the tool orientation (tool z into the surface, x along the surface's first axis, turning with it; 6 coordinates), "normal" only the tool z axis along the inward normal (rotation about it free; 5), "free" nothing (3). An arm with more joints than these coordinates is redundant: its rest posture resolves it."""


class CircleTask(TaskBase):
    """A circle traced in the surface's task coordinates: s(t) = center_s + r (cos θ, sin θ),
    θ = omega_rad_s·t + phase_rad. On a tilting_plane it is the paper's circle (Liu & Arimoto
    1996, Sec. 7): x_d = c + r (cos θ·u(α) + sin θ·b)."""

    type: Literal["circle"]
    """Selects this task."""
    radius_m: Pos
    """Circle radius r."""
    omega_rad_s: Finite
    """Angular velocity of the desired point on the circle."""
    phase_rad: Finite = 0.0
    """Starting angle θ0 on the circle."""
    center_s: Annotated[list[Finite], Field(min_length=2, max_length=2)] = [0.0, 0.0]
    """The circle's centre in the surface's task coordinates (s1, s2) [m]."""


class LineTask(TaskBase):
    """Back and forth along a segment of the surface's task coordinates, smoothly:
    s(t) = start_s + (end_s − start_s)·(1 − cos(2π t / period_s)) / 2."""

    type: Literal["line"]
    """Selects this task."""
    start_s: Annotated[list[Finite], Field(min_length=2, max_length=2)]
    """Where the motion starts, in task coordinates (s1, s2) [m]."""
    end_s: Annotated[list[Finite], Field(min_length=2, max_length=2)]
    """The far end of the segment, in task coordinates (s1, s2) [m]."""
    period_s: Pos
    """Time of one back-and-forth."""


class WaypointsTask(TaskBase):
    """A smooth (C², clamped cubic spline) path through given points of the surface's task
    coordinates at given times, at rest at its ends (and held after the last)."""

    type: Literal["waypoints"]
    """Selects this task."""
    times_s: Annotated[list[NonNeg], Field(min_length=2)]
    """The time of each point, strictly increasing, the first 0 [s]."""
    points_s: Annotated[
        list[Annotated[list[Finite], Field(min_length=2, max_length=2)]], Field(min_length=2)
    ]
    """The points, in task coordinates [[s1, s2], ...], one per time [m]."""

    @model_validator(mode="after")
    def _valid(self):
        if len(self.times_s) != len(self.points_s):
            raise ValueError("times_s and points_s need one entry each per point")
        if any(b <= a for a, b in zip(self.times_s, self.times_s[1:])):
            raise ValueError("times_s must be strictly increasing")
        if self.times_s[0] != 0:
            raise ValueError("times_s must start at 0 (the run's start)")
        return self


class UserTask(TaskBase):
    """A task of your own code: ``code = "package.module:Name"`` names a callable, called once as
    Name(surface, **params); it returns task(t) → coforce.trajectories.tasks.TaskSample (p, v, a
    in the world frame, and R, w, dw unless task.orientation = "free"). Imported like a user
    surface (it runs that code); works on any surface."""

    type: Literal["user"]
    """Selects this task."""
    code: UserRef
    """The callable, "package.module:Name" (a module beside the scenario file, or installed)."""
    params: dict[str, object] = {}
    """Keyword arguments of Name(surface, ...), as TOML values."""


class InitialSpec(Strict):
    """Initial joint error Δq(0) = Q·joint_offset_rad (projected on the tangent space, then
    corrected onto φ = 0); q̇(0) = Q q̇_d(0) + J⁺p (consistent with J_φ q̇ = p)."""

    joint_offset_rad: list[Finite]
    """Initial joint error before its projection on the tangent space, one per joint; each below sim.divergence_rad."""


class GainsSpec(Strict):
    """Gains of the Liu–Arimoto laws (coforce.control.liu_arimoto)."""

    gamma: Gain
    """γ: position-error feedback in the reference velocity (A10, A19), at most 1e9 [1/s]."""
    K_s: Annotated[list[Gain], Field(min_length=1)]
    """Diagonal of K_s, one per joint (A13, A22), each at most 1e9 [N·m·s/rad]."""
    lam: Gain | None = None
    """Explicit law only, required there: λ, weight of the integrated force error ΔF in the reference velocity (A19); small (Remark 4) [m/(N·s²)]."""
    K_f: list[Gain] | None = None
    """Explicit law only, required there: diagonal of K_f, the integral force feedback (A22), one per constraint [1/s]."""


class ArmControlSpec(ControlSpec):
    gain_check: bool = True
    """Before the run (and along it, as the desired motion is solved), refuse gains the sample period cannot hold: T·max eig(H⁻¹K_s) on the surface and the explicit law's force loops against their discrete-time bounds (coforce.control.margins); false, or ``coforce run --force``, runs them anyway."""


class SimSpec(EngineSpec):
    engine: Literal["coforce", "mujoco", "franka"] = "coforce"
    """"coforce": coforce's rigid-contact plant; "mujoco": the same controller also against MuJoCo, side by side, with the cross-check metrics (needs the mujoco extra); "franka": the controller drives a Franka FR3 through libfranka, franky-sim's or a real one ([franka]; needs the franka extra)."""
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
    inner_loop: Literal["auto", "compiled", "python"] = "auto"
    """How coforce's plant and the law are evaluated (coforce.kernels; one source, two paths): "compiled" (numba; the rigid-body terms from coforce's compiled algorithms), "python" (the same code run by the interpreter, the rigid-body terms from Pinocchio), "auto" (compiled when the arm has revolute or prismatic joints only and the surface is a built-in one, else python). Both paths give the same run to 1e-9."""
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


class Scenario(Strict):
    """One arm on a moving surface under the Liu–Arimoto implicit or explicit force law
    (Liu & Arimoto 1996; docs/theory.md Part A)."""

    scenario: ScenarioMeta
    """Name, duration, seed and the force law."""
    robot: RobotSpec = RobotSpec()
    """The arm: a built-in model or a URDF file."""
    surface: Annotated[
        TiltingPlaneSpec | PlaneSpec | MovingSphereSpec | CylinderSpec | UserSurfaceSpec,
        Field(discriminator="type"),
    ]
    """The moving surface the end-effector is held on; ``type`` selects which."""
    task: Annotated[CircleTask | LineTask | WaypointsTask | UserTask, Field(discriminator="type")]
    """The desired motion on the surface and the contact force; ``type`` selects which. The built-in tasks (circle, line, waypoints) run on every built-in surface; on a surface of your own, give a task of your own."""
    initial: InitialSpec
    """The initial joint error."""
    gains: GainsSpec
    """The controller's gains."""
    control: ArmControlSpec = ArmControlSpec()
    """The controller's sample period and the gain check against it."""
    sim: SimSpec = SimSpec()
    """The plant: engine, integrator, divergence limit and model error."""
    sensor: SensorSpec = SensorSpec()
    """The force sensor: noise, bias, delay."""
    franka: FrankaSpec = FrankaSpec()
    """The robot of ``sim.engine = "franka"``: its address (none: franky-sim), the force estimate, the safety limits."""
    claims: list[Claim] = []
    """Published claims, checked by ``coforce reproduce`` (none: the run is only simulated)."""

    @model_validator(mode="after")
    def _consistent(self):
        # messages start with the dotted field they are about (see coforce.scenarios.messages.first_error)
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
        if self.surface.type == "user" and self.task.type != "user":
            raise ValueError(
                f"task.type: task.type = {self.task.type!r} needs the task coordinates of a "
                "built-in surface (tilting_plane, plane, moving_sphere, cylinder); on "
                "surface.type = 'user' give task.type = 'user' (your own task)"
            )
        check_timing(self.scenario.duration_s, self.control.period_s, self.sim.dt_s)
        check_engine(self.sim, self.control.period_s)
        check_franka(
            self.franka,
            self.control.period_s,
            engine=self.sim.engine,
            sensor_given=self.sensor != SensorSpec(),
        )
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
        if self.robot.model is not None and "builtin" in self.robot.model_fields_set:
            raise ValueError("robot.builtin: give either builtin or model, not both")
        if self.task.ik_guess_rad is None and self.robot.model is None:
            raise ValueError(
                "task.ik_guess_rad: required (one starting angle per joint), except for a "
                "robot.model arm, whose rest posture is the default"
            )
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
