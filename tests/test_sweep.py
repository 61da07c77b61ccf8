"""``coforce sweep`` (coforce.sweep): the grid, dask against serial, resuming after a kill."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from coforce.errors import ScenarioError
from coforce.sweep import SweepSpec, grid, library_sweeps, load_sweep_file, parse_param, run_sweep


def test_param_parsing_and_grid():
    assert parse_param("gains.lam=0.005,0.01") == ("gains.lam", [0.005, 0.01])
    assert parse_param("task.goal=[0.0, 0.3, 0.1],[1.0, 0.3, 0.1]") == (
        "task.goal",
        [[0.0, 0.3, 0.1], [1.0, 0.3, 0.1]],
    )
    assert parse_param('sim.integrator="rk4","euler"') == ("sim.integrator", ["rk4", "euler"])
    for bad in ("gains.lam", "gains.lam=", "sim.integrator=rk4"):
        with pytest.raises(ScenarioError):
            parse_param(bad)
    spec = SweepSpec(
        "rigid-grasp-trapezoid",
        [parse_param("gains.k_I_per_s=1.0,2.0"), parse_param("gains.K_p_N_m=1000.0,3000.0,5000.0")],
        seeds=2,
    )
    pts = grid(spec)
    assert len(pts) == 12 and len({p["id"] for p in pts}) == 12  # every point its own folder
    assert (
        grid(spec)[5]["id"] == pts[5]["id"]
    )  # and the same one each time (what resuming relies on)


def test_shipped_sweep_files_validate():
    from coforce.kinds import load_scenario
    from coforce.runtime.nodes import scenario_hash  # noqa: F401  (run_point's hash)
    from coforce.scenarios.library import resolve_scenario

    sweeps = library_sweeps()
    assert {
        "robust-force-sensor",
        "robust-control-period",
        "robust-model-error",
        "open-contact-keeping",
        "open-rotating-load",
        "open-friction-cone",
    } <= set(sweeps)
    for name, path in sweeps.items():
        spec = load_sweep_file(path)
        assert spec.text and spec.metrics
        for p in grid(spec):  # every point of every shipped sweep is a valid scenario
            load_scenario(resolve_scenario(spec.scenario), p["overrides"])


def test_dask_and_serial_give_the_same_table_and_a_rerun_skips_everything(tmp_path):
    spec = SweepSpec(
        "rigid-grasp-trapezoid",
        [parse_param("gains.k_I_per_s=1.0,4.0"), parse_param("gains.K_p_N_m=1000.0,3000.0")],
        fixed=["scenario.duration_s=0.4"],
        metrics=["final_load_error"],
    )
    a = run_sweep(spec, out_dir=tmp_path / "dask", workers=2)
    b = run_sweep(spec, out_dir=tmp_path / "serial", serial=True)
    assert a["ran"] == b["ran"] == 4
    key = lambda r: r["id"]  # noqa: E731
    for ra, rb in zip(sorted(a["rows"], key=key), sorted(b["rows"], key=key)):
        assert (
            ra["status"] == rb["status"] == "complete"
            and ra["final_load_error"] == rb["final_load_error"]
        )
    again = run_sweep(spec, out_dir=tmp_path / "serial", serial=True)
    assert again["ran"] == 0 and again["skipped"] == 4
    rows = list(csv.DictReader(open(a["folder"] / "sweep.csv")))
    assert len(rows) == 4 and {
        "gains.k_I_per_s",
        "gains.K_p_N_m",
        "final_load_error",
        "status",
    } <= set(rows[0])
    assert (a["folder"] / "figures" / "final_load_error.png").exists() and (
        a["folder"] / "sweep.h5"
    ).exists()


def test_a_killed_sweep_resumes_without_redoing_finished_points(tmp_path):
    out = tmp_path / "out"
    cmd = [
        sys.executable,
        "-m",
        "coforce.cli",
        "sweep",
        "rigid-grasp-trapezoid",
        "--param",
        "gains.k_I_per_s=0.5,1.0,2.0,4.0,8.0,16.0",
        "--set",
        "scenario.duration_s=1.5",
        "--serial",
        "--out",
        str(out),
    ]
    runs = out / "sweep-rigid-grasp-trapezoid-k_I_per_s" / "runs"
    p = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    try:
        end = time.monotonic() + 120
        while time.monotonic() < end and len(list(runs.glob("*/point.json"))) < 2:
            time.sleep(0.05)
        os.killpg(p.pid, signal.SIGKILL)  # mid-sweep, by process group id
        p.wait(timeout=10)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)
    done = {
        f.parent.name: (f.stat().st_mtime_ns, json.loads(f.read_text()))
        for f in runs.glob("*/point.json")
    }
    assert 2 <= len(done) < 6
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"({len(done)} already done, {6 - len(done)} run" in r.stdout.replace("\n", " ")
    after = {f.parent.name: f.stat().st_mtime_ns for f in runs.glob("*/point.json")}
    assert len(after) == 6
    for pid, (mtime, row) in done.items():
        assert (
            after[pid] == mtime and row["status"] == "complete"
        )  # finished points were not redone
    rows = list(csv.DictReader(open(runs.parent / "sweep.csv")))
    why = {f.parent.name: json.loads(f.read_text())["diagnosis"] for f in runs.glob("*/point.json")}
    assert len(rows) == 6 and all(r["status"] == "complete" for r in rows), why


def test_bad_sweep_input_is_one_line(tmp_path, capsys):
    from coforce.cli import main

    f = tmp_path / "bad.toml"
    f.write_text(
        '[sweep]\nscenario = "rigid-grasp-trapezoid"\n[[param]]\nkey = "gains.k_I_per_s"\n'
    )
    for argv, words in (
        (["sweep", str(f)], "values"),
        (["sweep", "rigid-grasp-trapezoid"], "at least one --param"),
        (["sweep", "rigid-grasp-trapezoid", "--param", "gains.nope=1.0"], "gains.nope"),
    ):
        rc = main(argv + ["--out", str(tmp_path / "o"), "--serial"])
        err = capsys.readouterr().err
        assert rc == 2 and words in err and len(err.strip().splitlines()) == 1, err
