"""Kind "liu-arimoto" on a Franka FR3 (``[sim] engine = "franka"``): the same build, the same
law, driven through libfranka (coforce.sim.franka) in a controller process of its own, against
franky-sim started on loopback (coforce.sim.franka_server) or a real robot (``[franka] host``).

The build here (in ``coforce run``) checks everything the simulated run checks, before any
process starts; the controller process builds the same objects again from the validated
scenario (the build is deterministic) and runs the loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coforce.errors import ScenarioError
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
from coforce.kinds.liu_arimoto.build import Setup, build
from coforce.kinds.liu_arimoto.schema import Scenario
from coforce.results.metrics import compute_metrics
from coforce.sim.franka import FRANKA_UNITS, FrankaLog, FrankaOptions, FrankaPlant
from coforce.sim.guards import ReadingGuard

__all__ = ["FrankaSetup", "franka_arm", "franka_metrics", "SLACK_S"]

#: the desired motion is solved this much past the run (chosen): the robot's clock runs ahead
#: of the loop's sample count by the cycles it missed; past the slack the run stops
SLACK_S = 1.0


@dataclass
class FrankaSetup:
    """The simulated run's objects (for the checks, the metrics and the figures) and the job."""

    setup: Setup
    job: FrankaRun

    @property
    def scenario(self):
        return self.setup.scenario


def _options(sc: Scenario) -> FrankaOptions:
    return franka_options(sc.franka, host=sc.franka.host)


def _longer(sc: Scenario) -> Scenario:
    meta = sc.scenario.model_copy(update={"duration_s": sc.scenario.duration_s + SLACK_S})
    return sc.model_copy(update={"scenario": meta})


def _f0(setup: Setup) -> np.ndarray:
    f = setup.desired.at(0.0).f
    return np.asarray(f, float)


def _franka(sc: Scenario, *, base_dir: Path | None, source: str) -> FrankaSetup:
    if sc.franka.host is None:
        if sc.robot.model != "fr3":
            raise ScenarioError(
                "franky-sim simulates a Franka FR3: set robot.model = 'fr3' (or give franka.host, a real robot)",
                source=source,
                field="robot.model",
            )
        if sc.surface.type != "tilting_plane":
            raise ScenarioError(
                "franky-sim's scene has a tilting plate: surface.type must be 'tilting_plane' "
                "(on a real robot, franka.host, any surface coforce models)",
                source=source,
                field="surface.type",
            )
    need_franka(sc.franka, source=source)
    setup = build(_longer(sc), base_dir=base_dir, source=source)
    check_friction(sc.franka, n_joints=setup.robot.n, arm=setup.robot.name, source=source)
    payload = {
        "scenario": sc.model_dump(mode="python", exclude_unset=True),
        "base_dir": None if base_dir is None else str(base_dir),
        "source": source,
    }
    f = sc.franka
    server = None
    if f.host is None:
        robots = [{"q0": [float(x) for x in setup.q0], "position": [0.0, 0.0, 0.0]}]
        server = server_spec(f, robots, surface=setup.surface)
    job = FrankaRun(
        builder=franka_arm,
        payload=payload,
        n_robots=1,
        period_s=sc.control.period_s,
        units=FRANKA_UNITS,
        server=server,
        hosts=None if f.host is None else [f.host],
        attrs={
            "scenario": sc.name,
            "controller": sc.scenario.controller,
            "force_logging": "f: the simulator's contact force (server side); f_meas: the estimate the law read",
        },
    )
    return FrankaSetup(setup, job)


def franka_arm(payload: dict, index: int, send):
    """The controller process's objects (coforce.kinds.franka.FrankaRun.builder)."""
    sc = Scenario.model_validate(payload["scenario"])
    base = None if payload["base_dir"] is None else Path(payload["base_dir"])
    setup = build(_longer(sc), base_dir=base, source=payload["source"], whole=True)
    plant = FrankaPlant(
        setup.robot, setup.surface, _options(sc), q_hold=setup.q0, f_hold=_f0(setup)
    )
    log = FrankaLog(
        setup.desired,
        m=setup.surface.m,
        n=setup.robot.n,
        divergence_rad=sc.sim.divergence_rad,
        send=send,
    )
    return plant, setup.controller, log, sc.scenario.duration_s, ReadingGuard(1)


def _execute_franka(fs: FrankaSetup) -> Outcome:
    trs, status, diagnosis, meta, files = run_franka(fs.job)
    return Outcome(
        trs[0],
        status,
        diagnosis,
        meta["wall_time_s"],
        meta={"franka": meta},
        files=files,
        min_samples=20,
    )


def franka_metrics(fs: FrankaSetup, out: Outcome) -> dict:
    """The single-arm metrics on the server-side truth (``f`` is franky-sim's contact force),
    and what a robot adds: the estimate against the truth, the tool path, the timing."""
    tr = out.trajectory
    sc = fs.setup.scenario
    m = {}
    truth = tr["f"]
    known = np.all(np.isfinite(truth), axis=1)
    if known.all():
        m.update(compute_metrics(tr, wall_time_s=out.wall_time_s))
    t = tr.t
    late = t >= min(1.0, 0.5 * t[-1])  # chosen: after the first second (half a short run)
    ef = np.abs(tr["f"] - tr["f_d"])[:, 0]
    est = np.abs(tr["f_meas"] - tr["f"])[:, 0]
    robot = fs.setup.robot
    data = robot.new_data()
    p_d = np.array([robot.ee_position(data, q) for q in tr["q_d"]])
    path = np.linalg.norm(tr["p_WE"] - p_d, axis=1)
    tip = np.linalg.norm(tr["tip_server"] - tr["p_WE"], axis=1) if "tip_server" in tr else None
    m.update(
        {
            "samples": int(len(t)),
            "truth_aligned_fraction": float(np.mean(known)),
            "force_error_rms_late_N": _rms(ef[late]),
            "force_error_max_late_N": finite_stat(np.max, ef[late]),
            "mean_contact_force_late_N": finite_stat(np.mean, tr["f"][late, 0]),
            "min_contact_force_late_N": finite_stat(np.min, tr["f"][late, 0]),
            "estimate_error_rms_N": _rms(est[late]),
            "estimate_error_mean_N": finite_stat(np.mean, (tr["f_meas"] - tr["f"])[late, 0]),
            "path_error_rms_late_m": _f(np.sqrt(np.mean(path[late] ** 2))),
            "path_error_max_late_m": _f(np.max(path[late])),
            "model_vs_server_tool_max_m": finite_stat(np.max, tip) if tip is not None else None,
        }
    )
    m.update(
        timing_metrics(
            tr["period_ms"],
            tr["missed"],
            tr["compute_us"],
            late_budget=sc.franka.late_budget,
        )
    )
    return m


def _rms(x) -> float | None:
    return finite_stat(lambda v: np.sqrt(np.mean(v * v)), x)


def _f(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None
