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
    out["targets"] = {"controller step median_us": 20.0, "simulation realtime_factor": 30.0}
    return out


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
        if "median_us" in v:
            target = "≤ 20 µs" if "controller step" in k else ""
            t.add_row(k, f"{v['median_us']:.2f} µs", f"{v['min_us']:.2f}", f"{v['max_us']:.2f}", target)
        elif "ratio" in v:
            t.add_row(k, f"{v['ratio']:.1f}×", "", "", "")
        else:
            t.add_row(k + f" (|φ| ≤ {v['max_constraint_residual']:.0e})", f"{v['median']:.1f}×", f"{v['min']:.1f}", f"{v['max']:.1f}",
                      "≥ 30×" if "RK4" in k else "")
    c.print(t)
