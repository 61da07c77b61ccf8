"""A refactor changes no result: every shipped scenario, run at the short duration of
tests/golden.py, gives the metrics recorded in tests/golden_metrics.json before the one-engine
redesign (by tools/record_golden.py on the main of 2026-12-16), every number equal to 1e-9
relative (timings excluded), on the Python path (coforce.kernels).

One exception: a metric that is round-off by construction keeps no relative digits under a
reordering of the arithmetic (the kernels of coforce.kernels), so it is compared absolutely:
- a constraint residual (named ``*residual*``, |φ| ≈ 1e-12 m) and the cooperation's
  ``sum_dP_max`` (the sum over the arms of the internal-force integrals, zero in exact
  arithmetic, ≈ 1e-11), to NAMED_ATOL;
- a metric whose recorded value is itself below ROUNDOFF_ATOL (SI units: rad, m, N), the
  round-off of a quantity zero in exact arithmetic (the load angle of a symmetric rigid-grasp
  run, ≈ 1e-17 rad; its squeeze error, ≈ 1e-14 N), to ROUNDOFF_ATOL.
Both are many orders below what the claims on them require (1e-9)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from coforce.kinds.pipeline import run_scenario
from golden import DURATIONS, REAL_TIME, comparable

GOLDEN = json.loads((Path(__file__).parent / "golden_metrics.json").read_text())
RTOL = 1e-9
NAMED_ATOL = 1e-14  # (module docstring)
NAMED = ("residual", "sum_dP_max")
ROUNDOFF_ATOL = 1e-12  # (module docstring)


def _diff(path: str, want, got, out: list[str]) -> None:
    if isinstance(want, dict):
        if not isinstance(got, dict) or set(want) != set(got):
            missing, extra = set(want) - set(got or {}), set(got or {}) - set(want)
            out.append(f"{path}: keys differ (missing {sorted(missing)}, new {sorted(extra)})")
            return
        for k in want:
            _diff(f"{path}.{k}", want[k], got[k], out)
    elif isinstance(want, list):
        if not isinstance(got, list) or len(want) != len(got):
            out.append(f"{path}: {want!r} != {got!r}")
            return
        for i, (a, b) in enumerate(zip(want, got)):
            _diff(f"{path}[{i}]", a, b, out)
    elif isinstance(want, float) and isinstance(got, (int, float)) and not isinstance(got, bool):
        leaf = path.rsplit(".", 1)[-1]
        atol = NAMED_ATOL if any(r in leaf for r in NAMED) else 0.0
        if abs(want) < ROUNDOFF_ATOL:
            atol = max(atol, ROUNDOFF_ATOL)
        if not (
            math.isclose(want, got, rel_tol=RTOL, abs_tol=atol)
            or (math.isnan(want) and math.isnan(got))
        ):
            out.append(
                f"{path}: {want!r} != {got!r} (rel {abs(got - want) / max(abs(want), 1e-300):.2e})"
            )
    elif want != got:
        out.append(f"{path}: {want!r} != {got!r}")


def test_every_shipped_scenario_is_in_the_golden_file():
    from coforce.scenarios.library import library_names

    assert sorted(GOLDEN) == sorted(DURATIONS) == sorted(set(library_names()) - set(REAL_TIME))


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_metrics_equal_the_golden_file(name, tmp_path, monkeypatch):
    # the reference path (Pinocchio's algorithms, the kernels run as Python); the compiled
    # path is held equal to it by tests/test_compiled.py
    monkeypatch.setenv("COFORCE_INNER_LOOP", "python")
    want = GOLDEN[name]
    r = run_scenario(name, out_dir=tmp_path, duration_s=want["duration_s"], figures=False)
    assert r.status == want["status"], r.diagnosis
    problems: list[str] = []
    _diff(name, want["metrics"], comparable(r.metrics), problems)
    assert not problems, "\n".join(problems)


def test_the_comparison_can_fail():
    problems: list[str] = []
    _diff("x", {"a": 1.0, "b": [1, 2]}, {"a": 1.0 + 1e-8, "b": [1, 3]}, problems)
    assert len(problems) == 2
    _diff("y", {"a": 1e-17, "b": 1e-11}, {"a": 5e-13, "b": 2e-11}, problems)
    assert len(problems) == 3  # round-off compared absolutely, a small value that is not is not
