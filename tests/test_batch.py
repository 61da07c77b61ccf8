"""The batched planar-load path (coforce.sim.grasp_batch) equals the scenarios run one by one."""

from __future__ import annotations

import numpy as np

from coforce.control.rigid_grasp import (
    DecentralizedSqueezeController,
    GraspGains,
    RobotBank,
    RobotPlan,
)
from coforce.models.grasp import Grasp, grasp_points_on_circle
from coforce.sim.grasp_batch import simulate_grasp_batch
from coforce.sim.grasp_plant import GraspPlant, LoadParams
from coforce.sim.grasp_simulate import simulate_grasp
from coforce.trajectories.load import Trapezoid


def _bank(g, plan, kI, Kp, scale):
    f = scale * 21.9 * g.inward_normals(0.0)
    return RobotBank(
        [
            DecentralizedSqueezeController(
                i,
                RobotPlan(plan, tuple(g.r[i])),
                GraspGains(Kp, 100.0, kI),
                period_s=1e-3,
                f_des=f[i],
            )
            for i in range(g.n)
        ],
        plan,
        g.r,
    ), f


def test_batch_equals_one_by_one():
    g = Grasp(grasp_points_on_circle(0.1, 0.3 + 2 * np.pi * np.arange(3) / 3))
    plant = GraspPlant(g, 1.5, LoadParams(1.0, 0.004), dt_s=1e-3)
    plan = Trapezoid((0, 0, 0), (0, 0.3, 0.1), 1.0, 0.25, 0.1)
    cases = [(1.0, 3000.0, 1.0), (4.0, 1000.0, 0.5), (2.0, 5000.0, 1.5), (8.0, 2000.0, 1.0)]
    offsets = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.0]])
    banks = [_bank(g, plan, *c)[0] for c in cases]
    res = simulate_grasp_batch(plant, banks, duration_s=0.6, clock_offsets_s=offsets)
    for b, c in enumerate(cases):
        bank, f = _bank(g, plan, *c)
        one = simulate_grasp(
            plant, bank, plan=plan, duration_s=0.6, f_des=f, clock_offsets_s=offsets[b]
        ).trajectory
        assert np.max(np.abs(res["x_c"][:, b] - one["x_c"])) < 1e-12
        assert np.max(np.abs(res["f"][:, b].reshape(len(one), -1) - one["f"])) < 1e-9
    assert np.ptp(res["x_c"][-1, :, 1]) > 1e-4  # the scenarios do differ


def test_a_diverging_scenario_stops_the_batch_with_its_index_and_keeps_the_samples():
    g = Grasp(grasp_points_on_circle(0.1, 0.3 + 2 * np.pi * np.arange(3) / 3))
    plant = GraspPlant(g, 1.5, LoadParams(1.0, 0.004), dt_s=1e-3)
    plan = Trapezoid((0, 0, 0), (0, 0.3, 0.1), 1.0, 0.25, 0.1)
    banks = [
        _bank(g, plan, *c)[0] for c in [(1.0, 3000.0, 1.0), (1.0, 3000.0, 1.0), (1e9, 3000.0, 1.0)]
    ]  # k_I = 1e9 /s: unstable
    res = simulate_grasp_batch(plant, banks, duration_s=0.6, max_force_N=1e4)
    assert res["status"] == "aborted" and "scenario 2 of the batch" in res["diagnosis"], res[
        "diagnosis"
    ]
    K = len(res["t"])
    assert 1 <= K < 601 and res["x_c"].shape == (K, 3, 3) and res["f"].shape == (K, 3, 3, 2)
    assert np.all(np.isfinite(res["x_c"]))
    assert np.max(np.abs(res["f"][:, :2])) < 1e3  # the stable scenarios were fine up to the stop
    ok = simulate_grasp_batch(plant, banks[:2], duration_s=0.6)
    assert ok["status"] == "complete" and len(ok["t"]) == 601
    np.testing.assert_array_equal(
        ok["x_c"][:K], res["x_c"][:, :2]
    )  # the batch's other rows are untouched by the failing one


def test_bench_quick_runs_and_reports_every_figure(tmp_path):
    """``coforce bench --quick`` as a smoke test: it runs, prints the table and writes the JSON and
    the scaling figure. No timing is asserted (benchmarks measure; tests do not time)."""
    import json

    from coforce.cli import main

    rc = main(
        [
            "bench",
            "--quick",
            "--json",
            str(tmp_path / "b.json"),
            "--figure",
            str(tmp_path / "s.png"),
        ]
    )
    assert rc == 0
    d = json.loads((tmp_path / "b.json").read_text())
    for key in (
        "liu-arimoto-explicit controller step",
        "pin.rnea (PUMA 560)",
        "explicit step / rnea",
        "scaling",
    ):
        assert key in d
    assert any(k.startswith("batch of") for k in d) and any("rigid grasp N = 1000" in k for k in d)
    assert any(k.startswith("dask sweep") for k in d) and any(
        k.startswith("distributed lock-step") for k in d
    )
    assert (tmp_path / "s.png").stat().st_size > 0
