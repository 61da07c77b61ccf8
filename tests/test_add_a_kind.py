"""A kind added from outside the package, through the registry only (docs/architecture.md,
"How to add a kind"): a point mass on a moving line, x_d(t) = A sin(ωt), under a PD law, run
end to end by ``coforce run`` into a run folder. Nothing in coforce is edited for it."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Literal

import numpy as np

from coforce.kinds import ExperimentKind, Outcome, names, register
from coforce.results.run_folder import read_trajectory
from coforce.scenarios.fields import MetaBase, Strict
from coforce.signals import NO_INFO, Command, Measurement, Step
from coforce.sim.loop import run_loop


class LineMeta(MetaBase):
    kind: Literal["point-on-line"]


class LineScenario(Strict):
    scenario: LineMeta
    mass_kg: float = 1.0
    amplitude_m: float = 0.1
    omega_rad_s: float = 2.0
    K_p: float = 400.0
    K_d: float = 40.0
    period_s: float = 1e-3

    @property
    def name(self) -> str:
        return self.scenario.name


class PD:
    """u = m ẍ_d − K_p (x − x_d) − K_d (ẋ − ẋ_d): the error obeys ë + (K_d/m) ė + (K_p/m) e = 0."""

    def __init__(self, sc: LineScenario):
        self.sc, self.period_s = sc, sc.period_s

    def initial_memory(self):
        return None

    def step(self, t, y: Measurement, m, /, *, want_info=False) -> Step:
        sc = self.sc
        A, w = sc.amplitude_m, sc.omega_rad_s
        xd, vd, ad = A * math.sin(w * t), A * w * math.cos(w * t), -A * w * w * math.sin(w * t)
        u = sc.mass_kg * ad - sc.K_p * (y.q[0] - xd) - sc.K_d * (y.dq[0] - vd)
        info = {"x_d": xd} if want_info else NO_INFO
        return Step(Command(np.array([u])), None, info)


class PointOnLine:
    """m ẍ = u, exact under a held u over one period."""

    def __init__(self, sc: LineScenario):
        self.m = sc.mass_kg

    def initial_state(self):
        return (np.array([0.05]), np.zeros(1))

    def observe(self, s, t):
        return [Measurement(t, s[0].copy(), s[1].copy(), np.zeros(0))]

    def truth(self, s, t, commands):
        return {"x": s[0], "v": s[1], "u": commands[0]}

    def check(self, truth, t):
        pass

    def advance(self, s, commands, t, T):
        a = commands[0] / self.m
        return (s[0] + T * s[1] + 0.5 * T * T * a, s[1] + T * a)


class LineLog:
    units = {"x": "m", "v": "m/s", "u": "N", "x_d": "m"}

    def setpoints(self, t):
        return [None]

    def row(self, t, ys, step, truth):
        return {**truth, "x_d": step.info["x_d"][0]}

    def check(self, row, t):
        pass


def _execute(sc, *, remote=None) -> Outcome:
    return Outcome.of(
        run_loop(PointOnLine(sc), PD(sc), duration_s=sc.scenario.duration_s, log=LineLog())
    )


def _metrics(sc, out: Outcome) -> dict:
    e = np.abs(out.trajectory["x"][:, 0] - out.trajectory["x_d"])
    return {"initial_error_m": float(e[0]), "final_error_m": float(e[-1])}


def test_a_kind_from_outside_runs_end_to_end_through_coforce_run(tmp_path: Path, monkeypatch):
    from coforce.kinds import base

    monkeypatch.setattr(
        base, "_REGISTRY", dict(base._REGISTRY)
    )  # the other tests see the shipped kinds
    register(
        ExperimentKind(
            name="point-on-line",
            schema=LineScenario,
            build=lambda sc, *, path, source: sc,
            execute=_execute,
            metrics=_metrics,
            description="a point mass tracking a moving point on a line",
        )
    )
    assert "point-on-line" in names()
    f = tmp_path / "line.toml"
    f.write_text('[scenario]\nkind = "point-on-line"\nname = "line"\nduration_s = 2.0\n')
    from coforce.cli import main

    rc = main(["run", str(f), "--out", str(tmp_path / "out")])
    assert rc == 0
    folder = tmp_path / "out" / "line"
    meta = json.loads((folder / "meta.json").read_text())
    assert meta["status"] == "complete"
    metrics = json.loads((folder / "metrics.json").read_text())
    tr = read_trajectory(folder / "trajectory.h5")
    assert len(tr) == 2001 and tr.units["x"] == "m"
    # the error dynamics are ë + 40 ė + 400 e = 0 (critically damped, rate 20/s): after 2 s the
    # initial 5 cm error is below 5e-2 * (1 + 40) * e^-40, up to the sampling (ZOH) floor
    assert metrics["status"] == "complete" and meta["simulated_s"] == 2.0
    assert metrics["initial_error_m"] == 0.05
    assert metrics["final_error_m"] < 1e-3 * metrics["initial_error_m"]
    # a bad field of the new kind is one clear line, exit 2
    f.write_text('[scenario]\nkind = "point-on-line"\nname = "line"\nduration_s = 2.0\nK_q = 1\n')
    assert main(["run", str(f), "--out", str(tmp_path / "out2")]) == 2
