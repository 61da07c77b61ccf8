"""Run one rigid-grasp scenario (SPEC Part B) into its run folder; the same folder contract
as the arm scenarios (coforce.kinds.pipeline)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from coforce.identify.squeeze import identify_squeeze, squeeze_setpoint
from coforce.kinds.base import RunResult
from coforce.report.grasp_plots import plot_grasp_run, plot_singular_values
from coforce.results.grasp_metrics import grasp_metrics, identification_metrics
from coforce.results.run_folder import RunFolder
from coforce.results.trajectory import Trajectory
from coforce.scenarios.grasp_build import GraspSetup
from coforce.sim.grasp_simulate import simulate_grasp
from coforce.sim.guards import guard_meta

__all__ = ["run_grasp", "B21_N"]

#: the paper's force setpoint (B21), stacked [f_1ˣ f_1ʸ f_2ˣ …] [N]
B21_N = np.array([-20.92, -6.51, 16.12, -14.93, 4.89, 21.35])


def run_grasp(
    setup: GraspSetup, raw: dict, *, out_dir: Path, figures: bool, build_s: float
) -> RunResult:
    sc = setup.scenario
    folder = RunFolder.create(out_dir, sc.name, scenario_raw=raw, seed=sc.scenario.seed)
    with folder.guard():
        return _run(setup, folder, figures=figures, build_s=build_s)


def _run(setup: GraspSetup, folder: RunFolder, *, figures: bool, build_s: float) -> RunResult:
    sc = setup.scenario
    if sc.scenario.controller == "identify":
        return _run_identification(setup, folder, figures=figures, build_s=build_s)
    res = simulate_grasp(
        setup.plant,
        setup.controller,
        plan=setup.plan,
        duration_s=sc.scenario.duration_s,
        f_des=setup.f_des,
        clock_offsets_s=setup.offsets,
        sensor=setup.sensor,
        Kp=setup.Kp,
        divergence_m=sc.sim.divergence_m,
        max_force_N=sc.sim.max_force_N,
    )
    tr = res.trajectory
    tr.attrs.update(
        {
            "scenario": sc.name,
            "controller": sc.scenario.controller,
            "force_logging": "f: true contact force after the update of the sample; f_meas: sensor, before it",
            "squeeze_sign": "f_i · n_i > 0 squeezes; n_i is the inward normal from the grasp point to the load centre",
        }
    )
    folder.write_trajectory(tr)
    metrics = {}
    if len(tr) >= 2:
        metrics = grasp_metrics(
            tr,
            grasp=setup.grasp,
            Kp=setup.Kp,
            kI=setup.kI,
            damping_N_s_m=sc.load.damping_N_s_m,
            wall_time_s=res.wall_time_s,
            integral_law=sc.scenario.controller == "decentralized" and sc.task.type == "trapezoid",
        )
        f_raw = np.asarray(sc.force.f_d_N, float) if sc.force is not None else None
        if f_raw is not None:
            metrics["setpoint_residual_N"] = float(np.linalg.norm(setup.grasp.A(0.0).T @ f_raw))
    metrics["status"] = res.status
    folder.write_json("metrics.json", metrics)
    if figures and len(tr) >= 2:
        with folder.figures() as figdir:
            plot_grasp_run(tr, figdir, name=sc.name, load_radius_m=sc.load.radius_m)
    folder.finish(
        status=res.status,
        diagnosis=res.diagnosis,
        wall_time_s=res.wall_time_s,
        extra={
            "build_time_s": build_s,
            "simulated_s": float(tr.t[-1]) if len(tr) else 0.0,
            "notes": setup.notes,
            **guard_meta(res.guards),
        },
    )
    return RunResult(
        sc.name, folder.path, folder.meta["status"], folder.meta["diagnosis"], metrics, sc
    )


def _run_identification(
    setup: GraspSetup, folder: RunFolder, *, figures: bool, build_s: float
) -> RunResult:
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
    )
    folder.write_trajectory(tr)  # the experiments done, also when stopped early
    metrics = {}
    if K:
        n = setup.grasp.n
        helper = None
        if ident.dim >= 1:
            helper = squeeze_setpoint(
                ident.basis,
                float(np.mean(np.linalg.norm(B21_N.reshape(-1, 2), axis=1))) if n == 3 else 20.0,
                setup.grasp.positions(np.zeros(3)),
            )
        metrics = identification_metrics(
            ident,
            grasp=setup.grasp,
            f_b21=B21_N if n == 3 else None,
            identified_setpoint=helper,
            wall_time_s=wall,
        )
    metrics["status"] = ident.status
    folder.write_json("metrics.json", metrics)
    if figures and K:
        with folder.figures() as figdir:
            plot_singular_values(
                ident.singular_values,
                figdir / "singular_values.png",
                title=f"{sc.name}: setpoint noise σ = {idn.setpoint_noise_m:g} m, N = {setup.grasp.n}",
                true_dim=setup.grasp.squeeze_dim,
            )
    folder.finish(
        status=ident.status,
        diagnosis=ident.diagnosis,
        wall_time_s=wall,
        extra={"build_time_s": build_s, "experiments": K, "experiments_planned": idn.experiments},
    )
    return RunResult(
        sc.name, folder.path, folder.meta["status"], folder.meta["diagnosis"], metrics, sc
    )
