"""``coforce bench``: timing figures measured in one run (medians with min and max).

Not a test: the machines are shared and noisy; compare ratios measured in the same run.
"""

from __future__ import annotations

import os
import platform
import statistics
import time

import numpy as np

from coforce.errors import CoforceError
from coforce.results.figures import save_figure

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
    return {
        "median_us": statistics.median(per),
        "min_us": min(per),
        "max_us": max(per),
        "calls": calls,
        "repeats": repeats,
    }


def _cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


#: the stages of :func:`run_bench`, in order (its ``progress`` callback receives each name)
BENCH_STAGES = (
    "controller steps",
    "closed loop, three integrators",
    "compiled inner loop",
    "set-up of a run",
    "planar load",
    "two-PUMA cooperation",
    "rigid-grasp laws",
    "batched scenarios",
    "roboticstoolbox comparison",
    "scaling with N",
    "profile",
    "distributed runtime",
    "dask sweep",
)


def run_bench(*, quick: bool = False, progress=None) -> dict:
    """Every figure of ``coforce bench``; ``progress(stage)`` is called as each of
    :data:`BENCH_STAGES` starts (the profile is skipped with ``quick``)."""
    import pinocchio as pin

    def stage(name: str) -> None:
        if progress is not None:
            progress(name)

    from coforce import __version__
    from coforce.kinds.pipeline import load_and_build
    from coforce.scenarios.library import library_path
    from coforce.signals import Measurement
    from coforce.sim.simulate import simulate

    repeats = 5 if quick else 15
    calls = 300 if quick else 1000
    out: dict = {
        "machine": {
            "cpu": _cpu_name(),
            "cores": os.cpu_count(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "pinocchio": pin.__version__,
            "coforce": __version__,
            "quick": quick,
        }
    }
    stage("controller steps")
    for name in ("liu-arimoto-explicit", "liu-arimoto-implicit"):
        setup, _ = load_and_build(str(library_path(name)), ["scenario.duration_s=0.5"])
        ctl = setup.controller
        y = Measurement(t=0.123, q=setup.q0, dq=setup.dq0, f=np.array([9.5]))
        m = ctl.initial_memory()
        out[f"{name} controller step"] = _time_calls(
            lambda: ctl.step(0.123, y, m), calls=calls, repeats=repeats
        )
    model, data = setup.robot.model, setup.robot.new_data()
    q, v, a = setup.q0, setup.dq0, np.zeros(setup.robot.n)
    out["pin.rnea (PUMA 560)"] = _time_calls(
        lambda: pin.rnea(model, data, q, v, a), calls=calls * 10, repeats=repeats
    )
    step = out["liu-arimoto-explicit controller step"]["median_us"]
    out["explicit step / rnea"] = {"ratio": step / out["pin.rnea (PUMA 560)"]["median_us"]}
    # closed loop, with the scenario's integrator (RK4 at 1 ms) and the cheaper alternatives:
    # the loop (the desired motion tabulated first), and a normal run, which solves the desired
    # motion as it goes (every sample within the task's first period)
    stage("closed loop, three integrators")
    dur = 0.5 if quick else 2.0
    for integ, normal in (("rk4", False), ("rk2", False), ("euler", False), ("rk4", True)):
        rtf, cpu, resid = [], [], 0.0
        for _ in range(3 if quick else 5):
            setup, _ = load_and_build(
                str(library_path("liu-arimoto-explicit")),
                [f"scenario.duration_s={dur}", f"sim.integrator={integ!r}"],
            )
            if not normal:
                setup = _tabulated(setup, setup.controller.period_s, dur)
            c0 = time.thread_time()
            res = simulate(
                setup.plant,
                setup.controller,
                q0=setup.q0,
                dq0=setup.dq0,
                duration_s=dur,
                desired=setup.desired,
                sensor=setup.sensor,
                tau_init=setup.tau_init,
            )
            cpu.append(dur / max(time.thread_time() - c0, 1e-9))
            rtf.append(dur / res.wall_time_s)
            resid = float(np.max(np.abs(res.trajectory["phi"])))
        if normal:
            label = (
                "a normal run's real-time factor, desired motion solved during the run (RK4 1 ms)"
            )
        elif integ == "rk4":
            label = "closed loop real-time factor (explicit, 1 kHz, RK4 1 ms)"
        else:
            label = f"closed loop real-time factor, {integ} 1 ms"
        out[label] = {
            "median": statistics.median(rtf),
            "min": min(rtf),
            "max": max(rtf),
            "cpu_time_median": statistics.median(cpu),
            "simulated_s": dur,
            "runs": len(rtf),
            "max_constraint_residual": resid,
        }
    stage("compiled inner loop")
    out.update(_inner_loop_bench(quick))
    stage("set-up of a run")
    out.update(_setup_bench(quick))
    stage("planar load")
    out.update(_grasp_bench(quick))
    stage("two-PUMA cooperation")
    out.update(_cooperation_bench(quick))
    stage("rigid-grasp laws")
    out.update(_law_bench(quick))
    stage("batched scenarios")
    out.update(_batch_bench(quick))
    stage("roboticstoolbox comparison")
    out.update(_rtb_bench(quick))
    stage("scaling with N")
    out["scaling"] = _scaling(quick)
    if not quick:
        stage("profile")
        out["profile"] = _profile_puma_loop()
    stage("distributed runtime")
    out.update(_runtime_bench(quick))
    stage("dask sweep")
    out.update(_sweep_bench(quick))
    out["targets"] = {
        "controller step median_us": 20.0,
        "simulation realtime_factor": 30.0,
        "rigid grasp realtime_factor N=3/100/1000": [200.0, 20.0, 2.0],
    }
    return out


def _tabulated(setup, T: float, duration_s: float):
    """The setup with its desired motion solved before (a table): the loop's cost alone."""
    import dataclasses

    from coforce.trajectories.joint import DesiredTrajectory

    rows = [setup.desired.at(k * T) for k in range(int(round(duration_s / T)) + 2)]
    table = DesiredTrajectory(
        T, *(np.array([getattr(r, a) for r in rows]) for a in ("q", "dq", "ddq", "f"))
    )
    setup.controller.desired = table
    return dataclasses.replace(setup, desired=table)


def _pinocchio_floor(robot, q, v, *, calls: int, repeats: int) -> dict:
    """The Pinocchio calls one RK4 sample of the arm on a surface needs, from Python: four
    computeAllTerms (one per stage), the joint Jacobians and their rate, the tool's frame
    Jacobian and its rate, and H⁻¹."""
    import pinocchio as pin

    model, data, fid = robot.model, robot.new_data(), robot.ee_id
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def floor():
        for _ in range(4):
            pin.computeAllTerms(model, data, q, v)
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        pin.getFrameJacobian(model, data, fid, lwa)
        pin.getFrameJacobianTimeVariation(model, data, fid, lwa)
        pin.computeMinverse(model, data, q)

    return _time_calls(floor, calls=calls, repeats=repeats)


def _inner_loop_bench(quick: bool) -> dict:
    """One 1 ms sample of the PUMA on the moving plane (RK4 1 ms, explicit law, the desired
    motion tabulated before) on the compiled inner loop and on the Python path, beside the
    Pinocchio-call floor of that sample, measured interleaved in this run."""
    from coforce.kinds.pipeline import load_and_build
    from coforce.scenarios.library import library_path
    from coforce.sim.simulate import simulate

    dur, reps = (0.25, 3) if quick else (1.0, 7)
    T = 1e-3
    per = {"compiled": [], "python": [], "floor": []}
    setups = {}
    for mode in ("compiled", "python"):
        setup, _ = load_and_build(
            str(library_path("liu-arimoto-explicit")),
            [f"scenario.duration_s={dur}", f"sim.inner_loop={mode!r}"],
        )
        setups[mode] = _tabulated(setup, T, dur)
    K = int(round(dur / T))
    for _ in range(reps):
        for mode, setup in setups.items():
            res = simulate(
                setup.plant,
                setup.controller,
                q0=setup.q0,
                dq0=setup.dq0,
                duration_s=dur,
                desired=setup.desired,
                sensor=setup.sensor,
                tau_init=setup.tau_init,
            )
            per[mode].append(res.wall_time_s / K * 1e6)
        setup = setups["compiled"]
        fl = _pinocchio_floor(setup.robot, setup.q0, setup.dq0, calls=200, repeats=1)
        per["floor"].append(fl["median_us"])
    c, p, f = (statistics.median(per[k]) for k in ("compiled", "python", "floor"))
    ratios = [a / b for a, b in zip(per["compiled"], per["floor"])]
    return {
        "one arm, 1 ms sample (RK4 1 ms), compiled inner loop / Pinocchio-call floor": {
            "ratio": statistics.median(ratios),
            "ratio_max": 1.5,
            "compiled_us": c,
            "python_us": p,
            "floor_us": f,
            "realtime_factor": 1e6 * T / c,
            "min": min(ratios),
            "max": max(ratios),
        },
        "one arm, the Python path / the compiled inner loop (same run)": {
            "ratio": p / c,
        },
    }


def _cooperation_bench(quick: bool) -> dict:
    """Two PUMA 560 in a closed chain (Liu & Arimoto 1996, Sec. 6), explicit cooperation law,
    1 kHz, RK4 1 ms: the compiled inner loop and the Python path, interleaved in this run
    (target: the compiled loop at 10x real time or more)."""
    from coforce.kinds.pipeline import load_and_build
    from coforce.scenarios.library import library_path
    from coforce.sim.cooperation_simulate import simulate_cooperation

    dur, reps = (0.5, 1) if quick else (1.0, 5)
    setups = {
        mode: load_and_build(
            str(library_path("cooperation-puma-explicit")),
            [f"scenario.duration_s={dur}", f"sim.inner_loop={mode!r}"],
        )[0]
        for mode in ("compiled", "python")
    }
    rtf = {"compiled": [], "python": []}
    cpu = {
        "compiled": [],
        "python": [],
    }  # this thread's CPU time (not BLAS threads spinning): less sensitive to load
    resid = 0.0
    for _ in range(reps):
        for mode, coop in setups.items():
            c0 = time.thread_time()
            res = simulate_cooperation(
                coop.plant, coop.controllers, q0=coop.q0, dq0=coop.dq0, duration_s=dur
            )
            cpu[mode].append(dur / max(time.thread_time() - c0, 1e-9))
            rtf[mode].append(dur / res.wall_time_s)
            resid = max(resid, float(np.max(np.abs(res.trajectory["phi"]))))
    c, p = statistics.median(rtf["compiled"]), statistics.median(rtf["python"])
    return {
        "two-PUMA cooperation, explicit, 1 kHz, RK4 1 ms": {
            "median": c,
            "min": min(rtf["compiled"]),
            "max": max(rtf["compiled"]),
            "target": 10.0,
            "python_median": p,
            "compiled_over_python": c / p,
            "cpu_time_median": statistics.median(cpu["compiled"]),
            "python_cpu_time_median": statistics.median(cpu["python"]),
            "simulated_s": dur,
            "runs": reps,
            "max_constraint_residual": resid,
        },
    }


def _setup_bench(quick: bool) -> dict:
    """The set-up (read, check, model, desired motion, gain check, plant) of a 4 s and a 600 s
    run: the desired motion is solved in chunks as the run goes, so both cost the same."""
    import importlib.metadata

    from coforce.kinds.pipeline import prepare

    names = ["liu-arimoto-explicit"]
    try:
        importlib.metadata.distribution("example-robot-data")
        names.append("panda-explicit-tilting-plane")
    except importlib.metadata.PackageNotFoundError:
        pass
    out = {}
    for name in names:
        for dur in (4.0, 600.0):
            times = []
            for _ in range(2 if quick else 3):
                t0 = time.perf_counter()
                prepare(name, [f"scenario.duration_s={dur}"])
                times.append(time.perf_counter() - t0)
            out[f"set-up of {name}, {dur:g} s run"] = {
                "setup_s": statistics.median(times),
                "min_s": min(times),
                "max_s": max(times),
            }
    return out


def _grasp_setup(n: int, integrator: str, *, k_I: float = 2.0, plan=None, inner_loop: str = "auto"):
    """N robots evenly on the rim of the paper's load, inward squeeze of 21.9 N each, the
    shipped scenario's gains, decentralized law (B14 + B20), trapezoid of the paper's Sec. III.C,
    case (a); ``inner_loop``: the plant's and the bank's path (coforce.kernels)."""
    from coforce.control.rigid_grasp import (
        DecentralizedSqueezeController,
        GraspGains,
        RobotBank,
        RobotPlan,
    )
    from coforce.models.grasp import Grasp, grasp_points_on_circle
    from coforce.sim.grasp_plant import GraspPlant, LoadParams
    from coforce.trajectories.load import Trapezoid

    g = Grasp(grasp_points_on_circle(0.1, 0.3 + 2 * np.pi * np.arange(n) / n))
    plant = GraspPlant(
        g, 1.5, LoadParams(1.0, 0.004), dt_s=1e-3, integrator=integrator, inner_loop=inner_loop
    )
    plan = plan or Trapezoid((0, 0, 0), (0, 0.3, 0.1), 2.0, 0.5, 0.5)
    f = 21.9 * g.inward_normals(0.0)
    ctls = [
        DecentralizedSqueezeController(
            i,
            RobotPlan(plan, tuple(g.r[i])),
            GraspGains(3000.0, 100.0, k_I),
            period_s=1e-3,
            f_des=f[i],
        )
        for i in range(n)
    ]
    return plant, RobotBank(ctls, plan, g.r, inner_loop=inner_loop), plan, f


def _grasp_bench(quick: bool) -> dict:
    """The planar load under the decentralized law, N = 3, 100, 1000: the compiled inner loop
    and the Python path (the same kernels interpreted; shorter runs where it is slow),
    interleaved in one run so their ratio is measured under the same load."""
    from coforce.signals import StackedMeasurements
    from coforce.sim.grasp_simulate import simulate_grasp

    out = {}
    dur = 0.5 if quick else 2.0
    for integ in ("rk4", "euler"):
        for n in (3, 100, 1000):
            setups = {m: _grasp_setup(n, integ, inner_loop=m) for m in ("compiled", "python")}
            durs = {"compiled": dur, "python": dur if n <= 3 else (0.02 if quick else 0.1)}
            rtf = {"compiled": [], "python": []}
            for _ in range(2 if quick else 3):
                for mode, (plant, bank, plan, f) in setups.items():
                    res = simulate_grasp(plant, bank, plan=plan, duration_s=durs[mode], f_des=f)
                    rtf[mode].append(durs[mode] / res.wall_time_s)
            for mode in ("compiled", "python"):
                med = statistics.median(rtf[mode])
                # the compiled path's figure carries the target (bench_rows); the Python path's
                # is named apart
                key = (
                    f"rigid grasp N = {n}, decentralized, {integ} 1 ms"
                    if mode == "compiled"
                    else f"planar load N = {n}, decentralized, {integ} 1 ms, Python path, real-time factor"
                )
                out[key] = {
                    **({} if mode == "compiled" else {"ratio": med}),  # (the table's row)
                    "median": med,
                    "min": min(rtf[mode]),
                    "max": max(rtf[mode]),
                    "simulated_s": durs[mode],
                    "runs": len(rtf[mode]),
                    "wall_per_step_us": 1e3 / med,
                }
            out[f"planar load N = {n}, {integ}: compiled inner loop / Python path"] = {
                "ratio": statistics.median(rtf["compiled"]) / statistics.median(rtf["python"])
            }
    for mode in ("compiled", "python"):
        plant, bank, plan, f = _grasp_setup(3, "rk4", inner_loop=mode)
        x, v, fm = plant.grasp.positions(np.zeros(3)), np.zeros((3, 2)), f.copy()
        mem = bank.initial_memory()
        ys = StackedMeasurements(np.full(3, 0.7), x, v, fm)
        out[f"rigid grasp bank step, N = 3 (all robots), {mode} kernels"] = _time_calls(
            lambda bank=bank, ys=ys, mem=mem: bank.step_all(0.7, ys, mem),
            calls=300 if quick else 1000,
            repeats=5,
        )
    return out


#: seconds of each real-time figure of the distributed runtime (``coforce bench
#: --runtime-seconds``); None: 2 s with ``quick``, 10 s otherwise
RUNTIME_SECONDS: float | None = None


def _runtime_bench(quick: bool, seconds: float | None = None) -> dict:
    """The distributed runtime (coforce.runtime), processes on this machine over loopback:
    lock-step throughput for 2 and 3 robots; in real time, beside the middleware's floor (a
    bare Zenoh ping-pong at 1 kHz, the same pacing and settings), one arm at 1 kHz
    (liu-arimoto-explicit) and two arms at 500 Hz (cooperation-planar-explicit): deadline miss
    rate, plant overruns, round trips. Each real-time figure runs ``seconds`` (default
    :data:`RUNTIME_SECONDS`, else 2 s with ``quick`` and 10 s without); without ``quick`` they
    are measured again with one core kept busy by another process. The load average and the
    opt-in scheduling (coforce.runtime.realtime) are recorded with them. Skipped without
    eclipse-zenoh."""
    try:
        import zenoh  # noqa: F401
    except ImportError:
        return {
            "distributed runtime": {
                "skipped": "eclipse-zenoh not installed (pip install '.[runtime]')"
            }
        }
    import json
    import tempfile
    from pathlib import Path

    from coforce.runtime.nodes import launch

    seconds = float(seconds or RUNTIME_SECONDS or (2.0 if quick else 10.0))
    out = {}
    dur = 0.5 if quick else 2.0
    with tempfile.TemporaryDirectory() as tmp:
        for name, n in (("cooperation-planar-explicit", 2), ("rigid-grasp-trapezoid", 3)):
            rc, folder, _ = launch(name, out_dir=Path(tmp) / "ls", duration_s=dur, timeout_s=300)
            if folder is None:
                continue
            meta = json.loads((folder / "meta.json").read_text())
            steps = int(round(dur / 1e-3)) + 1
            out[f"distributed lock-step, {n} robots ({name})"] = {
                "steps_per_s": steps / meta["wall_time_s"],
                "status": meta["status"],
            }
        passes = [(False, None)] if quick else [(False, None), (True, None), (True, 50)]
        for busy, fifo in passes:
            with _busy_core(busy):
                out.update(_realtime_figures(Path(tmp), seconds, busy=busy, fifo=fifo))
    return out


def _realtime_figures(tmp, seconds: float, *, busy: bool, fifo: int | None = None) -> dict:
    """The floor and the two real-time runs of :func:`_runtime_bench`, ``seconds`` each;
    ``fifo``: every node (and both ping-pong processes) under SCHED_FIFO at this priority, by
    the opt-in environment (coforce.runtime.realtime; each figure says what held)."""
    import json
    from pathlib import Path

    from coforce.runtime.nodes import launch
    from coforce.runtime.pingpong import floor
    from coforce.runtime.realtime import FIFO_ENV

    tag = (", one core busy" if busy else "") + (f", SCHED_FIFO {fifo}" if fifo else "")
    was = os.environ.get(FIFO_ENV)
    if fifo:
        os.environ[FIFO_ENV] = str(int(fifo))  # the nodes' environment (never this process's)
    else:
        os.environ.pop(FIFO_ENV, None)
    out = {}
    try:
        fl = floor(seconds, rate_hz=1000.0, size=200)
        out[f"Zenoh ping-pong floor, 1 kHz, 200 B{tag} (overruns: the pinger's late starts)"] = {
            "miss_rate": fl["miss_rate"],
            "rtt_median_us": fl["rtt_median_us"],
            "rtt_p99_us": fl["rtt_p99_us"],
            "plant_overruns": fl["late_start"],
            "seconds": seconds,
            "load_average": os.getloadavg(),
            "scheduling": fl["scheduling"],
        }
        for name, period, label in (
            ("liu-arimoto-explicit", 1e-3, "1 kHz, 1 arm"),
            ("cooperation-planar-explicit", 2e-3, "500 Hz, 2 arms"),
        ):
            rc, folder, _ = launch(
                name,
                out_dir=Path(tmp) / "rt",
                mode="realtime",
                duration_s=seconds,
                overrides=[f"control.period_s={period}"],
                watchdog_periods=10**6,  # count the misses, never stop the run
                timeout_s=300 + 3 * seconds,
            )
            if folder is None:
                continue
            meta = json.loads((folder / "meta.json").read_text())
            if not (folder / "runtime.json").exists():  # the plant stopped before its run
                out[f"distributed real-time {label} ({name}){tag}"] = {
                    "status": meta.get("status"),
                    "diagnosis": meta.get("diagnosis"),
                    "seconds": seconds,
                    "load_average": os.getloadavg(),
                }
                continue
            rt = json.loads((folder / "runtime.json").read_text())
            rob = rt["robots"]
            sent = max(1, sum(r["sent"] for r in rob))
            out[f"distributed real-time {label} ({name}){tag}"] = {
                "rtt_median_us": float(
                    np.median([r["rtt_median_us"] for r in rob if r["rtt_median_us"]] or [np.nan])
                ),
                "rtt_p99_us": float(
                    np.max([r["rtt_p99_us"] for r in rob if r["rtt_p99_us"]] or [np.nan])
                ),
                "miss_rate": sum(r["deadline_misses"] for r in rob) / sent,
                "miss_rate_max": 0.01,  # the target: at most 1 % of the deadlines missed
                "plant_overruns": rt["plant_overruns"],
                "plant_overrun_rate": rt["plant_overruns"] / max(1, rob[0]["sent"]),
                "plant_step_us": rt.get("plant_step_us"),
                "plant_handoff_us": rt.get("handoff_us"),  # Zenoh's thread to the plant's
                "longest_miss_run": max(
                    [
                        x["length"]
                        for r in rob
                        for x in (r.get("miss_runs") or {}).get("longest", [])
                    ]
                    or [0]
                ),
                "controller_compute_median_us": [
                    (r.get("controller") or {}).get("compute_median_us") for r in rob
                ],
                "wall_per_simulated_s": meta["wall_time_s"] / seconds,
                "status": meta["status"],
                "seconds": seconds,
                "load_average": os.getloadavg(),
                "scheduling": rt.get("scheduling"),
            }
    finally:
        if was is None:
            os.environ.pop(FIFO_ENV, None)
        else:
            os.environ[FIFO_ENV] = was
    return out


class _busy_core:
    """With ``on``: one core kept busy by another process (a Python busy loop) inside, stopped
    by its id after."""

    def __init__(self, on: bool):
        self.on, self.proc = on, None

    def __enter__(self):
        if self.on:
            import subprocess
            import sys

            self.proc = subprocess.Popen([sys.executable, "-c", "while 1: pass"])
            time.sleep(0.5)
        return self

    def __exit__(self, *exc):
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait(timeout=10)
        return False


def _law_bench(quick: bool) -> dict:
    """One step of each rigid-grasp law: per robot (as a controller process runs it) and the
    centralized one (all robots)."""
    from coforce.control.rigid_grasp import (
        AdmittanceFollower,
        CentralizedSqueezeController,
        GraspGains,
        PDMotionController,
    )
    from coforce.signals import Measurement, StackedMeasurements

    plant, bank, plan, f = _grasp_setup(3, "rk4")
    g = plant.grasp
    rp = bank.controllers[1].plan
    y = Measurement(0.7, g.positions(np.zeros(3))[1], np.zeros(2), f[1].copy(), robot=1)
    gains = GraspGains(3000.0, 100.0, 2.0)
    laws = {
        "PD (B14)": PDMotionController(1, rp, gains, period_s=1e-3, f_ff=f[1]),
        "decentralized squeeze (B14 + B20)": bank.controllers[1],
        "admittance follower": AdmittanceFollower(
            1,
            rp,
            gains,
            period_s=1e-3,
            f_des=f[1],
            M_a_kg=1.0,
            D_a_N_s_m=50.0,
            K_a_N_m=200.0,
            x0=y.q,
        ),
    }
    out = {}
    calls, reps = (300, 5) if quick else (2000, 9)
    for name, c in laws.items():
        m = c.initial_memory()
        for mode in ("compiled", "python"):  # the law's kernels compiled (as in a bank) or not
            c.compiled = mode == "compiled"
            key = (
                f"rigid-grasp controller step, {name}, one robot"
                if mode == "compiled"
                else f"rigid-grasp law on the Python path, {name}, one robot"
            )
            out[key] = _time_calls(lambda c=c, m=m: c.step(0.7, y, m), calls=calls, repeats=reps)
    x, v = g.positions(np.zeros(3)), np.zeros((3, 2))
    ys = StackedMeasurements(np.full(3, 0.7), x, v, f)
    for mode in ("compiled", "python"):
        cen = CentralizedSqueezeController(
            g, plan, [gains] * 3, period_s=1e-3, f_des=f, inner_loop=mode
        )
        mem = cen.initial_memory()
        key = (
            "rigid-grasp controller step, centralized (B18), all 3 robots"
            if mode == "compiled"
            else "rigid-grasp law on the Python path, centralized (B18), all 3 robots"
        )
        out[key] = _time_calls(
            lambda cen=cen, mem=mem: cen.step_all(0.7, ys, mem), calls=calls, repeats=reps
        )
    return out


def _batch_bench(quick: bool) -> dict:
    """B planar-load scenarios (different k_I): the batched path (one vectorised step of all B
    per sample, for when the law runs as Python) against them one by one on the Python path,
    its target; and one by one on the compiled inner loop, which needs no batching."""
    from coforce.sim.grasp_batch import simulate_grasp_batch
    from coforce.sim.grasp_simulate import simulate_grasp

    B, dur = (20, 0.5) if quick else (100, 1.0)
    plant, _, plan, f = _grasp_setup(3, "rk4")
    kIs = np.linspace(0.5, 8.0, B)
    some = max(5, B // 10)  # one by one: a tenth of them, scaled (the cost is the same for each)
    one = {}
    for mode in ("python", "compiled"):
        p_m = _grasp_setup(3, "rk4", inner_loop=mode)[0]
        banks = [_grasp_setup(3, "rk4", k_I=k, plan=plan, inner_loop=mode)[1] for k in kIs[:some]]
        t0 = time.perf_counter()
        for bk in banks:
            simulate_grasp(p_m, bk, plan=plan, duration_s=dur, f_des=f)
        one[mode] = (time.perf_counter() - t0) * B / some
    banks = [_grasp_setup(3, "rk4", k_I=k, plan=plan)[1] for k in kIs]
    res = simulate_grasp_batch(plant, banks, duration_s=dur)
    if res["status"] != "complete":
        raise CoforceError(f"the batch benchmark run ended {res['status']}: {res['diagnosis']}")
    return {
        f"batch of {B} planar-load scenarios vs one by one on the Python path": {
            "ratio": one["python"] / res["wall_time_s"],
            "one_by_one_s": one["python"],
            "batch_s": res["wall_time_s"],
            "compiled_one_by_one_s": one["compiled"],
            "target": 10.0,
        }
    }


def _rtb_bench(quick: bool) -> dict:
    """The same closed loop on two libraries: the free PUMA 560 under computed torque (RK4, 1 ms,
    1 kHz), coforce's Pinocchio model against roboticstoolbox-python's DH Puma560 with its own
    dynamics (``pip install '.[bench]'``)."""
    try:
        import roboticstoolbox as rtb
    except ImportError:
        return {
            "vs roboticstoolbox-python": {
                "skipped": "roboticstoolbox-python not installed (pip install '.[bench]')"
            }
        }
    import pinocchio as pin

    from coforce.models.robot import Robot

    dur = 0.2 if quick else 1.0
    K, h = int(round(dur / 1e-3)), 1e-3
    qd = lambda t: 0.3 * np.sin(2 * np.pi * 0.5 * t) * np.ones(6)  # noqa: E731
    qdd_d = lambda t: -0.3 * (np.pi) ** 2 * np.sin(np.pi * t) * np.ones(6)  # noqa: E731
    Kp, Kd = 100.0, 20.0

    def loop(inv, fwd, q0):
        q, v = q0.copy(), np.zeros(6)
        t0 = time.perf_counter()
        for k in range(K):
            t = k * h
            tau = inv(q, v, qdd_d(t) + Kp * (qd(t) + q0 - q) - Kd * v)  # computed torque
            a1 = fwd(q, v, tau)
            a2 = fwd(q + 0.5 * h * v, v + 0.5 * h * a1, tau)
            a3 = fwd(q + 0.5 * h * (v + 0.5 * h * a1), v + 0.5 * h * a2, tau)
            a4 = fwd(q + h * (v + 0.5 * h * a2), v + h * a3, tau)
            q, v = q + h * v + h * h / 6 * (a1 + a2 + a3), v + h / 6 * (a1 + 2 * (a2 + a3) + a4)
        return dur / (time.perf_counter() - t0)

    robot = Robot.from_builtin("puma560")
    model, data = robot.model, robot.new_data()
    cf = loop(
        lambda q, v, a: pin.rnea(model, data, q, v, a),
        lambda q, v, tau: pin.aba(model, data, q, v, tau),
        np.array([0.0, 0.8, -2.6, 0, -0.6, 0]),
    )
    p = rtb.models.DH.Puma560()
    rt = loop(
        lambda q, v, a: p.rne(q, v, a),
        lambda q, v, tau: p.accel(q, v, tau),
        np.asarray(p.qn, float),
    )
    return {
        "free PUMA, computed torque, RK4 1 ms: coforce (Pinocchio) vs roboticstoolbox-python": {
            "ratio": cf / rt,
            "coforce_realtime_factor": cf,
            "rtb_realtime_factor": rt,
            "target": 50.0,
        }
    }


def _scaling(quick: bool) -> dict:
    """Wall time per simulated second against N: decentralized (RobotBank) and centralized (B18)
    on the compiled path (the decentralized bank in the compiled inner loop, the centralized law
    sample by sample), and decentralized on the Python path (shorter runs)."""
    from coforce.control.rigid_grasp import CentralizedSqueezeController, GraspGains
    from coforce.sim.grasp_simulate import simulate_grasp

    Ns = (3, 10, 30, 100) if quick else (3, 10, 30, 100, 300, 1000)
    dur = 0.2 if quick else 0.5
    out = {
        "N": list(Ns),
        "inner_loop": "compiled",
        "decentralized_s_per_s": [],
        "centralized_s_per_s": [],
        "python_decentralized_s_per_s": [],
    }
    for n in Ns:
        plant, bank, plan, f = _grasp_setup(n, "rk4", inner_loop="compiled")
        res = simulate_grasp(plant, bank, plan=plan, duration_s=dur, f_des=f)
        out["decentralized_s_per_s"].append(res.wall_time_s / dur)
        # the Python path (the same kernels interpreted), shorter runs where it is slow
        d_py = (0.05 if quick else 0.2) if n <= 30 else (0.01 if quick else 0.03)
        p_py, b_py, _, _ = _grasp_setup(n, "rk4", inner_loop="python")
        res = simulate_grasp(p_py, b_py, plan=plan, duration_s=d_py, f_des=f)
        out["python_decentralized_s_per_s"].append(res.wall_time_s / d_py)
        cen = CentralizedSqueezeController(
            plant.grasp,
            plan,
            [GraspGains(3000.0, 100.0, 2.0)] * n,
            period_s=1e-3,
            f_des=f,
            inner_loop="compiled",
        )
        res = simulate_grasp(plant, cen, plan=plan, duration_s=dur, f_des=f)
        out["centralized_s_per_s"].append(res.wall_time_s / dur)
    N = np.log(np.asarray(Ns, float))
    for k in ("decentralized", "centralized", "python_decentralized"):
        y = np.log(np.asarray(out[f"{k}_s_per_s"]))
        out[f"{k}_slope_large_N"] = float(np.polyfit(N[-3:], y[-3:], 1)[0])  # ≈ 1: linear in N
    return out


def plot_scaling(sc: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2), constrained_layout=True)
    for k, lab in (
        ("decentralized", "decentralized (B14 + B20), one bank, compiled"),
        ("centralized", "centralized (B18), compiled"),
        ("python_decentralized", "decentralized, the Python path"),
    ):
        if f"{k}_s_per_s" not in sc:
            continue
        ax.loglog(
            sc["N"], sc[f"{k}_s_per_s"], "o-", label=f"{lab}: slope {sc[f'{k}_slope_large_N']:.2f}"
        )
    ax.loglog(
        sc["N"],
        [sc["decentralized_s_per_s"][-1] * n / sc["N"][-1] for n in sc["N"]],
        "k:",
        lw=0.8,
        label="linear in N",
    )
    ax.axhline(1.0, color="r", lw=0.8, ls="--", label="real time")
    ax.set_xlabel("robots N")
    ax.set_ylabel("wall time per simulated second [s]")
    ax.set_title("planar rigid-grasp load, RK4 1 ms, 1 kHz control", fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    save_figure(fig, path, dpi=100)


def _profile_puma_loop() -> list[str]:
    """Where the PUMA closed loop spends its time: the top cProfile entries (own time)."""
    import cProfile
    import io
    import pstats

    from coforce.kinds.pipeline import load_and_build
    from coforce.scenarios.library import library_path
    from coforce.sim.simulate import simulate

    setup, _ = load_and_build(
        str(library_path("liu-arimoto-explicit")), ["scenario.duration_s=0.5"]
    )
    pr = cProfile.Profile()
    pr.enable()
    simulate(
        setup.plant,
        setup.controller,
        q0=setup.q0,
        dq0=setup.dq0,
        duration_s=0.5,
        desired=setup.desired,
        sensor=setup.sensor,
        tau_init=setup.tau_init,
    )
    pr.disable()
    buf = io.StringIO()
    pstats.Stats(pr, stream=buf).sort_stats("tottime").print_stats(8)
    return [
        ln for ln in buf.getvalue().splitlines() if ln.strip() and ("(" in ln or "ncalls" in ln)
    ][:10]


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

    from coforce.sweep import ONE_THREAD, SweepSpec, parse_param, run_sweep, warm_worker

    def spec_of(n: int, dur: float) -> SweepSpec:
        return SweepSpec(
            "liu-arimoto-explicit",
            [parse_param("gains.lam=" + ",".join(f"{0.0005 * (k + 1):g}" for k in range(n)))],
            fixed=[f"scenario.duration_s={dur:g}"],
        )

    # (runs, simulated seconds each, repeats, judged against the >= 1.8x target): a few runs
    # long enough for the steady-state ratio, and (full) a hundred short ones: their throughput
    plans = [(4, 1.0, 1, True)] if quick else [(8, 3.0, 3, True), (100, 0.25, 1, False)]
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        # serial first, with no cluster alive (idle workers and the scheduler would slow it: measured)
        serials = {
            n: [
                run_sweep(
                    spec_of(n, dur), out_dir=Path(tmp) / f"s{n}-{rep}", serial=True, figures=False
                )["wall_s"]
                for rep in range(reps)
            ]
            for n, dur, reps, _ in plans
        }
        t0 = time.perf_counter()
        cluster = LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            env=ONE_THREAD,
        )
        client = Client(cluster)
        client.run(warm_worker, "liu-arimoto-explicit")  # workers ready: coforce, its kernels
        startup = time.perf_counter() - t0
        try:
            pars = {
                n: [
                    run_sweep(
                        spec_of(n, dur),
                        out_dir=Path(tmp) / f"p{n}-{rep}",
                        scheduler=cluster.scheduler_address,
                        figures=False,
                    )["wall_s"]
                    for rep in range(reps)
                ]
                for n, dur, reps, _ in plans
            }
        finally:
            client.close()
            cluster.close()
    for n, dur, _, judged in plans:
        serial, par = statistics.median(serials[n]), statistics.median(pars[n])
        out[f"dask sweep, {n} runs of {dur:g} s, 2 workers vs serial"] = {
            "runs_per_s": n / par,
            "serial_runs_per_s": n / serial,
            "ratio": serial / par,
            "min": min(serials[n]) / max(pars[n]),
            "max": max(serials[n]) / min(pars[n]),
            "serial_s": serial,
            "dask_s": par,
            "startup_s": startup,
            "ratio_with_startup": serial / (par + startup),
            "judged": judged,
        }
    return out


def _target(k: str, v: dict) -> tuple[str, bool | None]:
    """The project's target for a figure (docs/performance.md), and whether this run met it (None: no target)."""
    if "miss_rate_max" in v:
        return f"≤ {100 * v['miss_rate_max']:g} % missed", v["miss_rate"] <= v["miss_rate_max"]
    if "median_us" in v and "controller step" in k:
        return "≤ 20 µs", v["median_us"] <= 20.0
    if k == "explicit step / rnea":
        return "≤ 15×", v["ratio"] <= 15.0
    if "ratio_max" in v:
        return f"≤ {v['ratio_max']:g}×", v["ratio"] <= v["ratio_max"]
    if "ratio_with_startup" in v:
        if not v.get("judged", True):  # a throughput, reported
            return "", None
        return "≥ 1.8×", v["ratio"] >= 1.8
    if "target" in v:  # a ratio, or a real-time factor (in CPU time where measured, else wall)
        val = v["ratio"] if "ratio" in v else v.get("cpu_time_median", v["median"])
        return f"≥ {v['target']:g}×", val >= v["target"]
    if "rigid grasp N" in k and "rk4" in k:
        n = int(k.split("N = ")[1].split(",")[0])
        goal = {3: 200.0, 100: 20.0, 1000: 2.0}[n]
        return f"≥ {goal:g}×", v["median"] >= goal
    if "closed loop real-time factor (explicit" in k:
        return "≥ 30×", v.get("cpu_time_median", v["median"]) >= 30.0
    if "setup_s" in v:
        return "≤ 2 s", v["setup_s"] <= 2.0
    return "", None


def bench_rows(res: dict) -> list[tuple]:
    """The table of ``coforce bench`` (also the report's): rows of (figure, median, min, max,
    target, met) as strings, met True/False/None (no target)."""
    rows = []
    for k, v in res.items():
        if k in ("machine", "targets", "scaling", "profile"):
            continue
        target, ok = _target(k, v)
        if "skipped" in v:
            row = (k, v["skipped"], "", "")
        elif "setup_s" in v:
            row = (k, f"{v['setup_s']:.2f} s", f"{v['min_s']:.2f}", f"{v['max_s']:.2f}")
        elif "steps_per_s" in v:
            row = (k, f"{v['steps_per_s']:.0f} steps/s", "", "")
        elif "miss_rate" in v:
            row = (
                k + f" (round trip median / p99; {v['plant_overruns']} plant overruns)",
                f"{v['rtt_median_us']:.0f} / {v['rtt_p99_us']:.0f} µs",
                f"misses {100 * v['miss_rate']:.2f} %",
                "",
            )
        elif "median_us" in v:
            row = (k, f"{v['median_us']:.2f} µs", f"{v['min_us']:.2f}", f"{v['max_us']:.2f}")
        elif "ratio_max" in v:
            row = (
                k + f" (compiled {v['compiled_us']:.0f} µs, Python path {v['python_us']:.0f} µs, "
                f"floor {v['floor_us']:.0f} µs per sample; {v['realtime_factor']:.0f}× real time)",
                f"{v['ratio']:.2f}×",
                f"{v['min']:.2f}",
                f"{v['max']:.2f}",
            )
        elif "ratio_with_startup" in v:
            row = (
                k
                + f" (serial {v['serial_s']:.1f} s, dask {v['dask_s']:.1f} s + start-up {v['startup_s']:.1f} s; "
                f"{v['ratio_with_startup']:.2f}× with start-up; {v['runs_per_s']:.1f} runs/s against "
                f"{v['serial_runs_per_s']:.1f} serially)",
                f"{v['ratio']:.2f}×",
                f"{v['min']:.2f}",
                f"{v['max']:.2f}",
            )
        elif "coforce_realtime_factor" in v:
            row = (
                k
                + f" (coforce {v['coforce_realtime_factor']:.1f}× real time, rtb {v['rtb_realtime_factor']:.2f}×)",
                f"{v['ratio']:.1f}×",
                "",
                "",
            )
        elif "batch_s" in v:
            row = (
                k + f" (one by one {v['one_by_one_s']:.2f} s, batch {v['batch_s']:.2f} s; one by "
                f"one on the compiled inner loop {v['compiled_one_by_one_s']:.2f} s)",
                f"{v['ratio']:.1f}×",
                "",
                "",
            )
        elif "ratio" in v:
            row = (k, f"{v['ratio']:.1f}×", "", "")
        elif "rigid grasp N" in k:
            row = (
                k + f" ({v['wall_per_step_us']:.0f} µs/step)",
                f"{v['median']:.1f}×",
                f"{v['min']:.1f}",
                f"{v['max']:.1f}",
            )
        elif "cpu_time_median" in v:  # judged in CPU time; the wall-clock median beside it
            row = (
                k
                + f" (in this thread's CPU time; wall {v['median']:.2f}× ({v['min']:.2f}-{v['max']:.2f}); "
                f"|φ| ≤ {v['max_constraint_residual']:.0e})",
                f"{v['cpu_time_median']:.2f}×",
                "",
                "",
            )
        else:
            row = (
                k + f" (|φ| ≤ {v['max_constraint_residual']:.0e})",
                f"{v['median']:.2f}×",
                f"{v['min']:.2f}",
                f"{v['max']:.2f}",
            )
        rows.append((*row, target, ok))
    return rows


def print_bench(res: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    m = res["machine"]
    c = Console()
    c.print(
        f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy {m['numpy']}, pinocchio {m['pinocchio']}, coforce {m['coforce']}"
    )
    t = Table(title="coforce bench")
    for col in ("figure", "median", "min", "max", "target", "met"):
        t.add_column(col)
    for *row, target, ok in bench_rows(res):
        met = "" if ok is None else ("[green]pass[/]" if ok else "[red]miss[/]")
        t.add_row(*row, target, met)
    c.print(t)
    sc = res.get("scaling")
    if sc:
        c.print(
            "scaling, wall time per simulated second [s] (N: decentralized / centralized, "
            "compiled / decentralized, the Python path): "
            + ", ".join(
                f"{n}: {d:.3g} / {z:.3g} / {p:.3g}"
                for n, d, z, p in zip(
                    sc["N"],
                    sc["decentralized_s_per_s"],
                    sc["centralized_s_per_s"],
                    sc.get("python_decentralized_s_per_s", [float("nan")] * len(sc["N"])),
                )
            )
            + f"; log-log slope at large N {sc['decentralized_slope_large_N']:.2f} / "
            f"{sc['centralized_slope_large_N']:.2f} / {sc.get('python_decentralized_slope_large_N', float('nan')):.2f}"
        )
    if res.get("profile"):
        c.print("where the PUMA closed loop spends its time (cProfile, own time):")
        for ln in res["profile"]:
            c.print("  " + ln, markup=False, highlight=False)
