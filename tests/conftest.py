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
