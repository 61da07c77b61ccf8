"""A single-arm scenario (kind "liu-arimoto") → the objects of a run (robot, surface, desired
trajectory, plant, controller)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coforce.control.liu_arimoto import (
    ExplicitForceController,
    ExplicitGains,
    ImplicitForceController,
    ImplicitGains,
    InvalidGain,
)
from coforce.control.margins import HORIZON_S, SAMPLES, GainMarginError, check_gains
from coforce.control.projection import pinv_and_rate
from coforce.errors import ConstraintError, ModelError, NumericalError, ScenarioError
from coforce.kinds.liu_arimoto.schema import Scenario
from coforce.models.rbd import arm_backend
from coforce.models.robot import Robot, reach_m
from coforce.models.surfaces import (
    Cylinder,
    MovingSphere,
    Plane,
    Surface,
    TiltingPlane,
    check_surface,
    constraint_terms,
)
from coforce.models.zoo import MODELS, load_model
from coforce.scenarios.user_code import load_object
from coforce.sim.plant import ConstrainedPlant, PlantOptions
from coforce.sim.sensors import ForceSensor
from coforce.trajectories.joint import Sampled
from coforce.trajectories.redundancy import ORIENTATIONS
from coforce.trajectories.surface_tasks import CirclePath, LinePath, WaypointPath, surface_task
from coforce.trajectories.tasks import circle_on_tilting_plane, common_period, joint_trajectory

__all__ = [
    "Setup",
    "build",
    "initial_state",
]


@dataclass
class Setup:
    scenario: Scenario
    robot: Robot
    surface: Surface
    desired: Sampled
    plant: ConstrainedPlant
    controller: ImplicitForceController | ExplicitForceController
    sensor: ForceSensor
    q0: np.ndarray
    dq0: np.ndarray
    tau_init: np.ndarray


def _robot(sc: Scenario, base: Path | None, source: str) -> Robot:
    spec = sc.robot
    tool = tuple(spec.tool_offset_m) if spec.tool_offset_m is not None else None
    try:
        if spec.model is not None:
            return load_model(
                spec.model, armature=spec.armature, tool_offset_m=tool, ee_frame=spec.ee_frame
            )
        if spec.urdf is not None:
            path = Path(spec.urdf)
            if not path.is_absolute() and base is not None:
                path = base / path
            if not path.is_file():
                raise ScenarioError(
                    f"URDF file {str(path)!r} does not exist", source=source, field="robot.urdf"
                )
            return Robot.from_urdf(
                path,
                spec.ee_frame,
                armature=spec.armature_kgm2,
                tool_offset_m=tool,
                locked_joints=spec.locked_joints,
            )
        robot = Robot.from_builtin(spec.builtin, armature=spec.armature, tool_offset_m=tool)
        if spec.ee_frame is not None and spec.ee_frame != robot.ee_frame:
            raise ScenarioError(
                "ee_frame can only be set with urdf (use tool_offset_m for a built-in robot)",
                source=source,
                field="robot.ee_frame",
            )
        return robot
    except ModelError as exc:
        field = "robot.locked_joints" if "locked joint" in str(exc) else "robot"
        raise ScenarioError(str(exc), source=source, field=field) from None


def _surface(sc: Scenario, base: Path | None, source: str) -> Surface:
    s = sc.surface
    if s.type == "tilting_plane":
        return TiltingPlane(
            center=tuple(s.center_m),
            alpha0_rad=s.alpha0_rad,
            amplitude_rad=s.amplitude_rad,
            omega_rad_s=s.omega_rad_s,
            phase_rad=s.phase_rad,
            n0=tuple(s.n0),
            b0=tuple(s.b0),
        )
    if s.type == "plane":
        return Plane(
            center=tuple(s.center_m),
            n0=tuple(s.n0),
            b0=tuple(s.b0),
            amplitude_m=tuple(s.amplitude_m),
            omega_rad_s=s.omega_rad_s,
            spin_rad_s=s.spin_rad_s,
        )
    if s.type == "moving_sphere":
        return MovingSphere(
            center=tuple(s.center_m),
            radius_m=s.radius_m,
            amplitude_m=tuple(s.amplitude_m),
            omega_rad_s=s.omega_rad_s,
            radius_amplitude_m=s.radius_amplitude_m,
            pole=tuple(s.pole),
            b0=tuple(s.b0),
        )
    if s.type == "cylinder":
        return Cylinder(
            center=tuple(s.center_m),
            axis=tuple(s.axis),
            radius_m=s.radius_m,
            b0=tuple(s.b0),
            amplitude_m=tuple(s.amplitude_m),
            omega_rad_s=s.omega_rad_s,
            radius_amplitude_m=s.radius_amplitude_m,
        )
    cls = load_object(s.code, source=source, field="surface.code", base_dir=base)
    try:
        surface = cls(**s.params)
    except Exception as exc:  # the user's constructor: one line, what it raised
        raise ScenarioError(
            f"{s.code}(**params) raised {type(exc).__name__}: {exc}",
            source=source,
            field="surface.params",
        ) from None
    if not all(hasattr(surface, a) for a in ("m", "phi", "evaluate")):
        raise ScenarioError(
            f"{s.code} must build a coforce.models.surfaces.Surface (with m, phi and evaluate), "
            f"got {type(surface).__name__}",
            source=source,
            field="surface.code",
        )
    return surface


def _task(sc: Scenario, surface: Surface, base: Path | None, source: str):
    """task(t) → TaskSample of the file's task on the surface, and its period (None if none)."""
    tk, orient = sc.task, sc.task.orientation != "free"
    omegas = [getattr(surface, "omega_rad_s", 0.0), getattr(surface, "spin_rad_s", 0.0)]
    if tk.type == "user":
        fn = load_object(tk.code, source=source, field="task.code", base_dir=base)
        try:
            task = fn(surface, **tk.params)
        except Exception as exc:
            raise ScenarioError(
                f"{tk.code}(surface, **params) raised {type(exc).__name__}: {exc}",
                source=source,
                field="task.params",
            ) from None
        _check_task(task, tk.code, orient, source)
        return task, None
    if tk.type == "circle" and isinstance(surface, TiltingPlane) and tk.center_s == [0.0, 0.0]:
        task = circle_on_tilting_plane(  # the paper's task, as the paper writes it
            surface,
            radius_m=tk.radius_m,
            omega_rad_s=tk.omega_rad_s,
            phase_rad=tk.phase_rad,
            orient=orient,
        )
        return task, common_period(tk.omega_rad_s, *omegas)
    try:
        if tk.type == "circle":
            path = CirclePath(tk.radius_m, tk.omega_rad_s, tk.phase_rad, tuple(tk.center_s))
            period = common_period(tk.omega_rad_s, *omegas)
        elif tk.type == "line":
            path = LinePath(tuple(tk.start_s), tuple(tk.end_s), tk.period_s)
            period = common_period(2 * math.pi / tk.period_s, *omegas)
        else:
            path = WaypointPath(tuple(tk.times_s), tuple(map(tuple, tk.points_s)))
            period = None
        return surface_task(surface, path, orient=orient), period
    except (ValueError, ModelError) as exc:
        raise ScenarioError(str(exc), source=source, field="task") from None


def _check_task(task, code: str, orient: bool, source: str) -> None:
    """A user's task returns what the laws need: p, v, a (3,), and R (3, 3), w, dw (3,)."""
    if not callable(task):
        raise ScenarioError(
            f"{code}(surface, ...) must return a callable task(t), got {type(task).__name__}",
            source=source,
            field="task.code",
        )
    try:
        s0 = task(0.0)
    except Exception as exc:
        raise ScenarioError(
            f"task(0.0) of {code} raised {type(exc).__name__}: {exc}",
            source=source,
            field="task.code",
        ) from None
    shapes = {"p": (3,), "v": (3,), "a": (3,)}
    if orient:
        shapes.update(R=(3, 3), w=(3,), dw=(3,))
    for name, shape in shapes.items():
        v = getattr(s0, name, None)
        a = None if v is None else np.asarray(v, float)
        if a is None or a.shape != shape or not np.all(np.isfinite(a)):
            what = (
                "missing" if v is None else f"shape {a.shape}" if a.shape != shape else "not finite"
            )
            raise ScenarioError(
                f"task(0.0) of {code} must return a TaskSample whose {name} is a finite array of "
                f"shape {shape} ({what})"
                + (
                    "; set task.orientation = 'free' for a task without orientation"
                    if name in ("R", "w", "dw")
                    else ""
                ),
                source=source,
                field="task.code",
            )


def _force_profile(sc: Scenario, f_d: np.ndarray):
    """f_d(t) = f_d_N × factor(t) (piecewise linear, held outside), or the constant f_d_N."""
    prof = sc.task.f_profile
    if prof is None:
        return f_d
    ts, fs = np.asarray(prof.times_s, float), np.asarray(prof.factor, float)
    return lambda t: f_d * float(np.interp(t, ts, fs))


def _need_len(values, n: int, field: str, source: str, what: str) -> np.ndarray:
    a = np.asarray(values, float)
    if a.shape != (n,):
        raise ScenarioError(
            f"needs {n} values ({what}), got {len(values)}", source=source, field=field
        )
    return a


#: how messages name each task's motion
_WHAT = {"circle": "circle", "line": "line", "waypoints": "path", "user": "motion"}


def _check_reach(robot: Robot, task, span_s: float, source: str, what: str = "circle") -> None:
    """Refuse a desired motion that leaves the arm's reach (before any inverse kinematics: far
    targets make it diverge): the task's position at up to 400 instants of ``span_s`` (chosen:
    400, a few milliseconds apart over a periodic task's first period; a motion solved later
    that cannot be followed stops the run with its diagnosis)."""
    R = reach_m(robot)
    for t in np.linspace(0.0, span_s, int(min(400, max(2, span_s / 1e-3)))):
        with np.errstate(all="ignore"):
            p = np.asarray(task(float(t)).p, float)
            d = float(np.linalg.norm(p))
        if not np.all(np.isfinite(p)) or not d <= R:
            shown = f"{d:.4g} m" if np.isfinite(d) else "not finite"
            raise ScenarioError(
                f"the desired {what} cannot be followed, it leaves the arm's reach: at t = {t:.4g} s its point is {shown} from the base, "
                f"and {robot.name} reaches at most {R:.4g} m; it must lie within the arm's reach (surface.center_m, task.radius_m)",
                source=source,
                field="task",
            )


#: step of the coarse preview of the desired motion the gain check looks along before the run
#: (chosen: 10 ms, ten times the paper's period: the posture moves at a few rad/s, so q_d is
#: within about 1e-4 rad of the run's; it costs a tenth of solving the motion itself)
PREVIEW_STEP_S = 0.01


def _check_gains(
    sc, robot, surface, desired, gains, T: float, source: str, preview, period: float | None
) -> None:
    """The gains against the sample period (coforce.control.margins), before the run along a
    coarse preview of the desired motion over its first period (at most 2 s), then along each
    chunk of the run's own motion beyond it as the run reaches it (a GainMarginError then stops
    the run with its diagnosis). ``preview(duration_s, dt_s)`` solves the coarse motion."""
    inertia = "robot.armature_kgm2" if sc.robot.urdf is not None else "robot.armature"
    ahead = min(desired.duration_s, period if period is not None else HORIZON_S, HORIZON_S)

    def check(traj, t0: float, t1: float, samples: int) -> None:
        check_gains(
            robot,
            surface,
            traj,
            gains,
            T,
            samples=samples,
            start_s=t0,
            horizon_s=max(t1 - t0, 0.0),
            inertia_field=inertia,
        )

    try:
        coarse = preview(ahead, max(T, PREVIEW_STEP_S)) if ahead > 0 else desired
        check(coarse, 0.0, ahead, SAMPLES)
    except GainMarginError as exc:
        raise ScenarioError(exc.message, source=source, field=exc.field) from None
    if hasattr(desired, "on_chunk") and (period is None or desired.duration_s > period):

        def along(t0: float, t1: float) -> None:
            if t1 > ahead:  # beyond the preview (a periodic motion repeats it)
                check(desired, max(t0, ahead), t1, 10)  # chosen: 10 instants per chunk

        desired.on_chunk = along


def initial_state(
    robot: Robot, plant: ConstrainedPlant, desired: Sampled, offset: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """q(0) = q_d(0) + Q·offset corrected onto φ = 0; q̇(0) = Q q̇_d(0) + J⁺p (so J_φ q̇ = p)."""
    d0 = desired.at(0.0)
    rt = robot.terms(robot.new_data(), d0.q, d0.dq, dynamics=False)
    check_surface(plant.surface, rt.p_WE, rt.J_v @ d0.dq, 0.0)  # a user's surface: one clear line
    st = constraint_terms(plant.surface, rt.p_WE, rt.J_v, rt.Jdot_v, d0.dq, 0.0)
    Jp, _ = pinv_and_rate(st.J_phi, st.Jdot_phi)
    tangent = offset - Jp @ (st.J_phi @ offset)  # Q·offset (A6)
    q0, dq0 = plant.project(0.0, d0.q + tangent, d0.dq, iterations=8)  # q̇(0) = Q q̇_d + J⁺p (A8, A9)
    phi, dphi = plant.residual(0.0, q0, dq0)
    if not (np.max(np.abs(phi)) <= 1e-10 and np.max(np.abs(dphi)) <= 1e-10):
        raise ConstraintError(
            f"cannot put the initial state on the surface (|phi| = {np.max(np.abs(phi)):.2g}, "
            f"|J_phi dq - p| = {np.max(np.abs(dphi)):.2g})"
        )
    return q0, dq0


def build(
    sc: Scenario,
    *,
    base_dir: Path | None = None,
    source: str = "scenario",
    robot: Robot | None = None,
    whole: bool = False,
) -> Setup:
    """Build every object of a run; semantic errors name the scenario field. ``robot``: use this
    model instead of the scenario's (e.g. the MuJoCo-compatible copy, coforce.sim.mujoco_plant).
    ``whole``: solve the whole desired motion now, in one chunk (a real-time run cannot wait
    for a chunk to be solved: a chunk of a redundant arm's resolved motion takes about 0.15 s)."""
    robot = robot if robot is not None else _robot(sc, base_dir, source)
    n = robot.n
    mode = sc.task.orientation
    dim = ORIENTATIONS[mode]  # the task's coordinates: tool pose, position and axis, position
    if n < dim:  # before the per-joint lists, whose lengths follow from it
        raise ScenarioError(
            f"{robot.name} has {n} joints, and a task with task.orientation = {mode!r} prescribes "
            f"{dim} coordinates; an arm needs at least {dim} joints for it"
            + (" (set task.orientation = 'free' for the tool position only)" if n >= 3 else ""),
            source=source,
            field="robot",
        )
    surface = _surface(sc, base_dir, source)
    m = surface.m
    Ks = _need_len(sc.gains.K_s, n, "gains.K_s", source, f"one per joint of {robot.name}")
    f_d = _need_len(sc.task.f_d_N, m, "task.f_d_N", source, "one per constraint")
    rest = MODELS[sc.robot.model].q_rest if sc.robot.model is not None else None
    guess = _need_len(
        sc.task.ik_guess_rad if sc.task.ik_guess_rad is not None else rest,
        n,
        "task.ik_guess_rad",
        source,
        f"one per joint of {robot.name}",
    )
    if sc.task.rest_posture_rad is not None:
        rest = _need_len(
            sc.task.rest_posture_rad,
            n,
            "task.rest_posture_rad",
            source,
            f"one per joint of {robot.name}",
        )
    else:
        rest = guess
    offset = _need_len(
        sc.initial.joint_offset_rad,
        n,
        "initial.joint_offset_rad",
        source,
        f"one per joint of {robot.name}",
    )
    T = sc.control.period_s
    task, period = _task(sc, surface, base_dir, source)
    f_of_t = _force_profile(sc, f_d)
    span = sc.scenario.duration_s if period is None else min(period, sc.scenario.duration_s)
    _check_reach(robot, task, span, source, _WHAT[sc.task.type])
    cover = (
        math.ceil(sc.scenario.duration_s / T - 1e-9) * T
    )  # the last control sample too, when T does not divide the duration
    if sc.sim.inner_loop == "compiled":  # before the desired motion, which takes it too
        try:
            arm_backend(robot, surface, "compiled")
        except ModelError as exc:
            raise ScenarioError(str(exc), source=source, field="sim.inner_loop") from None
    try:
        desired = joint_trajectory(
            robot,
            task,
            duration_s=max(cover, sc.scenario.duration_s),
            dt_s=T,
            q_guess=guess,
            f_d=f_of_t,
            orientation=mode,
            q_rest=np.asarray(rest, float),
            period_s=period if sc.task.f_profile is None else None,
            inner_loop=sc.sim.inner_loop,
            **({"chunk": 10**9} if whole else {}),
        )
    except (
        ModelError,
        np.linalg.LinAlgError,
    ) as exc:  # LinAlgError: the IK iteration blew up on a circle far out of reach
        if "limits" in str(exc):
            raise ScenarioError(str(exc), source=source, field="task.ik_guess_rad") from None
        raise ScenarioError(
            f"the desired {_WHAT[sc.task.type]} cannot be followed: {exc}; it must lie within the arm's reach",
            source=source,
            field="task",
        ) from None
    plant_robot, plant_surface = robot, surface
    if (
        sc.sim.plant_payload_kg > 0
    ):  # model error: the plant carries a mass the controller does not know
        plant_robot = robot.with_payload(sc.sim.plant_payload_kg, frame=robot.ee_frame)
    if (
        sc.sim.plant_amplitude_scale != 1.0
    ):  # model error: the surface moves otherwise than the controller believes
        import dataclasses

        if not hasattr(surface, "amplitude_rad"):
            raise ScenarioError(
                "sim.plant_amplitude_scale applies to a tilting plane only",
                source=source,
                field="sim.plant_amplitude_scale",
            )
        plant_surface = dataclasses.replace(
            surface, amplitude_rad=surface.amplitude_rad * sc.sim.plant_amplitude_scale
        )
    if sc.sim.inner_loop == "compiled":
        for arm, surf in ((plant_robot, plant_surface), (robot, surface)):
            try:
                arm_backend(arm, surf, "compiled")
            except ModelError as exc:
                raise ScenarioError(str(exc), source=source, field="sim.inner_loop") from None
    try:
        plant = ConstrainedPlant(
            plant_robot,
            plant_surface,
            PlantOptions(
                dt_s=sc.sim.dt_s,
                integrator=sc.sim.integrator,
                baumgarte_alpha_per_s=sc.sim.baumgarte_alpha_per_s,
                baumgarte_beta_per_s=sc.sim.baumgarte_beta_per_s,
                project=sc.sim.project,
                inner_loop=sc.sim.inner_loop,
            ),
        )
        q0, dq0 = initial_state(robot, plant, desired, offset)
        st = plant.prepare(0.0, q0, dq0)
    except (ConstraintError, NumericalError) as exc:
        raise ScenarioError(
            f"singular or infeasible start: {exc}; the start must be a finite state on the surface",
            source=source,
            field="initial",
        ) from None
    try:
        if sc.scenario.controller == "explicit":
            Kf = _need_len(sc.gains.K_f, m, "gains.K_f", source, "one per constraint")
            gains = ExplicitGains(
                gamma=sc.gains.gamma, K_s=tuple(Ks), lam=sc.gains.lam, K_f=tuple(Kf)
            )
            controller = ExplicitForceController(
                robot, surface, desired, gains, period_s=T, inner_loop=sc.sim.inner_loop
            )
        else:
            gains = ImplicitGains(gamma=sc.gains.gamma, K_s=tuple(Ks))
            controller = ImplicitForceController(
                robot, surface, desired, gains, period_s=T, inner_loop=sc.sim.inner_loop
            )
    except InvalidGain as exc:
        raise ScenarioError(str(exc), source=source, field="gains") from None
    if sc.control.gain_check:

        def preview(duration_s: float, dt_s: float):
            return joint_trajectory(
                robot,
                task,
                duration_s=duration_s,
                dt_s=dt_s,
                q_guess=guess,
                f_d=f_d,
                orientation=mode,
                q_rest=np.asarray(rest, float),
                chunk=10**9,
                q_start=desired.at(0.0).q,  # the run's own start (pink once, not twice)
                inner_loop=sc.sim.inner_loop,
            )

        try:
            _check_gains(sc, robot, surface, desired, gains, T, source, preview, period)
        except ModelError as exc:  # the coarse preview could not follow (the run would not)
            raise ScenarioError(str(exc), source=source, field="task") from None
    sensor = sc.sensor.force_sensor(period_s=T, seed=sc.scenario.seed)
    rt = robot.terms(robot.new_data(), q0, dq0)
    f0 = f_of_t(0.0) if callable(f_of_t) else f_d
    tau_init = rt.G - st.J.T @ f0  # chosen: static hold pressing with f_d(0) before t = 0
    return Setup(sc, robot, surface, desired, plant, controller, sensor, q0, dq0, tau_init)
