"""Scenarios with ``[sim] engine = "mujoco"``: the same controller against MuJoCo and against
coforce's plant, side by side (SPEC: the papers assume an exact model with rigid contact).

The run folder's ``trajectory.h5`` holds the MuJoCo run under the usual names (so the usual
metrics apply to it) and coforce's under ``ref_<name>``. ``metrics.json`` adds the cross-check:

- arm: ``crosscheck_max_joint_diff_rad`` (max over the run and the joints of |q_MuJoCo − q_coforce|),
  ``crosscheck_force_rms_diff_N`` (RMS difference of the contact force, both averaged over 10 ms,
  after the first 0.3 s), ``contact_open_fraction`` (share of samples after 0.3 s where MuJoCo's
  unilateral contact carries no force);
- planar load: ``crosscheck_max_load_diff_m`` (max |x_c difference|, translation) and
  ``crosscheck_force_rms_diff_N`` (over the robots' forces, after the first 0.1 s).

Why averaged, and why some open contacts: the controllers hold the tool *on* the surface with their
own motion loop, so MuJoCo's soft contact sits at nanometre penetrations and opens for single
samples, in bursts where the plate's angular acceleration |α̈| peaks (every 1 s). Seen on 3–5 % of
samples for both laws and for contact time constants from 0.5 to 10 ms; the joint motion agrees to
1e-5 rad and the force's 10 ms mean to about 0.5 N. A rigid contact (coforce's) cannot show this.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coforce.kinds.base import RunResult
from coforce.results.run_folder import RunFolder
from coforce.results.trajectory import Trajectory
from coforce.sim.grasp_simulate import GraspLog
from coforce.sim.loop import run_loop
from coforce.sim.mujoco_plant import MujocoArmPlant, MujocoGraspPlant
from coforce.sim.simulate import ArmLog

__all__ = ["run_mujoco_arm", "run_mujoco_grasp"]


def _avg(x: np.ndarray, w: int) -> np.ndarray:
    k = np.ones(w) / w
    return np.apply_along_axis(lambda c: np.convolve(c, k, mode="same"), 0, x)


def _merge(mj: dict, ref: Trajectory, t: np.ndarray, units: dict, attrs: dict) -> Trajectory:
    sig = dict(mj)
    un = dict(units)
    for k, v in ref.signals.items():
        sig[f"ref_{k}"] = v
        un[f"ref_{k}"] = ref.units.get(k, "") + " (coforce's plant)"
    return Trajectory(t, sig, un, attrs)


def _side_run(mj_plant, controller, log, ref_res):
    """The same controllers against MuJoCo for as many samples as coforce's reference run
    kept; returns (signals padded to that length, status, diagnosis, samples, wall time). A
    reference run that stopped early makes the side-by-side shorter, and says why."""
    K = len(ref_res.trajectory)
    T = controller.period_s
    res = run_loop(mj_plant, controller, duration_s=(K - 1) * T, log=log)
    sig = {}
    for k, v in res.trajectory.signals.items():
        sig[k] = np.full((K, *v.shape[1:]), np.nan)
        sig[k][: len(v)] = v
    status, diagnosis = res.status, res.diagnosis
    if ref_res.status != "complete":
        status, diagnosis = ref_res.status, f"coforce's reference run: {ref_res.diagnosis}"
    return sig, status, diagnosis, len(res.trajectory), res.wall_time_s


def _plot(pairs, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, len(pairs), figsize=(5 * len(pairs), 3.8), constrained_layout=True)
    for a, (name, t, y_mj, y_cf) in zip(np.atleast_1d(ax), pairs):
        a.plot(t, y_cf, lw=1.6, label="coforce (rigid)")
        a.plot(t, y_mj, lw=0.8, label="MuJoCo (soft)")
        a.set_title(name, fontsize=9)
        a.set_xlabel("t [s]")
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run_mujoco_arm(
    sc, raw: dict, *, out_dir: Path, figures: bool, base_dir: Path | None, source: str
) -> RunResult:
    from coforce.results.metrics import compute_metrics
    from coforce.scenarios.build import _robot, build
    from coforce.sim.mujoco_plant import ArmMujoco, mujoco_compatible
    from coforce.sim.simulate import simulate

    robot, notes = mujoco_compatible(_robot(sc, base_dir, source))
    setup = build(
        sc, base_dir=base_dir, source=source, robot=robot
    )  # both plants and the controller: the corrected model
    arm = ArmMujoco(
        robot,
        setup.surface,
        timestep_s=sc.sim.mujoco_timestep_s,
        solref=(sc.sim.contact_timeconst_s, sc.sim.contact_dampratio),
    )
    folder = RunFolder.create(out_dir, sc.name, scenario_raw=raw, seed=sc.scenario.seed)
    with folder.guard():
        ref_res = simulate(
            setup.plant,
            setup.controller,
            q0=setup.q0,
            dq0=setup.dq0,
            duration_s=sc.scenario.duration_s,
            desired=setup.desired,
            sensor=setup.sensor,
            tau_init=setup.tau_init,
        )
        ref = (
            ref_res.trajectory
        )  # a reference run that stopped early makes the side-by-side shorter, and says why
        T = setup.controller.period_s
        K = len(ref)
        mj_plant = MujocoArmPlant(
            arm, robot, setup.sensor, q0=setup.q0, dq0=setup.dq0, tau_init=setup.tau_init
        )
        log = ArmLog(setup.desired, m=1, n=robot.n, divergence_rad=sc.sim.divergence_rad)
        sig, status, diagnosis, logged, wall = _side_run(mj_plant, setup.controller, log, ref_res)
        units = {
            "q": "rad",
            "dq": "rad/s",
            "tau": "N*m",
            "q_d": "rad",
            "dq_d": "rad/s",
            "f": "N (MuJoCo force sensor, on the normal)",
            "f_d": "N",
            "f_meas": "N (after coforce's sensor model)",
            "phi": "m (tool point to surface)",
            "dF": "",
            "p_WE": "m",
            "V": "J",
        }
        tr = _merge(
            sig,
            ref,
            ref.t,
            units,
            {"scenario": sc.name, "engine": "mujoco", "inertia_notes": "; ".join(notes)},
        )
        if logged < K:
            tr = tr.truncated(logged)
        folder.write_trajectory(tr)
        metrics = (
            compute_metrics(Trajectory(tr.t, {k: tr[k] for k in sig}, {}, {}), wall_time_s=wall)
            if len(tr) >= 2
            else {}
        )
        late = tr.t > 0.3
        if late.sum() > 20:
            w = max(1, int(round(0.010 / T)))
            metrics.update(
                {
                    "crosscheck_max_joint_diff_rad": float(np.max(np.abs(tr["q"] - tr["ref_q"]))),
                    "crosscheck_force_rms_diff_N": float(
                        np.sqrt(
                            np.mean((_avg(tr["f"], w) - _avg(tr["ref_f_meas"], w))[late][w:-w] ** 2)
                        )
                    ),
                    "contact_open_fraction": float(np.mean(tr["f"][late, 0] < 0.05)),
                }
            )
        metrics["status"] = status
        folder.write_json("metrics.json", metrics)
        if figures and len(tr) >= 2:
            w = max(1, int(round(0.010 / T)))
            with folder.figures() as figdir:
                _plot(
                    [
                        ("joint 2 [rad]", tr.t, tr["q"][:, 1], tr["ref_q"][:, 1]),
                        ("joint 3 [rad]", tr.t, tr["q"][:, 2], tr["ref_q"][:, 2]),
                        (
                            "contact force, 10 ms average [N]",
                            tr.t,
                            _avg(tr["f"], w)[:, 0],
                            _avg(tr["ref_f_meas"], w)[:, 0],
                        ),
                    ],
                    figdir / "crosscheck.png",
                    f"{sc.name}: coforce's rigid plant and MuJoCo's soft contact, same controller",
                )
        folder.finish(status=status, diagnosis=diagnosis, wall_time_s=wall, extra={"notes": notes})
    return RunResult(
        sc.name, folder.path, folder.meta["status"], folder.meta["diagnosis"], metrics, sc
    )


def run_mujoco_grasp(setup, raw: dict, *, out_dir: Path, figures: bool) -> RunResult:
    from coforce.results.grasp_metrics import grasp_metrics
    from coforce.sim.grasp_simulate import simulate_grasp
    from coforce.sim.mujoco_plant import GraspMujoco

    sc = setup.scenario
    if sc.scenario.controller == "identify":
        from coforce.errors import ScenarioError

        raise ScenarioError(
            "the MuJoCo plant runs motion scenarios, not the identification", field="sim.engine"
        )
    g = (
        setup.grasp
    )  # the MuJoCo model is built before the run folder: a model MuJoCo refuses writes nothing
    mj = GraspMujoco(
        g,
        robot_mass_kg=sc.robots.mass_kg,
        load_mass_kg=sc.load.mass_kg,
        load_inertia_kgm2=sc.load.inertia_kgm2,
        damping=(sc.load.damping_N_s_m, sc.load.rot_damping_N_m_s),
        timestep_s=sc.sim.mujoco_timestep_s,
        solref=(sc.sim.contact_timeconst_s, sc.sim.contact_dampratio),
    )
    folder = RunFolder.create(out_dir, sc.name, scenario_raw=raw, seed=sc.scenario.seed)
    with folder.guard():
        ref_res = simulate_grasp(
            setup.plant,
            setup.controller,
            plan=setup.plan,
            duration_s=sc.scenario.duration_s,
            f_des=setup.f_des,
            clock_offsets_s=setup.offsets,
            sensor=setup.sensor,
            Kp=setup.Kp,
        )
        ref = ref_res.trajectory
        T = setup.controller.period_s
        K = len(ref)
        mj_plant = MujocoGraspPlant(
            mj,
            g,
            setup.sensor,
            xc0=ref["x_c"][0],
            F_init=setup.f_des,
            clock_offsets_s=setup.offsets,
        )
        log = GraspLog(setup.plan, f_des=setup.f_des, period_s=T, duration_s=(K - 1) * T)
        sig, status, diagnosis, logged, wall = _side_run(mj_plant, setup.controller, log, ref_res)
        tr = _merge(
            sig,
            ref,
            ref.t,
            {k: ref.units.get(k, "") for k in sig},
            {"scenario": sc.name, "engine": "mujoco"},
        )
        if logged < K:
            tr = tr.truncated(logged)
        folder.write_trajectory(tr)
        if len(tr) < 2:
            folder.write_json("metrics.json", {"status": status})
            folder.finish(status=status, diagnosis=diagnosis, wall_time_s=wall)
            return RunResult(
                sc.name,
                folder.path,
                folder.meta["status"],
                folder.meta["diagnosis"],
                {"status": status},
                sc,
            )
        metrics = grasp_metrics(
            Trajectory(tr.t, {k: tr[k] for k in sig}, {}, {}),
            grasp=g,
            Kp=setup.Kp,
            kI=setup.kI,
            damping_N_s_m=sc.load.damping_N_s_m,
            wall_time_s=wall,
            integral_law=sc.scenario.controller == "decentralized" and sc.task.type == "trapezoid",
        )
        late = tr.t > 0.1
        metrics.update(
            {
                "crosscheck_max_load_diff_m": float(
                    np.max(np.abs(tr["x_c"][:, 1:3] - tr["ref_x_c"][:, 1:3]))
                ),
                "crosscheck_force_rms_diff_N": float(
                    np.sqrt(np.mean((tr["f"] - tr["ref_f"])[late] ** 2))
                )
                if late.any()
                else None,
                "status": status,
            }
        )
        folder.write_json("metrics.json", metrics)
        if figures:
            with folder.figures() as figdir:
                _plot(
                    [
                        ("load x [m]", tr.t, tr["x_c"][:, 1], tr["ref_x_c"][:, 1]),
                        ("load y [m]", tr.t, tr["x_c"][:, 2], tr["ref_x_c"][:, 2]),
                        ("robot 1's force, x [N]", tr.t, tr["f"][:, 0], tr["ref_f"][:, 0]),
                    ],
                    figdir / "crosscheck.png",
                    f"{sc.name}: coforce's rigid grasp and MuJoCo's soft welds, same controllers",
                )
        folder.finish(status=status, diagnosis=diagnosis, wall_time_s=wall)
    return RunResult(
        sc.name, folder.path, folder.meta["status"], folder.meta["diagnosis"], metrics, sc
    )
