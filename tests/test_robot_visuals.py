"""The robots' look: every shipped URDF draws each link that has mass, the visual model loads
and follows the same joints as the dynamic model (locked fingers, tool and payload frames
included), and the visuals leave the dynamics unchanged."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from importlib import resources

import numpy as np
import pinocchio as pin
import pytest

from coforce.errors import ModelError
from coforce.models.robot import BUILTIN_ROBOTS, Robot

ASSETS = resources.files("coforce.models") / "assets"


def _urdfs():
    return sorted(
        p for d in ASSETS.iterdir() if d.is_dir() for p in d.iterdir() if p.name.endswith(".urdf")
    )


@pytest.mark.parametrize("urdf", _urdfs(), ids=lambda p: p.name)
def test_every_link_with_mass_has_a_visual(urdf):
    root = ET.parse(str(urdf)).getroot()
    massive = [
        link.get("name")
        for link in root.iter("link")
        if link.find("inertial/mass") is not None
        and float(link.find("inertial/mass").get("value")) > 0
    ]
    assert massive, "a shipped arm has links with mass"
    missing = [n for n in massive if root.find(f"link[@name='{n}']/visual") is None]
    assert not missing, f"{urdf.name}: links with mass and no <visual>: {missing}"


@pytest.mark.parametrize("name", BUILTIN_ROBOTS)
def test_builtin_visual_model_loads_and_follows_q(name):
    robot = Robot.from_builtin(name, tool_offset_m=(0.0, 0.0, 0.05)).with_payload(0.3)
    vmodel, geom = robot.visual_model()
    assert geom.ngeoms >= 3
    assert vmodel.nq == robot.model.nq
    assert [vmodel.names[j] for j in range(1, vmodel.njoints)] == [
        robot.model.names[j] for j in range(1, robot.model.njoints)
    ]
    kinds = {type(o.geometry).__name__ for o in geom.geometryObjects}
    assert kinds <= {"Cylinder", "Box", "Sphere", "Capsule"}, kinds
    # the last link's visual moves with the last joint, as the end-effector does
    q0 = pin.neutral(robot.model)
    q1 = q0.copy()
    q1[0] += 0.5
    vdata = vmodel.createData()
    gdata = geom.createData()
    placements = []
    for q in (q0, q1):
        pin.forwardKinematics(vmodel, vdata, q)
        pin.updateGeometryPlacements(vmodel, vdata, geom, gdata)
        placements.append(gdata.oMg[geom.ngeoms - 1].translation.copy())
    assert np.linalg.norm(placements[1] - placements[0]) > 1e-3


def test_visuals_leave_the_dynamics_unchanged():
    """The model built from the URDF with visuals has the inertias written in it (the same
    numbers as the generator's table for the PUMA)."""
    robot = Robot.from_builtin("puma560", armature=False)
    m = robot.model
    masses = [m.inertias[j].mass for j in range(1, m.njoints)]
    assert masses == pytest.approx([0.0, 17.4, 4.8, 0.82, 0.34, 0.09])
    H = pin.crba(m, m.createData(), np.array([0.1, -0.4, 0.3, 0.2, -0.5, 0.7]))
    assert H[0, 0] > 0 and np.allclose(H, H.T)


def test_panda_visual_model_has_meshes_and_locked_fingers():
    zoo = pytest.importorskip("coforce.models.zoo")
    try:
        robot = zoo.load_model("panda", tool_offset_m=(0.0, 0.0, 0.1))
    except ModelError as exc:
        pytest.skip(str(exc))
    vmodel, geom = robot.visual_model()
    assert vmodel.nq == robot.model.nq == 7
    meshes = [o.meshPath for o in geom.geometryObjects if o.meshPath]
    assert meshes and all(p.endswith((".dae", ".stl", ".obj")) for p in meshes)
    assert all(not p.startswith("package://") for p in meshes)
    # the fingers are there, held in place
    assert any("finger" in o.name for o in geom.geometryObjects)


def test_robot_built_in_code_has_no_visuals():
    robot = Robot(pin.buildSampleModelManipulator(), "effector_body")
    with pytest.raises(ModelError, match="not loaded from a URDF"):
        robot.visual_model()
