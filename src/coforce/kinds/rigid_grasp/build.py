"""GraspScenario → the objects of a rigid-grasp run."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coforce.control.rigid_grasp import (
    AdmittanceFollower,
    CentralizedSqueezeController,
    DecentralizedSqueezeController,
    GraspGains,
    PDMotionController,
    PlanFrameSqueezeController,
    RobotBank,
    RobotPlan,
)
from coforce.control.rigid_grasp_kernels import grasp_backend
from coforce.errors import ModelError, ScenarioError
from coforce.kinds.rigid_grasp.rotation import RotationMode, rotation_mode
from coforce.kinds.rigid_grasp.schema import GraspScenario
from coforce.models.grasp import Grasp, grasp_points_on_circle
from coforce.sim.grasp_plant import GraspPlant, LoadParams
from coforce.sim.sensors import ForceSensor
from coforce.trajectories.load import Circle, Hold, LoadPlan, Trapezoid

__all__ = ["GraspSetup", "build_grasp", "setpoint_in_squeeze_subspace", "goal_setpoint_outside"]


@dataclass
class GraspSetup:
    scenario: GraspScenario
    grasp: Grasp
    plant: GraspPlant
    plan: LoadPlan
    controller: object  # RobotBank | CentralizedSqueezeController | None (identification)
    f_des: np.ndarray  # (N, 2) the squeeze setpoint the controllers use
    offsets: np.ndarray  # (N,)
    sensor: ForceSensor
    Kp: np.ndarray  # (N,)
    Kd: np.ndarray
    kI: np.ndarray
    notes: list[str] = field(default_factory=list)
    #: the load's rotation about the start pose under the squeeze (findings 2 and 4)
    rotation: RotationMode | None = None
    #: decentralized, world frame, a turned goal: ‖f_s,des − P_N(θ_goal) f_s,des‖ [N] (finding 5)
    goal_setpoint_outside_N: float | None = None


def _per_robot(v, n) -> np.ndarray:
    return np.broadcast_to(np.asarray(v, float), (n,)).copy()


def setpoint_in_squeeze_subspace(
    grasp: Grasp, f_d: np.ndarray, *, theta: float = 0.0
) -> tuple[np.ndarray, float]:
    """(projection of f_d onto N(Aᵀ(θ)), residual ‖Aᵀ f_d‖ [N])."""
    grasp.squeeze_basis(theta)  # raises ModelError for a degenerate A
    f = np.asarray(f_d, float).ravel()
    return grasp.project_squeeze(f, theta).reshape(-1, 2), float(
        np.linalg.norm(grasp.A(theta).T @ f)
    )


def goal_setpoint_outside(grasp: Grasp, f_des: np.ndarray, theta: float) -> tuple[float, float]:
    """(‖f − P_N(θ) f‖ [N], τ [N·m]): the part of the world-fixed setpoint f (N, 2) outside
    N(Aᵀ(θ)) with the load turned to θ, and the torque Σ ρ_i^⊥·f_i it puts on the load (the
    first row of Aᵀf, B4, B8; its other rows, Σ f_i, do not change with θ)."""
    f = np.asarray(f_des, float).ravel()
    return float(np.linalg.norm(f - grasp.project_squeeze(f, theta))), float(
        (grasp.A(theta).T @ f)[0]
    )


def gain_notes(
    grasp: Grasp,
    f_des: np.ndarray,
    *,
    Kp: np.ndarray,
    Kd: np.ndarray,
    kI: np.ndarray,
    robot_mass_kg: np.ndarray,
    load: LoadParams,
    integral: bool,
    move_m: float,
) -> tuple[list[str], RotationMode]:
    """What the chosen gains imply (docs/theory.md B.7, findings 2–4), so a user sees why a run
    behaves; and the rotation mode about the start pose (coforce.kinds.rigid_grasp.rotation;
    k_I: the robots' mean)."""
    mode = rotation_mode(
        grasp,
        f_des,
        Kp=Kp,
        Kd=Kd,
        kI=float(np.mean(kI)) if integral else 0.0,
        robot_mass_kg=robot_mass_kg,
        load_mass_kg=load.mass_kg,
        load_inertia_kgm2=load.inertia_kgm2,
        damping_N_s_m=load.damping_N_s_m,
        rot_damping_N_m_s=load.rot_damping_N_m_s,
    )
    s, k = mode.s_N_m, mode.k_N_m
    notes = []
    if not mode.statically_stable:
        notes.append(
            f"WARNING: the PD's rotational stiffness {k:.3g} N·m/rad does not exceed the squeeze's s = −Σ r_i·f_i = {s:.3g} N·m/rad: "
            "θ = 0 is statically unstable (finding 2); "
            + (
                f"raise K_p above about {float(np.mean(Kp)) * s / k:.3g} N/m"
                if k > 0 and np.isfinite(k)
                else "the gains are out of scale (the stiffness is lost to rounding)"
            )
        )
    elif integral and s != 0.0:
        lam = mode.rate_per_s
        notes.append(
            f"integral squeeze law with a setpoint that does not turn with the load: slow rotation mode, rate {lam:+.3g} 1/s "
            f"({'grows' if lam > 0 else 'decays'}; s = −Σ r_i·f_i = {s:.3g} N·m/rad, finding 4)"
        )
    if integral and move_m > 0 and np.allclose(Kp, Kp[0]) and np.allclose(kI, kI[0]):
        rho = float(kI[0]) * load.damping_N_s_m / (grasp.n * float(Kp[0]))
        notes.append(
            f"damped-load integral offset: the load stops short by {move_m * rho / (1 + rho) * 1000:.3g} mm "
            f"(k_I b/(N K_p) = {rho:.3g}, finding 3)"
        )
    return notes, mode


def _plan(sc: GraspScenario) -> LoadPlan:
    t = sc.task
    start = (0.0, 0.0, 0.0)  # the paper's Sec. III.C: load centre at the origin, frames aligned
    if t.type == "trapezoid":
        return Trapezoid(start, tuple(t.goal), t.move_time_s, t.accel_time_s, t.start_s)
    if t.type == "circle":
        return Circle(start, t.radius_m, t.period_s, t.ramp_s, t.start_s)
    return Hold(start)


def build_grasp(sc: GraspScenario, *, source: str = "scenario") -> GraspSetup:
    rb = sc.robots
    n = rb.count
    try:
        r = (
            grasp_points_on_circle(sc.load.radius_m, rb.grasp_angles_rad)
            if rb.grasp_angles_rad is not None
            else np.asarray(rb.grasp_points_m, float)
        )
        with np.errstate(over="ignore", invalid="ignore"):
            sizes = np.sum(r * r, axis=1)
        if not np.all(np.isfinite(sizes)):
            where = "load.radius_m" if rb.grasp_angles_rad is not None else "robots.grasp_points_m"
            raise ScenarioError(
                "grasp points must be of a physical size (their distance from the load centre overflows)",
                source=source,
                field=where,
            )
        grasp = Grasp(r)
    except ModelError as exc:
        raise ScenarioError(
            f"{exc}; grasp points must be distinct and away from the load centre",
            source=source,
            field="robots",
        ) from None
    load = LoadParams(
        sc.load.mass_kg, sc.load.inertia_kgm2, sc.load.damping_N_s_m, sc.load.rot_damping_N_m_s
    )
    inner_loop = sc.sim.inner_loop
    try:
        grasp_backend(inner_loop)
    except ModelError as exc:
        raise ScenarioError(str(exc), source=source, field="sim.inner_loop") from None
    plant = GraspPlant(
        grasp,
        _per_robot(rb.mass_kg, n),
        load,
        dt_s=sc.sim.dt_s,
        integrator=sc.sim.integrator,
        inner_loop=inner_loop,
    )
    plan = _plan(sc)
    T = sc.control.period_s
    Kp, Kd, kI = (
        _per_robot(v, n) for v in (sc.gains.K_p_N_m, sc.gains.K_d_N_s_m, sc.gains.k_I_per_s)
    )
    offsets = np.zeros(n) if sc.clocks is None else np.asarray(sc.clocks.offset_s, float)
    notes: list[str] = []
    f_des = np.zeros((n, 2))
    if sc.force is not None:
        f_raw = np.asarray(sc.force.f_d_N, float).reshape(n, 2)
        try:
            f_proj, resid = setpoint_in_squeeze_subspace(grasp, f_raw)
        except ModelError as exc:
            raise ScenarioError(str(exc), source=source, field="robots") from None
        norm = float(np.linalg.norm(f_raw))
        mode = sc.force.setpoint
        if mode == "strict" and resid > 1e-9:
            raise ScenarioError(
                f"not in the squeeze subspace N(Aᵀ): |Aᵀ f_d| = {resid:.3g} N (setpoint = 'strict')",
                source=source,
                field="force.f_d_N",
            )
        if mode == "project":
            if resid > sc.force.max_residual_fraction * max(norm, 1e-12):
                raise ScenarioError(
                    f"not a squeeze setpoint: |Aᵀ f_d| = {resid:.3g} N is more than {sc.force.max_residual_fraction:.0%} of |f_d| = {norm:.3g} N "
                    "(it would push the load); give a force in N(Aᵀ), or set force.setpoint = 'as-is'",
                    source=source,
                    field="force.f_d_N",
                )
            f_des = f_proj
            if resid > 1e-9:
                notes.append(
                    f"force.f_d_N projected onto N(Aᵀ): removed |Aᵀ f_d| = {resid:.3g} N"
                    " (docs/theory.md B.7, finding 1)"
                )
        elif mode == "as-is":
            f_des = f_raw
            if resid > 1e-9:
                notes.append(
                    f"force.f_d_N used as given, |Aᵀ f_d| = {resid:.3g} N: no equilibrium for the integral law"
                )
        else:
            f_des = f_proj
    ctl_kind = sc.scenario.controller
    move = (
        float(np.linalg.norm(np.asarray(sc.task.goal[1:3]))) if sc.task.type == "trapezoid" else 0.0
    )
    more, rotation = gain_notes(
        grasp,
        f_des,
        Kp=Kp,
        Kd=Kd,
        kI=kI,
        robot_mass_kg=plant.m,
        load=load,
        integral=ctl_kind == "decentralized",
        move_m=move,
    )
    notes += more
    plan_frame = sc.force is not None and sc.force.frame == "plan"
    outside = None
    th_goal = float(sc.task.goal[0]) if sc.task.type == "trapezoid" else 0.0
    if ctl_kind == "decentralized" and not plan_frame and th_goal != 0.0:
        outside, torque = goal_setpoint_outside(grasp, f_des, th_goal)
        if outside > 1e-9:
            notes.append(
                f"WARNING: at the goal θ = {th_goal:.3g} rad the world-fixed squeeze setpoint is {outside:.3g} N outside N(Aᵀ) "
                f"(a torque of {torque:.3g} N·m on the load): the integral law has no equilibrium there and the load drifts "
                "(finding 5); force.frame = 'plan' turns each robot's setpoint with its own plan"
            )
    plans = [RobotPlan(plan, tuple(grasp.r[i])) for i in range(n)]
    gains = [GraspGains(float(Kp[i]), float(Kd[i]), float(kI[i])) for i in range(n)]
    if ctl_kind == "decentralized":
        law = PlanFrameSqueezeController if plan_frame else DecentralizedSqueezeController
        ctls = [law(i, plans[i], gains[i], period_s=T, f_des=f_des[i]) for i in range(n)]
        controller = RobotBank(ctls, plan, grasp.r, inner_loop=inner_loop)
    elif ctl_kind == "pd":
        ctls = [
            PDMotionController(i, plans[i], gains[i], period_s=T, f_ff=f_des[i]) for i in range(n)
        ]
        controller = RobotBank(ctls, plan, grasp.r, inner_loop=inner_loop)
    elif ctl_kind == "leader-follower":
        x0 = grasp.positions(plan.at(0.0)[0])
        ctls = [PDMotionController(0, plans[0], gains[0], period_s=T, f_ff=f_des[0])]
        ctls += [
            AdmittanceFollower(
                i,
                plans[i],
                gains[i],
                period_s=T,
                f_des=f_des[i],
                M_a_kg=sc.gains.follower_M_a_kg,
                D_a_N_s_m=sc.gains.follower_D_a_N_s_m,
                K_a_N_m=sc.gains.follower_K_a_N_m,
                x0=x0[i],
            )
            for i in range(1, n)
        ]
        controller = RobotBank(ctls, plan, grasp.r, inner_loop=inner_loop)
    elif ctl_kind == "centralized":
        controller = CentralizedSqueezeController(
            grasp,
            plan,
            gains,
            period_s=T,
            f_des=f_des,
            adapt_alpha_per_s=sc.gains.adapt_alpha_per_s,
            adapt_beta=sc.gains.adapt_beta,
            inner_loop=inner_loop,
        )
    else:  # identify
        controller = None
    sensor = sc.sensor.force_sensor(period_s=T, seed=sc.scenario.seed)
    return GraspSetup(
        sc,
        grasp,
        plant,
        plan,
        controller,
        f_des,
        offsets,
        sensor,
        Kp,
        Kd,
        kI,
        notes,
        rotation,
        outside,
    )
