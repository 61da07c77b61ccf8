"""The scripts in examples/ run, and their closed loops do what the theory guarantees.

Every ``examples/*.py`` must expose ``main(duration_s, out=None) -> dict`` returning the
metrics of :func:`coforce.results.metrics.compute_metrics` (plus ``"status"``).
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
DURATION_S = 1.0  # shorter than the examples' default (2 s); enough for the transients to die out


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(f"coforce_example_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_there_are_examples():
    assert EXAMPLES, "no examples/*.py found"


@pytest.fixture(scope="module", params=EXAMPLES, ids=lambda p: p.stem)
def metrics(request) -> dict:
    module = _load(request.param)
    assert hasattr(module, "main"), f"{request.param.name} has no main()"
    return module.main(duration_s=DURATION_S)


def test_example_completes(metrics):
    assert metrics["status"] == "complete"


def test_example_keeps_the_constraint(metrics):
    # The plant enforces φ = 0 (index-1 DAE + Baumgarte); measured: 2.7e-12 for explicit_on_sphere.
    assert metrics["max_constraint_residual"] < 1e-6


def test_example_joint_error_converges(metrics):
    # Theorem 2: Δq → 0 (tangentially at rate γ once s ≈ 0). explicit_on_sphere, 1 s:
    # 0.0513 rad → 9.6e-4 rad, a 53-fold reduction (at 2 s: 340-fold, floor ∝ sample time).
    assert metrics["final_joint_error_rad"] * 10 < metrics["initial_joint_error_rad"]


def test_example_force_error_converges(metrics):
    # Theorem 3: Δf → 0. explicit_on_sphere, 1 s: 0.277 N → 3.5e-3 N, a 78-fold reduction;
    # what remains is the sampling floor (it halves when the sample time halves).
    assert metrics["final_force_error_N"] * 10 < metrics["initial_force_error_N"]


def test_example_keeps_contact(metrics):
    # f > 0: the surface pushes, never pulls (measured minimum 4.72 N for f_d = 5 N).
    assert metrics["min_contact_force_N"] > 0


@pytest.mark.parametrize(
    "path", [p for p in EXAMPLES if p.name == "explicit_on_sphere.py"], ids=lambda p: p.stem
)
def test_example_runs_as_a_script(path, tmp_path):
    proc = subprocess.run(
        [sys.executable, str(path.relative_to(ROOT)), "--duration", "0.3", "--out", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "max_constraint_residual" in proc.stdout
    assert (tmp_path / "overview.png").is_file()
