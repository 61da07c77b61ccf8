"""The cooperation law of this tree against an earlier copy of it, interleaved in one process.

    git show d52d288:src/coforce/control/cooperation.py > /tmp/cooperation_before.py
    python benchmarks/ab_cooperation_law.py /tmp/cooperation_before.py

On the cooperation-planar-explicit setup (two planar 3R arms, explicit law, RK4 1 ms): both
laws' trajectories must be bit-identical; then one law step (arm 0, on a state of the run,
with and without its diagnostics) and the whole loop, before and after in alternating pairs.
Prints the medians [µs] and the median of the pairs' after/before ratios (min … max).
"""

from __future__ import annotations

import importlib.util
import statistics
import sys
import time
import timeit

import numpy as np

from coforce.kinds.pipeline import load_and_build
from coforce.scenarios.library import library_path
from coforce.signals import Measurement
from coforce.sim.cooperation_simulate import simulate_cooperation


def _load(path: str):
    spec = importlib.util.spec_from_file_location("cooperation_before", path)
    mod = sys.modules[spec.name] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _pairs(run_before, run_after, n: int) -> tuple[float, float, list[float]]:
    """Medians of n alternating (before, after) pairs and the pairs' after/before ratios."""
    b, a = [], []
    for i in range(n):
        for fn, out in (
            ((run_before, b), (run_after, a)) if i % 2 == 0 else ((run_after, a), (run_before, b))
        ):
            out.append(fn())
    return statistics.median(b), statistics.median(a), [y / x for x, y in zip(b, a)]


def _line(label: str, before: float, after: float, ratios: list[float], unit: str) -> str:
    return (
        f"{label}: before {before:.1f} {unit}, after {after:.1f} {unit}, after/before "
        f"{statistics.median(ratios):.3f} ({min(ratios):.3f} … {max(ratios):.3f})"
    )


def main(path: str, pairs: int = 8, duration_s: float = 0.5) -> None:
    old = _load(path)
    setup, _ = load_and_build(
        str(library_path("cooperation-planar-explicit")), [f"scenario.duration_s={duration_s}"]
    )
    new = list(setup.controllers)
    before = [
        old.CooperativeArmController(c.arm, c.chain, c.plan, c.gains, period_s=c.period_s)
        for c in new
    ]

    def loop(ctls):
        return simulate_cooperation(
            setup.plant, ctls, q0=setup.q0, dq0=setup.dq0, duration_s=duration_s
        )

    ra, rb = loop(new), loop(before)
    tr, K = ra.trajectory, len(ra.trajectory)
    if not all(
        np.array_equal(tr[k], rb.trajectory[k], equal_nan=True) for k in rb.trajectory.signals
    ):
        raise SystemExit("the two laws' trajectories differ")
    print(f"trajectories bit-identical ({K} samples)")
    k = K // 2
    y = Measurement(
        t=float(tr.t[k]), q=tr["q"][k][:3].copy(), dq=tr["dq"][k][:3].copy(), f=tr["f"][k].copy()
    )

    def one_step(c, want_info):
        m = c.initial_memory()
        fn = lambda: c.step(y.t, y, m, want_info=want_info)  # noqa: E731
        return min(timeit.repeat(fn, number=1000, repeat=3)) / 1000 * 1e6

    for wi in (False, True):
        res = _pairs(lambda: one_step(before[0], wi), lambda: one_step(new[0], wi), 2 * pairs)
        print(_line(f"law step, want_info={wi}", *res, "µs"))

    def per_step(ctls):
        t0 = time.perf_counter()
        loop(ctls)
        return (time.perf_counter() - t0) / K * 1e6

    res = _pairs(lambda: per_step(before), lambda: per_step(new), pairs)
    print(_line("whole loop, 2 arms, RK4 1 ms", *res, "µs/step"))


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    main(sys.argv[1])
