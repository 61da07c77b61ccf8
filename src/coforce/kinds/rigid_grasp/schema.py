"""Scenario files for the rigid-grasp paper: ``[scenario] kind = "rigid-grasp"``.

Same conventions as the Liu–Arimoto files (coforce.kinds.liu_arimoto.schema): units in the names,
unknown keys rejected, every value the paper does not give marked "chosen" in the file.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field, model_validator

from coforce.scenarios.fields import (
    MAX_SAMPLES,
    Claim,
    ControlSpec,
    EngineSpec,
    Finite,
    MetaBase,
    NonNeg,
    Pos,
    SensorSpec,
    Strict,
    check_engine,
    check_sensor_delay,
    check_timing,
)

__all__ = ["GraspScenario"]

Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
ScalarOrList = Pos | Annotated[list[Pos], Field(min_length=2)]


class GraspMeta(MetaBase):
    kind: Literal["rigid-grasp"]
    """Selects this schema: point robots rigidly grasping a planar load (the rigid-grasp paper)."""
    controller: Literal["decentralized", "centralized", "leader-follower", "pd", "identify"]
    """"decentralized": B14 + B20 on every robot, each with its own force only; "centralized": B18 on the projected squeeze error (optional gain adaptation); "leader-follower": robot 0 runs B14, the others an admittance (baseline); "pd": B14 with the setpoint as open-loop feedforward; "identify": the squeeze identification of Prop. 2 (needs [identify]; duration_s is then not simulated)."""


class LoadSpec(Strict):
    """The planar load; its pose is x_c = [θ, x, y], starting at [0, 0, 0] (the rigid-grasp
    paper, Sec. III.C, Table I)."""

    mass_kg: Pos
    """Load mass."""
    inertia_kgm2: Pos
    """Load's moment of inertia about its centre (planar: one number)."""
    damping_N_s_m: NonNeg = 25.0  # Table I: b
    """Viscous damping b of the load's translation (Table I)."""
    rot_damping_N_m_s: NonNeg = 0.5  # Table I: b_c
    """Viscous damping b_c of the load's rotation (Table I)."""
    radius_m: Pos = 0.1  # Table I: r_c
    """Load radius r_c: the rim on which grasp_angles_rad places the robots; also drawn in the figures."""


class RobotsSpec(Strict):
    """Grasp points on the rim (``grasp_angles_rad``, r_i = r_c[cos a_i, sin a_i]) or explicit
    ``grasp_points_m`` ([[x, y], ...] in the load frame)."""

    mass_kg: ScalarOrList = 1.5  # Table I: m_i
    """Mass m_i of each point robot: one value for all, or one per robot (Table I)."""
    grasp_angles_rad: list[Finite] | None = None
    """Grasp points on the rim, one angle a_i per robot (at least 2); exactly one of grasp_angles_rad and grasp_points_m."""
    grasp_points_m: list[Annotated[list[Finite], Field(min_length=2, max_length=2)]] | None = None
    """Grasp points [x, y] in the load frame, one per robot (at least 2); exactly one of grasp_angles_rad and grasp_points_m."""

    @model_validator(mode="after")
    def _one(self):
        if (self.grasp_angles_rad is None) == (self.grasp_points_m is None):
            raise ValueError("give exactly one of grasp_angles_rad or grasp_points_m")
        return self

    @property
    def count(self) -> int:
        return len(
            self.grasp_angles_rad if self.grasp_angles_rad is not None else self.grasp_points_m
        )


class GraspGainsSpec(Strict):
    """Gains of the rigid-grasp laws (coforce.control.rigid_grasp); a list gives one value per robot."""

    K_p_N_m: ScalarOrList
    """Position gain K_p of B14: one value for all robots, or one per robot [N/m]."""
    K_d_N_s_m: ScalarOrList
    """Damping gain K_d of B14 (on the velocity error): one value, or one per robot."""
    k_I_per_s: NonNeg | Annotated[list[NonNeg], Field(min_length=2)] = 0.0
    """Integral squeeze-force gain k_I of B20 / B18, C(s) = k_I/s: one value, or one per robot; > 0 for decentralized and centralized, unused by the other controllers."""
    adapt_alpha_per_s: NonNeg = 0.0
    """Centralized only: α of the gain adaptation k̇_I,i = −α (k_I,i − k_I,0) + β‖f_s,i − f_s,des,i‖²."""
    adapt_beta: NonNeg = 0.0
    """Centralized only: β of the gain adaptation (0 with adapt_alpha_per_s = 0: no adaptation) [1/(N²·s²)]."""
    follower_M_a_kg: Pos = 1.0
    """Leader-follower only: the followers' admittance mass M_a."""
    follower_D_a_N_s_m: NonNeg = 50.0
    """Leader-follower only: the followers' admittance damping D_a."""
    follower_K_a_N_m: NonNeg = 200.0
    """Leader-follower only: the admittance spring K_a to the follower's planned position (with 0 the load turns about the leader) [N/m]."""


class TrapezoidTask(Strict):
    type: Literal["trapezoid"]
    """Selects this task: a rest-to-rest straight-line move of the load from [0, 0, 0], trapezoidal velocity profile."""
    goal: Vec3
    """Final load pose [θ, x, y] [rad, m, m]."""
    move_time_s: Pos
    """Duration of the move."""
    accel_time_s: Pos
    """Acceleration (and deceleration) time; at most move_time_s / 2."""
    start_s: NonNeg = 0.0
    """Time the move starts (the start pose is held before)."""

    @model_validator(mode="after")
    def _shape(self):
        if self.accel_time_s > self.move_time_s / 2:
            raise ValueError("accel_time_s must be at most move_time_s / 2")
        return self


class CircleTask(Strict):
    type: Literal["circle"]
    """Selects this task: the load's centre on a circle at constant orientation, from its leftmost point (the origin), clockwise."""
    radius_m: Pos
    """Circle radius."""
    period_s: Pos
    """Time per revolution once the ramp is over."""
    ramp_s: NonNeg = 0.5
    """The phase rate ramps linearly from 0 over this time, so the desired velocity starts at 0."""
    start_s: NonNeg = 0.0
    """Time the circle starts."""


class HoldTask(Strict):
    type: Literal["hold"]
    """Selects this task: hold the start pose [0, 0, 0]."""


class ForceSpec(Strict):
    """Squeeze setpoint f_s,des, stacked [f_1ˣ f_1ʸ f_2ˣ …] [N].

    ``setpoint``: "project" (default) projects it onto N(Aᵀ) at the start pose when the
    residual ‖Aᵀ f‖ is below ``max_residual_fraction`` of ‖f‖ (rounding, as in B21), and
    rejects it otherwise; "strict" rejects any residual above 1e-9 N; "as-is" uses it
    unchanged (then the decentralized integral law drifts: docs/theory.md B.7, finding 1).
    """

    f_d_N: list[Finite]
    """Squeeze setpoint, 2 values (x, y) per robot."""
    setpoint: Literal["project", "strict", "as-is"] = "project"
    """What is done with the part of f_d_N outside N(Aᵀ) (see above)."""
    max_residual_fraction: Annotated[float, Field(gt=0, le=1)] = 0.05
    """setpoint = "project" only: the largest residual ‖Aᵀ f‖ / ‖f‖ accepted [1]."""
    frame: Literal["world", "plan"] = "world"
    """Decentralized only: "world" holds each robot's setpoint fixed in the world (B20 as written; a goal with θ ≠ 0 then leaves it outside N(Aᵀ) and the load drifts, docs/theory.md B.7, finding 5); "plan" turns robot i's setpoint by its own planned load angle, R(θ_des(t_i)) f_s,des,i (still decentralized)."""


class ClockSpec(Strict):
    offset_s: list[Finite]  # robot i's clock reads t + offset_i: its plan runs ahead by offset_i
    """Clock offset of each robot, one per robot: robot i's clock reads t + offset_i, so its plan runs ahead by offset_i."""


class IdentifySpec(Strict):
    """Squeeze identification (Prop. 2, controller = "identify"): PD only, K experiments with random
    infeasible setpoints, each settling from the last; the SVD of the steady errors estimates N(Aᵀ)."""

    experiments: Annotated[int, Field(ge=1, le=10000)] = 45
    """Number of experiments K [1]."""
    setpoint_noise_m: Pos = 0.001
    """Standard deviation of each robot's random setpoint offset, per axis."""
    measurement_noise_m: NonNeg = 0.0
    """Standard deviation of the noise on the measured rest positions, per axis."""
    settle_s: Pos = 1.0
    """Simulated time each experiment settles before its rest position is taken."""
    rel_tol: Annotated[float, Field(gt=0, lt=1)] = 0.05
    """Singular values below rel_tol × the largest count as zero in the estimated dimension [1]."""


class GraspSimSpec(EngineSpec):
    dt_s: Pos = 1e-3
    """Integrator step of coforce's plant; must divide control.period_s."""
    integrator: Literal["rk4", "euler"] = "rk4"
    """"rk4" or "euler" (semi-implicit Euler)."""
    inner_loop: Literal["auto", "compiled", "python"] = "auto"
    """How coforce's plant and the laws are evaluated (coforce.kernels; one source, two paths): "compiled" (numba), "python" (the same code run by the interpreter), "auto" (compiled when numba is available, else python). Both paths give the same run to 1e-9."""
    divergence_m: Pos = 1.0
    """Abort the run when the load's position error exceeds this (coforce's plant)."""
    max_force_N: Pos = 1e5
    """Abort the run when a contact force exceeds this (diverged)."""
    max_rotation_rad: Pos = math.pi / 4  # chosen: π/4, see the docstring
    """Abort a motion run (diagnosis, data kept) when the load has turned farther than this from its planned orientation, |θ − θ_des|. Default π/4 (chosen): there a world-fixed squeeze stands 45° off the turned contact normals, so a frictional grasp would need μ ≥ 1, beyond a rubber fingertip; it is above the 0.54 rad the shipped asynchronous circle turns [rad]."""


class GraspScenario(Strict):
    """Point robots rigidly grasping a planar load (the rigid-grasp paper, Sec. III.C;
    docs/theory.md B.7)."""

    scenario: GraspMeta
    """Name, duration, seed, kind and the controller."""
    load: LoadSpec
    """The load."""
    robots: RobotsSpec
    """The robots and their grasp points (their number is the number of grasp points)."""
    gains: GraspGainsSpec
    """The controllers' gains."""
    task: Annotated[TrapezoidTask | CircleTask | HoldTask, Field(discriminator="type")]
    """The load's desired motion; ``type`` selects which."""
    force: ForceSpec | None = None
    """The squeeze setpoint: required by decentralized, centralized and leader-follower; pd feeds it forward (none: zero); identify ignores it."""
    clocks: ClockSpec | None = None
    """The robots' clock offsets (none: synchronous clocks)."""
    identify: IdentifySpec | None = None
    """The identification's settings; required by controller = "identify", ignored otherwise."""
    control: ControlSpec = ControlSpec()
    """The controllers' sample period."""
    sim: GraspSimSpec = GraspSimSpec()
    """The plant: engine, integrator, divergence limit."""
    sensor: SensorSpec = SensorSpec()
    """Each robot's force sensor (the same noise, bias and delay on every component of every robot)."""
    claims: list[Claim] = []
    """Published claims, checked by ``coforce reproduce``."""

    @model_validator(mode="after")
    def _consistent(self):
        # messages start with the dotted field they are about (see coforce.scenarios.messages.first_error)
        n = self.robots.count
        where = (
            "robots.grasp_angles_rad"
            if self.robots.grasp_angles_rad is not None
            else "robots.grasp_points_m"
        )
        if n < 2:
            raise ValueError(f"{where}: a rigid grasp needs at least two robots, got {n}")
        for name, v in (
            ("robots.mass_kg", self.robots.mass_kg),
            ("gains.K_p_N_m", self.gains.K_p_N_m),
            ("gains.K_d_N_s_m", self.gains.K_d_N_s_m),
            ("gains.k_I_per_s", self.gains.k_I_per_s),
        ):
            if isinstance(v, list) and len(v) != n:
                raise ValueError(f"{name}: needs 1 or {n} values (one per robot), got {len(v)}")
        ctl = self.scenario.controller
        if ctl in ("decentralized", "centralized", "leader-follower") and self.force is None:
            raise ValueError(
                f"force.f_d_N: controller {ctl!r} needs a [force] table with the squeeze setpoint"
            )
        if self.force is not None and len(self.force.f_d_N) != 2 * n:
            raise ValueError(
                f"force.f_d_N: needs {2 * n} values (x and y per robot), got {len(self.force.f_d_N)}"
            )
        if self.force is not None and self.force.frame == "plan" and ctl != "decentralized":
            raise ValueError(
                f"force.frame: 'plan' turns the decentralized law's setpoint; controller {ctl!r} needs frame = 'world'"
            )
        if self.clocks is not None and len(self.clocks.offset_s) != n:
            raise ValueError(
                f"clocks.offset_s: needs {n} values (one per robot), got {len(self.clocks.offset_s)}"
            )
        if ctl == "identify" and self.identify is None:
            raise ValueError(
                "identify.experiments: controller 'identify' needs an [identify] table"
            )
        kI = self.gains.k_I_per_s
        if (
            ctl in ("decentralized", "centralized")
            and (min(kI) if isinstance(kI, list) else kI) <= 0
        ):
            raise ValueError("gains.k_I_per_s: squeeze control needs k_I > 0 on every robot")
        check_timing(self.scenario.duration_s, self.control.period_s, self.sim.dt_s)
        check_engine(self.sim, self.control.period_s)
        check_sensor_delay(self.sensor.delay_s, self.control.period_s, self.scenario.duration_s)
        if ctl == "identify" and self.identify is not None:
            samples = self.identify.experiments * self.identify.settle_s / self.control.period_s
            if samples > MAX_SAMPLES:
                raise ValueError(
                    f"identify.settle_s: {self.identify.experiments} experiments of {self.identify.settle_s} s are {samples:.3g} "
                    f"control periods; at most {MAX_SAMPLES:.0e}"
                )
        if self.sim.engine == "mujoco" and ctl == "identify":
            raise ValueError(
                "sim.engine: the MuJoCo plant runs motion scenarios, not the identification (controller = 'identify'); "
                "use engine = 'coforce'"
            )
        return self

    @property
    def name(self) -> str:
        return self.scenario.name
