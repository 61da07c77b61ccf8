"""Shared fixtures: the PUMA 560 stand-in, the paper's plane, a prepared paper scenario."""

from __future__ import annotations

import numpy as np
import pytest

from coforce.models import Robot, TiltingPlane

# A configuration on the paper's circle (IK branch of the shipped scenarios).
Q_NOMINAL = np.array([0.357, 1.513, -3.544, -0.629, -0.433, 0.841])


@pytest.fixture(scope="session")
def puma() -> Robot:
    return Robot.from_builtin("puma560", tool_offset_m=(0.0, 0.0, 0.1))


@pytest.fixture(scope="session")
def plane() -> TiltingPlane:
    return TiltingPlane()


@pytest.fixture(scope="session")
def explicit_setup():
    from coforce.kinds.pipeline import load_and_build
    from coforce.scenarios.library import library_path

    setup, _ = load_and_build(
        str(library_path("liu-arimoto-explicit")), ["scenario.duration_s=1.0"]
    )
    return setup


@pytest.fixture(scope="session")
def implicit_setup():
    from coforce.kinds.pipeline import load_and_build
    from coforce.scenarios.library import library_path

    setup, _ = load_and_build(
        str(library_path("liu-arimoto-implicit")), ["scenario.duration_s=1.0"]
    )
    return setup


def edited_scenario(tmp_path, name: str, edit, filename: str = "edited.toml"):
    """Write library scenario ``name`` after ``edit(data)`` to a TOML file in ``tmp_path``."""
    import tomllib

    from coforce.results.toml_writer import write_toml
    from coforce.scenarios.library import library_path

    data = tomllib.loads(library_path(name).read_text())
    edit(data)
    p = tmp_path / filename
    p.write_text(write_toml(data))
    return p


@pytest.fixture(scope="session")
def new_user(tmp_path_factory):
    """A new user's first command, exactly as the README gives it: ``coforce reproduce`` with no
    options, in a fresh folder. Shared by the full-reproduction test, the README test (which checks
    that this is the README's command) and the browser test (which opens the report it wrote)."""
    import os
    from types import SimpleNamespace

    from coforce.cli import main

    cwd = tmp_path_factory.mktemp("new-user")
    args = ["reproduce"]
    old = os.getcwd()
    os.chdir(cwd)
    try:
        rc = main(list(args))
    finally:
        os.chdir(old)
    return SimpleNamespace(cwd=cwd, out=cwd / "coforce-out", args=args, rc=rc)


#: one short run of each kind (a shipped scenario, 0.3 s), for the scene, the viewer and the export
SHORT_RUNS = (
    "liu-arimoto-explicit",
    "cooperation-puma-explicit",
    "rigid-grasp-trapezoid",
    "dual-puma-box-move",
)


@pytest.fixture(scope="session")
def short_runs(tmp_path_factory) -> dict:
    """Scenario name → its run folder (``coforce run NAME --duration 0.3``), one per kind."""
    from coforce.kinds.pipeline import run_scenario

    out = tmp_path_factory.mktemp("short-runs")
    folders = {}
    for name in SHORT_RUNS:
        res = run_scenario(name, out_dir=out, duration_s=0.3, figures=False)
        assert res.status == "complete", (name, res.diagnosis)
        folders[name] = res.folder
    return folders


#: session and module fixtures that do expensive work (a full reproduction, whole runs) for
#: several tests. Under pytest-xdist (``-n 2 --dist loadgroup``, pyproject.toml) each worker
#: process would build its own copy, so every test that uses one of them gets the same
#: ``xdist_group``: they run in one worker and the work is done once.
SHARED_FIXTURES = (
    "new_user",
    "reproduced_explicit",
    "box_move",
    "box_setup",
    "metrics",
    "short_runs",
)
#: modules kept whole in one worker: the fuzz tests count the scenarios they checked per module,
#: the interrupt tests draw their waits from one seeded generator in test order
WHOLE_MODULES = ("test_fuzz_scenarios.py", "test_interrupt.py")


def pytest_collection_modifyitems(config, items):
    for item in items:
        names = getattr(item, "fixturenames", ())
        group = next((f for f in SHARED_FIXTURES if f in names), None)
        if group is None and item.path.name in WHOLE_MODULES:
            group = item.path.stem
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))
    # the tests of the full reproduction first (a stable sort): under xdist (with
    # --no-loadscope-reorder, work goes out in this order) one worker starts the suite's longest
    # piece of work at once while the other takes everything else
    items.sort(key=lambda item: "new_user" not in getattr(item, "fixturenames", ()))


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error):
    """Under xdist: the lines a worker left for the terminal (the fuzz tests' count) are printed
    here, by the controller."""
    tr = node.config.pluginmanager.get_plugin("terminalreporter")
    for line in getattr(node, "workeroutput", {}).get("report_lines", []):
        if tr is not None:
            tr.write_line("\n" + line)
