"""Build and run a cooperation scenario (Liu & Arimoto 1996, Sec. 6) into the usual run folder.

Datasets of ``trajectory.h5``: the arms' joint signals are stacked along the last axis in arm
order (``q`` is (K, Σ N_i); arm i occupies columns sum(N_0..N_{i−1}) … + N_i), ``f``/``f_d``/
``phi``/``sum_dP`` are (K, M) with the constrained rows of each pair (arm j relative to arm 0)
in order, ``V`` (K,) is (A36) summed over arms and ``s_norm`` (K,) is ‖(s_1, …, s_L)‖.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from coforce.control.cooperation import (
    CooperationGains,
    CooperativeArmController,
    chain_backend,
    check_equal_gains,
)
from coforce.control.liu_arimoto import InvalidGain
from coforce.errors import CoforceError, ModelError, ScenarioError
from coforce.kinds.base import Outcome
from coforce.kinds.cooperation.plans import cooperative_plans
from coforce.kinds.cooperation.schema import CoopScenario
from coforce.models.robot import Robot, reach_m
from coforce.models.scene import joint_names
from coforce.models.zoo import load_model
from coforce.results.figures import save_figure
from coforce.results.metrics import decay_rate
from coforce.sim.cooperation_simulate import simulate_cooperation
from coforce.sim.multiarm import ClosedChain, Mount, MultiArmPlant

__all__ = [
    "CoopSetup",
    "build_cooperation",
    "build_coop_setup",
    "execute_cooperation",
    "coop_metrics",
    "coop_run_metrics",
    "coop_figures",
    "coop_controllers",
]


def _path(sc: CoopScenario):
    R, w = sc.path.radius_m, 2 * np.pi / sc.path.period_s
    ax = (0, 1) if sc.path.plane == "xy" else (0, 2)

    def path(t):
        e1, e2 = np.zeros(3), np.zeros(3)
        e1[ax[0]], e2[ax[1]] = 1.0, 1.0
        c, s = np.cos(w * t), np.sin(w * t)
        return (
            R * (s * e1 + (1 - c) * e2),
            R * w * (c * e1 + s * e2),
            R * w * w * (-s * e1 + c * e2),
        )

    return path


def build_cooperation(sc: CoopScenario, *, source: str = "scenario"):
    a = sc.arms
    tool = tuple(a.tool_offset_m) if a.tool_offset_m is not None else None
    try:
        if a.model is not None:  # an example-robot-data arm (the [robots] extra)
            robot = load_model(a.model, armature=a.armature, tool_offset_m=tool)
        else:
            robot = Robot.from_builtin(a.builtin, armature=a.armature, tool_offset_m=tool)
    except CoforceError as exc:
        raise ScenarioError(
            str(exc), source=source, field="arms.model" if a.model is not None else "arms"
        ) from None
    R = reach_m(robot)
    for i in range(1, len(a.bases)):  # every arm holds the same object: within reach of arm 1's
        d = float(np.linalg.norm(np.subtract(a.bases[i][:3], a.bases[0][:3])))
        if not d <= 2 * R:
            raise ScenarioError(
                f"arms 1 and {i + 1} stand {d:.4g} m apart, beyond what two {robot.name} arms reach together ({2 * R:.4g} m): "
                "they cannot hold one object; bases must be within reach of each other",
                source=source,
                field="arms.bases",
            )
    if (
        not 2 * sc.path.radius_m <= 2 * R
    ):  # the circle's diameter: how far each end-effector travels
        raise ScenarioError(
            f"the shared motion cannot be followed: a circle of radius {sc.path.radius_m:.4g} m moves each end-effector up to {2 * sc.path.radius_m:.4g} m, "
            f"more than a {robot.name} arm can ({2 * R:.4g} m across its reach); the path must lie within the arms' reach",
            source=source,
            field="path.radius_m",
        )
    mounts = [
        Mount(robot, pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, b[3]), np.array(b[:3], float)))
        for b in a.bases
    ]
    q_ref = [np.asarray(q, float) for q in a.q_ref_rad]
    if any(q.size != robot.n for q in q_ref):
        raise ScenarioError(
            f"each configuration needs {robot.n} joint angles for {robot.name}",
            source=source,
            field="arms.q_ref_rad",
        )
    try:
        chain = ClosedChain(mounts, q_ref, rows=tuple(a.rows))
        T = sc.control["period_s"]
        plans = cooperative_plans(
            chain,
            q_ref,
            _path(sc),
            duration_s=sc.scenario.duration_s,
            dt_s=T,
            f_d=np.asarray(sc.force["f_d"], float),
        )
    except CoforceError as exc:
        raise ScenarioError(
            f"the shared motion cannot be followed: {exc}", source=source, field="path"
        ) from None
    L = len(mounts)
    if len(sc.gains.K_s) != robot.n:
        raise ScenarioError(
            f"needs {robot.n} values (one per joint of {robot.name}), got {len(sc.gains.K_s)}",
            source=source,
            field="gains.K_s",
        )
    Kf = sc.gains.K_f
    for i, k in enumerate([] if Kf is None else (Kf if isinstance(Kf[0], list) else [Kf])):
        if len(k) != chain.m:
            raise ScenarioError(
                f"needs {chain.m} values (one per constrained row and pair: {len(a.rows)} × {L - 1}), got {len(k)}",
                source=source,
                field="gains.K_f" if not isinstance(Kf[0], list) else f"gains.K_f[{i}]",
            )
    betas = sc.gains.beta if isinstance(sc.gains.beta, list) else [sc.gains.beta] * L
    Kf = sc.gains.K_f
    Kfs = [None] * L if Kf is None else (Kf if isinstance(Kf[0], list) else [Kf] * L)
    explicit = sc.scenario.controller == "explicit"
    try:
        gains = [
            CooperationGains(
                gamma=sc.gains.gamma,
                K_s=tuple(sc.gains.K_s),
                beta=float(betas[i]),
                lam=sc.gains.lam if explicit else None,
                K_f=tuple(Kfs[i]) if explicit else None,
            )
            for i in range(L)
        ]
        check_equal_gains(gains, experimental=sc.gains.experimental_unequal_gains)
    except InvalidGain as exc:
        raise ScenarioError(str(exc), source=source, field="gains") from None
    inner_loop = sc.sim.inner_loop
    if inner_loop == "compiled":
        try:
            chain_backend([m.robot for m in mounts], "compiled")
        except ModelError as exc:
            raise ScenarioError(str(exc), source=source, field="sim.inner_loop") from None
    try:
        ctls = [
            CooperativeArmController(
                i, chain, plans[i], gains[i], period_s=T, inner_loop=inner_loop
            )
            for i in range(L)
        ]
    except InvalidGain as exc:
        raise ScenarioError(str(exc), source=source, field="gains") from None
    if sc.object.mass_kg > 0:  # the option beyond the paper: a rigid object with mass
        from coforce.sim.multiarm import MassiveObjectPlant, ObjectParams

        gz = tuple(robot.model.gravity.linear.tolist())
        plant = MassiveObjectPlant(
            mounts,
            q_ref,
            ObjectParams(sc.object.mass_kg, tuple(sc.object.inertia_kgm2), gravity=gz),
            rows=tuple(a.rows),
        )
    else:
        plant = MultiArmPlant(
            ClosedChain(mounts, q_ref, rows=tuple(a.rows)), inner_loop=inner_loop
        )  # its own chain and Data
    J = np.hstack(chain.terms([p.q[0] for p in plans], [np.zeros(robot.n)] * L).blocks)
    rng = np.random.default_rng(sc.scenario.seed)
    v = np.concatenate(
        [p.dq[0] for p in plans]
    ) + sc.initial.velocity_error_rad_s * rng.standard_normal(J.shape[1])
    if np.all(np.isfinite(v)):
        v -= J.T @ np.linalg.lstsq(J @ J.T, J @ v, rcond=None)[0]  # onto Σ J_φi q̇_i = 0
    if not np.all(np.isfinite(v)):
        raise ScenarioError(
            f"the initial joint velocity is not finite (velocity_error_rad_s = {sc.initial.velocity_error_rad_s:g} is too large); "
            "give a joint-velocity error of a physical size",
            source=source,
            field="initial.velocity_error_rad_s",
        )
    n = robot.n
    return plant, ctls, [p.q[0] for p in plans], [v[i * n : (i + 1) * n] for i in range(L)]


def coop_metrics(tr, *, wall_time_s: float) -> dict:
    def _f(x):
        x = float(x)
        return x if np.isfinite(x) else None

    eq = np.max(np.abs(tr["q"] - tr["q_d"]), axis=1)
    ef = np.max(np.abs(tr["f"] - tr["f_d"]), axis=1)
    s, V = tr["s_norm"], tr["V"]
    live = V[:-1] > 1e-3 * V[0]
    return {
        "final_joint_error_rad": _f(eq[-1]),
        "final_force_error_N": _f(ef[-1]),
        "initial_force_error_N": _f(ef[0]),
        "max_constraint_residual": _f(np.max(np.abs(tr["phi"]))),
        "sum_dP_max": _f(np.max(np.linalg.norm(tr["sum_dP"], axis=1))),
        "s_decay_rate_per_s": _f(decay_rate(tr.t, s)),
        "force_error_decay_rate_per_s": _f(decay_rate(tr.t, ef)),
        "s_reduction": _f(s[0] / max(np.max(s[int(0.9 * len(s)) :]), 1e-300)),
        "force_error_reduction": _f(ef[0] / max(np.max(ef[int(0.9 * len(ef)) :]), 1e-300)),
        "lyapunov_increase_fraction": float(np.mean(np.diff(V)[live] > 0)) if live.any() else 0.0,
        "wall_time_s": float(wall_time_s),
        "realtime_factor": _f(tr.t[-1] / wall_time_s) if wall_time_s > 0 else None,
    }


def _plot(tr, figdir: Path, name: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4), constrained_layout=True)
    e = tr["q"] - tr["q_d"]
    for c in range(e.shape[1]):
        ax[0].plot(tr.t, e[:, c], lw=0.8)
    ax[0].set_title(f"{name}: joint errors, all arms")
    ax[0].set_xlabel("t [s]")
    ax[0].set_ylabel("Δq [rad]")
    df = tr["f"] - tr["f_d"]
    for c in range(df.shape[1]):
        ax[1].plot(tr.t, df[:, c], lw=0.8, label=f"Δf{c + 1}")
    ax[1].set_title("internal-force error (shared multiplier)")
    ax[1].set_xlabel("t [s]")
    ax[1].set_ylabel("Δf [N]")
    ax[1].legend(fontsize=6, ncol=3)
    floor = 1e-16  # chosen: below double precision's relative epsilon (Σ ΔP_i starts at exactly 0)
    ax[2].semilogy(tr.t, np.maximum(tr["s_norm"], floor), label="|s| (all arms)")
    ax[2].semilogy(tr.t, np.maximum(np.max(np.abs(df), axis=1), floor), label="max |Δf|")
    ax[2].semilogy(tr.t, np.maximum(tr["V"], floor), label="V (A36)")
    ax[2].semilogy(
        tr.t, np.maximum(np.linalg.norm(tr["sum_dP"], axis=1), floor), label="|Σ ΔP_i| (A35)"
    )
    ax[2].set_xlabel("t [s]")
    ax[2].set_ylabel("error norms and V (log)")
    ax[2].set_title("errors and Lyapunov function (A36)")
    ax[2].legend(fontsize=7)
    for a in ax:
        a.grid(alpha=0.3, which="both")
    figdir.mkdir(parents=True, exist_ok=True)
    save_figure(fig, figdir / "overview.png", dpi=100)


@dataclass
class CoopSetup:
    """A cooperation scenario built: the closed-chain plant, one law per arm, the start."""

    scenario: CoopScenario
    plant: Any
    controllers: list
    q0: list
    dq0: list


def build_coop_setup(sc: CoopScenario, *, path: Path | None = None, source: str) -> CoopSetup:
    return CoopSetup(sc, *build_cooperation(sc, source=source))


def coop_controllers(setup: CoopSetup, *, source: str) -> list:
    return list(setup.controllers)


def execute_cooperation(setup: CoopSetup, *, remote=None) -> Outcome:
    sc = setup.scenario
    ctls = setup.controllers
    if remote is not None:  # each arm's controller in its own process (coforce.runtime)
        ctls = remote.wrap(ctls)
    res = simulate_cooperation(
        setup.plant, ctls, q0=setup.q0, dq0=setup.dq0, duration_s=sc.scenario.duration_s
    )
    res.trajectory.attrs.update(
        {
            "scenario": sc.name,
            "controller": sc.scenario.controller,
            "stacking": "arms stacked in order along the last axis",
        }
    )
    joints = [joint_names(m.robot) for m in setup.plant.chain.mounts]
    res.trajectory.name_stacked({k: joints for k in ("q", "dq", "q_d", "tau")})
    out = Outcome.of(res)
    out.meta["inner_loop"] = coop_inner_loop(setup.plant, setup.controllers)
    return out


def coop_inner_loop(plant, controllers) -> dict:
    """Which path the plant and the arms' laws ran (coforce.kernels) and why not the compiled
    one."""
    out = {}
    if hasattr(plant, "compiled"):
        out["plant"] = "compiled" if plant.compiled else "python"
        if not plant.compiled:
            out["plant_why_python"] = plant.why_python
    else:
        out["plant"] = "python"
        out["plant_why_python"] = "the object has mass (its plant runs as Python)"
    laws = [c for c in controllers if hasattr(c, "compiled")]
    if laws:
        out["controller"] = "compiled" if all(c.compiled for c in laws) else "python"
        why = next((c.why_python for c in laws if not c.compiled), None)
        if why is not None:
            out["controller_why_python"] = why
    return out


def coop_run_metrics(setup: CoopSetup, out: Outcome) -> dict:
    return coop_metrics(out.trajectory, wall_time_s=out.wall_time_s)


def coop_figures(setup: CoopSetup, out: Outcome, figdir: Path) -> None:
    _plot(out.trajectory, figdir, setup.scenario.name)
