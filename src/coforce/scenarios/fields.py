"""Shared parts of the scenario schemas: the strict base model, the ``[scenario]`` table every
kind shares, number types, claims, the MuJoCo ``[sim]`` fields, the force sensor, and the checks
of timing, engine, sensor delay and arm bases that several kinds use.

Every field has its unit in its name or description. Unknown keys, wrong types and
out-of-range values are rejected (coforce.scenarios.messages turns pydantic's errors into one
line naming the file and the dotted field).
"""

from __future__ import annotations

import math
import sys
from typing import Annotated, Any, Literal, get_args, get_origin

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, field_validator, model_validator
from pydantic.fields import FieldInfo

from coforce.sim.sensors import ForceSensor

__all__ = [
    "Strict",
    "MetaBase",
    "PaperFigure",
    "paper_order",
    "Claim",
    "EngineSpec",
    "SensorSpec",
    "Pos",
    "NonNeg",
    "Finite",
    "Vec3",
    "ToolOffset",
    "METRIC_NAMES",
    "MAX_SAMPLES",
    "MIN_SAMPLES",
    "MAX_SUBSTEPS",
    "MIN_BASE_SEPARATION_M",
    "unwrap_annotated",
    "Gain",
    "Force",
    "check_sensor_delay",
    "check_timing",
    "check_engine",
    "check_bases",
]


def _not_subnormal(x: float) -> float:
    """Refuse subnormal numbers (0 < |x| < 2.2e-308): no physical value, and some consumers (e.g.
    MuJoCo's model parser) fail on them."""
    if x != 0 and abs(x) < sys.float_info.min:
        raise ValueError(
            f"must be 0 or at least {sys.float_info.min:.3g} in size (a subnormal number is no physical value)"
        )
    return x


Pos = Annotated[float, Field(gt=0, allow_inf_nan=False), AfterValidator(_not_subnormal)]
#: a gain (chosen bound: 1e9 in any unit is no setting a robot runs with, and 1e308 overflowed at
#: t = 0 instead of being refused)
Gain = Annotated[float, Field(gt=0, le=1e9, allow_inf_nan=False), AfterValidator(_not_subnormal)]
#: a desired force (chosen bound: 1 MN, far above any manipulator's)
Force = Annotated[float, Field(gt=0, le=1e6, allow_inf_nan=False)]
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
    # a run on a Franka (coforce.kinds.liu_arimoto.franka.franka_metrics)
    "force_error_rms_late_N",
    "force_error_max_late_N",
    "mean_contact_force_late_N",
    "min_contact_force_late_N",
    "estimate_error_rms_N",
    "estimate_error_mean_N",
    "path_error_rms_late_m",
    "path_error_max_late_m",
    "model_vs_server_tool_max_m",
    "truth_aligned_fraction",
    "period_median_ms",
    "period_p99_ms",
    "period_max_ms",
    "late_share",
    "missed_share",
    "missed_cycles",
    "compute_median_us",
    "compute_p99_us",
    # MuJoCo cross-check (coforce.kinds.crosscheck)
    "crosscheck_max_joint_diff_rad",
    "crosscheck_force_rms_diff_N",
    "crosscheck_max_load_diff_m",
    "contact_open_fraction",
    # rigid grasp (coforce.kinds.rigid_grasp.metrics)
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
    "max_load_rotation_rad",
    "predicted_final_load_error_m",
    "offset_prediction_error_m",
    "setpoint_residual_N",
    "squeeze_dim_estimated",
    "squeeze_dim_true",
    "squeeze_principal_angle_deg",
    "experiments_to_full_rank",
    "identified_setpoint_angle_to_B21_deg",
    # cooperation (coforce.kinds.cooperation.run)
    "sum_dP_max",
    "s_decay_rate_per_s",
    "s_reduction",
    # the dual-arm box experiment (coforce.kinds.arm_grasp.run)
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
    # two arms holding a box on Franka FR3 (coforce.kinds.arm_grasp.franka)
    "force_estimate_error_rms_N",
)


#: at most this many control samples per run (memory: ~0.5 kB per sample is logged)
MAX_SAMPLES = 10_000_000
#: at least this many samples, so that metrics and figures mean something
MIN_SAMPLES = 10


#: at most this many integrator steps per control period
MAX_SUBSTEPS = 1000


class Strict(BaseModel):
    # strict: a string or a boolean is never silently turned into a number (ints are accepted
    # for floats); extra="forbid": a misspelt key is an error, not a silent default.
    # use_attribute_docstrings: the string under each field is its description, with its unit in
    # [brackets] at the end when the name's suffix does not give it; docs/scenario-format.md is
    # generated from them (python tools/make_scenario_doc.py; tests/test_scenario_doc.py checks it)
    model_config = ConfigDict(
        extra="forbid", frozen=True, strict=True, use_attribute_docstrings=True
    )


class PaperFigure(Strict):
    """What a paper scenario reproduces: ``coforce reproduce`` runs the shipped scenarios that have
    this table, the report puts it beside coforce's figures and in its summary, and the README's
    scenario table is checked against it."""

    source: str
    """The paper, as the report names it (e.g. "Liu & Arimoto (1996)")."""
    figure: str
    """The figure(s) or section reproduced (e.g. "Fig. 2", "Sec. 6, Theorem 4")."""
    shows: str
    """What the paper shows there, in a few words."""
    order: Annotated[int, Field(ge=0)] | None = None
    """Where the scenario comes in ``coforce reproduce``'s run, its table and the report: ascending; left out: after the numbered ones, by name [1]."""
    extra: Literal["mujoco", "robots", "franka"] | None = None
    """The optional extra the scenario needs (``pip install '.[mujoco]'``; "robots": the example-robot-data arms; "franka": pylibfranka and franky-sim): ``coforce reproduce`` runs it when that package is installed and otherwise skips it, saying why; left out: none."""


def paper_order(name: str, paper: PaperFigure | None) -> tuple:
    """Sort key of scenarios in the papers' order (``[scenario.paper] order``): the numbered ones
    first, then the other paper scenarios, then the rest, each by name."""
    if paper is None:
        return (2, 0, name)
    return (0, paper.order, name) if paper.order is not None else (1, 0, name)


class MetaBase(Strict):
    """The ``[scenario]`` table every kind shares (each kind adds ``controller`` and ``kind``)."""

    name: Annotated[str, Field(pattern=r"^[a-z0-9][a-z0-9._-]{0,99}$")]
    """Run name, and the run folder ``<out>/<name>/``: lowercase letters, digits, ``.``, ``_`` and ``-``, starting with a letter or digit, at most 100 characters."""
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
    paper: PaperFigure | None = None
    """The paper figure this scenario reproduces; left out: not a paper scenario (``coforce reproduce`` does not run it by default)."""


class EngineSpec(Strict):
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


class FrankaSpec(Strict):
    """How a run on Franka arms (``[sim] engine = "franka"``, the franka extra) reaches its robots and keeps them safe (coforce.sim.franka; docs/franka.md). Without ``host`` the run starts franky-sim, a simulator that speaks the robot's own protocol, on loopback."""

    host: str | None = None
    """The robot's address (a real FR3; ``coforce run --host``), two robots' addresses comma-separated in arm order; none: start franky-sim on 127.0.0.1 (and 127.0.0.2, … for more robots)."""
    force_source: Literal["auto", "robot", "observer"] = "auto"
    """The contact force the law reads: "robot" (libfranka's O_F_ext_hat_K), "observer" (coforce's momentum observer on joint signals), "auto" (the robot's when it is not all zero at the start: franky-sim leaves it zero)."""
    observer_gain_per_s: Pos = 200.0
    """K_O of the momentum observer: the estimate is the true external torque through a first-order low-pass of this bandwidth; K_O · control.period_s below 1 [1/s]."""
    friction_viscous_Nms: list[NonNeg] | None = None
    """The joint friction model the observer takes out: viscous D per joint, the arm's identified values (none: no viscous friction) [N·m·s/rad]."""
    friction_coulomb_Nm: list[NonNeg] | None = None
    """The joint friction model the observer takes out: Coulomb F_c per joint, smoothed below 0.01 rad/s (none: no Coulomb friction) [N·m]."""
    preload_s: Pos = 0.5
    """Before t = 0 the arm holds its start posture pressing with f_d(0), the surface still: the contact forms and the observer settles [s]."""
    stop_s: Pos = 0.3
    """The safe stop's damping-only torques last this long before the torque loop ends [s]."""
    max_force_N: Pos = 60.0
    """Safety: stop when the estimated contact force exceeds this [N]."""
    max_surface_distance_m: Pos = 0.01
    """Safety: stop when the tool is farther than this from the modelled surface (the constraint is lost) [m]."""
    velocity_fraction: Annotated[float, Field(gt=0, le=1)] = 0.8
    """Safety: stop when a joint moves faster than this share of its URDF velocity limit [1]."""
    missed_in_row: Annotated[int, Field(ge=0, le=1000)] = 10
    """Safety: stop when the robot's clock steps over more than this many missed cycles at once [cycles]."""
    late_budget: Annotated[float, Field(ge=0, le=1)] = 0.01
    """Timing: the share of cycles whose period exceeds 1.5 ms that a run may have before it is flagged (``timing_flagged`` in metrics.json) [1]."""
    watchdog_ms: Annotated[int, Field(ge=2, le=1000)] = 20
    """franky-sim only: a robot that gets no command for this long is stopped by the simulator (a real robot's communication reflex) [ms]."""
    sphere_radius_m: Pos = 0.01
    """franky-sim only: the tool sphere at the hand's TCP that touches the plate [m]."""
    contact_timeconst_s: Annotated[float, Field(ge=0.002, le=1.0)] = 0.005
    """franky-sim only: the time constant of the sphere-plate contact, MuJoCo's solref[0], at least 2 of its 1 ms steps [s]."""
    realtime: bool = True
    """franky-sim only: pace the simulator at 1 kHz (false: as fast as it goes; the robot's clock is the same)."""
    enforce_realtime: bool = False
    """libfranka's RealtimeConfig.kEnforce: refuse to run without a real-time kernel, as a lab's FR3 workstation should (false: kIgnore, what franky-sim on an ordinary machine needs)."""


class SensorSpec(Strict):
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

    def force_sensor(self, *, period_s: float, seed: int) -> ForceSensor:
        """The sensor model these fields describe, read every ``period_s``."""
        return ForceSensor(
            period_s=period_s,
            noise_std_N=self.noise_std_N,
            bias_N=self.bias_N,
            delay_s=self.delay_s,
            seed=seed,
            range_N=self.range_N or float("inf"),
            dropout_s=tuple(tuple(w) for w in self.dropout_s),
            max_bad_s=self.max_bad_s,
        )


class Claim(Strict):
    """A published claim checked by ``coforce reproduce``: ``metric op value`` or, with
    ``other``, ``metric op (the same metric of scenario other)``."""

    id: Annotated[str, Field(pattern=r"^[a-z0-9][a-z0-9_-]*$")]
    """The claim's id: lowercase letters, digits, ``_`` and ``-``."""
    text: str
    """The claim in words, shown by ``coforce reproduce`` and in the report."""
    source: str = ""
    """Where the claim comes from (section, figure, equation)."""
    metric: str
    """The metric tested: one of METRIC_NAMES (coforce.scenarios.fields; an unknown name is rejected with the list)."""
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


class ControlSpec(Strict):
    period_s: Pos = 1e-3
    """Controller sample period (zero-order hold); sim.dt_s must divide it."""


#: the [control] table of the kinds whose plant steps at the control period
PeriodTable = dict[Literal["period_s"], Pos]


def check_period_table(control: dict) -> float:
    """The period of a :data:`PeriodTable` (a [control] table must give it)."""
    if "period_s" not in control:
        raise ValueError(
            "control.period_s: required field is missing (a [control] table must give it; without the table it is 0.001 s)"
        )
    return control["period_s"]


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


def check_franka(franka: FrankaSpec, period_s: float, *, engine: str, sensor_given: bool) -> None:
    """The ``[franka]`` table only with ``sim.engine = "franka"``; then the robot's 1 kHz torque
    loop, an observer that steps without overshoot, and no simulated force sensor."""
    if engine != "franka":
        if franka != FrankaSpec():
            raise ValueError(
                "franka: the [franka] table (and --host) can only be given with sim.engine = 'franka'; this "
                f"scenario runs on the {engine!r} engine"
            )
        return
    if abs(period_s - 1e-3) > 1e-12:
        raise ValueError(
            f"control.period_s: a Franka runs its torque loop at 1 kHz, so the period must be 0.001 s, got {period_s}"
        )
    if franka.observer_gain_per_s * period_s >= 1:
        raise ValueError(
            f"franka.observer_gain_per_s: K_O * control.period_s must be below 1 (the sampled observer steps without overshoot), got {franka.observer_gain_per_s}"
        )
    if sensor_given:
        raise ValueError(
            "sensor: a Franka run reads the robot's own force estimate or coforce's observer, not a simulated sensor; remove [sensor]"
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


#: two arm bases closer than this are on the same spot
MIN_BASE_SEPARATION_M = 1e-3


def check_bases(bases: list[list[float]], field: str) -> None:
    """Two arms cannot stand on the same spot: each pair of bases [x, y, z, yaw] at least 1 mm apart."""
    for i in range(len(bases)):
        for j in range(i):
            d = math.dist(bases[i][:3], bases[j][:3])
            if d < MIN_BASE_SEPARATION_M:
                raise ValueError(
                    f"{field}: arms {j + 1} and {i + 1} stand on the same spot ({d:.3g} m apart); "
                    f"bases must be at least {MIN_BASE_SEPARATION_M * 1e3:g} mm apart"
                )
