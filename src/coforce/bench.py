"""``coforce bench``: timing figures measured in one run (medians with min and max).

Not a test: the machines are shared and noisy; compare ratios measured in the same run.
"""

from __future__ import annotations

import os
import platform
import statistics
import time

import numpy as np

__all__ = ["run_bench", "print_bench"]


def _time_calls(fn, *, calls: int, repeats: int) -> dict:
    """Per-call time [µs]: median, min and max over ``repeats`` batches of ``calls`` calls."""
    fn()
    per = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        per.append((time.perf_counter() - t0) / calls * 1e6)
    return {"median_us": statistics.median(per), "min_us": min(per), "max_us": max(per), "calls": calls, "repeats": repeats}


def _cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def run_bench(*, quick: bool = False) -> dict:
    import pinocchio as pin

    from coforce import __version__
    from coforce.scenarios.build import library_path, load_and_build
    from coforce.signals import Measurement
    from coforce.sim.simulate import simulate

    repeats = 5 if quick else 15
    calls = 300 if quick else 1000
    out: dict = {"machine": {
        "cpu": _cpu_name(), "cores": os.cpu_count(), "python": platform.python_version(),
        "numpy": np.__version__, "pinocchio": pin.__version__, "coforce": __version__}}
    for name in ("liu-arimoto-explicit", "liu-arimoto-implicit"):
        setup, _ = load_and_build(str(library_path(name)), ["scenario.duration_s=0.5"])
        ctl = setup.controller
        y = Measurement(t=0.123, q=setup.q0, dq=setup.dq0, f=np.array([9.5]))
        m = ctl.initial_memory()
        out[f"{name} controller step"] = _time_calls(lambda: ctl(0.123, y, m), calls=calls, repeats=repeats)
    model, data = setup.robot.model, setup.robot.new_data()
    q, v, a = setup.q0, setup.dq0, np.zeros(setup.robot.n)
    out["pin.rnea (PUMA 560)"] = _time_calls(lambda: pin.rnea(model, data, q, v, a), calls=calls * 10, repeats=repeats)
    step = out["liu-arimoto-explicit controller step"]["median_us"]
    out["explicit step / rnea"] = {"ratio": step / out["pin.rnea (PUMA 560)"]["median_us"]}
    # closed loop, with the scenario's integrator (RK4 at 1 ms) and the cheaper alternatives
    dur = 0.5 if quick else 2.0
    for integ in ("rk4", "rk2", "euler"):
        rtf, resid = [], 0.0
        for _ in range(3 if quick else 5):
            setup, _ = load_and_build(str(library_path("liu-arimoto-explicit")), [f"scenario.duration_s={dur}", f"sim.integrator={integ!r}"])
            res = simulate(setup.plant, setup.controller, q0=setup.q0, dq0=setup.dq0, duration_s=dur, desired=setup.desired,
                           sensor=setup.sensor, tau_init=setup.tau_init)
            rtf.append(dur / res.wall_time_s)
            resid = float(np.max(np.abs(res.trajectory["phi"])))
        label = "closed loop real-time factor (explicit, 1 kHz, RK4 1 ms)" if integ == "rk4" else f"closed loop real-time factor, {integ} 1 ms"
        out[label] = {"median": statistics.median(rtf), "min": min(rtf), "max": max(rtf), "simulated_s": dur, "runs": len(rtf),
                      "max_constraint_residual": resid}
    out.update(_grasp_bench(quick))
    # two PUMA 560 in a closed chain (SPEC A.5), explicit cooperation law
    from coforce.coop_runner import build_cooperation
    from coforce.sim.cooperation_simulate import simulate_cooperation

    sc, _ = load_and_build(str(library_path("cooperation-puma-explicit")), [f"scenario.duration_s={0.5 if quick else 1.0}"])
    plant, ctls, q0, dq0 = build_cooperation(sc)
    res = simulate_cooperation(plant, ctls, q0=q0, dq0=dq0, duration_s=sc.scenario.duration_s)
    out["two-PUMA cooperation, explicit, 1 kHz, RK4 1 ms"] = {"median": sc.scenario.duration_s / res.wall_time_s, "min": sc.scenario.duration_s / res.wall_time_s,
                                                            "max": sc.scenario.duration_s / res.wall_time_s, "simulated_s": sc.scenario.duration_s, "runs": 1,
                                                            "max_constraint_residual": float(np.max(np.abs(res.trajectory["phi"])))}
    out.update(_runtime_bench(quick))
    out.update(_sweep_bench(quick))
    out["targets"] = {"controller step median_us": 20.0, "simulation realtime_factor": 30.0,
                      "rigid grasp realtime_factor N=3/100/1000": [200.0, 20.0, 2.0]}
    return out


def _grasp_setup(n: int, integrator: str):
    """N robots evenly on the rim of the paper's load, inward squeeze of 21.9 N each, the
    shipped scenario's gains, decentralized law (B14 + B20), trapezoid of SPEC B.4 (a)."""
    from coforce.control.rigid_grasp import DecentralizedSqueezeController, GraspGains, RobotBank, RobotPlan
    from coforce.models.grasp import Grasp, grasp_points_on_circle
    from coforce.sim.grasp_plant import GraspPlant, LoadParams
    from coforce.trajectories.load import Trapezoid

    g = Grasp(grasp_points_on_circle(0.1, 0.3 + 2 * np.pi * np.arange(n) / n))
    plant = GraspPlant(g, 1.5, LoadParams(1.0, 0.004), dt_s=1e-3, integrator=integrator)
    plan = Trapezoid((0, 0, 0), (0, 0.3, 0.1), 2.0, 0.5, 0.5)
    f = 21.9 * g.inward_normals(0.0)
    ctls = [DecentralizedSqueezeController(i, RobotPlan(plan, tuple(g.r[i])), GraspGains(3000.0, 100.0, 2.0), period_s=1e-3, f_des=f[i])
            for i in range(n)]
    return plant, RobotBank(ctls, plan, g.r), plan, f


def _grasp_bench(quick: bool) -> dict:
    from coforce.sim.grasp_simulate import simulate_grasp

    out = {}
    dur = 0.5 if quick else 2.0
    for integ in ("rk4", "euler"):
        for n in (3, 100, 1000):
            plant, bank, plan, f = _grasp_setup(n, integ)
            rtf = []
            for _ in range(2 if quick else 3):
                res = simulate_grasp(plant, bank, plan=plan, duration_s=dur, f_des=f)
                rtf.append(dur / res.wall_time_s)
            out[f"rigid grasp N = {n}, decentralized, {integ} 1 ms"] = {
                "median": statistics.median(rtf), "min": min(rtf), "max": max(rtf), "simulated_s": dur, "runs": len(rtf),
                "wall_per_step_us": 1e3 / statistics.median(rtf)}
    plant, bank, plan, f = _grasp_setup(3, "rk4")
    x, v, fm = plant.grasp.positions(np.zeros(3)), np.zeros((3, 2)), f.copy()
    mem = bank.initial_memory()
    out["rigid grasp bank step, N = 3 (all robots)"] = _time_calls(lambda: bank.step(np.full(3, 0.7), x, v, fm, mem),
                                                                  calls=300 if quick else 1000, repeats=5)
    return out


def _runtime_bench(quick: bool) -> dict:
    """The distributed runtime (coforce.runtime), processes on this machine over loopback:
    lock-step throughput for 2 and 3 robots; real-time round trips and deadline misses at
    1 kHz and 250 Hz (3 robots). Skipped without eclipse-zenoh."""
    try:
        import zenoh  # noqa: F401
    except ImportError:
        return {"distributed runtime": {"skipped": "eclipse-zenoh not installed (pip install '.[runtime]')"}}
    import json
    import tempfile
    from pathlib import Path

    from coforce.runtime.nodes import launch

    out = {}
    dur = 0.5 if quick else 2.0
    with tempfile.TemporaryDirectory() as tmp:
        for name, n in (("cooperation-planar-explicit", 2), ("rigid-grasp-trapezoid", 3)):
            rc, folder, _ = launch(name, out_dir=Path(tmp) / "ls", duration_s=dur, timeout_s=300)
            if folder is None:
                continue
            meta = json.loads((folder / "meta.json").read_text())
            steps = int(round(dur / 1e-3)) + 1
            out[f"distributed lock-step, {n} robots ({name})"] = {"steps_per_s": steps / meta["wall_time_s"], "status": meta["status"]}
        for period, label in ((1e-3, "1 kHz"), (4e-3, "250 Hz")):
            rc, folder, _ = launch("rigid-grasp-trapezoid", out_dir=Path(tmp) / "rt", mode="realtime", duration_s=dur,
                                   overrides=[f"control.period_s={period}"], watchdog_periods=10**6, timeout_s=300)
            if folder is None:
                continue
            rt = json.loads((folder / "runtime.json").read_text())
            rob = rt["robots"]
            out[f"distributed real-time {label}, 3 robots"] = {
                "rtt_median_us": float(np.median([r["rtt_median_us"] for r in rob if r["rtt_median_us"]])),
                "rtt_p99_us": float(np.max([r["rtt_p99_us"] for r in rob if r["rtt_p99_us"]])),
                "miss_rate": sum(r["deadline_misses"] for r in rob) / max(1, sum(r["sent"] for r in rob)),
                "plant_overruns": rt["plant_overruns"]}
    return out


def _sweep_bench(quick: bool) -> dict:
    """The same sweep serially and on a 2-worker LocalCluster (127.0.0.1). The cluster's start-up
    (spawning workers that import coforce, about 2-3 s) is timed apart: it is paid once per
    sweep, so long sweeps see the steady-state ratio."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        return {"dask sweep": {"skipped": "dask not installed (pip install '.[sweep]')"}}
    import tempfile
    from pathlib import Path

    from coforce.sweep import ONE_THREAD, SweepSpec, parse_param, run_sweep

    n = 4 if quick else 8
    spec = SweepSpec("liu-arimoto-explicit", [parse_param("gains.lam=" + ",".join(f"{0.005 * (k + 1):g}" for k in range(n)))],
                     fixed=[f"scenario.duration_s={1.0 if quick else 3.0}"])
    reps = 1 if quick else 3
    with tempfile.TemporaryDirectory() as tmp:
        # serial first, with no cluster alive (idle workers and the scheduler would slow it: measured)
        serials = [run_sweep(spec, out_dir=Path(tmp) / f"s{rep}", serial=True, figures=False)["wall_s"] for rep in range(reps)]
        t0 = time.perf_counter()
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
                               env=ONE_THREAD)
        client = Client(cluster)
        client.run(lambda: __import__("coforce.runner"))  # workers ready, coforce imported
        startup = time.perf_counter() - t0
        try:
            pars = [run_sweep(spec, out_dir=Path(tmp) / f"p{rep}", scheduler=cluster.scheduler_address, figures=False)["wall_s"]
                    for rep in range(reps)]
        finally:
            client.close()
            cluster.close()
    serial, par = statistics.median(serials), statistics.median(pars)
    return {f"dask sweep, {n} runs, 2 workers vs serial": {"ratio": serial / par, "min": min(serials) / max(pars), "max": max(serials) / min(pars),
                                                          "serial_s": serial, "dask_s": par, "startup_s": startup,
                                                          "ratio_with_startup": serial / (par + startup)}}


def print_bench(res: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    m = res["machine"]
    c = Console()
    c.print(f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy {m['numpy']}, pinocchio {m['pinocchio']}, coforce {m['coforce']}")
    t = Table(title="coforce bench")
    for col in ("figure", "median", "min", "max", "target"):
        t.add_column(col)
    for k, v in res.items():
        if k in ("machine", "targets"):
            continue
        if "skipped" in v:
            t.add_row(k, v["skipped"], "", "", "")
        elif "steps_per_s" in v:
            t.add_row(k, f"{v['steps_per_s']:.0f} steps/s", "", "", "")
        elif "miss_rate" in v:
            t.add_row(k + f" (round trip median / p99; {v['plant_overruns']} plant overruns)",
                      f"{v['rtt_median_us']:.0f} / {v['rtt_p99_us']:.0f} µs", f"misses {100 * v['miss_rate']:.1f} %", "", "")
        elif "median_us" in v:
            target = "≤ 20 µs" if "controller step" in k else ""
            t.add_row(k, f"{v['median_us']:.2f} µs", f"{v['min_us']:.2f}", f"{v['max_us']:.2f}", target)
        elif "ratio_with_startup" in v:
            t.add_row(k + f" (serial {v['serial_s']:.1f} s, dask {v['dask_s']:.1f} s + start-up {v['startup_s']:.1f} s; "
                      f"{v['ratio_with_startup']:.2f}× with start-up)", f"{v['ratio']:.2f}×", f"{v['min']:.2f}", f"{v['max']:.2f}", "≥ 1.8×")
        elif "ratio" in v:
            t.add_row(k, f"{v['ratio']:.1f}×", "", "", "")
        elif "rigid grasp N" in k:
            n = int(k.split("N = ")[1].split(",")[0])
            target = {3: "≥ 200×", 100: "≥ 20×", 1000: "≥ 2×"}[n] if "rk4" in k else ""
            t.add_row(k + f" ({v['wall_per_step_us']:.0f} µs/step)", f"{v['median']:.1f}×", f"{v['min']:.1f}", f"{v['max']:.1f}", target)
        else:
            t.add_row(k + f" (|φ| ≤ {v['max_constraint_residual']:.0e})", f"{v['median']:.2f}×", f"{v['min']:.2f}", f"{v['max']:.2f}",
                      "≥ 30×" if "RK4" in k and "PUMA cooperation" not in k else "")
    c.print(t)
