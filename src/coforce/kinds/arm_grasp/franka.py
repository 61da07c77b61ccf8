"""Kind "arm-grasp" on two Franka FR3 (``[sim] engine = "franka"``): the same set-up, the same
law (B14 + B20) on each arm, driven through libfranka (coforce.sim.franka), each controller in a
process of its own with its own connection, against franky-sim started on loopback (its scene:
the two arms and a free box held at each grasp point, coforce.sim.franka_server) or two real
robots (``[franka] host = "A,B"``).

The procedure is the one of coforce's own plant (coforce.kinds.arm_grasp.run), in two sessions
of the robots:

1. **The identification** (``force.direction = "identify"``): every controller runs its own
   schedule of infeasible setpoints (PD only, k_I = 0, its weight share fed forward); the
   orchestrator (``coforce run``, the supervisor of the paper's procedure) takes each arm's
   logged grasp positions and computes the squeeze direction (Prop. 2) as on coforce's plant.
2. **The move**: a new session from the same start (franky-sim builds its scene again, the box
   held where the arms hold it), each controller with its own identified direction, and no
   traffic between the controllers.

Each arm's contact force is the force it exerts on the box, from the robot's own estimate or
coforce's momentum observer (:class:`~coforce.sim.franka.FrankaGraspPlant`, ``force_input =
"estimate"`` in the law). Beside each robot's own log, the run folder keeps franky-sim's truth:
each grasp's force on the box, the box's pose, the grasp points and their gap.

**One time axis.** Each robot's clock counts from its own connection; the samples are put on
the simulator's steps (1 ms each) by the robot times each state carried, from t = 0 of both
robots. A cycle a controller missed holds its last sample (its torque was held too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from coforce.kinds.arm_grasp.run import (
    ArmGraspSetup,
    arm_grasp_columns,
    build_arm_grasp,
    directions_for,
    identification_file,
    identification_metrics,
    identification_targets,
    identify_on_arms,
    move_f_des,
    move_metrics,
    move_targets,
)
from coforce.kinds.arm_grasp.schema import ArmGraspScenario
from coforce.kinds.base import Outcome
from coforce.kinds.franka import (
    FrankaRun,
    check_friction,
    finite_stat,
    franka_options,
    need_franka,
    run_franka,
    server_spec,
    timing_metrics,
)
from coforce.results.trajectory import Trajectory
from coforce.sim.arm_grasp_simulate import ARM_GRASP_UNITS, squeeze_along_line
from coforce.sim.franka import FRANKA_UNITS, TIMING_SIGNALS, RowBatches
from coforce.sim.guards import ReadingGuard

__all__ = [
    "FrankaGraspSetup",
    "franka_grasp",
    "franka_grasp_arm",
    "execute_franka_grasp",
    "FRANKA_GRASP_UNITS",
    "stack_robots",
]

#: one robot's log (its own base axes, its own clock)
ROBOT_UNITS = {
    "q": "rad",
    "dq": "rad/s",
    "tau": "N*m (the law's torque, gravity included)",
    "x": "m (base axes, the arm's own grasp position)",
    "x_des": "m (base axes)",
    "f_hat": "N (base axes, the force on the load the law read)",
    "z": "N*s (base axes)",
    **{k: FRANKA_UNITS[k] for k in TIMING_SIGNALS},
}

#: the two robots on one time axis (world axes unless said; arms stacked along the last axis)
FRANKA_GRASP_UNITS = {
    **{k: ARM_GRASP_UNITS[k] for k in ("q", "dq", "tau", "x_des", "f_hat", "z", "x_meas")},
    "box_p": "m (world, franky-sim's box)",
    "box_rotvec": "rad (log R R0', franky-sim's box)",
    "x": "m (world, franky-sim's grasp points on the hands)",
    "f": "N (world, franky-sim's force of each grasp on the box)",
    "squeeze_N": "N (along the contact line, from franky-sim's grasp forces)",
    "residual": "m (the larger of franky-sim's grasp gaps)",
    "tau_sent": "N*m (written to the robots)",
    "t_robot": "s (each robot's own clock)",
    "period_ms": "ms (wall clock, each robot's readOnce to readOnce)",
    "compute_us": "us (each robot's controller)",
    "missed": "cycles each robot missed before this sample",
    "held": "1 where a robot's sample is its previous one (a missed cycle)",
}


@dataclass
class FrankaGraspSetup:
    """The set-up of coforce's plant (for the checks and the analysis) and the run's jobs."""

    setup: ArmGraspSetup
    identify: FrankaRun | None
    move: FrankaRun | None

    @property
    def sc(self) -> ArmGraspScenario:
        return self.setup.sc


def _hosts(sc: ArmGraspScenario) -> list[str] | None:
    h = sc.franka.host
    return None if h is None else [x.strip() for x in h.split(",")]


def franka_grasp(sc: ArmGraspScenario, *, source: str) -> FrankaGraspSetup:
    """Check and build (in ``coforce run``): the set-up as on coforce's plant, the jobs."""
    need_franka(sc.franka, source=source)
    setup = build_arm_grasp(sc, source=source)
    check_friction(sc.franka, n_joints=setup.ctl_robots[0].n, arm="the arm", source=source)
    payload = {"scenario": sc.model_dump(mode="python", exclude_unset=True), "source": source}
    identify = None
    if sc.scenario.task == "squeeze-id" or sc.force.direction == "identify":
        identify = _job(setup, {**payload, "phase": "identify"})
    move = None
    if sc.scenario.task == "move":
        move = _job(setup, {**payload, "phase": "move"})  # its directions are set in execute
    return FrankaGraspSetup(setup, identify, move)


def _experiments(sc: ArmGraspScenario) -> int:
    idn = sc.identification
    if sc.scenario.task == "squeeze-id":
        return int(math.floor(sc.scenario.duration_s / idn.experiment_s + 1e-9))
    return idn.experiments


def _server(setup: ArmGraspSetup) -> dict:
    sc, b = setup.sc, setup.sc.box
    robots = []
    for i, base in enumerate(sc.arms.bases):
        robots.append(
            {
                "q0": [float(x) for x in setup.q0[i]],
                "position": [float(x) for x in base[:3]],
                "yaw": float(base[3]),
            }
        )
    flange_to_grasp = float(sc.arms.flange_to_grasp_m[2])
    box = {
        "mass_kg": b.mass_kg,
        "inertia_kgm2": list(b.inertia_kgm2),
        "centre_m": list(b.centre_m),
        "size_m": [2 * b.half_length_m, 0.06, 0.06],  # chosen: its drawing only (no collisions)
        "grasp_m": flange_to_grasp,
        "damping": list(b.damping),
    }
    return server_spec(sc.franka, robots, box=box)


def _job(setup: ArmGraspSetup, payload: dict) -> FrankaRun:
    sc = setup.sc
    hosts = _hosts(sc)
    return FrankaRun(
        builder=franka_grasp_arm,
        payload=payload,
        n_robots=2,
        period_s=setup.period_s,
        units=ROBOT_UNITS,
        server=None if hosts is not None else _server(setup),
        hosts=hosts,
        attrs={"scenario": sc.name, "phase": payload["phase"]},
    )


class FrankaGraspLog:
    """One robot's log (ROBOT_UNITS): the law's info and the plant's timing; every ``batch``
    rows go to ``send`` stacked (coforce.sim.franka.FrankaLog)."""

    units = ROBOT_UNITS

    def __init__(self, send, batch: int = 50):
        self._batches = RowBatches(send, batch)

    def setpoints(self, t: float) -> list:
        return [None]

    def row(self, t: float, ys, step, truth) -> dict[str, Any]:
        info = step.info.robots[0]
        out = {k: truth[k] for k in ("q", "dq", "tau", *TIMING_SIGNALS)}
        out.update({k: info[k] for k in ("x", "x_des", "f_hat", "z")})
        self._batches.add(out)
        return out

    def check(self, row, t: float) -> None:
        pass

    def flush(self) -> None:
        self._batches.flush()


def franka_grasp_arm(payload: dict, index: int, send):
    """The controller process of arm ``index`` (coforce.kinds.franka.FrankaRun.builder): its
    own law, its own plant, nothing of the other arm's."""
    from coforce.sim.franka import FrankaGraspPlant

    sc = ArmGraspScenario.model_validate(payload["scenario"])
    setup = build_arm_grasp(sc, source=payload["source"])
    if payload["phase"] == "identify":
        K = _experiments(sc)
        targets, _ = identification_targets(setup, K)
        f_des = [setup.weight_share()] * 2
        dirs, k_I = None, 0.0
        duration = K * sc.identification.experiment_s - setup.period_s
    else:
        targets, _ = move_targets(setup)
        dirs = [np.asarray(d, float) for d in payload["directions"]]
        f_des = move_f_des(setup, dirs)
        dirs = dirs if sc.force.integral == "squeeze" else None
        k_I = None
        duration = sc.scenario.duration_s
    law = setup.controllers(targets, f_des, dirs, k_I=k_I, force_input="estimate")[index]
    law.robot_index = 0  # the only robot of its plant
    Rb = setup.base_R(index)
    hosts = _hosts(sc)
    plant = FrankaGraspPlant(
        setup.ctl_robots[index],
        franka_options(sc.franka, host=None if hosts is None else hosts[index], robot_index=index),
        q_hold=setup.q0[index],
        f_hold=-(Rb.T @ f_des[index]),
    )
    return plant, law, FrankaGraspLog(send), duration, ReadingGuard(1)


# ----------------------------------------------------------------------------- one time axis
def _server_rows(tr: Trajectory, truth: dict, robot: int, t0_ms: int) -> np.ndarray:
    """The server step of each of the robot's samples (−1 where none: not in its session)."""
    session = np.flatnonzero(truth["torque_mode"][:, robot])
    ms = np.asarray(truth["time_ms"][session, robot], np.int64)
    order = np.argsort(ms, kind="stable")
    ms, rows = ms[order], session[order]
    if not len(ms) or not len(tr.t):
        return np.full(len(tr.t), -1, np.int64)
    want = np.round(tr["t_robot"] * 1000).astype(np.int64) + int(t0_ms)
    pos = np.minimum(np.searchsorted(ms, want), len(ms) - 1)
    return np.where(ms[pos] == want, rows[pos], -1)


def stack_robots(setup: ArmGraspSetup, trs: list[Trajectory], truth: dict, t0s: list) -> Trajectory:
    """The robots' logs and franky-sim's truth on the simulator's steps from t = 0 (module
    docstring), in the signals of coforce's plant (coforce.sim.arm_grasp_simulate)."""
    attrs = {"period_s": setup.period_s, **trs[0].attrs}
    if truth is None or any(t0 is None for t0 in t0s) or any(len(tr.t) == 0 for tr in trs):
        return Trajectory(np.zeros(0), {}, dict(FRANKA_GRASP_UNITS), attrs)
    at = [_server_rows(tr, truth, i, t0s[i]) for i, tr in enumerate(trs)]
    first = max(int(np.min(a[a >= 0])) if np.any(a >= 0) else 10**12 for a in at)
    last = min(int(np.max(a)) for a in at)
    if last < first:
        return Trajectory(np.zeros(0), {}, dict(FRANKA_GRASP_UNITS), attrs)
    steps = np.arange(first, last + 1)
    pick, held = [], []
    for a in at:
        ok = np.flatnonzero(a >= 0)
        pos = np.searchsorted(a[ok], steps, side="right") - 1  # the latest sample at or before
        pick.append(ok[np.maximum(pos, 0)])
        held.append(a[ok][np.maximum(pos, 0)] != steps)
    sig: dict[str, np.ndarray] = {}

    def own(name):
        return [tr[name][p] for tr, p in zip(trs, pick)]

    def world(name, *, translate: bool):
        out = []
        for i, v in enumerate(own(name)):
            w = v @ setup.base_R(i).T
            out.append(w + setup.mounts[i].base.translation if translate else w)
        return np.concatenate(out, axis=1)

    for name in ("q", "dq", "tau", "tau_sent", "z"):
        sig[name] = np.concatenate(own(name), axis=1)
    for name in ("t_robot", "period_ms", "compute_us", "missed"):
        sig[name] = np.column_stack(own(name))
    sig["held"] = np.column_stack(held).astype(float)
    sig["x_meas"] = world("x", translate=True)
    sig["x_des"] = world("x_des", translate=True)
    sig["f_hat"] = world("f_hat", translate=False)
    f = truth["grasp_force"][steps]  # (K, 2, 3)
    pts = truth["grasp_p"][steps]
    sig["f"] = f.reshape(len(steps), -1)
    sig["x"] = pts.reshape(len(steps), -1)
    sig["box_p"] = truth["box_p"][steps]
    R0 = _rot(truth["box_quat"][steps[0]])
    sig["box_rotvec"] = np.array([pin.log3(_rot(qt) @ R0.T) for qt in truth["box_quat"][steps]])
    sig["squeeze_N"] = np.array([squeeze_along_line(p, g) for p, g in zip(pts, f)])
    sig["residual"] = np.max(truth["grasp_gap"][steps], axis=1)
    t = (steps - first) * setup.period_s
    tr = Trajectory(t, sig, dict(FRANKA_GRASP_UNITS), attrs)
    return tr.name_stacked(arm_grasp_columns(setup))


def _rot(wxyz) -> np.ndarray:
    w, x, y, z = (float(v) for v in wxyz)
    return pin.Quaternion(w, x, y, z).normalized().toRotationMatrix()


# ----------------------------------------------------------------------------- the run
def _session(fs: FrankaGraspSetup, job: FrankaRun):
    trs, status, diagnosis, meta, files = run_franka(job)
    t0s = [meta.get(f"robot{i + 1}", {}).get("t0_ms") for i in range(2)]
    truth = None
    if "franky_truth.npz" in files:
        import io

        with np.load(io.BytesIO(files["franky_truth.npz"])) as z:
            truth = {k: z[k] for k in z.files}
    return stack_robots(fs.setup, trs, truth, t0s), status, diagnosis, meta, files


def _npz(tr: Trajectory) -> bytes:
    import io

    buf = io.BytesIO()
    np.savez_compressed(buf, t=tr.t, **tr.signals)
    return buf.getvalue()


def execute_franka_grasp(fs: FrankaGraspSetup) -> Outcome:
    """The identification session (if asked), then the move's (module docstring); the metrics
    are made here, with the run (the identification's and the move's), also when short."""
    sc, setup = fs.sc, fs.setup
    files: dict[str, Any] = {}
    meta: dict[str, Any] = {}
    metrics: dict[str, Any] = {}
    wall, ident = 0.0, None
    if fs.identify is not None:
        tr, status, diagnosis, m_id, f_id = _session(fs, fs.identify)
        wall += m_id["wall_time_s"]
        meta["identification"] = m_id
        files.update({f"identification_{k}": v for k, v in f_id.items()})
        K = _experiments(sc)
        if status == "complete" and len(tr.t) < int(
            round(K * sc.identification.experiment_s / setup.period_s)
        ):
            status, diagnosis = (
                "aborted",
                "the identification's record is shorter than its experiments",
            )
        if status == "complete":
            _, offs = identification_targets(setup, K)
            ident = identify_on_arms(setup, tr, offs)
            files["identification.json"] = identification_file(setup, ident)
            metrics.update(identification_metrics(ident))
        metrics.update(_robot_metrics(sc, tr, prefix="identification_"))
        if fs.move is None or status != "complete":
            if fs.move is not None:
                diagnosis = f"during the squeeze identification before the move: {diagnosis}"
            return _outcome(tr, status, diagnosis, wall, meta, files, ident, metrics)
        files["identification_trajectory.npz"] = _npz(tr)
    dirs = directions_for(setup, ident)
    fs.move.payload = {**fs.move.payload, "directions": [d.tolist() for d in dirs]}
    tr, status, diagnosis, m_mv, f_mv = _session(fs, fs.move)
    wall += m_mv["wall_time_s"]
    meta["move"] = m_mv
    files.update(f_mv)
    if len(tr.t) >= 2 and status == "complete":
        _, lags = move_targets(setup)
        metrics.update(
            move_metrics(setup, tr, dirs, estimate_errors(tr), lags=lags, wall_time_s=wall)
        )
    metrics.update(_robot_metrics(sc, tr, prefix=""))
    return _outcome(tr, status, diagnosis, wall, meta, files, ident, metrics)


def estimate_errors(tr: Trajectory, window_s: float = 0.5) -> list[np.ndarray]:
    """ε_i (world): each arm's force-estimate error against franky-sim's grasp force, the mean
    over the last ``window_s`` (the window of the squeeze offset, move_metrics). On coforce's
    plant ε comes from the wrist sensors' known errors before the run; on a Franka the
    observer's error (model, dry friction) is known only against the simulator's truth, so the
    offset and drift predictions here are made from the errors measured in the same window."""
    late = tr.t >= tr.t[-1] - window_s
    e = np.mean(tr["f_hat"][late] - tr["f"][late], axis=0)
    return [e[:3], e[3:]]


def _robot_metrics(sc: ArmGraspScenario, tr: Trajectory, *, prefix: str) -> dict:
    """What a robot adds: the force estimate against franky-sim's truth, the timing."""
    if len(tr.t) < 2:
        return {}
    late = tr.t >= 0.5 * tr.t[-1]  # chosen: the second half
    err = np.linalg.norm((tr["f_hat"] - tr["f"]).reshape(len(tr.t), -1, 3), axis=2)
    m = {
        "force_estimate_error_rms_N": finite_stat(lambda v: np.sqrt(np.mean(v * v)), err[late]),
        "force_estimate_error_max_N": finite_stat(np.max, err),
        "held_samples": int(np.sum(tr["held"])),
        **timing_metrics(
            tr["period_ms"], tr["missed"], tr["compute_us"], late_budget=sc.franka.late_budget
        ),
    }
    return {f"{prefix}{k}": v for k, v in m.items()}


def _outcome(tr, status, diagnosis, wall, meta, files, ident, metrics) -> Outcome:
    tr.attrs.update({"stacking": "arms stacked in order along the last axis"})
    return Outcome(
        tr,
        status,
        diagnosis,
        wall,
        meta={"franka": meta},
        files=files,
        min_samples=0,
        data=(ident, metrics),
    )
