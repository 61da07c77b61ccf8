"""The steps of kind "liu-arimoto" (one arm on a moving surface, Liu & Arimoto's laws) for the
one pipeline (coforce.kinds.pipeline): build, execute, metrics, figures, and the MuJoCo
cross-check of a scenario with ``[sim] engine = "mujoco"``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coforce.errors import ScenarioError
from coforce.kernels import inner_loop_of
from coforce.kinds.base import Outcome
from coforce.kinds.crosscheck import CrossCheck, moving_average
from coforce.kinds.liu_arimoto.build import Setup, _robot, build
from coforce.kinds.liu_arimoto.franka import (
    FrankaSetup,
    _execute_franka,
    _franka,
    franka_metrics,
)
from coforce.results.metrics import compute_metrics
from coforce.sim.simulate import ArmLog, simulate

__all__ = [
    "build_liu_arimoto",
    "execute_liu_arimoto",
    "liu_arimoto_metrics",
    "liu_arimoto_figures",
    "liu_arimoto_controllers",
]


def build_liu_arimoto(sc, *, path: Path, source: str) -> Setup | CrossCheck | FrankaSetup:
    """The built experiment, its MuJoCo cross-check (both plants built, the model corrected
    for MuJoCo first), or its run on a Franka (the robot's processes start in execute)."""
    if sc.sim.engine == "mujoco":
        return _crosscheck(sc, base_dir=path.parent, source=source)
    if sc.sim.engine == "franka":
        return _franka(sc, base_dir=path.parent, source=source)
    return build(sc, base_dir=path.parent, source=source)


def liu_arimoto_controllers(setup, *, source: str) -> list:
    if not isinstance(setup, Setup):
        what = (
            "a Franka run starts its own processes"
            if isinstance(setup, FrankaSetup)
            else ("the MuJoCo cross-check runs in one process")
        )
        raise ScenarioError(
            f"{what}; run it with `coforce run`",
            source=source,
            field="sim.engine",
        )
    return [setup.controller]


def _simulate(setup: Setup, controller, **limits):
    return simulate(
        setup.plant,
        controller,
        q0=setup.q0,
        dq0=setup.dq0,
        duration_s=setup.scenario.scenario.duration_s,
        desired=setup.desired,
        sensor=setup.sensor,
        tau_init=setup.tau_init,
        **limits,
    )


def execute_liu_arimoto(setup: Setup, *, remote=None) -> Outcome:
    if isinstance(setup, FrankaSetup):
        return _execute_franka(setup)
    sc = setup.scenario
    controller = setup.controller if remote is None else remote.wrap(setup.controller)
    res = _simulate(
        setup, controller, divergence_rad=sc.sim.divergence_rad, max_force_N=sc.sim.max_force_N
    )
    res.trajectory.attrs.update(
        {
            "scenario": sc.name,
            "controller": sc.scenario.controller,
            "force_logging": "f: true force after the torque update of the sample; f_meas: sensor, before it",
        }
    )
    out = Outcome.of(res)
    out.meta["inner_loop"] = inner_loop_of(setup.plant, setup.controller)
    return out


def liu_arimoto_metrics(setup: Setup, out: Outcome) -> dict:
    if isinstance(setup, FrankaSetup):
        return franka_metrics(setup, out)
    return compute_metrics(out.trajectory, wall_time_s=out.wall_time_s)


def liu_arimoto_figures(setup: Setup, out: Outcome, figdir: Path) -> None:
    from coforce.kinds.liu_arimoto.figures import plot_franka, plot_run

    if isinstance(setup, FrankaSetup):
        plot_franka(out.trajectory, figdir, name=setup.setup.scenario.name)
        return
    plot_run(out.trajectory, figdir, name=setup.scenario.name)


# ------------------------------------------------------------------------- MuJoCo cross-check
#: the MuJoCo signals' units
_MJ_UNITS = {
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


def _crosscheck(sc, *, base_dir: Path | None, source: str) -> CrossCheck:
    """The arm on the surface against MuJoCo's soft contact. ``metrics.json`` adds
    ``crosscheck_max_joint_diff_rad`` (max over the run and the joints of |q_MuJoCo − q_coforce|),
    ``crosscheck_force_rms_diff_N`` (RMS difference of the contact force, both averaged over
    10 ms, after the first 0.3 s) and ``contact_open_fraction`` (share of samples after 0.3 s
    where MuJoCo's unilateral contact carries no force).

    Why averaged, and why some open contacts: the controllers hold the tool *on* the surface
    with their own motion loop, so MuJoCo's soft contact sits at nanometre penetrations and
    opens for single samples, in bursts where the plate's angular acceleration |α̈| peaks
    (every 1 s). Seen on 3–5 % of samples for both laws and for contact time constants from
    0.5 to 10 ms; the joint motion agrees to 1e-5 rad and the force's 10 ms mean to about
    0.5 N. A rigid contact (coforce's) cannot show this.
    """
    from coforce.sim.mujoco_plant import ArmMujoco, MujocoArmPlant, mujoco_compatible

    robot, notes = mujoco_compatible(_robot(sc, base_dir, source))
    setup = build(sc, base_dir=base_dir, source=source, robot=robot)  # the corrected model
    arm = ArmMujoco(
        robot,
        setup.surface,
        timestep_s=sc.sim.mujoco_timestep_s,
        solref=(sc.sim.contact_timeconst_s, sc.sim.contact_dampratio),
    )
    T = setup.controller.period_s
    w = max(1, int(round(0.010 / T)))  # samples in 10 ms

    def metrics_of(mj, tr, wall_time_s) -> dict:
        metrics = compute_metrics(mj, wall_time_s=wall_time_s)
        late = tr.t > 0.3
        if late.sum() > 20:
            df = moving_average(tr["f"], w) - moving_average(tr["ref_f_meas"], w)
            metrics.update(
                {
                    "crosscheck_max_joint_diff_rad": float(np.max(np.abs(tr["q"] - tr["ref_q"]))),
                    "crosscheck_force_rms_diff_N": float(np.sqrt(np.mean(df[late][w:-w] ** 2))),
                    "contact_open_fraction": float(np.mean(tr["f"][late, 0] < 0.05)),
                }
            )
        return metrics

    def pairs(tr) -> list:
        return [
            ("joint 2 [rad]", tr.t, tr["q"][:, 1], tr["ref_q"][:, 1]),
            ("joint 3 [rad]", tr.t, tr["q"][:, 2], tr["ref_q"][:, 2]),
            (
                "contact force, 10 ms average [N]",
                tr.t,
                moving_average(tr["f"], w)[:, 0],
                moving_average(tr["ref_f_meas"], w)[:, 0],
            ),
        ]

    return CrossCheck(
        setup=setup,
        reference=lambda: _simulate(setup, setup.controller),
        mujoco=MujocoArmPlant(
            arm, robot, setup.sensor, q0=setup.q0, dq0=setup.dq0, tau_init=setup.tau_init
        ),
        controllers=setup.controller,
        log=lambda duration_s: ArmLog(
            setup.desired, m=1, n=robot.n, divergence_rad=sc.sim.divergence_rad
        ),
        metrics_of=metrics_of,
        pairs=pairs,
        title=f"{sc.name}: coforce's rigid plant and MuJoCo's soft contact, same controller",
        units=_MJ_UNITS,
        attrs={"scenario": sc.name, "inertia_notes": "; ".join(notes)},
        meta={"notes": notes, "inner_loop": inner_loop_of(setup.plant, setup.controller)},
    )
