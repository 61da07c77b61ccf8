"""Force sensor model: ideal by default; bias, noise (seeded) and delay (whole samples)."""

from __future__ import annotations

import numpy as np
import pytest

from coforce.sim import ForceSensor


def test_ideal_sensor_is_the_identity():
    s = ForceSensor(period_s=1e-3)
    f = np.array([3.0])
    out = s.measure(f)
    assert s.ideal and np.array_equal(out, f) and out is not f


def test_delay_bias_and_noise():
    s = ForceSensor(period_s=1e-3, delay_s=3e-3, bias_N=0.5)
    assert s.delay_samples == 3
    reads = [s.measure(np.array([float(k)]))[0] for k in range(8)]
    # the first reading is held until the delay line fills, then samples come 3 late, + bias
    assert reads == [0.5, 0.5, 0.5, 0.5, 1.5, 2.5, 3.5, 4.5]
    a = ForceSensor(period_s=1e-3, noise_std_N=0.1, seed=4)
    b = ForceSensor(period_s=1e-3, noise_std_N=0.1, seed=4)
    xa = np.array([a.measure(np.zeros(1))[0] for _ in range(4000)])
    xb = np.array([b.measure(np.zeros(1))[0] for _ in range(4000)])
    np.testing.assert_array_equal(xa, xb)  # reproducible from the seed
    assert (
        abs(xa.std() - 0.1) < 0.005 and abs(xa.mean()) < 0.005
    )  # N(0, σ²): 4000 samples, ~3σ bounds
    a.reset()
    assert a.measure(np.zeros(1))[0] == xb[0]  # reset restarts the noise stream


def test_invalid_sensor():
    with pytest.raises(ValueError):
        ForceSensor(period_s=1e-3, noise_std_N=-1.0)


def test_explicit_controller_with_a_noisy_delayed_sensor(tmp_path):
    """The explicit law integrates the measured force: zero-mean noise averages out in ΔF, so
    the true force still converges to f_d (within a few noise σ); a bias does not average out
    and shifts the true force by −bias (the integral drives the *measured* error to zero)."""
    from coforce.kinds.pipeline import run_scenario

    noisy = run_scenario(
        "liu-arimoto-explicit",
        out_dir=tmp_path,
        duration_s=1.0,
        overrides=["sensor.noise_std_N=0.2", "sensor.delay_s=0.001"],
        figures=False,
    )
    assert noisy.status == "complete"
    assert (
        noisy.metrics["final_force_error_N"] < 0.3
        and noisy.metrics["max_constraint_residual"] < 1e-6
    )
    biased = run_scenario(
        "liu-arimoto-explicit",
        out_dir=tmp_path,
        duration_s=2.0,
        overrides=["sensor.bias_N=0.5"],
        figures=False,
    )
    from coforce.results.run_folder import read_trajectory

    tr = read_trajectory(biased.folder / "trajectory.h5")
    late = tr.t > 1.5
    mean_err = float(np.mean(tr["f"][late, 0] - tr["f_d"][late, 0]))
    assert mean_err == pytest.approx(-0.5, abs=0.1)
