"""The steps of kind "rigid-grasp" (N robots rigidly holding a planar load) for the one pipeline
(coforce.kinds.pipeline): build, execute (the motion run or the squeeze identification),
metrics, figures, and the MuJoCo cross-check of a scenario with ``[sim] engine = "mujoco"``."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from coforce.errors import ScenarioError
from coforce.identify.squeeze import identify_squeeze, squeeze_setpoint
from coforce.kernels import inner_loop_of
from coforce.kinds.base import Outcome
from coforce.kinds.crosscheck import CrossCheck
from coforce.kinds.rigid_grasp.build import GraspSetup, build_grasp
from coforce.kinds.rigid_grasp.metrics import grasp_metrics, identification_metrics
from coforce.results.trajectory import Trajectory
from coforce.sim.grasp_simulate import GraspLog, simulate_grasp

__all__ = [
    "build_rigid_grasp",
    "execute_grasp",
    "grasp_run_metrics",
    "grasp_figures",
    "grasp_controllers",
    "B21_N",
]

#: the paper's force setpoint (B21), stacked [f_1ˣ f_1ʸ f_2ˣ …] [N]
B21_N = np.array([-20.92, -6.51, 16.12, -14.93, 4.89, 21.35])


def build_rigid_grasp(sc, *, path: Path, source: str) -> GraspSetup | CrossCheck:
    setup = build_grasp(sc, source=source)
    if sc.sim.engine == "mujoco":  # the independent plant, side by side with coforce's
        return _crosscheck(setup, source=source)
    return setup


def grasp_controllers(setup, *, source: str) -> list:
    from coforce.control.rigid_grasp import RobotBank

    if isinstance(setup, CrossCheck):
        raise ScenarioError(
            "the MuJoCo cross-check runs in one process; run it with `coforce run`",
            source=source,
            field="sim.engine",
        )
    if not isinstance(setup.controller, RobotBank):
        why = (
            "squeeze identification is a supervisor's procedure"
            if setup.controller is None
            else "the centralized law needs every robot's force in one place"
        )
        raise ScenarioError(
            f"cannot run one process per robot: {why}", source=source, field="scenario.controller"
        )
    return list(setup.controller.controllers)


def _remote(setup: GraspSetup, remote):
    """The bank's laws in other processes; the logged desired states computed here, from the
    shared plan, as the bank does."""
    from coforce.control.rigid_grasp import desired_robot_states
    from coforce.signals import StackedMeasurements

    bank = setup.controller

    def local_info(ys):
        x_des, v_des = desired_robot_states(bank.plan, bank.r, StackedMeasurements.stack(ys).t)
        return {"x_des": x_des, "v_des": v_des}

    return remote.wrap(bank, local_info=local_info)


#: the signals with the robots stacked along the last axis, and each robot's columns
_PLANAR = ("x", "y")
GRASP_COLUMNS = {
    **{k: _PLANAR for k in ("x", "x_des", "F", "f", "f_meas", "f_des")},
    "contact_angle_deg": ("contact_angle_deg",),
}
IDENTIFICATION_COLUMNS = {k: _PLANAR for k in ("g", "x_des", "x_star")}


def _simulate(setup: GraspSetup, controller, **limits):
    res = simulate_grasp(
        setup.plant,
        controller,
        plan=setup.plan,
        duration_s=setup.scenario.scenario.duration_s,
        f_des=setup.f_des,
        clock_offsets_s=setup.offsets,
        sensor=setup.sensor,
        Kp=setup.Kp,
        **limits,
    )
    res.trajectory.name_stacked({k: [c] * setup.grasp.n for k, c in GRASP_COLUMNS.items()})
    return res


def execute_grasp(setup: GraspSetup, *, remote=None) -> Outcome:
    sc = setup.scenario
    if sc.scenario.controller == "identify":
        return _identification(setup)
    controller = setup.controller if remote is None else _remote(setup, remote)
    res = _simulate(
        setup,
        controller,
        divergence_m=sc.sim.divergence_m,
        max_force_N=sc.sim.max_force_N,
        max_rotation_rad=sc.sim.max_rotation_rad,
    )
    res.trajectory.attrs.update(
        {
            "scenario": sc.name,
            "controller": sc.scenario.controller,
            "force_logging": "f: true contact force after the update of the sample; f_meas: sensor, before it",
            "squeeze_sign": "f_i · n_i > 0 squeezes; n_i is the inward normal from the grasp point to the load centre",
        }
    )
    meta = {"notes": setup.notes, "inner_loop": inner_loop_of(setup.plant, setup.controller)}
    if (
        setup.goal_setpoint_outside_N is not None
    ):  # finding 5: a turned goal, a world-fixed setpoint
        meta["goal_setpoint_outside_squeeze_N"] = setup.goal_setpoint_outside_N
    return Outcome.of(res, meta=meta)


def _motion_metrics(setup: GraspSetup, tr: Trajectory, wall_time_s: float) -> dict:
    sc = setup.scenario
    return grasp_metrics(
        tr,
        grasp=setup.grasp,
        Kp=setup.Kp,
        kI=setup.kI,
        damping_N_s_m=sc.load.damping_N_s_m,
        wall_time_s=wall_time_s,
        integral_law=sc.scenario.controller == "decentralized" and sc.task.type == "trapezoid",
    )


def grasp_run_metrics(setup: GraspSetup, out: Outcome) -> dict:
    sc = setup.scenario
    if sc.scenario.controller == "identify":
        return _identification_metrics(setup, out.data, out.wall_time_s)
    metrics = _motion_metrics(setup, out.trajectory, out.wall_time_s)
    if sc.force is not None:
        f_raw = np.asarray(sc.force.f_d_N, float)
        metrics["setpoint_residual_N"] = float(np.linalg.norm(setup.grasp.A(0.0).T @ f_raw))
    return metrics


def grasp_figures(setup: GraspSetup, out: Outcome, figdir: Path) -> None:
    from coforce.kinds.rigid_grasp.figures import plot_grasp_run, plot_singular_values

    sc = setup.scenario
    if sc.scenario.controller == "identify":
        plot_singular_values(
            out.data.singular_values,
            figdir / "singular_values.png",
            title=f"{sc.name}: setpoint noise σ = {sc.identify.setpoint_noise_m:g} m, N = {setup.grasp.n}",
            true_dim=setup.grasp.squeeze_dim,
        )
    else:
        plot_grasp_run(out.trajectory, figdir, name=sc.name, load_radius_m=sc.load.radius_m)


# --------------------------------------------------------------------------- identification
def _identification(setup: GraspSetup) -> Outcome:
    """The squeeze identification (Prop. 2): the trajectory's ``t`` is the experiment number."""
    sc = setup.scenario
    idn = sc.identify
    t0 = time.perf_counter()
    ident = identify_squeeze(
        setup.plant,
        setup.Kp,
        setup.Kd,
        experiments=idn.experiments,
        setpoint_noise_m=idn.setpoint_noise_m,
        measurement_noise_m=idn.measurement_noise_m,
        settle_s=idn.settle_s,
        period_s=sc.control.period_s,
        seed=sc.scenario.seed,
        rel_tol=idn.rel_tol,
    )
    wall = time.perf_counter() - t0
    K = ident.g.shape[0]
    sig = {
        "g": ident.g,
        "x_des": ident.x_des,
        "x_star": ident.x_star,
        "theta_star": ident.theta_star,
        "singular_values": ident.singular_values,
        "dims": ident.dims.astype(float),
    }
    units = {
        "g": "N (K_p (x* − x_des))",
        "x_des": "m",
        "x_star": "m",
        "theta_star": "rad",
        "singular_values": "N",
        "dims": "estimated dim N(Aᵀ) after k experiments",
    }
    tr = Trajectory(
        np.arange(1, K + 1, dtype=float),
        sig,
        units,
        {"scenario": sc.name, "t_is": "experiment number (1..K)"},
    ).name_stacked({k: [c] * setup.grasp.n for k, c in IDENTIFICATION_COLUMNS.items()})
    return Outcome(
        tr,  # the experiments done, also when stopped early
        ident.status,
        ident.diagnosis,
        wall,
        meta={"experiments": K, "experiments_planned": idn.experiments},
        min_samples=1,
        simulated=False,
        data=ident,
    )


def _identification_metrics(setup: GraspSetup, ident, wall_time_s: float) -> dict:
    n = setup.grasp.n
    helper = None
    if ident.dim >= 1:
        helper = squeeze_setpoint(
            ident.basis,
            float(np.mean(np.linalg.norm(B21_N.reshape(-1, 2), axis=1))) if n == 3 else 20.0,
            setup.grasp.positions(np.zeros(3)),
        )
    return identification_metrics(
        ident,
        grasp=setup.grasp,
        f_b21=B21_N if n == 3 else None,
        identified_setpoint=helper,
        wall_time_s=wall_time_s,
    )


# ------------------------------------------------------------------------- MuJoCo cross-check
def _crosscheck(setup: GraspSetup, *, source: str) -> CrossCheck:
    """The grasp against MuJoCo's soft welds. ``metrics.json`` adds
    ``crosscheck_max_load_diff_m`` (max |x_c difference|, translation) and
    ``crosscheck_force_rms_diff_N`` (over the robots' forces, after the first 0.1 s)."""
    from coforce.sim.mujoco_plant import GraspMujoco, MujocoGraspPlant

    sc = setup.scenario
    if sc.scenario.controller == "identify":
        raise ScenarioError(
            "the MuJoCo plant runs motion scenarios, not the identification",
            source=source,
            field="sim.engine",
        )
    g = setup.grasp
    mj = GraspMujoco(  # built before the run folder: a model MuJoCo refuses writes nothing
        g,
        robot_mass_kg=sc.robots.mass_kg,
        load_mass_kg=sc.load.mass_kg,
        load_inertia_kgm2=sc.load.inertia_kgm2,
        damping=(sc.load.damping_N_s_m, sc.load.rot_damping_N_m_s),
        timestep_s=sc.sim.mujoco_timestep_s,
        solref=(sc.sim.contact_timeconst_s, sc.sim.contact_dampratio),
    )
    T = setup.controller.period_s

    def metrics_of(mj_tr, tr, wall_time_s) -> dict:
        metrics = _motion_metrics(setup, mj_tr, wall_time_s)
        late = tr.t > 0.1
        metrics["crosscheck_max_load_diff_m"] = float(
            np.max(np.abs(tr["x_c"][:, 1:3] - tr["ref_x_c"][:, 1:3]))
        )
        metrics["crosscheck_force_rms_diff_N"] = (
            float(np.sqrt(np.mean((tr["f"] - tr["ref_f"])[late] ** 2))) if late.any() else None
        )
        return metrics

    def pairs(tr) -> list:
        return [
            ("load x [m]", tr.t, tr["x_c"][:, 1], tr["ref_x_c"][:, 1]),
            ("load y [m]", tr.t, tr["x_c"][:, 2], tr["ref_x_c"][:, 2]),
            ("robot 1's force, x [N]", tr.t, tr["f"][:, 0], tr["ref_f"][:, 0]),
        ]

    return CrossCheck(
        setup=setup,
        reference=lambda: _simulate(
            setup, setup.controller, max_rotation_rad=sc.sim.max_rotation_rad
        ),
        mujoco=MujocoGraspPlant(
            mj,
            g,
            setup.sensor,
            xc0=setup.plan.at(0.0)[0],  # where coforce's run starts (simulate_grasp's default)
            F_init=setup.f_des,
            clock_offsets_s=setup.offsets,
        ),
        controllers=setup.controller,
        log=lambda duration_s: GraspLog(
            setup.plan,
            f_des=setup.f_des,
            period_s=T,
            duration_s=duration_s,
            max_rotation_rad=sc.sim.max_rotation_rad,
        ),
        metrics_of=metrics_of,
        pairs=pairs,
        title=f"{sc.name}: coforce's rigid grasp and MuJoCo's soft welds, same controllers",
        attrs={"scenario": sc.name},
        meta={"inner_loop": inner_loop_of(setup.plant, setup.controller)},
    )
