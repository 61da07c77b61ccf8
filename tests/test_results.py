"""Run folder (atomic, never corrupt) and metric definitions on synthetic signals."""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest

from coforce.results.metrics import compute_metrics, decay_rate, settling_time
from coforce.results.run_folder import RunFolder, read_trajectory
from coforce.results.toml_writer import write_toml
from coforce.results.trajectory import Trajectory


def test_decay_rate_recovers_a_known_exponential():
    t = np.linspace(0, 4, 4001)
    e = 0.03 * np.exp(-1.7 * t) * (1 + 0.3 * np.cos(9 * t) ** 2) + 1e-6  # oscillating, with a floor
    assert decay_rate(t, e) == pytest.approx(1.7, rel=0.03)
    assert math.isnan(decay_rate(t[:5], e[:5]))


def test_settling_time_definition():
    t = np.arange(10) * 0.1
    e = np.array([5, 3, 1, 0.1, 0.5, 0.05, 0.01, 0.01, 0.0, 0.0])
    assert settling_time(t, e, 0.2) == pytest.approx(0.5)  # last sample above 0.2 is t = 0.4
    assert settling_time(t, e, 10.0) == 0.0
    assert settling_time(t, np.ones(10), 0.5) is None  # never settles


def _traj(K=50):
    t = np.arange(K) * 0.01
    rng = np.random.default_rng(0)
    sig = {
        "q": rng.standard_normal((K, 2)),
        "q_d": np.zeros((K, 2)),
        "f": 10 + np.exp(-t)[:, None],
        "f_d": np.full((K, 1), 10.0),
        "phi": 1e-12 * rng.standard_normal((K, 1)),
        "V": np.exp(-t),
    }
    return Trajectory(t, sig, {k: "u" for k in sig}, {"period_s": 0.01})


def test_metrics_on_a_synthetic_trajectory():
    m = compute_metrics(_traj(), wall_time_s=0.1)
    assert m["lyapunov_increase_fraction"] == 0.0 and m["lyapunov_first_increase_ratio"] == 0.0
    assert m["final_force_error_N"] == pytest.approx(math.exp(-0.49))
    assert m["realtime_factor"] == pytest.approx(0.49 / 0.1)
    json.dumps(m, allow_nan=False)  # metrics.json never holds NaN/Inf


def test_run_folder_roundtrip_and_status(tmp_path):
    raw = {
        "scenario": {"name": "x", "duration_s": 1.0, "notes": ['a "quoted" note']},
        "gains": {"K_s": [1.0, 2.0]},
        "claims": [{"id": "c", "op": "<", "value": 1e-6}],
    }
    rf = RunFolder.create(tmp_path, "x", scenario_raw=raw, seed=3)
    meta = json.loads((tmp_path / "x" / "meta.json").read_text())
    assert meta["status"] == "running"  # an interrupted run is visibly incomplete
    assert tomllib.loads((tmp_path / "x" / "scenario.toml").read_text()) == raw
    tr = _traj()
    rf.write_trajectory(tr)
    back = read_trajectory(tmp_path / "x" / "trajectory.h5")
    for k in tr.signals:
        np.testing.assert_array_equal(back[k], tr[k])
        assert back.units[k] == "u"
    rf.finish(status="complete", diagnosis=None, wall_time_s=0.5)
    assert json.loads((tmp_path / "x" / "meta.json").read_text())["status"] == "complete"


def test_failed_write_leaves_previous_file_intact(tmp_path):
    """A write that fails half-way (h5py cannot store an object array) leaves the previous
    trajectory.h5 untouched and no temporary file behind."""
    rf = RunFolder.create(tmp_path, "x", scenario_raw={"a": 1}, seed=0)
    good = _traj()
    rf.write_trajectory(good)
    bad = _traj()
    bad.signals["zz_bad"] = np.array([object()] * len(bad.t), dtype=object)
    with pytest.raises(TypeError):
        rf.write_trajectory(bad)
    back = read_trajectory(tmp_path / "x" / "trajectory.h5")
    assert "zz_bad" not in back.signals
    np.testing.assert_array_equal(back["q"], good["q"])
    assert not list((tmp_path / "x").glob(".*.tmp"))


def test_write_toml_roundtrip_of_library_scenarios():
    from coforce.scenarios.library import library_names, library_path

    for name in library_names():
        data = tomllib.loads(library_path(name).read_text())
        assert tomllib.loads(write_toml(data)) == data
