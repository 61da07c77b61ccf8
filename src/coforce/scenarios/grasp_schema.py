"""Scenario files for the rigid-grasp paper (SPEC Part B): ``[scenario] kind = "rigid-grasp"``.

Same conventions as the Liu–Arimoto files (coforce.scenarios.schema): units in the names,
unknown keys rejected, every value the paper does not give marked "chosen" in the file.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from coforce.scenarios.schema import Claim, EngineSpec, Finite, MetaBase, NonNeg, Pos, SensorSpec, _Strict, check_timing

__all__ = ["GraspScenario"]

Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
ScalarOrList = Pos | Annotated[list[Pos], Field(min_length=2)]


class GraspMeta(MetaBase):
    kind: Literal["rigid-grasp"]
    controller: Literal["decentralized", "centralized", "leader-follower", "pd", "identify"]


class LoadSpec(_Strict):
    mass_kg: Pos
    inertia_kgm2: Pos
    damping_N_s_m: NonNeg = 25.0  # Table I: b
    rot_damping_N_m_s: NonNeg = 0.5  # Table I: b_c
    radius_m: Pos = 0.1  # Table I: r_c


class RobotsSpec(_Strict):
    """Grasp points on the rim (``grasp_angles_rad``, r_i = r_c[cos a_i, sin a_i]) or explicit
    ``grasp_points_m`` ([[x, y], ...] in the load frame)."""

    mass_kg: ScalarOrList = 1.5  # Table I: m_i
    grasp_angles_rad: list[Finite] | None = None
    grasp_points_m: list[Annotated[list[Finite], Field(min_length=2, max_length=2)]] | None = None

    @model_validator(mode="after")
    def _one(self):
        if (self.grasp_angles_rad is None) == (self.grasp_points_m is None):
            raise ValueError("give exactly one of grasp_angles_rad or grasp_points_m")
        return self

    @property
    def count(self) -> int:
        return len(self.grasp_angles_rad if self.grasp_angles_rad is not None else self.grasp_points_m)


class GraspGainsSpec(_Strict):
    K_p_N_m: ScalarOrList
    K_d_N_s_m: ScalarOrList
    k_I_per_s: NonNeg | Annotated[list[NonNeg], Field(min_length=2)] = 0.0
    adapt_alpha_per_s: NonNeg = 0.0
    adapt_beta: NonNeg = 0.0
    follower_M_a_kg: Pos = 1.0
    follower_D_a_N_s_m: NonNeg = 50.0
    follower_K_a_N_m: NonNeg = 200.0


class TrapezoidTask(_Strict):
    type: Literal["trapezoid"]
    goal: Vec3
    move_time_s: Pos
    accel_time_s: Pos
    start_s: NonNeg = 0.0

    @model_validator(mode="after")
    def _shape(self):
        if self.accel_time_s > self.move_time_s / 2:
            raise ValueError("accel_time_s must be at most move_time_s / 2")
        return self


class CircleTask(_Strict):
    type: Literal["circle"]
    radius_m: Pos
    period_s: Pos
    ramp_s: NonNeg = 0.5
    start_s: NonNeg = 0.0


class HoldTask(_Strict):
    type: Literal["hold"]


class ForceSpec(_Strict):
    """Squeeze setpoint f_s,des, stacked [f_1ˣ f_1ʸ f_2ˣ …] [N].

    ``setpoint``: "project" (default) projects it onto N(Aᵀ) at the start pose when the
    residual ‖Aᵀ f‖ is below ``max_residual_fraction`` of ‖f‖ (rounding, as in B21), and
    rejects it otherwise; "strict" rejects any residual above 1e-9 N; "as-is" uses it
    unchanged (then the decentralized integral law drifts: SPEC B.4 finding 1).
    """

    f_d_N: list[Finite]
    setpoint: Literal["project", "strict", "as-is"] = "project"
    max_residual_fraction: Annotated[float, Field(gt=0, le=1)] = 0.05


class ClockSpec(_Strict):
    offset_s: list[Finite]  # robot i's clock reads t + offset_i: its plan runs ahead by offset_i


class IdentifySpec(_Strict):
    experiments: Annotated[int, Field(ge=1, le=10000)] = 45
    setpoint_noise_m: Pos = 0.001
    measurement_noise_m: NonNeg = 0.0
    settle_s: Pos = 1.0
    rel_tol: Annotated[float, Field(gt=0, lt=1)] = 0.05


class GraspControlSpec(_Strict):
    period_s: Pos = 1e-3


class GraspSimSpec(EngineSpec):
    dt_s: Pos = 1e-3
    integrator: Literal["rk4", "euler"] = "rk4"
    divergence_m: Pos = 1.0


class GraspScenario(_Strict):
    scenario: GraspMeta
    load: LoadSpec
    robots: RobotsSpec
    gains: GraspGainsSpec
    task: Annotated[TrapezoidTask | CircleTask | HoldTask, Field(discriminator="type")]
    force: ForceSpec | None = None
    clocks: ClockSpec | None = None
    identify: IdentifySpec | None = None
    control: GraspControlSpec = GraspControlSpec()
    sim: GraspSimSpec = GraspSimSpec()
    sensor: SensorSpec = SensorSpec()
    claims: list[Claim] = []

    @model_validator(mode="after")
    def _consistent(self):
        # messages start with the dotted field they are about (see schema._first_error)
        n = self.robots.count
        where = "robots.grasp_angles_rad" if self.robots.grasp_angles_rad is not None else "robots.grasp_points_m"
        if n < 2:
            raise ValueError(f"{where}: a rigid grasp needs at least two robots, got {n}")
        for name, v in (("robots.mass_kg", self.robots.mass_kg), ("gains.K_p_N_m", self.gains.K_p_N_m),
                        ("gains.K_d_N_s_m", self.gains.K_d_N_s_m), ("gains.k_I_per_s", self.gains.k_I_per_s)):
            if isinstance(v, list) and len(v) != n:
                raise ValueError(f"{name}: needs 1 or {n} values (one per robot), got {len(v)}")
        ctl = self.scenario.controller
        if ctl in ("decentralized", "centralized", "leader-follower") and self.force is None:
            raise ValueError(f"force.f_d_N: controller {ctl!r} needs a [force] table with the squeeze setpoint")
        if self.force is not None and len(self.force.f_d_N) != 2 * n:
            raise ValueError(f"force.f_d_N: needs {2 * n} values (x and y per robot), got {len(self.force.f_d_N)}")
        if self.clocks is not None and len(self.clocks.offset_s) != n:
            raise ValueError(f"clocks.offset_s: needs {n} values (one per robot), got {len(self.clocks.offset_s)}")
        if ctl == "identify" and self.identify is None:
            raise ValueError("identify.experiments: controller 'identify' needs an [identify] table")
        kI = self.gains.k_I_per_s
        if ctl in ("decentralized", "centralized") and (min(kI) if isinstance(kI, list) else kI) <= 0:
            raise ValueError("gains.k_I_per_s: squeeze control needs k_I > 0 on every robot")
        check_timing(self.scenario.duration_s, self.control.period_s, self.sim.dt_s)
        return self

    @property
    def name(self) -> str:
        return self.scenario.name
