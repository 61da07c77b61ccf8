"""Explicit force control (Liu & Arimoto, A19–A22) of a user's own arm on a user's own surface.

Everything is built with the library API, no scenario file: a made-up 3-joint arm from
``assets/rrr_arm.urdf`` presses its tip with f_d = 5 N on a sphere whose centre moves up
and down, while the tip traces a horizontal circle on the sphere's upper cap.

    python examples/explicit_on_sphere.py [--duration 2.0] [--out DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from coforce.control.liu_arimoto import ExplicitForceController, ExplicitGains
from coforce.kinds.liu_arimoto.build import initial_state
from coforce.models.robot import Robot
from coforce.models.surfaces import MovingSphere
from coforce.results.metrics import compute_metrics
from coforce.sim.plant import ConstrainedPlant, PlantOptions
from coforce.sim.simulate import simulate
from coforce.trajectories.tasks import TaskSample, joint_trajectory

URDF = Path(__file__).resolve().parent / "assets" / "rrr_arm.urdf"
PERIOD_S = 1e-3  # controller sample time (also the integrator step below)
F_D = np.array([5.0])  # desired normal force [N]; f > 0: the sphere pushes the tip outwards


def cap_circle(sphere: MovingSphere, *, colatitude_rad: float, omega_rad_s: float):
    """Task: a circle of latitude on the moving sphere, p(t) = c(t) + R·u(ψ), ψ = Ω t, with
    u = (sin θ0 cos ψ, sin θ0 sin ψ, cos θ0) a unit vector, so ‖p − c‖ = R, i.e. φ = 0, for
    every t. Velocity and acceleration are the exact derivatives (ċ + R u̇, c̈ + R ü)."""
    c0, a, w = np.asarray(sphere.center), np.asarray(sphere.amplitude_m), sphere.omega_rad_s
    R, st, ct, W = sphere.radius_m, np.sin(colatitude_rad), np.cos(colatitude_rad), omega_rad_s

    def task(t: float) -> TaskSample:
        c, dc, ddc = c0 + a * np.sin(w * t), a * w * np.cos(w * t), -a * w * w * np.sin(w * t)
        sp, cp = np.sin(W * t), np.cos(W * t)
        u = np.array([st * cp, st * sp, ct])
        du = W * st * np.array([-sp, cp, 0.0])
        ddu = -W * W * st * np.array([cp, sp, 0.0])
        return TaskSample(
            p=c + R * u, v=dc + R * du, a=ddc + R * ddu
        )  # no R/w/dw: position-only task

    return task


def main(duration_s: float = 2.0, out: Path | None = None) -> dict:
    # 1. The arm. Small reflected motor inertias (armature) on the diagonal of H [kg m²].
    robot = Robot.from_urdf(URDF, "tip", armature=[0.02, 0.02, 0.01])

    # 2. The surface: radius 0.12 m, centre (0.40, 0, 0.05) m oscillating ±3 cm in z at 0.5 Hz.
    #    The cap's circle stays 0.36–0.49 m from the shoulder (at (0, 0, 0.3)): well inside the
    #    0.6 m reach and away from the stretched-arm and folded-elbow singularities
    #    (smallest singular value of J_v along the path: 0.15 m).
    sphere = MovingSphere(
        center=(0.40, 0.0, 0.05), radius_m=0.12, amplitude_m=(0.0, 0.0, 0.03), omega_rad_s=np.pi
    )

    # 3. The task: colatitude 0.6 rad (circle radius 0.068 m), one turn every 2 s.
    task = cap_circle(sphere, colatitude_rad=0.6, omega_rad_s=np.pi)
    for t in np.linspace(0.0, duration_s, 7):  # the task really lies on the moving surface
        assert abs(sphere.phi(task(t).p, t)[0]) < 1e-12

    # 4. Joint-space desired trajectory (3 joints, 3-D task: square, solved by IK on the grid).
    #    q_guess picks the elbow-up branch (shoulder slightly raised, elbow bent downwards).
    desired = joint_trajectory(
        robot,
        task,
        duration_s=duration_s,
        dt_s=PERIOD_S,
        q_guess=np.array([0.0, -0.3, 1.2]),
        f_d=F_D,
    )

    # 5. Plant (same model as the controller: no model error) and an initial state off the
    #    desired one by a small joint error, projected onto the surface's tangent space.
    plant = ConstrainedPlant(robot, sphere, PlantOptions(dt_s=PERIOD_S, integrator="rk4"))
    q0, dq0 = initial_state(robot, plant, desired, np.array([0.04, -0.03, 0.05]))

    # 6. Before t = 0 the held torque is the static hold G(q0) − J_φᵀ f_d (as scenarios do).
    tau_init = robot.terms(robot.new_data(), q0, dq0).G - plant.prepare(0.0, q0, dq0).J.T @ F_D

    # 7. Gains. gamma = 5 /s: the tangential joint error decays like e^(−5t) once s ≈ 0.
    #    K_s ≈ 10·H_ii per joint (H_ii ≈ 0.16–0.23, 0.16–0.23, 0.04 kg m²) makes s itself settle in ~0.1 s,
    #    while K_s·T/H stays ≪ 1 so the 1 ms zero-order hold is harmless.
    #    lam = 0.01 (small, Remark 4 of the paper); K_f = 100: ΔF decays at ≈ K_f·D/(D + λ) ≈ K_f
    #    per second (D = J_φ H⁻¹ J_φᵀ ≈ 0.5–2 /kg ≫ λ), i.e. the force error settles in a few tens of ms.
    gains = ExplicitGains(gamma=5.0, K_s=(2.0, 2.0, 0.5), lam=0.01, K_f=(100.0,))
    controller = ExplicitForceController(robot, sphere, desired, gains, period_s=PERIOD_S)

    # 8. Close the loop.
    res = simulate(
        plant, controller, q0=q0, dq0=dq0, duration_s=duration_s, desired=desired, tau_init=tau_init
    )
    if not res.ok:
        raise RuntimeError(f"simulation {res.status}: {res.diagnosis}")
    metrics = compute_metrics(res.trajectory, wall_time_s=res.wall_time_s)
    metrics["status"] = res.status

    for key in (
        "initial_joint_error_rad",
        "final_joint_error_rad",
        "initial_force_error_N",
        "final_force_error_N",
        "max_constraint_residual",
        "min_contact_force_N",
        "realtime_factor",
    ):
        print(f"{key:26s} {metrics[key]:.3g}")
    if out is not None:
        # matplotlib only when a figure is wanted
        from coforce.kinds.liu_arimoto.figures import plot_run

        for path in plot_run(res.trajectory, Path(out), name="rrr_arm on a moving sphere"):
            print(f"figure: {path}")
    return metrics


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=2.0, help="simulated time [s]")
    ap.add_argument("--out", type=Path, default=None, help="folder for the overview figure")
    args = ap.parse_args()
    main(args.duration, args.out)
