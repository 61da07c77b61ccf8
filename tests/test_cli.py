"""CLI and scenario files: the run folder contract, and one clear line for every bad input."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest

from coforce.cli import main
from coforce.scenarios.library import library_names, library_path
from conftest import edited_scenario


def _write(tmp_path: Path, edit) -> Path:
    return edited_scenario(tmp_path, "liu-arimoto-explicit", edit, "bad.toml")


def _run_cli(args, timeout=120):
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.run(
        [sys.executable, "-m", "coforce.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


def test_list_shows_every_library_scenario(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in library_names():
        assert name in out


def test_version_and_short_help(capsys):
    """--version prints the installed version; -h is --help on every command; help text is
    plain: units such as "[s]" are kept (rich markup took "[s]" for strike-through), flags show
    no "<bool>", repeatable overrides show what they take."""
    from importlib.metadata import version

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"coforce {version('coforce')}"
    for args in (["-h"], ["run", "-h"], ["sweep", "-h"], ["node", "-h"], ["reproduce", "-h"]):
        assert main(args) == 0, args
        out = capsys.readouterr().out
        assert out.startswith("Usage: coforce"), (args, out[:200])
        assert "<bool>" not in out and "<list" not in out and "[/" not in out, (args, out)
    main(["run", "--help"])
    out = capsys.readouterr().out
    assert "override scenario.duration_s [s]" in out and "--set KEY=VALUE" in out
    main(["sweep", "--help"])
    assert "--duration" in capsys.readouterr().out  # as on run, reproduce and launch


def test_run_writes_the_run_folder(tmp_path):
    rc = main(
        [
            "run",
            "liu-arimoto-explicit",
            "--out",
            str(tmp_path),
            "--duration",
            "0.2",
            "--set",
            "gains.gamma=2.5",
        ]
    )
    assert rc == 0
    run = tmp_path / "liu-arimoto-explicit"
    meta = json.loads((run / "meta.json").read_text())
    assert (
        meta["status"] == "complete"
        and meta["seed"] == 0
        and "coforce_version" in meta
        and meta["wall_time_s"] > 0
    )
    as_run = tomllib.loads((run / "scenario.toml").read_text())
    assert (
        as_run["gains"]["gamma"] == 2.5 and as_run["scenario"]["duration_s"] == 0.2
    )  # overrides applied
    metrics = json.loads((run / "metrics.json").read_text())
    for key in (
        "final_joint_error_rad",
        "final_force_error_N",
        "max_constraint_residual",
        "joint_error_decay_rate_per_s",
        "force_error_decay_rate_per_s",
        "force_settling_time_s",
        "lyapunov_increase_fraction",
        "wall_time_s",
        "realtime_factor",
    ):
        assert key in metrics
    with h5py.File(run / "trajectory.h5") as h5:
        K = h5["t"].shape[0]
        assert K == 201 and h5["t"].attrs["units"] == "s"
        shapes = {
            "q": (K, 6),
            "dq": (K, 6),
            "q_d": (K, 6),
            "tau": (K, 6),
            "f": (K, 1),
            "f_d": (K, 1),
            "f_meas": (K, 1),
            "p_WE": (K, 3),
            "phi": (K, 1),
        }
        for name, shape in shapes.items():
            assert h5[name].shape == shape, name
            assert h5[name].attrs["units"], name
        assert np.all(np.isfinite(h5["q"][()]))
        # the stored constraint residual agrees with the metric
        assert np.max(np.abs(h5["phi"][()])) == pytest.approx(metrics["max_constraint_residual"])
    assert (run / "figures" / "overview.png").stat().st_size > 10_000
    # no temporary files left behind
    assert not list(run.glob(".*.tmp"))


def test_numerical_trouble_keeps_the_data(tmp_path):
    """Absurd gains at 1 ms are refused before the run (the gain check: one line naming
    gains.K_s, a value that works and --force, exit 2, nothing written); run anyway with
    --force, the diverging run stops with a diagnosis, exit 3, and keeps the samples up to the
    stop, marked aborted."""
    p = _write(tmp_path, lambda d: d["gains"].update(K_s=[5000.0] * 6))
    args = ["run", str(p), "--out", str(tmp_path / "out"), "--duration", "1.0"]
    r = _run_cli(args)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "gains.K_s: T·max eig(H⁻¹K_s)" in r.stderr and "--force runs it anyway" in r.stderr
    assert "K_s ≤ [" in r.stderr and not (tmp_path / "out").exists()
    r = _run_cli([*args, "--force"])
    assert r.returncode == 3, r.stderr
    assert "Traceback" not in r.stderr and "aborted" in r.stderr
    run = tmp_path / "out" / "liu-arimoto-explicit"
    meta = json.loads((run / "meta.json").read_text())
    assert meta["status"] == "aborted" and meta["diagnosis"]
    t_stop = float(re.search(r"t = ([0-9.eE+-]+) s", meta["diagnosis"]).group(1))
    with h5py.File(run / "trajectory.h5") as h5:
        t = h5["t"][()]
        assert 1 <= len(t) < 1001  # stopped early …
        assert abs(t[-1] - t_stop) <= 1e-3 + 1e-12  # … with every sample up to the stop kept
        assert np.all(np.isfinite(h5["q"][()]))


def _implicit_with_lam(d):
    d["scenario"]["controller"] = "implicit"


BAD_INPUTS = [
    ("unknown key", lambda d: d["gains"].update(gama=2.0), "gains.gama", "unknown key"),
    ("unknown table", lambda d: d.update(gainz={"gamma": 2.0}), "gainz", "unknown key"),
    ("wrong type", lambda d: d["gains"].update(gamma="fast"), "gains.gamma", "number"),
    ("bool for a number", lambda d: d["gains"].update(gamma=True), "gains.gamma", "number"),
    ("string for a bool", lambda d: d["robot"].update(armature="off"), "robot.armature", "boolean"),
    ("out of range", lambda d: d["gains"].update(gamma=-1.0), "gains.gamma", "greater than 0"),
    ("pulling force", lambda d: d["task"].update(f_d_N=[-10.0]), "task.f_d_N[0]", "greater than 0"),
    ("K_s length", lambda d: d["gains"].update(K_s=[1.0, 2.0]), "gains.K_s", "needs 6"),
    ("missing K_f", lambda d: d["gains"].pop("K_f"), "gains.K_f", "needs K_f"),
    ("lam with implicit", _implicit_with_lam, "gains.lam", "explicit controller"),
    (
        "bad controller",
        lambda d: d["scenario"].update(controller="pid"),
        "scenario.controller",
        "implicit",
    ),
    (
        "unreachable circle",
        lambda d: d["surface"].update(center_m=[2.5, 0.0, 0.2]),
        "task",
        "cannot be followed",
    ),
    (
        "non-orthonormal plane",
        lambda d: d["surface"].update(n0=[0.0, 0.0, 2.0]),
        "surface",
        "orthonormal",
    ),
    ("dt does not divide period", lambda d: d["sim"].update(dt_s=0.0007), "sim.dt_s", "divide"),
    (
        "run too short",
        lambda d: d["scenario"].update(duration_s=0.002),
        "scenario.duration_s",
        "at least 10",
    ),
    (
        "run too long",
        lambda d: d["scenario"].update(duration_s=1e9),
        "scenario.duration_s",
        "at most",
    ),
    (
        "delay not whole periods",
        lambda d: d.update(sensor={"delay_s": 0.0004}),
        "sensor.delay_s",
        "whole number",
    ),
    (
        "huge initial offset",
        lambda d: d["initial"].update(joint_offset_rad=[3.0, 0, 0, 0, 0, 0]),
        "initial.joint_offset_rad",
        "divergence",
    ),
    (
        "joint limits",
        lambda d: d["task"].update(
            ik_guess_rad=[0.357 + 6.283185307179586, 1.513, -3.544, -0.629, -0.433, 0.841]
        ),
        "task.ik_guess_rad",
        "limits",
    ),
    (
        "unknown metric",
        lambda d: d["claims"][0].update(metric="speed"),
        "claims[0].metric",
        "unknown metric",
    ),
    ("unknown robot", lambda d: d["robot"].update(builtin="kuka"), "robot.builtin", "puma560"),
    (
        "missing urdf",
        lambda d: [
            d["robot"].pop("builtin"),
            d["robot"].pop("armature"),
            d["robot"].update(urdf="nope.urdf", ee_frame="tool"),
        ],
        "robot.urdf",
        "does not exist",
    ),
    ("NaN", lambda d: d["task"].update(radius_m=float("nan")), "task.radius_m", "finite"),
]


@pytest.mark.parametrize("label,edit,field,words", BAD_INPUTS, ids=[b[0] for b in BAD_INPUTS])
def test_bad_input_gives_one_clear_line(tmp_path, capsys, label, edit, field, words):
    p = _write(tmp_path, edit)
    rc = main(["run", str(p), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1, err
    assert str(p) in lines[0] and field in lines[0] and words in lines[0], lines[0]
    assert not (tmp_path / "out").exists()  # nothing written for bad input


@pytest.mark.parametrize(
    "args,words",
    [
        (["run", "no-such-scenario"], "scenarios are:"),
        (["run", "missing.toml"], "file not found"),
        (["run", "liu-arimoto-explicit", "--set", "gains"], "dotted.key=value"),
        (["run", "liu-arimoto-explicit", "--set", "gains.K_s=[1,2,3]"], "gains.K_s"),
        (["run", "liu-arimoto-explicit", "--duration", "-1"], "--duration"),
        (["run", "liu-arimoto-explicit", "--bogus"], "--bogus"),
        (["reproduce", "not-a-paper-scenario"], "unknown scenario"),
    ],
)
def test_bad_command_lines(tmp_path, capsys, args, words):
    rc = main(
        args
        + (
            ["--out", str(tmp_path)]
            if args[0] in ("run", "reproduce") and "--bogus" not in args
            else []
        )
    )
    err = capsys.readouterr().err
    assert rc == 2, err
    assert len([x for x in err.splitlines() if x.strip()]) == 1 and words in err, err


def test_not_toml_and_debug_traceback(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text("this is = = not toml")
    r = _run_cli(["run", str(p)])
    assert r.returncode == 2 and "not valid TOML" in r.stderr and "Traceback" not in r.stderr
    r = _run_cli(["--debug", "run", str(p)])
    assert r.returncode != 0 and "Traceback" in r.stderr  # --debug shows where it came from


def test_library_scenarios_validate_and_mark_chosen_values():
    """Every shipped scenario validates, cites its source and has claims, with the papers' values:
    Liu & Arimoto's gains (SPEC A.6), Table I and (B21) for the rigid grasp (SPEC B.4)."""
    from coforce.kinds import load_scenario
    from coforce.kinds.arm_grasp.schema import ArmGraspScenario
    from coforce.kinds.cooperation.schema import CoopScenario
    from coforce.kinds.rigid_grasp.schema import GraspScenario

    for name in library_names():
        sc, raw = load_scenario(library_path(name))
        assert sc.scenario.citation and sc.claims
        assert "chosen" in library_path(name).read_text()
        if isinstance(sc, CoopScenario):
            betas = sc.gains.beta if isinstance(sc.gains.beta, list) else [sc.gains.beta]
            assert (
                len(set(betas)) == 1 and not sc.gains.experimental_unequal_gains
            )  # Theorem 4's condition
            continue
        if isinstance(
            sc, ArmGraspScenario
        ):  # SPEC B.5: two PUMA 560, wrists not aligned, a light box
            assert sc.arms.builtin == "puma560" and len(sc.arms.bases) == 2
            assert any(sc.box.misalignment_m) and sc.box.mass_kg <= 2.0
            continue
        if isinstance(sc, GraspScenario):
            assert sc.robots.mass_kg == 1.5 and sc.load.radius_m == 0.1
            assert sc.load.damping_N_s_m == 25.0 and sc.load.rot_damping_N_m_s == 0.5
            np.testing.assert_allclose(
                sc.robots.grasp_angles_rad, [0.3, 0.3 + 2 * np.pi / 3, 0.3 - 2 * np.pi / 3]
            )
            if sc.force is not None:
                assert sc.force.f_d_N == [-20.92, -6.51, 16.12, -14.93, 4.89, 21.35]
            continue
        if sc.sim.engine == "franka":  # a robot: gains chosen for its friction, said so
            assert "[gains]                   # chosen" in library_path(name).read_text()
            assert sc.task.f_d_N == [10.0] and sc.task.radius_m == 0.07
            continue
        # the paper's gains (a 7-joint arm repeats the elbow's 50 for its extra joint)
        paper_Ks = [50.0, 30.0, 50.0, 10.0, 10.0, 0.5]
        Ks = list(sc.gains.K_s)
        assert sc.gains.gamma == 2.0 and Ks in (paper_Ks, paper_Ks[:3] + [50.0] + paper_Ks[3:])
        if sc.scenario.controller == "explicit":
            assert sc.gains.lam == 0.01 and list(sc.gains.K_f) == [100.0]
        assert sc.task.f_d_N == [10.0]
        if sc.surface.type == "tilting_plane":  # the paper's circle
            assert sc.task.radius_m == 0.07 and sc.surface.alpha0_rad == pytest.approx(np.pi / 4)


def test_non_urdf_file_and_out_is_a_file(tmp_path):
    junk = tmp_path / "junk.urdf"
    junk.write_text("hello, I am not XML")
    p = _write(
        tmp_path,
        lambda d: [
            d["robot"].pop("builtin"),
            d["robot"].pop("armature"),
            d["robot"].update(urdf=str(junk), ee_frame="tool"),
        ],
    )
    r = _run_cli(["run", str(p)])
    assert (
        r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "not a URDF" in r.stderr
    ), r.stderr
    f = tmp_path / "a_file"
    f.write_text("x")
    r = _run_cli(["run", "liu-arimoto-explicit", "--out", str(f), "--duration", "0.05"])
    assert (
        r.returncode == 2
        and len(r.stderr.strip().splitlines()) == 1
        and "Traceback" not in r.stderr
    ), r.stderr


def test_singular_start_is_rejected(tmp_path, capsys):
    """A circle whose first point asks for the PUMA's zero pose (q5 = 0: joints 4 and 6 aligned,
    the wrist singularity) is rejected on load with the field and the time of the singularity."""
    from coforce.models import Robot

    arm = Robot.from_builtin("puma560")  # no tool offset: the flange at the wrist centre
    pose = arm.ee_pose(arm.new_data(), np.zeros(6))
    R = pose.rotation
    r = 0.07
    n0, b0 = (
        -R[:, 2],
        R[:, 0],
    )  # tool z = −n0 and tool x = b0 at α = 0 (see circle_on_tilting_plane)
    center = pose.translation - r * b0  # the circle starts at c + r·b0

    def edit(d):
        d["robot"].pop("tool_offset_m")
        d["surface"].update(
            center_m=center.tolist(),
            alpha0_rad=0.0,
            amplitude_rad=0.0,
            n0=n0.tolist(),
            b0=b0.tolist(),
        )
        d["task"]["ik_guess_rad"] = [0.0, 0.01, -0.01, 0.0, 0.0, 0.0]

    p = _write(tmp_path, edit)
    rc = main(["run", str(p), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "task" in err and "singular configuration at t = 0 s" in err, err
